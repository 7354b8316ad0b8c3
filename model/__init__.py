"""ettrack.model: the faithful PyTorch definition of E.T.Track and its checkpoint loader."""

from .checkpoint import CheckpointError, load_model, read_state_dict, save_checkpoint, sha256_of
from .ettrack import ETTrack

__all__ = ["ETTrack", "CheckpointError", "load_model", "read_state_dict", "save_checkpoint", "sha256_of"]
