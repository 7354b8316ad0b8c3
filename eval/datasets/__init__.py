"""Readers of the standard single-object tracking benchmarks, for ``ettrack-eval``: one module per family.

:func:`load_dataset` finds the sequences of a dataset on disk and returns a
:class:`DatasetLoad`: the :class:`Sequence` objects that loaded and, apart,
the ones that did not (:class:`LoadFailure`, name + reason). Only a problem
with the *request* raises :class:`~ettrack.common.errors.InputError` (an
unknown format, a root that is missing or holds no sequence of the format,
``sequences`` names that match nothing); a problem with one sequence never
aborts the load. Ground truth is ``(T, 4)`` float64 ``x, y, w, h``, NaN where
unknown.

The formats are a registry (:data:`REGISTRY`), in the manner of pytracking's
evaluation package: :mod:`.otb`, :mod:`.uav`, :mod:`.nfs`, :mod:`.lasot`,
:mod:`.got10k`, :mod:`.trackingnet`, :mod:`.vot`, :mod:`.folder`, each giving
its ``FORMAT`` name, its ``LAYOUT`` and ``discover(root)``; what they share is
in :mod:`.base`. Each layout and quirk is written out in docs/eval.md.
"""

from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence as Seq
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from ettrack.common.errors import InputError
from ettrack.runtime.boxes import read_ground_truth

from . import folder, got10k, lasot, nfs, otb, trackingnet, uav, vot
from .base import Candidate, DatasetLoad, LoadFailure, Sequence, SequenceProblem
from .nfs import NFS_LENGTH_FIXES
from .otb import OTB_FRAME_RANGES
from .uav import UAV123_SPLITS

__all__ = [
    "ALIASES",
    "FORMATS",
    "LAYOUTS",
    "NFS_LENGTH_FIXES",
    "OTB_FRAME_RANGES",
    "REGISTRY",
    "UAV123_SPLITS",
    "DatasetFormat",
    "DatasetLoad",
    "LoadFailure",
    "Sequence",
    "load_dataset",
    "read_ground_truth",
]


@dataclass(frozen=True)
class DatasetFormat:
    """One benchmark family: its name, its layout (for messages), and how to find its sequences under a root."""

    name: str
    layout: str
    discover: Callable[[Path], list[Candidate]]

    @classmethod
    def of(cls, module: ModuleType) -> DatasetFormat:
        return cls(module.FORMAT, module.LAYOUT, module.discover)


#: The formats :func:`load_dataset` reads, by name, in the order ``--format`` lists them.
REGISTRY: dict[str, DatasetFormat] = {
    f.name: f for f in map(DatasetFormat.of, (otb, uav, nfs, lasot, got10k, trackingnet, vot, folder))
}
#: Dataset formats :func:`load_dataset` reads.
FORMATS: tuple[str, ...] = tuple(REGISTRY)
#: Other spellings accepted for a format.
ALIASES: dict[str, str] = {"uav123": "uav", "got-10k": "got10k", "tracking-net": "trackingnet"}
#: One-line description of each format's layout (used in error messages).
LAYOUTS: dict[str, str] = {name: f.layout for name, f in REGISTRY.items()}


def _unique_names(cands: list[Candidate], root: Path) -> None:
    """Rename clashing candidates to their path relative to root (the plain name stays an alias)."""
    seen: dict[str, int] = {}
    for c in cands:
        seen[c.name] = seen.get(c.name, 0) + 1
    for c in cands:
        if seen[c.name] > 1:
            try:
                rel = c.where.relative_to(root).as_posix()
            except ValueError:
                rel = c.where.as_posix()
            c.aliases = c.aliases + (c.name,)
            c.name = rel


def load_dataset(root: str | Path, fmt: str, sequences: Seq[str] | None = None) -> DatasetLoad:
    """Find and load the sequences of a ``fmt`` dataset under ``root``.

    ``fmt`` is one of :data:`FORMATS` (case-insensitive; ``uav123`` and
    ``got-10k`` are accepted too). ``sequences`` restricts the load to those
    names; a name also selects every sequence it is an alias of (an OTB
    folder name such as ``Jogging`` selects ``Jogging-1`` and ``Jogging-2``).
    ``None`` or an empty list loads everything.

    Returns a :class:`DatasetLoad`; per-sequence problems land in its
    ``failures``. Raises :class:`InputError` for an unknown format, a missing
    root, a root without sequences of that format, or requested names that
    match nothing.
    """
    key = str(fmt).strip().lower()
    key = ALIASES.get(key, key)
    if key not in REGISTRY:
        raise InputError(f"unknown dataset format {fmt!r}; expected one of: {', '.join(FORMATS)}")
    base = Path(root).expanduser()
    layout = LAYOUTS[key]
    if not base.exists():
        raise InputError(f"dataset root not found: {base} (expected the {key} layout: {layout})")
    if not base.is_dir():
        raise InputError(f"dataset root is not a folder: {base} (expected the {key} layout: {layout})")
    try:
        cands = REGISTRY[key].discover(base)
    except OSError as exc:
        raise InputError(f"cannot list dataset root {base}: {exc.strerror or exc}") from None
    if not cands:
        raise InputError(f"no {key} sequences found under {base}; expected the layout {layout}")
    _unique_names(cands, base)

    if sequences:
        wanted = list(dict.fromkeys(str(s) for s in sequences))
        picked = [c for c in cands if c.name in wanted or any(a in wanted for a in c.aliases)]
        known = {c.name for c in picked} | {a for c in picked for a in c.aliases}
        missing = [w for w in wanted if w not in known]
        if missing:
            listing = ", ".join(c.name for c in cands[:8]) + (", ..." if len(cands) > 8 else "")
            raise InputError(
                f"sequence{'s' if len(missing) > 1 else ''} not found in {base} ({key}): "
                f"{', '.join(missing)} (found {len(cands)}: {listing})"
            )
        cands = picked

    loaded: list[Sequence] = []
    failures: list[LoadFailure] = []
    for c in cands:
        try:
            seq = c.load()
        except SequenceProblem as exc:
            failures.append(LoadFailure(c.name, str(exc)))
            continue
        except OSError as exc:
            failures.append(LoadFailure(c.name, f"cannot read {exc.filename or c.where}: {exc.strerror or exc}"))
            continue
        except (InputError, ValueError) as exc:
            failures.append(LoadFailure(c.name, str(exc)))
            continue
        seq.name = c.name
        loaded.append(seq)
    return DatasetLoad(root=base, fmt=key, sequences=loaded, failures=failures)
