"""Checks of an int8 variant against the fp32 graphs: output differences and tracker agreement.

Both sides are the runtime's :class:`~ettrack.runtime.session.GraphPair` (the
candidate loaded from a staged variant, see :mod:`.variant`), so what is
measured is what ``ettrack-track --precision int8`` will run. Differences are
the project's one comparison (:mod:`ettrack.common.parity`, ``max_abs`` in the
network's units beside each output's figure), tracker agreement the runtime's
lockstep loop (:func:`ettrack.runtime.loop.track_lockstep`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ettrack.common import parity
from ettrack.common.geometry import iou
from ettrack.runtime.loop import track_lockstep
from ettrack.runtime.session import Backend, GraphPair
from ettrack.runtime.tracker import Tracker

from .calibration import CalibrationSource

__all__ = ["compare_trackers", "in_network_units", "output_difference", "tracking_agreement"]


def in_network_units(figures: dict[str, Any], stride: float) -> dict[str, Any]:
    """``figures`` with ``max_abs`` (the worst of its ``*_max_abs``, reg / stride) and ``units`` set, as fp32's."""
    return {**figures, "max_abs": parity.worst([figures], stride), "units": parity.units(stride)}


def output_difference(
    reference: GraphPair, candidate: GraphPair, feeds: Sequence[dict[str, np.ndarray]], graph: str = "search"
) -> dict[str, Any]:
    """Max and mean abs difference of every output of ``candidate``'s ``graph`` vs ``reference``'s over ``feeds``.

    ``graph`` is ``"search"`` or ``"template"``; ``<output>_fp32_max_abs_value``
    gives the scale the differences are to be read against; ``max_abs`` the
    worst in the network's units (:func:`in_network_units`).
    """
    ref_session, cand_session = getattr(reference, graph), getattr(candidate, graph)
    names = [o.name for o in ref_session.get_outputs()]
    worst = dict.fromkeys(names, 0.0)
    total = dict.fromkeys(names, 0.0)
    scale = dict.fromkeys(names, 0.0)
    count = dict.fromkeys(names, 0)
    finite = True
    for f in feeds:
        ref = ref_session.run(names, f)
        got = cand_session.run(names, f)
        for name, r, g in zip(names, ref, got, strict=True):
            finite = finite and bool(np.isfinite(g).all())
            worst[name] = max(worst[name], parity.max_abs(r, g))
            total[name] += float(np.abs(g.astype(np.float64) - r).sum())
            scale[name] = max(scale[name], float(np.abs(r).max()))
            count[name] += r.size
    out: dict[str, Any] = {"count": len(feeds), "finite": finite}
    for name in names:
        out[f"{name}_max_abs"] = worst[name]
        out[f"{name}_mean_abs"] = total[name] / max(count[name], 1)
        out[f"{name}_fp32_max_abs_value"] = scale[name]
    return in_network_units(out, reference.params.stride)


def compare_trackers(
    reference: Backend, candidate: Backend, frames: Iterable[np.ndarray], box: Sequence[float], *,
    max_frames: int | None = None,
) -> dict[str, np.ndarray]:
    """Per-frame IoU of trackers on ``candidate`` vs the tracker on ``reference`` (frame 0 left out).

    ``free``: the candidate tracker follows its own boxes, so differences
    compound (on an untrained network even a 1e-4 perturbation of the outputs
    can send it elsewhere). ``step``: a second candidate tracker is put back on
    the reference tracker's state before every frame (teacher forcing), so
    each figure is the agreement of one update from the same state. The three
    trackers step through the frames in lockstep (:func:`track_lockstep`).
    """
    trackers = [Tracker(backend=reference), Tracker(backend=candidate), Tracker(backend=candidate)]
    ref, free, step = track_lockstep(trackers, frames, [box], teacher=0, forced=[2], max_frames=max_frames)
    want = ref.first_target[1:]
    return {"free": iou(free.first_target[1:], want), "step": iou(step.first_target[1:], want)}


def tracking_agreement(reference: Backend, candidate: Backend, sources: Sequence[CalibrationSource]) -> dict[str, Any]:
    """:func:`compare_trackers` over ``sources``: mean / min IoU, free-running and teacher-forced."""
    per_source, free, step = [], [], []
    for source in sources:
        frames, box = source.open()
        with frames:
            r = compare_trackers(reference, candidate, frames.images(), box, max_frames=source.max_frames)
        free.append(r["free"])
        step.append(r["step"])
        per_source.append({"source": source.label, "frames": int(r["free"].size + 1),
                           "mean_iou": float(r["free"].mean()), "min_iou": float(r["free"].min()),
                           "step_mean_iou": float(r["step"].mean()), "step_min_iou": float(r["step"].min())})
    f, s_ = np.concatenate(free), np.concatenate(step)
    return {"mean_iou": float(f.mean()), "min_iou": float(f.min()), "step_mean_iou": float(s_.mean()),
            "step_min_iou": float(s_.min()), "sources": per_source}
