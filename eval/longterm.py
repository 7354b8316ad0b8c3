"""Long-term scores as the vot-toolkit computes them: pure functions on numpy arrays, and the results layout.

Short-term one-pass figures (AUC, precision) treat a target that leaves as a
run of failures and cannot credit a tracker for saying "not here". The
long-term measures can, and published long-term results are the toolkit's
figures, so these follow the vot-toolkit 0.9.0 code line by line
(``vot/analysis/longterm.py``, ``vot/region/raster.py``), quirks included;
``tests/test_longterm.py`` runs the toolkit's own functions on the same
results and asserts equality:

* **VOT-LT tracking precision / recall / F-score** (``PrecisionRecall``):
  per sequence, over confidence thresholds, the mean overlap of the frames
  whose confidence is at or above the threshold (precision) and their
  overlap sum over the frames the target is visible in (recall); the curves
  are averaged over sequences and the reported triple is the one at the
  threshold of the best F.
* **VOTS absence-detection quality** (``QualityAuxiliary``): per sequence
  with more than 10 absent frames, the share of them with an empty
  prediction; averaged over those sequences. The non-reported and
  drift-rate errors come from the same frame counts.

The two benchmarks read absence differently, so a run has two trajectories
(:func:`longterm_trajectory`): VOT-LT's convention is a box every frame with
its confidence (absence is a low confidence, which the analysis thresholds;
an empty prediction there would meet the toolkit's rule that two empty
regions overlap 1 and lift recall past 1, votchallenge/toolkit issue 122);
VOTS's is an empty prediction where the tracker says the target is absent.

Regions are ``(T, 4)`` arrays ``x, y, w, h``; a NaN row is the toolkit's
empty region (a ``Special``: ``0`` in a results file, ``nan,...`` in a
ground-truth file). Frames to re-acquire are :mod:`.reacquire`'s, not
repeated here. docs/eval.md ("Long-term results and scores") has the
conventions.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ettrack.common.util import write_atomic

__all__ = ["VOT_TOOLKIT_VERSION", "RESOLUTION", "ABSENCE_THRESHOLD", "LongtermSequence", "region_overlaps",
           "determine_thresholds", "tpr_curves", "precision_recall", "frame_counts", "quality_auxiliary",
           "LongtermTrajectory", "longterm_trajectory", "write_vot_longterm", "write_vot_trajectories", "VOT_RESULTS_DIR", "VOT_EXPERIMENT",
           "VOTS_EXPERIMENT"]

#: The vot-toolkit release whose analysis code these functions reproduce (and the oracle test runs).
VOT_TOOLKIT_VERSION = "0.9.0"
#: ``_Thresholds.resolution``: how many confidence thresholds (two of them +-inf).
RESOLUTION = 100
#: ``QualityAuxiliary.absence_threshold``: a sequence scores absence detection with more absent frames than this.
ABSENCE_THRESHOLD = 10
#: Folder of RESULTS/ laid out as a toolkit workspace's ``results/`` (:func:`write_vot_longterm`).
VOT_RESULTS_DIR = "vot_results"
#: The experiment name of the VOT-LT stacks (``vot-lt2019``..``vot-lt2022``: ``longterm``): VOT-LT trajectories.
VOT_EXPERIMENT = "longterm"
#: The experiment name of the VOTS stacks (``vots2023``..``vots2026``: ``baseline``): VOTS trajectories.
VOTS_EXPERIMENT = "baseline"


@dataclass(frozen=True)
class LongtermSequence:
    """One tracked sequence as the long-term analyses see it.

    ``pred`` (T, 4): the reported regions as VOT-LT reads them, NaN rows
    empty (no prediction; frame 0 is the toolkit's initialisation marker,
    empty too). ``confidence`` (T,): the reported confidence (0 where none
    was reported, as the toolkit's ``.get('confidence', 0)``). ``gt`` (T, 4)
    the ground truth, ``absent`` (T,) where the dataset marks the target
    absent, ``size`` the frame's (width, height), the overlap's bounds.
    ``vots_pred`` (T, 4): the regions as VOTS reads them (empty where the
    tracker reported the target absent), where the two conventions differ;
    None: ``pred`` for both.
    """

    name: str
    pred: np.ndarray
    confidence: np.ndarray
    gt: np.ndarray
    absent: np.ndarray
    size: tuple[int, int]
    vots_pred: np.ndarray | None = None

    @property
    def absence_pred(self) -> np.ndarray:
        """The trajectory VOTS's absence measures read: ``vots_pred``, or ``pred`` where there is one only."""
        return self.pred if self.vots_pred is None else self.vots_pred

    def lt_groundtruth(self) -> np.ndarray:
        """The ground truth as a VOT-LT dataset writes it: absent and unknown frames ``nan`` (empty, ``Special``)."""
        g = np.array(self.gt, dtype=np.float64).reshape(-1, 4)
        g[np.asarray(self.absent, bool)] = np.nan
        return g


# -- the toolkit's region overlap, for rectangles and empty regions ------------------------------------------


def _regions(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rounded float32 x, y, w, h; empty (Special) mask; bounds left, top, right, bottom) as ``_infer_meta`` and
    ``_region_bounds`` make them: ``np.round`` of the float32 data, an empty region's bounds (0, 0, 0, 0)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    special = ~np.isfinite(b).all(axis=1)
    data = np.round(np.where(special[:, None], 0.0, b).astype(np.float32)).astype(np.float64)
    x, y, w, h = data.T
    bounds = np.stack([x, y, x + w - 1, y + h - 1], axis=1)
    bounds[special] = 0.0
    return data, special, bounds


def _pixels(data: np.ndarray, special: np.ndarray, rb: np.ndarray) -> tuple[np.ndarray, ...]:
    """The pixel columns and rows (first, last) ``rasterize_rectangle`` sets inside the raster bounds ``rb``;
    an empty range (last < first) where it sets none."""
    x, y, w, h = data.T
    outside = special | (x > rb[:, 2]) | (x + w - 1 < rb[:, 0]) | (y > rb[:, 3]) | (y + h - 1 < rb[:, 1])
    c0, c1 = np.maximum(x, rb[:, 0]), np.minimum(rb[:, 2], x + w - 1)
    r0, r1 = np.maximum(y, rb[:, 1]), np.minimum(rb[:, 3], y + h - 1)
    c1 = np.where(outside, c0 - 1, c1)
    return c0, c1, r0, r1


def region_overlaps(pred: np.ndarray, gt: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Per frame, the toolkit's ``calculate_overlaps(pred, gt, bounds=size)`` for rectangles and empty regions.

    The toolkit rasterises both regions (rounded to whole pixels, a box
    covering pixels ``x .. x + w - 1``) inside the frame (``size`` = (W, H):
    its analyses are bounded) and counts pixels; boxes make those pixel sets
    rectangles, so the counts are interval products here, the same integers.
    Its rules kept: two regions whose joint bounds are degenerate (both
    empty, or both one pixel wide in a column) overlap 1; joint bounds that
    leave the frame, or are one pixel wide there, overlap 0.
    """
    d1, s1, b1 = _regions(pred)
    d2, s2, b2 = _regions(gt)
    if len(d1) != len(d2):
        raise ValueError(f"{len(d1)} regions against {len(d2)}")
    u = np.stack([np.minimum(b1[:, 0], b2[:, 0]), np.minimum(b1[:, 1], b2[:, 1]),
                  np.maximum(b1[:, 2], b2[:, 2]), np.maximum(b1[:, 3], b2[:, 3])], axis=1)
    same = (u[:, 0] >= u[:, 2]) | (u[:, 1] >= u[:, 3])
    rb = np.stack([np.maximum(0, u[:, 0]), np.maximum(0, u[:, 1]),
                   np.minimum(size[0] - 1, u[:, 2]), np.minimum(size[1] - 1, u[:, 3])], axis=1)
    off = (rb[:, 0] >= rb[:, 2]) | (rb[:, 1] >= rb[:, 3])
    a0, a1, ar0, ar1 = _pixels(d1, s1, rb)
    g0, g1, gr0, gr1 = _pixels(d2, s2, rb)
    area1 = np.maximum(0, a1 - a0 + 1) * np.maximum(0, ar1 - ar0 + 1)
    area2 = np.maximum(0, g1 - g0 + 1) * np.maximum(0, gr1 - gr0 + 1)
    inter = (np.maximum(0, np.minimum(a1, g1) - np.maximum(a0, g0) + 1)
             * np.maximum(0, np.minimum(ar1, gr1) - np.maximum(ar0, gr0) + 1))
    inter = np.where((area1 > 0) & (area2 > 0), inter, 0)
    union = area1 + area2 - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        ov = np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)
    return np.where(same, 1.0, np.where(off, 0.0, ov))


def _is_empty(boxes: np.ndarray) -> np.ndarray:
    """``Region.is_empty``: a Special, or a rectangle without positive float32 width and height (not rounded)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    f = b.astype(np.float32)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(b).all(axis=1) | ~((f[:, 2] > 0) & (f[:, 3] > 0))


# -- VOT-LT tracking precision / recall / F-score ---------------------------------------------------------------


def determine_thresholds(scores: Iterable[float], resolution: int = RESOLUTION) -> list[float]:
    """The toolkit's confidence thresholds: ``resolution - 2`` of the pooled scores, evenly spaced in rank, with
    +inf and -inf added (so the curve runs from "nothing reported" to "everything"). NaN scores are dropped."""
    ranked = sorted((float(s) for s in scores if not math.isnan(s)), reverse=True)
    if len(ranked) > resolution - 2:
        delta = math.floor(len(ranked) / (resolution - 2))
        idxs = np.round(np.linspace(delta, len(ranked) - delta, num=resolution - 2)).astype(int)
        thresholds = [ranked[i] for i in idxs]
    else:
        thresholds = ranked
    return [math.inf, *thresholds, -math.inf]


def tpr_curves(overlaps: np.ndarray, confidence: np.ndarray, n_visible: int,
               thresholds: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """One sequence's (precision, recall) per threshold: ``compute_tpr_curves``.

    Frames with confidence >= threshold count, empty predictions included
    (an empty prediction on an absent frame overlaps 1, on a visible one 0).
    No frame: precision 1, recall 0. Recall divides by the visible frames,
    so credited absent frames can lift it; with none visible it is inf/NaN,
    as the toolkit's numpy division gives.
    """
    ov = np.asarray(overlaps, dtype=np.float64)
    conf = np.asarray(confidence, dtype=np.float64)
    pr, re = np.zeros(len(thresholds)), np.zeros(len(thresholds))
    for i, t in enumerate(thresholds):
        subset = conf >= t
        if np.sum(subset) == 0:
            pr[i], re[i] = 1.0, 0.0
        else:
            pr[i] = np.mean(ov[subset])
            with np.errstate(divide="ignore", invalid="ignore"):
                re[i] = np.sum(ov[subset]) / np.int64(n_visible)
    return pr, re


def precision_recall(seqs: Sequence[LongtermSequence], resolution: int = RESOLUTION, beta: float = 1.0) -> dict:
    """VOT-LT tracking precision, recall and F over ``seqs``: ``PrecisionRecall`` and its dependencies.

    Thresholds from every sequence's confidences pooled; per-sequence curves
    (overlaps against the ground truth with absent frames empty, bounded by
    the frame) averaged with equal weight per sequence; F per threshold,
    and the (precision, recall, F) at the first threshold of the largest F
    (Python's ``max``: a NaN F is never chosen past the first). Returns
    those and the curves (lists, for JSON).
    """
    if not seqs:
        raise ValueError("no sequence to score")
    thresholds = determine_thresholds((c for s in seqs for c in np.asarray(s.confidence, float)), resolution)
    total_pr = total_re = None
    for s in seqs:
        gt = s.lt_groundtruth()
        n_visible = int(np.isfinite(gt).all(axis=1).sum())
        pr, re = tpr_curves(region_overlaps(s.pred, gt, s.size), s.confidence, n_visible, thresholds)
        total_pr, total_re = (pr, re) if total_pr is None else (total_pr + pr, total_re + re)
    pr, re = total_pr / len(seqs), total_re / len(seqs)
    b2 = beta * beta
    with np.errstate(divide="ignore", invalid="ignore"):
        f = ((1 + b2) * re * pr) / (b2 * re + pr)  # the toolkit's order: its curve holds (recall, precision) pairs
    best = 0
    for i in range(1, len(f)):
        if f[i] > f[best]:
            best = i
    return {"precision": float(pr[best]), "recall": float(re[best]), "f_score": float(f[best]),
            "threshold": float(thresholds[best]), "sequences": len(seqs), "resolution": resolution,
            "thresholds": [float(t) for t in thresholds], "precision_curve": pr.tolist(),
            "recall_curve": re.tolist(), "f_curve": f.tolist()}


# -- VOTS absence-detection quality -----------------------------------------------------------------------------


def frame_counts(seq: LongtermSequence) -> tuple[int, int, int, int, int]:
    """``count_frames`` (threshold 0, bounded) on the VOTS trajectory: tracked, failed, missed, hallucinated,
    noticed frames.

    As a VOTS dataset has it, an absent frame's ground truth is an empty
    region (not the unknown marker, which is skipped: here a visible frame
    without a finite box). On an absent frame an empty prediction is noticed
    (N), a box hallucinated (H); on a present one overlap > 0 is tracked
    (T), else missed (M) with an empty prediction, failed (F) with a box.
    """
    absent = np.asarray(seq.absent, bool).ravel()
    gt = np.asarray(seq.gt, np.float64).reshape(-1, 4)
    unknown = ~absent & ~np.isfinite(gt).all(axis=1)
    # the empty ground truth of an absent frame overlaps nothing that matters: only the prediction's emptiness does
    pred = seq.absence_pred
    ov = region_overlaps(pred, np.where(absent[:, None], np.nan, gt), seq.size)
    pred_empty = _is_empty(pred)
    gt_empty = _is_empty(gt) | absent
    known = ~unknown
    tracked = known & ~gt_empty & (ov > 0)
    rest = known & ~gt_empty & ~(ov > 0)
    return (int(tracked.sum()), int((rest & ~pred_empty).sum()), int((rest & pred_empty).sum()),
            int((known & gt_empty & ~pred_empty).sum()), int((known & gt_empty & pred_empty).sum()))


def _mean(values: list[float]) -> float | None:
    """``SafeAverage``: the Python sum over the count, None with nothing added."""
    if not values:
        return None
    total = 0
    for v in values:
        total += v
    return total / len(values)


def quality_auxiliary(seqs: Sequence[LongtermSequence], absence_threshold: int = ABSENCE_THRESHOLD) -> dict:
    """VOTS's non-reported error, drift-rate error and absence-detection quality: ``AverageQualityAuxiliary``.

    Per sequence (one object, one run) from :func:`frame_counts`:
    NRE = M / (T + F + M), DRE = F / (T + F + M) where the target is ever
    present; ADQ = N / (N + H) where more than ``absence_threshold`` frames
    are absent. Each averaged over the sequences that have it (None if
    none). ``adq_sequences`` says how many had enough absent frames.
    """
    nre, dre, adq = [], [], []
    for s in seqs:
        t, f, m, h, n = (float(v) for v in frame_counts(s))
        if t + f + m > 0:
            nre.append(m / (t + f + m))
            dre.append(f / (t + f + m))
        if n + h > absence_threshold:
            adq.append(n / (n + h))
    return {"non_reported_error": _mean(nre), "drift_rate_error": _mean(dre), "absence_quality": _mean(adq),
            "adq_sequences": len(adq), "sequences": len(seqs), "absence_threshold": absence_threshold}


# -- what a long-term toolkit reads ----------------------------------------------------------------------------


@dataclass(frozen=True)
class LongtermTrajectory:
    """One run's two long-term trajectories (T rows each, NaN rows empty) and its confidence (T,).

    ``vot_lt``: a box every frame (frame 0 the initialisation, empty), the
    VOT-LT convention: a lost frame keeps the tracker's box and its low
    confidence says "absent". ``vots``: the same with an empty prediction on
    every ``lost`` frame, the VOTS convention. ``lost`` (T,) marks those.
    """

    vot_lt: np.ndarray
    vots: np.ndarray
    confidence: np.ndarray
    lost: np.ndarray

    def sequence(self, name: str, gt: np.ndarray, absent: np.ndarray, size: tuple[int, int]) -> LongtermSequence:
        """The :class:`LongtermSequence` both analyses score: VOT-LT on ``vot_lt``, VOTS on ``vots``."""
        return LongtermSequence(name, self.vot_lt, self.confidence, np.asarray(gt, np.float64),
                                np.asarray(absent, bool), size, self.vots)


def longterm_trajectory(boxes: np.ndarray, scores: np.ndarray, statuses: Sequence[str]) -> LongtermTrajectory:
    """ettrack's results as long-term trajectories, each benchmark's convention (:class:`LongtermTrajectory`).

    Frame 0 is the initialisation (the toolkit's ``1`` marker, empty) with
    no confidence (the toolkit reads 0: ``ettrack-vot`` sends none on
    initialize). VOT-LT: every other frame its box and score, ``lost`` ones
    too (as ``ettrack-vot`` answers). VOTS: a ``lost`` frame reports no
    prediction (empty, ``0``). Confidences as ``ettrack-vot`` sends them:
    clipped to [0, 1], 0 where not finite.
    """
    from .vot import confidence as vot_confidence

    b = np.array(boxes, dtype=np.float64).reshape(-1, 4)
    s = np.asarray(scores, dtype=np.float64).ravel()
    if not len(b) == len(s) == len(statuses):
        raise ValueError(f"{len(b)} boxes, {len(s)} scores, {len(statuses)} statuses")
    lost = np.asarray([st == "lost" for st in statuses], bool)
    if len(b):
        b[0] = np.nan
    vots = b.copy()
    vots[lost] = np.nan
    conf = np.array([vot_confidence(v) for v in s], dtype=np.float64)
    if len(conf):
        conf[0] = 0.0
    return LongtermTrajectory(b, vots, conf, lost)


def write_vot_longterm(folder: Path, name: str, regions: np.ndarray, confidence: np.ndarray,
                       times: np.ndarray | None = None) -> list[Path]:
    """One run in the toolkit's long-term results layout: ``folder/<name>/<name>_001.txt`` and ``_001_*.value``.

    As the toolkit's ``Trajectory.write`` writes them: one region per line,
    ``1`` on frame 0 (initialisation), ``0`` for no prediction, else
    ``x,y,w,h``; ``<name>_001_confidence.value`` one value per line, empty
    on frame 0 (none reported); ``<name>_001_time.value`` the seconds per
    frame when given. ``folder`` is ``results/<tracker>/longterm`` of a
    workspace. Written atomically, the regions last.
    """
    seq_dir = Path(folder) / name
    seq_dir.mkdir(parents=True, exist_ok=True)
    r = np.asarray(regions, dtype=np.float64).reshape(-1, 4)
    lines = []
    for i, box in enumerate(r):
        if i == 0:
            lines.append("1")
        elif not np.isfinite(box).all():
            lines.append("0")
        else:
            lines.append(",".join(repr(float(v)) for v in box))
    files = [(seq_dir / f"{name}_001_confidence.value",
              "".join(("" if i == 0 else repr(float(c))) + "\n" for i, c in enumerate(confidence)))]
    if times is not None:
        files.append((seq_dir / f"{name}_001_time.value", "".join(repr(float(t)) + "\n" for t in times)))
    files.append((seq_dir / f"{name}_001.txt", "\n".join(lines) + "\n"))
    for path, text in files:
        write_atomic(path, text)
    return [p for p, _ in files]


def write_vot_trajectories(root: Path, tracker: str, seq: LongtermSequence) -> list[Path]:
    """``seq``'s trajectories where each toolkit stack reads them (a workspace's ``results/`` is ``root``):
    the VOT-LT one in ``<tracker>/longterm/`` (the VOT-LT stacks' experiment), the VOTS one in
    ``<tracker>/baseline/`` (the VOTS stacks'), both with the same confidence."""
    base = Path(root) / tracker
    return (write_vot_longterm(base / VOT_EXPERIMENT, seq.name, seq.pred, seq.confidence)
            + write_vot_longterm(base / VOTS_EXPERIMENT, seq.name, seq.absence_pred, seq.confidence))
