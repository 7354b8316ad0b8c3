"""Which number read off the score map tells an absent target from a present one: AUROC per peak measure.

Writes ``COUNT`` generated absence clips of each kind (seeds FIRST..FIRST+COUNT-1,
``ettrack.train.synthetic.write_absence_clips``), tracks them with the real
tracker on the export given, records on every update the search graph's
maps for the crop the tracker actually took, and scores each of
``ettrack.runtime.redetect.MEASURES`` as an absence detector (AUROC: a low
value means absent; frame 0 left out), also with "present" narrowed to the
frames where the tracker is on the target (IoU > 0.3), and as a detector of
"on target" against everything else (absent, or present with the tracker off
it). Prints a markdown table and writes
``OUT/measures.json`` (per clip and frame) for threshold choices without
tracking again (``--measures``). docs/redetect.md has the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from ettrack.common.geometry import iou
from ettrack.common.params import StatusParams
from ettrack.common.stats import auroc
from ettrack.common.util import write_atomic
from ettrack.runtime import redetect as rd
from ettrack.runtime import track_math as tm
from ettrack.runtime.status import status_sequence

#: IoU above which the tracker counts as on the target (docs/live.md's "lost while on target" uses the same).
ON_TARGET = 0.3


class Recording:
    """The backend, passed through, keeping each search call's (cls, reg): what the tracker saw."""

    def __init__(self, backend) -> None:
        self.backend, self.params, self.color, self.calls = backend, backend.params, backend.color, []

    def template_features(self, crops):
        return self.backend.template_features(crops)

    def search_maps(self, features, crops):
        cls_, reg = self.backend.search_maps(features, crops)
        self.calls.append((np.array(cls_), np.array(reg), crops.shape[1]))
        return cls_, reg


