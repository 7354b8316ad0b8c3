"""Measure the lost-target signal of some weights on generated absence clips: how the status defaults were chosen.

Writes ``COUNT`` clips of each absence kind (target leaves the frame; target
fully occluded; ``ettrack.train.synthetic.write_absence_clip``), tracks them
with the export given, and prints, for the default ``StatusParams`` and a few
alternatives, the precision and recall of ``lost`` against the absent frames
(frames pooled over the clips), plus the score percentiles on present and
absent frames. The scores go to ``OUT/scores.json`` so other thresholds can
be scored without tracking again (``--scores``). docs/live.md has the figures
for the demo weights (seeds 2000-2009 and 2100-2104, 120 frames).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ettrack.common.geometry import iou
from ettrack.common.params import StatusParams
from ettrack.common.util import write_atomic
from ettrack.eval.metrics import LostCounts, lost_vs_absent
from ettrack.runtime.status import status_sequence

ALTERNATIVES = [(0.5, 0.8, 3), (0.7, 0.9, 3), (0.85, 0.95, 1), (0.85, 0.95, 5), (0.9, 0.95, 3), (0.95, 0.98, 3),
                (0.97, 0.99, 3)]


def track(out: Path, onnx: Path, count: int, first_seed: int, frames: int, threads: int) -> dict:
    from ettrack.eval.datasets import load_dataset
    from ettrack.runtime.loop import read_image_files, track_clip
    from ettrack.runtime.tracker import Tracker
    from ettrack.train.synthetic import write_absence_clips

    write_absence_clips(out, count, first_seed, frames=frames)
    tracker = Tracker.from_export(onnx, threads=threads)
    result = {}
    for seq in load_dataset(out, "lasot"):
        clip = track_clip(tracker, read_image_files(seq.frames), [seq.init_box])
        result[seq.name] = {
            "scores": clip.scores[:, 0].tolist(),
            "absent": (~seq.visible).tolist(),
            "iou": np.nan_to_num(iou(clip.first_target, seq.ground_truth)).tolist(),
        }
        print(f"{seq.name}: {int((~seq.visible).sum())} absent frames, {clip.update_fps:.0f} FPS", flush=True)
    write_atomic(out / "scores.json", json.dumps(result))
    return result


def score(clips: dict, params: StatusParams) -> tuple[LostCounts, float]:
    """Pooled counts, and the share of frames with the target present and tracked (IoU > 0.3) reported lost."""
    total, on, on_lost = LostCounts(), 0, 0
    for r in clips.values():
        statuses = status_sequence(r["scores"], params)
        _, _, c = lost_vs_absent(statuses, r["absent"])
        total = total + c
        good = (~np.asarray(r["absent"])) & (np.asarray(r["iou"]) > 0.3)
        good[0] = False
        on += int(good.sum())
        on_lost += int(np.sum(good & (np.asarray(statuses) == "lost")))
    return total, on_lost / max(1, on)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--onnx", type=Path, help="ettrack-export folder (not needed with --scores)")
    ap.add_argument("--out", type=Path, default=Path("absence_clips"), help="where the clips and scores.json go")
    ap.add_argument("--scores", type=Path, nargs="*", help="score the stored scores.json file(s) instead of tracking")
    ap.add_argument("--count", type=int, default=10, help="clips of each kind")
    ap.add_argument("--first-seed", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.scores:
        clips = {}
        for p in args.scores:
            clips.update(json.loads(Path(p).read_text()))
    else:
        if args.onnx is None:
            ap.error("give --onnx (or --scores)")
        clips = track(args.out, args.onnx, args.count, args.first_seed, args.frames, args.threads)

    present = np.concatenate([np.asarray(r["scores"][1:])[~np.asarray(r["absent"][1:])] for r in clips.values()])
    absent = np.concatenate([np.asarray(r["scores"][1:])[np.asarray(r["absent"][1:])] for r in clips.values()])
    q = [5, 10, 25, 50, 75, 90]
    print(f"\n{len(clips)} clips; score percentiles {q}:")
    print(f"  present ({len(present)} frames): {np.round(np.percentile(present, q), 3).tolist()}")
    print(f"  absent  ({len(absent)} frames): {np.round(np.percentile(absent, q), 3).tolist()}")
    print("\n| lost_below | track_above | frames | precision | recall | lost frames | lost while on target |")
    print("|---|---|---|---|---|---|---|")
    d = StatusParams()
    for lo, hi, k in [(d.lost_below, d.track_above, d.frames)] + ALTERNATIVES:
        c, on_lost = score(clips, StatusParams(lo, hi, k))
        tag = " (default)" if (lo, hi, k) == (d.lost_below, d.track_above, d.frames) else ""
        print(f"| {lo}{tag} | {hi} | {k} | {c.precision:.2f} | {c.recall:.3f} | {c.tp + c.fp} | {100 * on_lost:.1f}% |")


if __name__ == "__main__":
    main()
