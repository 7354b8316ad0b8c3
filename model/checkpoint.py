"""Loading official E.T.Track checkpoints safely and strictly."""

from __future__ import annotations

import pickle
import warnings
from collections.abc import Mapping
from pathlib import Path

import torch

from ettrack.common.errors import EttrackError
from ettrack.common.params import StatusParams

from .ettrack import ETTrack


class CheckpointError(EttrackError):
    """The checkpoint is missing, unreadable or of another architecture."""


# The demo weights shipped with the package (``make train-demo`` reproduces them): what
# ``ettrack-export OUT_DIR`` exports when no checkpoint is given.
DEMO_WEIGHTS = Path(__file__).resolve().parent / "weights" / "ettrack_demo.pth"
# The lost-target thresholds measured for the demo weights, recorded in the manifest of every export of them:
# the sigmoid score, fitted on generated absence clips (seeds 5000-5009) by the rule of
# scripts/measure_absence_score.py --fit (``lost`` on at most 5 % of the updates where the tracker is on the
# target; ``track_above`` the absent frames' 95th percentile). Figures: docs/redetect.md, "Thresholds".
DEMO_STATUS = StatusParams(lost_below=0.179, track_above=0.934, frames=3, quantity="score")
# A checkpoint may carry a sentence about what it is; the export copies it into the manifest and the
# runtime prints it, so demo weights never pass for the authors'.
NOTE_KEY = "ettrack_note"
DEMO_NOTE = ("these are ettrack's demo weights, trained on synthetic data only (make train-demo): "
             "they show the tools working; for real tracking export the official E.T.Track checkpoint")


def strip_module_prefix(state: Mapping[str, torch.Tensor], prefix: str = "module.") -> dict[str, torch.Tensor]:
    """The authors' loader strips a leading ``module.`` (DataParallel) prefix."""
    if state and all(k.startswith(prefix) for k in state):
        return {k[len(prefix):]: v for k, v in state.items()}
    return dict(state)


#: How a file torch.save wrote begins: a zip archive (torch >= 1.6) or the legacy format's pickle (protocol 2+).
_ZIP_MAGIC, _PICKLE_MAGIC = b"PK\x03\x04", b"\x80"


def _one_line(text: str, limit: int = 200) -> str:
    first = " ".join(text.split())
    return first if len(first) <= limit else first[: limit - 3] + "..."


def _load(path: str | Path) -> object:
    """``torch.load(path, weights_only=True)``, with a one-line CheckpointError naming what is wrong with the file.

    A file that does not begin as torch.save writes it (a text file, an image,
    an ONNX graph) is named as such before torch sees it: torch's unpickler
    answers those with whatever its parser hit (``KeyError: 101`` for a text
    file). Any failure of torch.load itself is reported by its first sentence,
    since a corrupt archive can surface as any exception type.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a folder, not a .pth file")
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as e:
        raise CheckpointError(f"cannot read checkpoint {path}: {e.strerror or e}") from None
    if not head:
        raise CheckpointError(f"checkpoint is empty: {path}")
    if not (head.startswith(_ZIP_MAGIC) or head.startswith(_PICKLE_MAGIC)):
        kind = "a text file" if _looks_like_text(head) else "not a file torch.save wrote"
        raise CheckpointError(f"{path} is not a PyTorch checkpoint ({kind}, beginning {head[:16]!r})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. "Detected pickle protocol 4": the outcome is what matters
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        reason = str(e)
        if "Weights only load failed" in reason:
            detail = reason.split("WeightsUnpickler error:", 1)[-1].split("Check the documentation", 1)[0]
            raise CheckpointError(f"cannot read checkpoint {path}: it holds Python objects other than tensors and "
                                  f"plain containers, which are not loaded ({_one_line(detail, 120)})") from None
        raise CheckpointError(f"cannot read checkpoint {path}: {_one_line(reason) or 'corrupt pickle'}") from None
    except Exception as e:  # a damaged archive can raise any type (KeyError, IndexError, ...); the message names it
        raise CheckpointError(f"cannot read checkpoint {path} (corrupt or truncated?): "
                              f"{_one_line(str(e)) or type(e).__name__}") from None


def _looks_like_text(head: bytes) -> bool:
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:  # may also be UTF-8 cut mid-character at 64 bytes: then "not torch.save's" is still true
        return False
    return all(c.isprintable() or c.isspace() for c in text)


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Read either official format (dict with ``state_dict`` or a bare state dict) with weights_only=True."""
    obj = _load(path)
    if isinstance(obj, Mapping) and "state_dict" in obj and isinstance(obj["state_dict"], Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"{path} holds no state dict (expected a dict of tensors, or a dict with 'state_dict')")
    return strip_module_prefix(obj)


def _summarise(keys: list[str], limit: int = 5) -> str:
    shown = ", ".join(keys[:limit])
    more = f", ... ({len(keys) - limit} more)" if len(keys) > limit else ""
    return f"{len(keys)}: {shown}{more}"


def check_architecture(model: torch.nn.Module, state: Mapping[str, torch.Tensor]) -> None:
    """Raise CheckpointError naming the missing, unexpected and mis-shaped keys."""
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    wrong_shape = [
        f"{k} {tuple(state[k].shape)} vs {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    if missing or unexpected or wrong_shape:
        parts = ["checkpoint does not match the E.T.Track architecture"]
        if missing:
            parts.append(f"missing keys {_summarise(missing)}")
        if unexpected:
            parts.append(f"unexpected keys {_summarise(unexpected)}")
        if wrong_shape:
            parts.append(f"keys of the wrong shape {_summarise(wrong_shape)}")
        raise CheckpointError("; ".join(parts))


def load_model(path: str | Path) -> ETTrack:
    """Load a checkpoint strictly into a CPU :class:`ETTrack` in eval mode."""
    state = read_state_dict(path)
    model = ETTrack()
    check_architecture(model, state)
    model.load_state_dict(state, strict=True)
    return model.eval()


def _half(name: str, t: torch.Tensor) -> torch.Tensor:
    if not t.is_floating_point():
        return t
    h = t.detach().to(torch.float16)
    if not torch.isfinite(h).all():
        raise ValueError(f"{name}: values beyond float16's range, cannot store it as float16")
    return h


def save_checkpoint(model: torch.nn.Module, path: str | Path, epoch: int = 0, half: bool = False,
                    note: str | None = None, **extra) -> None:
    """Write ``model`` in the official file format: ``state_dict`` with ``module.`` prefixes.

    ``half`` stores the floating tensors as float16 (half the size; :func:`load_model`
    loads them into the float32 model); ``note`` is stored under ``NOTE_KEY``.
    """
    state = {f"module.{k}": (_half(k, v) if half else v) for k, v in model.state_dict().items()}
    if note is not None:
        extra[NOTE_KEY] = str(note)
    torch.save({"epoch": epoch, "state_dict": state, **extra}, path)


def checkpoint_note(path: str | Path) -> str | None:
    """The checkpoint's ``NOTE_KEY`` sentence (demo weights say what they are), else None."""
    obj = _load(path)
    note = obj.get(NOTE_KEY) if isinstance(obj, Mapping) else None
    return str(note) if isinstance(note, str) else None
