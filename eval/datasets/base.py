"""What every benchmark reader shares: the :class:`Sequence` it returns, and the readers of files and folders.

A reader module (one per benchmark family: :mod:`.otb`, :mod:`.uav`, ...)
finds :class:`Candidate` sequences under a root and loads each with
:func:`make_sequence`, which checks what every format must satisfy (one box
per frame, a usable first box, per-frame attributes of the right length). A
problem with one sequence is a :class:`SequenceProblem`: the registry
(:func:`ettrack.eval.datasets.load_dataset`) turns it into a
:class:`LoadFailure` and loads the others.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ettrack.common.errors import InputError
from ettrack.common.geometry import Box
from ettrack.runtime.boxes import read_ground_truth
from ettrack.runtime.sources import list_images, natural_key

__all__ = ["Candidate", "DatasetLoad", "LoadFailure", "Sequence", "SequenceProblem", "check_length", "discover_listed",
           "frame_number", "image_dir", "images_in", "list_dirs", "make_sequence", "own_name", "read_boxes",
           "read_flags", "read_list_file", "select_frames"]


def own_name(path: Path) -> str:
    """A folder's name as given (a symlinked sequence keeps its link's name), '.' and '..' made absolute."""
    return Path(os.path.abspath(path)).name


@dataclass(eq=False)
class Sequence:
    """One benchmark sequence.

    Attributes:
        name: unique name within the load (``Jogging-1``, ``airplane-1`` ...).
        frames: the image files, in tracking order.
        ground_truth: ``(T, 4)`` float64 ``x, y, w, h`` with ``T = len(frames)``;
            NaN rows where the box is unknown.
        init_box: the first box (finite, ``w, h > 0``), ready for ``Tracker.init``.
        attributes: per-frame arrays of length ``T`` (bool for 0/1 flags, int
            otherwise): LaSOT ``full_occlusion`` / ``out_of_view``, GOT-10k
            ``cover`` / ``absence`` / ``cut_by_image``, VOT ``*.tag`` files.
        tags: sequence-level attributes when the dataset stores them on disk.
        path: the sequence folder.
        meta: extra key/value text (GOT-10k ``meta_info.ini``, LaSOT ``nlp``).
    """

    name: str
    frames: list[Path]
    ground_truth: np.ndarray
    init_box: Box
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    tags: list[str] = field(default_factory=list)
    path: Path | None = None
    meta: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def visible(self) -> np.ndarray | None:
        """Per-frame "target visible" mask from the attributes, or ``None``.

        LaSOT: not ``full_occlusion`` and not ``out_of_view`` (pytracking's
        ``target_visible``). GOT-10k: ``cover > 0`` (the got10k toolkit
        scores only those frames), else not ``absence``. Pass it to
        :func:`ettrack.eval.metrics.evaluate_sequence`.
        """
        a = self.attributes
        if "full_occlusion" in a or "out_of_view" in a:
            hidden = np.zeros(len(self), dtype=bool)
            for key in ("full_occlusion", "out_of_view"):
                if key in a:
                    hidden |= a[key].astype(bool)
            return ~hidden
        if "cover" in a:
            return a["cover"] > 0
        if "absence" in a:
            return ~a["absence"].astype(bool)
        return None

    def __repr__(self) -> str:
        return f"Sequence(name={self.name!r}, frames={len(self.frames)}, path={str(self.path) if self.path else None!r})"


class LoadFailure(NamedTuple):
    """A sequence that was found but could not be loaded."""

    name: str
    reason: str


@dataclass(eq=False)
class DatasetLoad:
    """What :func:`load_dataset` returns.

    ``sequences`` loaded, in dataset order (natural sort of the names, or
    ``list.txt`` order); ``failures`` were found but could not be loaded, each
    ``(name, reason)``. Iterating a ``DatasetLoad`` iterates ``sequences``.
    """

    root: Path
    fmt: str
    sequences: list[Sequence]
    failures: list[LoadFailure]

    def __iter__(self) -> Iterator[Sequence]:
        return iter(self.sequences)

    def __len__(self) -> int:
        return len(self.sequences)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.sequences]



class SequenceProblem(Exception):
    """A problem with one sequence: becomes a LoadFailure."""


@dataclass
class Candidate:
    """A sequence found on disk: its name, other names that select it, how to load it, where it is."""

    name: str
    aliases: tuple[str, ...]
    load: Callable[[], Sequence]
    where: Path


def list_dirs(folder: Path) -> list[Path]:
    return sorted(
        (d for d in folder.iterdir() if d.is_dir() and not d.name.startswith(".")),
        key=lambda d: natural_key(d.name),
    )


def images_in(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise SequenceProblem(f"image folder not found: {folder}")
    try:
        files = list_images(folder)
    except OSError as exc:
        raise SequenceProblem(f"cannot list {folder}: {exc.strerror or exc}") from None
    if not files:
        raise SequenceProblem(f"no images in {folder}")
    return files


def image_dir(seq_dir: Path, sub: str = "img") -> Path:
    d = seq_dir / sub
    return d if d.is_dir() else seq_dir


def read_boxes(path: Path) -> np.ndarray:
    try:
        return read_ground_truth(path)
    except InputError as exc:
        raise SequenceProblem(str(exc)) from None


def frame_number(p: Path) -> int | None:
    m = re.search(r"(\d+)$", p.stem)
    return int(m.group(1)) if m else None


def select_frames(frames: list[Path], first: int, last: int) -> list[Path]:
    """Frames numbered ``first..last`` (numbers from the file names, 1-based);
    by position when the names carry no numbers."""
    numbers = [frame_number(p) for p in frames]
    if all(n is not None for n in numbers):
        return [p for p, n in zip(frames, numbers, strict=True) if first <= n <= last]
    return frames[first - 1 : last]


def read_flags(path: Path) -> np.ndarray:
    """Per-frame integer labels: comma/space/newline separated; bool when all 0/1."""
    try:
        text = path.read_text(encoding="utf-8-sig").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SequenceProblem(f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if not text:
        return np.zeros(0, dtype=bool)
    try:
        values = np.array([float(t) for t in re.split(r"[,\s]+", text)], dtype=np.float64)
    except ValueError:
        raise SequenceProblem(f"{path} is not a list of numbers") from None
    if not np.all(np.isfinite(values)) or np.any(values != np.round(values)):
        raise SequenceProblem(f"{path} holds non-integer labels")
    ints = values.astype(np.int64)
    return ints.astype(bool) if np.isin(ints, (0, 1)).all() else ints


def check_length(values: np.ndarray, n: int, path: Path) -> None:
    if len(values) != n:
        raise SequenceProblem(f"{path.name} has {len(values)} values for {n} frames")


def make_sequence(
    name: str,
    frames: list[Path],
    gt: np.ndarray,
    gt_path: Path,
    *,
    path: Path,
    first_box_only: bool = False,
    attributes: dict[str, np.ndarray] | None = None,
    tags: list[str] | None = None,
    meta: dict[str, str] | None = None,
) -> Sequence:
    n = len(frames)
    if not n:
        raise SequenceProblem(f"no images for sequence {name}")
    if first_box_only and len(gt) == 1 and n > 1:
        gt = np.vstack([gt, np.full((n - 1, 4), np.nan)])
    if len(gt) != n:
        raise SequenceProblem(f"{n} frames but {len(gt)} ground-truth boxes in {gt_path}")
    first = gt[0]
    if not (np.all(np.isfinite(first)) and first[2] > 0 and first[3] > 0):
        raise SequenceProblem(f"first ground-truth box in {gt_path} is unusable: {first.tolist()}")
    for key, values in (attributes or {}).items():
        if len(values) != n:
            raise SequenceProblem(f"{key} has {len(values)} values for {n} frames")
    return Sequence(
        name=name,
        frames=frames,
        ground_truth=np.ascontiguousarray(gt, dtype=np.float64),
        init_box=(float(first[0]), float(first[1]), float(first[2]), float(first[3])),
        attributes=dict(attributes or {}),
        tags=list(tags or []),
        path=path,
        meta=dict(meta or {}),
    )


def read_list_file(path: Path) -> list[str]:
    try:
        return [ln.strip() for ln in path.read_text(encoding="utf-8-sig").splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None



def discover_listed(root: Path, loader: Callable[[Path], Sequence]) -> list[Candidate]:
    """Sequences named in root/list.txt (in that order) or else folders holding groundtruth.txt."""
    list_file = root / "list.txt"
    if list_file.is_file():
        names = read_list_file(list_file)
        return [Candidate(n, (), partial(loader, root / n), root / n) for n in names]
    return [Candidate(d.name, (), partial(loader, d), d) for d in list_dirs(root) if (d / "groundtruth.txt").is_file()]

