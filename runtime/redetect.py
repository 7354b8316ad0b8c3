"""Re-detection of a lost target, and the peak measures the lost-target status can read: pure numpy functions.

Two jobs, both without state (the tracker keeps it):

* **Peak measures** (:func:`peak_measures`): numbers read off one search
  crop's score map that may tell a present target from an absent one: the
  sigmoid score the tracker reports, the raw logit, the peak's margin over
  the map's mean and its peak-to-sidelobe ratio, before and after the cosine
  window and the size penalty. docs/redetect.md has how well each separates
  present from absent frames (scripts/measure_absence_score.py); the status
  reads the one :class:`~ettrack.common.params.StatusParams` names.
* **The search while lost** (:func:`tile_centers`, :func:`scan_order`,
  :func:`best_candidate`): search crops at the target's last scale tiled
  over the frame, a per-frame budget of them run as one batch, the best
  candidate by the status quantity. The tracker accepts a candidate only
  through the status rule's own hysteresis.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ettrack.common.params import STATUS_QUANTITIES, RedetectParams, TrackerParams

from . import track_math as tm

__all__ = ["MEASURES", "SIDELOBE_RADIUS", "peak_measures", "measure", "penalised_map", "tile_centers",
           "scan_order", "prior_order", "crops_in_time", "Candidate", "best_candidate", "peak_center", "SEARCHES"]

#: Cells either side of the peak left out of the sidelobe (a 5x5 block on the 16x16 map: the peak of a target
#: spans the 1 to 4 cells within L1 distance 16 search px, docs/training.md, plus one cell of blur each side).
SIDELOBE_RADIUS = 2

#: Every measure :func:`peak_measures` returns. ``score``: the sigmoid at the chosen cell (the reported score);
#: ``logit``: the raw logit there; ``max_logit``: the largest logit of the map; ``margin``: the largest logit over
#: the map's mean logit; ``psr``: the peak-to-sidelobe ratio of the logit map; ``p_*``: the same on the map the
#: tracker picks its cell from, after the cosine window and the size penalty (``pscore``).
MEASURES: tuple[str, ...] = STATUS_QUANTITIES


#: The searches ``ettrack-track --redetect-search`` names (docs/redetect.md has the figures of each): ``0.3``, the
#: default (one raster tile a frame at the last scale, a candidate dropped on one low update); ``multiscale``, issue
#: 25's (a lost frame at most 4x a tracked one's time, tiles at two scales where targets return first, a candidate
#: confirmed at three scales over 3 updates, surviving 2 low ones).
SEARCHES: dict[str, RedetectParams] = {
    "0.3": RedetectParams(),
    "multiscale": RedetectParams(None, cost=4.0, scales=(1.0, 1.6), order="prior", confirm_scales=(0.8, 1.0, 1.25),
                                 confirm=3, patience=2),
}


def _psr(maps: np.ndarray, radius: int = SIDELOBE_RADIUS) -> np.ndarray:
    """(peak - mean(sidelobe)) / std(sidelobe) per (S, S) map of (K, S, S); sidelobe: all but the peak's block."""
    k, s, _ = maps.shape
    flat = maps.reshape(k, -1)
    r, c = np.unravel_index(np.argmax(flat, axis=1), (s, s))
    rows = np.arange(s)[None, :, None]
    cols = np.arange(s)[None, None, :]
    block = (np.abs(rows - r[:, None, None]) <= radius) & (np.abs(cols - c[:, None, None]) <= radius)
    side = np.where(block, np.nan, maps).reshape(k, -1)
    mean = np.nanmean(side, axis=1)
    std = np.nanstd(side, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (flat.max(axis=1) - mean) / std


def peak_measures(logits: np.ndarray, pscore: np.ndarray | None = None, idx: np.ndarray | None = None
                  ) -> dict[str, np.ndarray]:
    """Every :data:`MEASURES` entry for K maps: ``logits`` (K, S, S) raw, ``pscore`` (K, S, S) penalised.

    ``idx`` is the chosen cell (flat, (K,)): ``score`` and ``logit`` are read
    there; ``None`` takes the argmax of ``pscore`` (the tracker's choice) or,
    without ``pscore``, of the logits. Without ``pscore`` the ``p_*`` measures
    are left out. Float64, (K,) each.
    """
    lg = np.asarray(logits, dtype=np.float64)
    if lg.ndim == 4 and lg.shape[1] == 1:
        lg = lg[:, 0]
    k = lg.shape[0]
    flat = lg.reshape(k, -1)
    if idx is None:
        idx = np.argmax((flat if pscore is None else np.asarray(pscore, np.float64).reshape(k, -1)), axis=1)
    at = flat[np.arange(k), np.asarray(idx)]
    out = {"score": tm.sigmoid(at), "logit": at, "max_logit": flat.max(axis=1),
           "margin": flat.max(axis=1) - flat.mean(axis=1), "psr": _psr(lg)}
    if pscore is not None:
        ps = np.asarray(pscore, dtype=np.float64)
        pf = ps.reshape(k, -1)
        out.update(p_max=pf.max(axis=1), p_margin=pf.max(axis=1) - pf.mean(axis=1), p_psr=_psr(ps))
    return out


def penalised_map(cls: np.ndarray, reg: np.ndarray, size: np.ndarray, scale: np.ndarray, window: np.ndarray,
                  grid: tuple[np.ndarray, np.ndarray], params: TrackerParams) -> np.ndarray:
    """The map ``track_step`` picks its cell from (K, S, S): penalty * sigmoid * (1 - wi) + window * wi.

    The same operations as :func:`~.track_math.select_peak` on the same
    inputs, so its argmax is the tracker's cell.
    """
    logits = np.asarray(cls, dtype=np.float64)
    if logits.ndim == 4 and logits.shape[1] == 1:
        logits = logits[:, 0]
    x1, y1, x2, y2 = tm.decode_boxes(reg, *grid)
    ts = np.asarray(size, np.float64).reshape(-1, 2) * np.asarray(scale, np.float64).reshape(-1)[:, None]
    penalty = tm.size_penalty(x1, y1, x2, y2, ts, params.penalty_k)
    with np.errstate(invalid="ignore"):
        p = penalty * tm.sigmoid(logits)
        return p * (1 - params.window_influence) + np.asarray(window, np.float64) * params.window_influence


def measure(quantity: str, logits: np.ndarray, pscore: np.ndarray | None = None,
            idx: np.ndarray | None = None) -> np.ndarray:
    """One of :data:`MEASURES` for K maps (:func:`peak_measures`; ``pscore`` is needed for the ``p_*`` ones)."""
    if quantity not in MEASURES:
        raise ValueError(f"unknown measure {quantity!r}; expected one of: {', '.join(MEASURES)}")
    if quantity.startswith("p_") and pscore is None:
        raise ValueError(f"measure {quantity!r} needs the penalised map")
    return peak_measures(logits, pscore if quantity.startswith("p_") else None, idx)[quantity]


# ----------------------------------------------------------------------------- the search while lost


def tile_centers(frame_wh: tuple[int, int], side: float) -> np.ndarray:
    """Centres (N, 2) of search crops of ``side`` frame px whose central halves cover the whole frame.

    A crop's central half (``side / 2`` square) is where a target's centre
    lies in the crops the network was trained on (shifts up to 64 of 256
    search px, docs/training.md): n = ceil(W / (side / 2)) columns, evenly
    spaced, likewise rows; row-major order. At least one tile.
    """
    w, h = float(frame_wh[0]), float(frame_wh[1])
    half = max(1.0, float(side) / 2)
    nx, ny = max(1, math.ceil(w / half)), max(1, math.ceil(h / half))
    xs = (np.arange(nx) + 0.5) * (w / nx)
    ys = (np.arange(ny) + 0.5) * (h / ny)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def scan_order(n_tiles: int, budget: int, cursor: int) -> tuple[np.ndarray, int]:
    """The ``budget`` tiles (indices) to search this frame, round-robin from ``cursor``, and the next cursor.

    A sweep over every tile takes ceil(n_tiles / budget) frames; a budget of
    n_tiles or more searches the whole frame every frame (each tile once).
    """
    n = int(n_tiles)
    take = min(int(budget), n)
    idx = (int(cursor) + np.arange(take)) % n
    return idx.astype(np.int64), (int(cursor) + take) % n


def prior_order(tiles: np.ndarray, anchor: tuple[float, float], frame_wh: tuple[int, int]) -> np.ndarray:
    """``tiles`` (N, 2) reordered, where a lost target comes back first: by the smaller of the distance to
    ``anchor`` (where it was lost) and the distance to the nearest frame border (where one walks back in).

    The frame's middle, far from both, comes last; ties keep raster order
    (a stable sort), so the order is a pure function of its inputs.
    """
    t = np.asarray(tiles, dtype=np.float64).reshape(-1, 2)
    w, h = float(frame_wh[0]), float(frame_wh[1])
    to_anchor = np.hypot(t[:, 0] - float(anchor[0]), t[:, 1] - float(anchor[1]))
    to_border = np.minimum.reduce([t[:, 0], w - t[:, 0], t[:, 1], h - t[:, 1]])
    return t[np.argsort(np.minimum(to_anchor, to_border), kind="stable")]


def crops_in_time(cost: float, frame_s: float, crop_s: float, most: int) -> int:
    """How many scan crops a lost frame may take so that it costs at most ``cost`` times a tracked frame.

    ``frame_s``: a tracked frame's time (the local search, which a lost
    frame runs too); ``crop_s``: one scan crop's time (crop and network,
    measured on the scans so far). At least 1 (the search must move on),
    at most ``most`` (a whole sweep).
    """
    if not (frame_s > 0 and crop_s > 0):
        return max(1, min(int(most), 1))
    n = math.floor((float(cost) - 1.0) * frame_s / crop_s)
    return max(1, min(int(most), n))


class Candidate(NamedTuple):
    """The best place a scan found: which crop, its measure, and the target's centre there (frame px)."""

    index: int
    value: float
    center: tuple[float, float]


def best_candidate(values: np.ndarray, peak_centers: np.ndarray) -> Candidate | None:
    """The crop with the highest finite measure, or None when none is finite.

    ``values`` (N,): each crop's measure; ``peak_centers`` (N, 2): where each
    crop's peak puts the target (:func:`peak_center`). Ties go to the first.
    """
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    if not ok.any():
        return None
    i = int(np.argmax(np.where(ok, v, -np.inf)))
    c = np.asarray(peak_centers, dtype=np.float64)[i]
    return Candidate(i, float(v[i]), (float(c[0]), float(c[1])))


def peak_center(logits: np.ndarray, reg: np.ndarray, centers: np.ndarray, scale: np.ndarray,
                grid: tuple[np.ndarray, np.ndarray], search_size: int) -> np.ndarray:
    """Where the largest logit of each crop puts the target's centre, frame px (N, 2).

    No cosine window or size penalty: a scan has no motion prior, the tile's
    centre is arbitrary. The centre of the box regressed at the peak cell,
    shifted from the crop's centre by 1 / scale, as ``update_state`` does.
    """
    lg = np.asarray(logits, dtype=np.float64)
    if lg.ndim == 4 and lg.shape[1] == 1:
        lg = lg[:, 0]
    k = lg.shape[0]
    idx = np.argmax(lg.reshape(k, -1), axis=1)
    x1, y1, x2, y2 = (tm.gather_peak(a, idx) for a in tm.decode_boxes(reg, *grid))
    scale = np.asarray(scale, dtype=np.float64).reshape(-1)
    half = int(search_size) // 2
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    return np.stack([c[:, 0] + ((x1 + x2) / 2 - half) / scale, c[:, 1] + ((y1 + y2) / 2 - half) / scale], axis=1)
