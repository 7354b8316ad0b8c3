"""ettrack.model: the faithful PyTorch definition of E.T.Track and its checkpoint loader."""

import ettrack.common  # noqa: F401  (first: turns the inference libraries' telemetry off)

from .checkpoint import (
    DEMO_NOTE,
    DEMO_STATUS,
    DEMO_WEIGHTS,
    CheckpointError,
    checkpoint_note,
    load_model,
    read_state_dict,
    save_checkpoint,
)
from .ettrack import ETTrack

__all__ = ["ETTrack", "CheckpointError", "DEMO_NOTE", "DEMO_STATUS", "DEMO_WEIGHTS", "checkpoint_note", "load_model", "read_state_dict",
           "save_checkpoint"]