def track(out: Path, onnx: Path, count: int, first_seed: int, frames: int, threads: int) -> dict:
    from ettrack.eval.datasets import load_dataset
    from ettrack.runtime.loop import read_image_files
    from ettrack.runtime.session import load_backend
    from ettrack.runtime.tracker import Tracker
    from ettrack.train.synthetic import write_absence_clips

    write_absence_clips(out, count, first_seed, frames=frames)
    rec = Recording(load_backend(onnx, threads=threads))
    tracker = Tracker(rec)
    p = rec.params
    result = {}
    for seq in load_dataset(out, "lasot"):
        values: dict[str, list[float]] = {m: [float("nan")] for m in rd.MEASURES}
        boxes = [list(seq.init_box)]
        for i, frame in enumerate(read_image_files(seq.frames)):
            if i == 0:
                tracker.init(frame, seq.init_box)
                continue
            state = tracker.state()
            rec.calls.clear()
            r = tracker.update(frame)
            (cls_, reg, instance), = rec.calls
            scale, _ = tm.search_geometry(state.sizes, p, instance)
            window, grid = tm.hann_window(p.score_size(instance)), tm.score_grid(p.score_size(instance), instance,
                                                                                  p.stride)
            ps = rd.penalised_map(cls_, reg, state.sizes, scale, window, grid, p)
            m = rd.peak_measures(cls_, ps)
            if abs(float(m["score"][0]) - r.score) > 1e-6:  # the recomputed cell must be the tracker's
                raise RuntimeError(f"{seq.name} frame {i}: recomputed score {m['score'][0]} != {r.score}")
            for k in rd.MEASURES:
                values[k].append(float(m[k][0]))
            boxes.append(list(r.box))
        ious = np.nan_to_num(iou(np.asarray(boxes), np.asarray(seq.ground_truth, float)))
        result[seq.name] = {"absent": (~seq.visible).tolist(), "iou": ious.tolist(), **values}
        print(f"{seq.name}: {int((~seq.visible).sum())} absent frames", flush=True)
    write_atomic(out / "measures.json", json.dumps(result))
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--onnx", type=Path, help="ettrack-export folder (not needed with --measures)")
    ap.add_argument("--out", type=Path, default=Path("absence_measure"), help="where the clips and measures go")
    ap.add_argument("--measures", type=Path, help="score a stored measures.json instead of tracking")
    ap.add_argument("--count", type=int, default=10, help="clips of each kind")
    ap.add_argument("--first-seed", type=int, default=5000)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--fit", action="append", default=[], metavar="QUANTITY",
                    help="fit status thresholds for QUANTITY by the rule of fit_status (repeatable)")
    ap.add_argument("--status", action="append", default=[], metavar="QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES",
                    help="also replay the status rule with these thresholds on the recorded values (repeatable)")
    args = ap.parse_args()
    try:
        statuses = [StatusParams.parse(spec) for spec in args.status]
    except ValueError as e:
        ap.error(f"--status: {e}")
    if args.measures:
        clips = json.loads(args.measures.read_text())
    elif args.onnx is None:
        ap.error("give --onnx (or --measures)")
    else:
        clips = track(args.out, args.onnx, args.count, args.first_seed, args.frames, args.threads)
    absent = np.concatenate([np.asarray(c["absent"][1:], bool) for c in clips.values()])
    print(f"\n{len(clips)} clips, {len(absent)} updates, {int(absent.sum())} absent; "
          f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    on = np.concatenate([np.asarray(c["iou"][1:], float) > ON_TARGET for c in clips.values()]) & ~absent
    print(f"{int(on.sum())} present frames with the tracker on the target (IoU > {ON_TARGET})")
    print("\n| measure | AUROC | AUROC on target vs absent | AUROC on target vs the rest | present 5/50/95 % | "
          "absent 5/50/95 % |\n|---|---|---|---|---|---|")
    for k in rd.MEASURES:
        v = np.concatenate([np.asarray(c[k][1:], float) for c in clips.values()])
        pr, ab = v[~absent], v[absent]
        q = lambda a: "/".join(f"{x:.3g}" for x in np.nanpercentile(a, [5, 50, 95]))  # noqa: E731
        print(f"| {k} | {auroc(pr, ab):.3f} | {auroc(v[on], ab):.3f} | {auroc(v[on], v[~on]):.3f} | {q(pr)} | "
              f"{q(ab)} |")
    print("\nThreshold candidates: on-target 5/10/25 %, absent 50/90/95 %\n\n| measure | on target | absent |\n|---|---|---|")
    for k in rd.MEASURES:
        v = np.concatenate([np.asarray(c[k][1:], float) for c in clips.values()])
        q = lambda a, ps: "/".join(f"{x:.3g}" for x in np.nanpercentile(a, ps))  # noqa: E731
        print(f"| {k} | {q(v[on], [5, 10, 25])} | {q(v[absent], [50, 90, 95])} |")
    for quantity in args.fit:
        fitted = fit_status(clips, quantity)
        print(f"fitted for {quantity}: lost_below {fitted.lost_below:.3g}, track_above {fitted.track_above:.3g}, "
              f"frames {fitted.frames}")
        replay_status(clips, fitted)
    for params in statuses:
        replay_status(clips, params)


#: The rule for an export's status thresholds (docs/redetect.md, "Thresholds"): at most this share of the updates
#: where the tracker is on the target may be reported ``lost`` ...
FIT_LOST_ON_TARGET = 0.05
#: ... and ``track_above`` is the absent frames' 95th percentile: a lost target's stand-in (a look-alike, the
#: background) rarely reaches it, so it rarely holds it for ``frames`` updates in a row and is accepted.
FIT_ABSENT_QUANTILE = 95.0


def fit_status(clips: dict, quantity: str, frames: int = 3) -> StatusParams:
    """Thresholds for ``quantity`` by the fitting rule above: ``track_above`` from the absent frames, then the
    largest ``lost_below`` <= it (on a grid of the recorded values' percentiles) whose replayed status is
    ``lost`` on at most ``FIT_LOST_ON_TARGET`` of the on-target updates: as much of the absence found as
    that allows."""
    values = np.concatenate([np.asarray(c[quantity][1:], float) for c in clips.values()])
    absent = np.concatenate([np.asarray(c["absent"][1:], bool) for c in clips.values()])
    hi = float(np.nanpercentile(values[absent], FIT_ABSENT_QUANTILE))
    best = None
    for lo in sorted(set(np.round(np.nanpercentile(values, np.arange(1, 100)), 3)) | {hi}):
        if lo > hi:
            break
        params = StatusParams(float(lo), hi, frames, quantity)
        if status_figures(clips, params)["lost_on_target"] <= FIT_LOST_ON_TARGET:
            best = params
    return best or StatusParams(float(np.nanmin(values)), hi, frames, quantity)


def status_figures(clips: dict, params: StatusParams) -> dict[str, float]:
    """Replay the status rule over each clip's recorded values: how often ``lost`` is right and how much it finds."""
    lost, absent, on = [], [], []
    for c in clips.values():
        seq = status_sequence([float(x) for x in c[params.quantity][1:]], params)
        lost.append(np.array([s == "lost" for s in seq]))
        absent.append(np.asarray(c["absent"][1:], bool))
        on.append((np.asarray(c["iou"][1:], float) > ON_TARGET) & ~absent[-1])
    lost, absent, on = np.concatenate(lost), np.concatenate(absent), np.concatenate(on)
    return {"lost": float(lost.mean()), "precision": float(absent[lost].mean()) if lost.any() else float("nan"),
            "recall": float(lost[absent].mean()), "lost_on_target": float(lost[on].mean())}


def replay_status(clips: dict, params: StatusParams) -> None:
    f = status_figures(clips, params)
    print(f"status {params.quantity} {params.lost_below:.3g}/{params.track_above:.3g}/{params.frames}: lost on "
          f"{f['lost']:.3f} of updates; precision (absent when lost) {f['precision']:.3f}, recall (lost when absent) "
          f"{f['recall']:.3f}; lost while on the target {f['lost_on_target']:.3f}")


if __name__ == "__main__":
    main()
