"""Small helpers several packages need: a file's sha256, timing statistics, atomic writes, optional imports."""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

from .errors import InputError, MissingExtraError

#: The extras that bring torch (its default Linux wheel is the CUDA build).
TORCH_EXTRAS = ("export", "train")

__all__ = ["atomic_path", "ettrack_version", "optional_import", "sha256_file", "timing_stats", "write_atomic"]


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks (checkpoints and graphs are tens of MB)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def timing_stats(seconds: Sequence[float]) -> dict[str, float]:
    """Median, p10, p90 and count of durations in milliseconds: the spread beside the median.

    Every timing the project reports goes through this, so the bench, the int8
    study and the live mode state the same statistics.
    """
    a = np.asarray(seconds, dtype=np.float64) * 1000.0
    if a.size == 0:
        return {"median_ms": float("nan"), "p10_ms": float("nan"), "p90_ms": float("nan"), "n": 0}
    return {"median_ms": float(np.median(a)), "p10_ms": float(np.percentile(a, 10)),
            "p90_ms": float(np.percentile(a, 90)), "n": int(a.size)}


@contextlib.contextmanager
def atomic_path(path: str | Path, mode: int | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed over ``path`` when the block succeeds.

    Readers (another process, a resumed run) see the old file or the new one,
    never half of one; on an exception the temporary file is removed and
    ``path`` is untouched. The new file gets ``mode``, else the permissions
    of the file it replaces, else 0o644.
    """
    path = Path(path)
    if mode is None:
        mode = path.stat().st_mode & 0o7777 if path.exists() else 0o644
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | Path, data: str | bytes, mode: int | None = None) -> None:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` through :func:`atomic_path`."""
    with atomic_path(path, mode) as tmp:
        tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)


def optional_import(module: str, extra: str, feature: str, *, name: str | None = None,
                    error: type[InputError] = MissingExtraError) -> ModuleType:
    """``import module``, or an ``error`` (:class:`MissingExtraError`) naming the extra that installs it (exit 2).

    ``feature`` is what needs it, for the message (``"ettrack-export"``,
    ``"--ray"``), ``name`` what to call the package there (default: the
    module's top-level name). Only a missing module becomes the error; any
    other failure of the import propagates. The torch extras point at the
    README's install section: a plain ``pip install`` of torch on Linux takes
    its CUDA build.
    """
    try:
        return importlib.import_module(module)
    except ImportError as e:
        hint = f"pip install 'ettrack[{extra}]'"
        if extra in TORCH_EXTRAS:
            hint += " (with -c constraints.txt for torch's CPU build: README, Install)"
        raise error(f"{feature} needs {name or module.split('.')[0]}, which is not installed here ({e}): {hint}") from None


def ettrack_version() -> str:
    """The installed ettrack's version (package metadata), ``"unknown"`` in a source tree that was never installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ettrack")
    except PackageNotFoundError:
        return "unknown"
