"""The one tracking loop: read a frame, ``init`` or ``update``, record; every caller passes in what differs.

``ettrack-track``, ``ettrack-eval``, the bench, int8 calibration and the
fp32-vs-int8 comparisons all track a clip through :func:`track_sequence`.
What they need beyond the loop comes in as arguments: the frames (files,
a video, frames in memory), a hook run before each update (teacher forcing:
copy a reference tracker's state into this one) and the records it yields
(write them as they come, or gather them with :func:`track_clip`).
Several trackers compared on one clip (the bench's rows, int8 against
fp32, the int8 study) step through it together with :func:`track_lockstep`,
the one place teacher forcing is written.
Live streams come through here too: ``LiveStream.images()`` is just another
iterable of frames, and the stream's ``last`` frame says which stream frame
each record is of and when it was captured.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ettrack.common.errors import InputError
from ettrack.common.geometry import Box

from .sources import read_image
from .status import TRACKING

__all__ = ["FrameRecord", "TrackedClip", "gather", "lockstep", "read_image_files", "track_clip", "track_lockstep",
           "track_sequence"]


@dataclass(frozen=True)
class FrameRecord:
    """One frame's outcome: a box per target, their scores (``None`` on the init frame) and the call's time.

    ``seconds`` is the ``init`` / ``update`` call alone (no decoding);
    ``timing`` the tracker's own split of an update (crops, network, decoding)
    when it reports one (``Tracker.last_timing``). ``statuses``: each
    target's lost-target status (``"tracking"`` on the init frame, and for
    trackers without one, e.g. OpenCV's). ``done`` is ``perf_counter()``
    right after the call, what a live source's capture-to-result latency is
    measured to (``Frame.captured_mono``).
    """

    index: int
    frame: np.ndarray
    boxes: list[Box]
    scores: list[float] | None
    seconds: float
    timing: object | None = None
    statuses: list[str] | None = None
    done: float = 0.0


def _is_multi(tracker: object) -> bool:
    return hasattr(tracker, "num_targets")


def read_image_files(paths: Iterable[str | Path]) -> Iterator[np.ndarray]:
    """Decode image files in order (BGR); an unreadable one raises :class:`InputError` naming it."""
    for path in paths:
        frame = read_image(path)
        if frame is None:
            raise InputError(f"cannot read image {path}")
        yield frame


def track_sequence(
    tracker,
    frames: Iterable[np.ndarray],
    boxes: Sequence[Sequence[float]],
    *,
    max_frames: int | None = None,
    before_update: Callable[[int], None] | None = None,
) -> Iterator[FrameRecord]:
    """Initialise ``tracker`` on the first frame with ``boxes`` and update it on every later one.

    ``tracker`` is single-target (``init(frame, box)``, ``update(frame) ->
    TrackResult``: :class:`~ettrack.runtime.tracker.Tracker`, an OpenCV peer)
    with one box, or a :class:`~ettrack.runtime.tracker.MultiTracker` with
    any number. ``before_update(index)`` runs before frame ``index`` is
    tracked, outside the timed call. Records are yielded as frames are done,
    so a caller that writes them loses nothing when the loop is cut short.
    """
    multi = _is_multi(tracker)
    init_boxes = [tuple(float(v) for v in b) for b in boxes]
    if not multi and len(init_boxes) != 1:
        raise ValueError(f"a single-target tracker takes one box, got {len(init_boxes)}")
    for index, frame in enumerate(frames):
        if max_frames is not None and index >= max_frames:
            return
        if index == 0:
            t0 = time.perf_counter()
            tracker.init(frame, init_boxes if multi else init_boxes[0])
            done = time.perf_counter()
            yield FrameRecord(0, frame, list(init_boxes), None, done - t0, statuses=[TRACKING] * len(init_boxes),
                              done=done)
            continue
        if before_update is not None:
            before_update(index)
        t0 = time.perf_counter()
        results = tracker.update(frame)
        done = time.perf_counter()
        results = results if multi else [results]
        yield FrameRecord(index, frame, [tuple(float(v) for v in r.box) for r in results],
                          [float(r.score) for r in results], done - t0, getattr(tracker, "last_timing", None),
                          [getattr(r, "status", TRACKING) for r in results], done)


@dataclass
class TrackedClip:
    """A whole clip's records gathered: boxes ``(T, K, 4)``, scores ``(T, K)`` (NaN on frame 0), seconds ``(T,)``.

    ``statuses``: per frame, each target's status (``FrameRecord.statuses``).
    """

    boxes: np.ndarray
    scores: np.ndarray
    seconds: np.ndarray
    timings: list = field(default_factory=list)
    statuses: list = field(default_factory=list)

    @property
    def first_target(self) -> np.ndarray:
        """``(T, 4)`` boxes of the first target, what single-target callers store."""
        return self.boxes[:, 0, :]

    @property
    def update_fps(self) -> float:
        """Frames per second of the update calls (the init frame left out)."""
        total = float(np.sum(self.seconds[1:]))
        return (len(self.seconds) - 1) / total if total > 0 else float("nan")


def gather(records: Iterable[FrameRecord], targets: int) -> TrackedClip:
    """Records of one tracker (``targets`` boxes each) gathered into a :class:`TrackedClip`."""
    b, s, t, timings, statuses = [], [], [], [], []
    for rec in records:
        b.append(rec.boxes)
        s.append(rec.scores if rec.scores is not None else [float("nan")] * len(rec.boxes))
        t.append(rec.seconds)
        timings.append(rec.timing)
        statuses.append(rec.statuses)
    return TrackedClip(np.array(b, dtype=np.float64).reshape(-1, targets, 4),
                       np.array(s, dtype=np.float64).reshape(-1, targets), np.array(t, dtype=np.float64),
                       timings, statuses)


def track_clip(tracker, frames: Iterable[np.ndarray], boxes: Sequence[Sequence[float]], **kwargs) -> TrackedClip:
    """:func:`track_sequence` gathered into arrays (for callers that need the whole clip's result)."""
    return gather(track_sequence(tracker, frames, boxes, **kwargs), len(boxes))


def lockstep(
    trackers: Sequence,
    frames: Iterable[np.ndarray],
    boxes: Sequence[Sequence[float]],
    *,
    teacher: int | None = None,
    forced: Collection[int] = (),
    before: Sequence[Callable[[], None] | None] | None = None,
    max_frames: int | None = None,
) -> Iterator[list[FrameRecord]]:
    """Every tracker through the same clip in lockstep, each through :func:`track_sequence`; one list per frame.

    Frame ``i`` is tracked by every tracker before any tracks frame ``i + 1``
    (the frames are read once, so a video source works too). The trackers
    that are not ``forced`` go first, in rotating order (starting at tracker
    ``i % n``), so the per-frame times of all come from the same moments of the
    run and a slow spell or a neighbour's after-effects land on all alike;
    then the ``forced`` ones in the order given. ``before[k]`` runs (untimed)
    before each step of tracker ``k`` (e.g. PyTorch's process-wide thread count).

    Teacher forcing: the trackers listed in ``forced`` are put back on the
    state of tracker ``teacher`` (its state before it took frame ``i``) before
    their update of frame ``i``, through ``track_sequence``'s ``before_update``
    hook, so each of their boxes is one update from the teacher's state and
    differences do not compound. Each list holds the frame's records in the
    order of ``trackers``.
    """
    n = len(trackers)
    forced = list(dict.fromkeys(forced))
    if forced and (teacher is None or not 0 <= teacher < n or teacher in forced):
        raise ValueError(f"teacher forcing needs a teacher (one of the {n} trackers, not forced), got {teacher}")
    if any(not 0 <= k < n for k in forced):
        raise ValueError(f"forced trackers {forced} are not all among the {n} trackers")
    hooks = list(before) if before is not None else [None] * n
    if len(hooks) != n:
        raise ValueError(f"{len(hooks)} before-hooks for {n} trackers")
    free = [k for k in range(n) if k not in set(forced)]
    taught: dict[str, object] = {}  # the teacher's state before the current frame

    def from_teacher(tracker) -> Callable[[int], None]:
        return lambda _index: tracker.set_state(taught["state"])

    if max_frames is not None:
        frames = itertools.islice(frames, max_frames)
    streams = itertools.tee(frames, n)  # lockstep: the buffer holds at most one frame
    loops = [track_sequence(t, stream, boxes, before_update=from_teacher(t) if k in forced else None)
             for k, (t, stream) in enumerate(zip(trackers, streams, strict=True))]
    for index in itertools.count():
        if forced and index > 0:
            taught["state"] = trackers[teacher].state()
        order = [free[(index + j) % len(free)] for j in range(len(free))] + forced
        records: list[FrameRecord | None] = [None] * n
        for k in order:
            if hooks[k] is not None:
                hooks[k]()
            rec = next(loops[k], None)
            if rec is None:  # the frames are used up (every loop reads the same ones)
                return
            records[k] = rec
        yield records  # type: ignore[misc]


def track_lockstep(trackers: Sequence, frames: Iterable[np.ndarray], boxes: Sequence[Sequence[float]],
                   **kwargs) -> list[TrackedClip]:
    """:func:`lockstep` gathered: one :class:`TrackedClip` per tracker, in the order of ``trackers``."""
    per_tracker: list[list[FrameRecord]] = [[] for _ in trackers]
    for records in lockstep(trackers, frames, boxes, **kwargs):
        for k, rec in enumerate(records):
            per_tracker[k].append(rec)
    return [gather(r, len(boxes)) for r in per_tracker]
