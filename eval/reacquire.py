"""Re-acquisition figures of one tracked clip with absence labels: pure functions, pooled by adding counts.

For clips where the target leaves and comes back (generated re-entry clips,
LaSOT's out-of-view stretches) the one-pass AUC says little about recovery,
so beside it:

* **frames to re-acquire**: per absence stretch, the frames from the first
  frame the target is fully back (its box clear of the frame's border) to
  the first frame with IoU above ``iou_ok``; ``inf`` when never;
* **false re-acquisitions**: re-acquisitions (``TrackResult.reacquired``)
  whose box centre is not inside the target's box (or the target is absent):
  a distractor accepted (the centre, not the IoU: the tracker jumps with the
  size it had, which the next updates correct);
* **losses**: onsets of ``lost`` (a run of lost frames counts once);
* **lost on absent frames**: the share of absent frames reported ``lost``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["IOU_OK", "absence_stretches", "fully_back", "frames_to_reacquire", "false_reacquisitions",
           "loss_onsets", "ReacquireCounts", "reacquire_counts"]

#: IoU above which a box is on the target (the success rate's usual 0.5).
IOU_OK = 0.5


def absence_stretches(absent: Sequence[bool] | np.ndarray) -> list[tuple[int, int]]:
    """Runs of absent frames as (first, last) frame indices, in order."""
    a = np.asarray(absent, dtype=bool).ravel()
    edges = np.diff(np.concatenate([[0], a.astype(np.int8), [0]]))
    return [(int(s), int(e) - 1) for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)]


def fully_back(gt: np.ndarray, after: int, frame_wh: tuple[int, int], border: float = 1.0) -> int | None:
    """The first frame after ``after`` whose ground-truth box (x, y, w, h) is clear of the frame's border.

    A box within ``border`` px of an edge is the in-frame part of a target
    still crossing it (how LaSOT and the generated clips label it). None
    when the target never is fully inside again.
    """
    g = np.asarray(gt, dtype=np.float64).reshape(-1, 4)
    w, h = float(frame_wh[0]), float(frame_wh[1])
    for i in range(int(after) + 1, len(g)):
        x, y, bw, bh = g[i]
        if bw > 0 and bh > 0 and x >= border and y >= border and x + bw <= w - border and y + bh <= h - border:
            return i
    return None


def frames_to_reacquire(ious: np.ndarray, gt: np.ndarray, absent: np.ndarray, frame_wh: tuple[int, int],
                        iou_ok: float = IOU_OK) -> list[float]:
    """Per absence stretch that the target comes back from: frames from fully back to IoU > ``iou_ok``; inf never.

    ``ious`` (T,): the tracker's box against the ground truth per frame
    (NaN or anything where absent). A stretch after which the target is
    never fully inside again is left out. 0 means on target on the first
    frame it is fully back.
    """
    v = np.nan_to_num(np.asarray(ious, dtype=np.float64).ravel(), nan=0.0)
    out: list[float] = []
    for _, last in absence_stretches(absent):
        back = fully_back(gt, last, frame_wh)
        if back is None:
            continue
        hit = np.flatnonzero(v[back:] > iou_ok)
        out.append(float(hit[0]) if len(hit) else math.inf)
    return out


def false_reacquisitions(reacquired: np.ndarray, boxes: np.ndarray, gt: np.ndarray, absent: np.ndarray) -> int:
    """Re-acquisitions not on the target: the box centre (x, y, w, h boxes) outside the ground-truth box, or
    the target absent there."""
    r = np.asarray(reacquired, dtype=bool).ravel()
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    g = np.asarray(gt, dtype=np.float64).reshape(-1, 4)
    a = np.asarray(absent, dtype=bool).ravel()
    cx, cy = b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2
    inside = (cx >= g[:, 0]) & (cx <= g[:, 0] + g[:, 2]) & (cy >= g[:, 1]) & (cy <= g[:, 1] + g[:, 3])
    return int(np.sum(r & (~inside | a)))


def loss_onsets(statuses: Sequence[str]) -> int:
    """How many times the status turns ``lost`` (a run of lost frames counts once)."""
    lost = np.asarray([s == "lost" for s in statuses], dtype=bool)
    return int(np.sum(lost & ~np.concatenate([[False], lost[:-1]])))


@dataclass
class ReacquireCounts:
    """One clip's (or, added up, many clips') re-acquisition figures (module docstring)."""

    reacquire_frames: list[float] = field(default_factory=list)
    reacquisitions: int = 0
    false_reacquisitions: int = 0
    losses: int = 0
    absent_frames: int = 0
    lost_on_absent: int = 0

    def __add__(self, other: "ReacquireCounts") -> "ReacquireCounts":
        return ReacquireCounts(self.reacquire_frames + other.reacquire_frames,
                               self.reacquisitions + other.reacquisitions,
                               self.false_reacquisitions + other.false_reacquisitions, self.losses + other.losses,
                               self.absent_frames + other.absent_frames, self.lost_on_absent + other.lost_on_absent)

    @property
    def median_frames(self) -> float:
        """Median frames to re-acquire (inf when most stretches never are); NaN with no stretch."""
        return float(np.median(self.reacquire_frames)) if self.reacquire_frames else math.nan

    @property
    def never(self) -> int:
        """Stretches after which the target was never re-acquired."""
        return int(sum(math.isinf(f) for f in self.reacquire_frames))

    @property
    def lost_share(self) -> float:
        """Share of absent frames reported lost (NaN with none absent)."""
        return self.lost_on_absent / self.absent_frames if self.absent_frames else math.nan

    @property
    def false_share(self) -> float:
        """False re-acquisitions per loss (NaN with no loss)."""
        return self.false_reacquisitions / self.losses if self.losses else math.nan


def reacquire_counts(boxes: np.ndarray, ious: np.ndarray, gt: np.ndarray, absent: np.ndarray,
                     statuses: Sequence[str], reacquired: np.ndarray | None, frame_wh: tuple[int, int],
                     iou_ok: float = IOU_OK, skip_first: bool = True) -> ReacquireCounts:
    """All of one clip's figures (``boxes`` the tracker's, ``ious`` theirs against ``gt``); ``reacquired`` None:
    a tracker without re-detection (none). Frame 0 is skipped for the status counts (given, not measured)."""
    a = np.asarray(absent, dtype=bool).ravel()
    st = list(statuses)
    if len(st) != len(a):
        raise ValueError(f"{len(st)} statuses for {len(a)} absence labels")
    r = np.zeros(len(a), bool) if reacquired is None else np.asarray(reacquired, dtype=bool).ravel()
    lo = 1 if skip_first else 0
    lost = np.asarray([s == "lost" for s in st], dtype=bool)
    return ReacquireCounts(frames_to_reacquire(ious, gt, a, frame_wh, iou_ok), int(r.sum()),
                           false_reacquisitions(r, boxes, gt, a), loss_onsets(st[lo:]),
                           int(a[lo:].sum()), int((lost & a)[lo:].sum()))
