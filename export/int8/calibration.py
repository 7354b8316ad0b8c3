"""Calibration data: the clips, the crops the fp32 tracker feeds its graphs on them, and feeds.

Calibration crops are recorded from the runtime's own tracker rather than cut
at the ground-truth boxes, so int8 is calibrated on the pixels it will see,
both search sizes included (docs/int8.md, "Calibration").
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from onnxruntime.quantization import CalibrationDataReader

from ettrack.common.errors import EttrackError
from ettrack.common.geometry import Box
from ettrack.runtime import track_math as tm
from ettrack.runtime.boxes import GROUND_TRUTH_NAMES, find_ground_truth, parse_box, read_init_file, validate_box
from ettrack.runtime.data import BUNDLED_CLIP
from ettrack.runtime.loop import track_sequence
from ettrack.runtime.session import Backend, GraphPair, SessionConfig
from ettrack.runtime.sources import IMAGE_EXTENSIONS, FrameSource, open_source
from ettrack.runtime.tracker import Tracker

from ..graphs import ExportError
from ..recording import RecordingBackend

__all__ = [
    "CalibrationError", "CalibrationSet", "CalibrationSource", "FeedReader", "chunks_by_shape",
    "collect_calibration", "default_calibration_sources", "search_feeds", "template_feeds",
]

VIDEO_EXTENSIONS = frozenset({".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv"})


class CalibrationError(ExportError):
    """A calibration source cannot be used (missing, unreadable, no box) or gave no crops."""


def format_box(box: Sequence[float]) -> str:
    return ",".join(f"{v:g}" for v in box)


@dataclass(frozen=True)
class CalibrationSource:
    """A clip to calibrate on: frames + the initial box of the one target the fp32 tracker follows.

    ``path`` is an OTB-style sequence folder (``img/`` + a ground-truth file),
    a folder of images, a video file, or a folder holding one video next to its
    ground-truth file. ``box`` (x, y, w, h on the first frame) is required
    unless a ground-truth file is found (:func:`ettrack.runtime.boxes.find_ground_truth`).
    ``max_frames`` caps the frames tracked.
    """

    path: Path
    box: Box | None = None
    max_frames: int | None = None

    @classmethod
    def parse(cls, spec: str | os.PathLike, max_frames: int | None = None) -> CalibrationSource:
        """``PATH`` or ``PATH@x,y,w,h`` (the ``--calibration`` syntax); an existing path keeps its ``@``."""
        text = str(spec).strip()
        if not text:
            raise CalibrationError("empty calibration source (expected PATH or PATH@x,y,w,h)")
        box = None
        if "@" in text and not Path(text).expanduser().exists():
            head, tail = text.rsplit("@", 1)
            try:
                box = parse_box(tail)
            except EttrackError as e:
                raise CalibrationError(f"calibration source {text!r}: {e}") from None
            text = head
        return cls(Path(text).expanduser(), box, max_frames)

    @property
    def label(self) -> str:
        return str(self.path) + (f"@{format_box(self.box)}" if self.box is not None else "")

    def _frames_path(self) -> Path:
        p = self.path
        if p.is_dir() and not (p / "img").is_dir():
            has_images = any(c.suffix.lower() in IMAGE_EXTENSIONS for c in p.iterdir() if c.is_file())
            videos = sorted(c for c in p.iterdir() if c.is_file() and c.suffix.lower() in VIDEO_EXTENSIONS)
            if not has_images and len(videos) == 1:
                return videos[0]
        return p

    def open(self) -> tuple[FrameSource, Box]:
        """The runtime's frame source (first frame decoded) and the validated initial box."""
        if not self.path.exists():
            raise CalibrationError(f"calibration source not found: {self.path}")
        try:
            source = open_source(self._frames_path())
        except EttrackError as e:
            raise CalibrationError(f"calibration source {self.path}: {e}") from None
        try:
            box = self.box
            if box is None:
                gt = find_ground_truth(self.path if self.path.is_dir() else self.path.parent)
                if gt is None:
                    raise CalibrationError(
                        f"calibration source {self.path} has no {' / '.join(GROUND_TRUTH_NAMES)}: "
                        "give the first frame's box as PATH@x,y,w,h"
                    )
                box = read_init_file(gt)
            box = validate_box(box, *source.frame_size)
        except EttrackError as e:
            source.close()
            if isinstance(e, CalibrationError):
                raise
            raise CalibrationError(f"calibration source {self.path}: {e}") from None
        return source, box

    def read_frames(self) -> tuple[list[np.ndarray], Box]:
        """All the frames tracked (at most ``max_frames``) decoded into memory, and the initial box."""
        source, box = self.open()
        frames: list[np.ndarray] = []
        with source:
            for frame in source:
                if self.max_frames is not None and frame.index >= self.max_frames:
                    break
                frames.append(frame.image)
        return frames, box


def default_calibration_sources() -> list[CalibrationSource]:
    """The clip shipped with the runtime (:data:`ettrack.runtime.data.BUNDLED_CLIP`), found from any folder."""
    if not BUNDLED_CLIP.is_dir():
        raise CalibrationError(
            f"the bundled calibration clip is not installed ({BUNDLED_CLIP}); give --calibration SEQUENCE_FOLDER "
            "(img/ + groundtruth_rect.txt) or --calibration PATH@x,y,w,h"
        )
    return [CalibrationSource(BUNDLED_CLIP)]


@dataclass
class CalibrationSet:
    """Crops recorded from the fp32 tracker, ready to feed the graphs (N=1 per feed)."""

    templates: list[np.ndarray] = field(default_factory=list)  # (127,127,3) uint8, graph channel order
    searches: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # ((96,8,8) f32, (S,S,3) u8)
    sources: list[dict[str, Any]] = field(default_factory=list)

    def split(self, holdout_every: int) -> tuple[CalibrationSet, CalibrationSet]:
        """(calibration, held-out): every ``holdout_every``-th search pair is held out (0: none)."""
        if holdout_every <= 1 or len(self.searches) < 2:
            return self, CalibrationSet()
        held = [i for i in range(len(self.searches)) if i % holdout_every == holdout_every - 1] or [
            len(self.searches) - 1
        ]
        held_set = set(held)
        calib = CalibrationSet(self.templates, [p for i, p in enumerate(self.searches) if i not in held_set],
                               self.sources)
        return calib, CalibrationSet([], [self.searches[i] for i in held])

    def search_sizes(self) -> list[int]:
        return sorted({int(c.shape[0]) for _, c in self.searches})


def collect_calibration(
    onnx_dir: str | os.PathLike,
    sources: Sequence[CalibrationSource],
    *,
    sizes: Sequence[int] | None = None,
    frame_step: int = 1,
    threads: int | None = None,
    backend: Backend | None = None,
) -> CalibrationSet:
    """Track every source with the fp32 graphs once per search size and record the crops.

    ``sizes`` defaults to the export's search sizes (256 and 288): each pass
    forces one through the tracker parameters, so the one search graph is
    calibrated for both. ``frame_step`` records every k-th frame only (the
    tracker still runs on every frame); the template crop is recorded once.
    ``backend`` replaces the export's fp32 :class:`GraphPair`.
    """
    pair = backend if backend is not None else GraphPair.load(onnx_dir, SessionConfig(threads=threads))
    p = pair.params
    sizes = tuple(sizes) if sizes else tuple(dict.fromkeys((p.search_size, p.small_search_size)))
    data = CalibrationSet()
    for source in sources:
        natural: int | None = None
        frames_used = 0
        for pass_index, size in enumerate(sizes):
            rec = RecordingBackend(pair, force_size=size)
            frames, init_box = source.open()
            with frames:
                if natural is None:
                    w, h = frames.frame_size
                    small = tm.is_small_target(init_box[2], init_box[3], w, h, p.small_target_ratio)
                    natural = p.small_search_size if small else p.search_size
                rec.recording = pass_index == 0  # the template crop is the same in every pass

                def record_every_kth(index: int, rec: RecordingBackend = rec) -> None:
                    rec.recording = index % frame_step == 0

                # a clip whose decoding breaks part-way is used up to there
                n = sum(1 for _ in track_sequence(Tracker(backend=rec), frames.images(), [init_box],
                                                  max_frames=source.max_frames, before_update=record_every_kth))
            if n < 2:
                raise CalibrationError(
                    f"calibration source {source.path} has {n} frame(s); at least 2 are needed "
                    "(the first one only initialises the tracker)"
                )
            frames_used = n
            data.templates.extend(rec.templates)
            data.searches.extend(rec.searches)
        data.sources.append({"source": source.label, "frames": frames_used, "search_sizes": list(sizes),
                             "tracker_search_size": natural})
    if not data.searches:
        raise CalibrationError("the calibration sources gave no search crops")
    return data


class FeedReader(CalibrationDataReader):
    """onnxruntime's ``CalibrationDataReader`` over ready-made feeds (dicts of input name -> array)."""

    def __init__(self, feeds: Iterable[dict[str, np.ndarray]]) -> None:
        self._feeds = list(feeds)
        self._next = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self._next >= len(self._feeds):
            return None
        self._next += 1
        return self._feeds[self._next - 1]

    def rewind(self) -> None:
        self._next = 0

    def __len__(self) -> int:
        return len(self._feeds)

    def set_range(self, start_index: int, end_index: int) -> None:
        self._feeds = self._feeds[start_index:end_index]
        self._next = 0


def search_feeds(data: CalibrationSet, names: Sequence[str]) -> list[dict[str, np.ndarray]]:
    """One feed per recorded pair, N=1: {template_features: (1,96,8,8), search: (1,S,S,3)}."""
    return [{names[0]: f[None], names[1]: c[None]} for f, c in data.searches]


def template_feeds(data: CalibrationSet, name: str) -> list[dict[str, np.ndarray]]:
    return [{name: t[None]} for t in data.templates]


def chunks_by_shape(feeds: Sequence[dict[str, np.ndarray]], size: int) -> Iterator[list[dict[str, np.ndarray]]]:
    """Feeds grouped by input shapes (the calibrators stack a chunk's tensors), ``size`` at most per chunk."""
    groups: dict[tuple, list[dict[str, np.ndarray]]] = {}
    for f in feeds:
        groups.setdefault(tuple((k, v.shape) for k, v in sorted(f.items())), []).append(f)
    for group in groups.values():
        for i in range(0, len(group), size):
            yield group[i:i + size]

