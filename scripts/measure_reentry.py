"""Re-entry clips tracked with and without re-detection: AUC, frames to re-acquire, false re-acquisitions, FPS.

Writes ``COUNT`` generated re-entry clips (seeds FIRST.., the target leaves
across one side and comes back across the opposite one, a look-alike in the
frame; ``ettrack.train.synthetic.write_reentry_clips``), tracks each with the
export's tracker as it is and with ``redetect=RedetectParams(BUDGET)``, and
prints the one-pass AUC (pysot, absent frames as LaSOT scores them), the
``ettrack.eval.reacquire`` figures, the long-term scores as ``ettrack-eval``
reports them (``ettrack.eval.longterm``: VOT-LT F-score, precision, recall;
VOTS absence-detection quality), and the update FPS on frames tracked
normally and on frames spent searching (lost). docs/redetect.md has the
figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from ettrack.common.geometry import iou
from ettrack.common.params import RedetectParams, StatusParams
from ettrack.common.util import write_atomic
from ettrack.eval import reacquire as rq
from ettrack.eval.datasets import load_dataset
from ettrack.eval.longterm import longterm_trajectory, precision_recall, quality_auxiliary
from ettrack.eval.metrics import evaluate_sequence
from ettrack.runtime.loop import read_image_files
from ettrack.runtime.sources import read_capture
from ettrack.runtime.status import LOST
from ettrack.runtime.tracker import Tracker
from ettrack.train.synthetic import write_reentry_clips


def run(tracker: Tracker, seq) -> dict:
    frames = list(read_image_files(seq.frames))
    tracker.init(frames[0], seq.init_box)
    boxes, statuses, reacq, secs, searching, scores = [list(seq.init_box)], ["tracking"], [False], [], [], [np.nan]
    for f in frames[1:]:
        was_lost = statuses[-1] == LOST  # this update searches beyond the window (with redetect)
        t0 = time.perf_counter()
        r = tracker.update(f)
        secs.append(time.perf_counter() - t0)
        searching.append(bool(r.searched) or was_lost)
        boxes.append(list(r.box))
        statuses.append(r.status)
        reacq.append(r.reacquired)
        scores.append(r.score)
    h, w = frames[0].shape[:2]
    gt = np.asarray(seq.ground_truth, float)
    ious = np.nan_to_num(iou(np.asarray(boxes), gt))
    absent = ~seq.visible
    trajectory = longterm_trajectory(np.asarray(boxes), np.asarray(scores), statuses)
    return {"longterm": trajectory.sequence(seq.name, gt, absent, (w, h)),
            "auc": evaluate_sequence(np.asarray(boxes), gt, "pysot", visible=seq.visible).auc,
            "counts": rq.reacquire_counts(np.asarray(boxes), ious, gt, absent, statuses, np.asarray(reacq), (w, h)),
            "record": {"boxes": boxes, "statuses": statuses, "reacquired": reacq},
            "secs": np.asarray(secs), "searching": np.asarray(searching)}


def parse_config(spec: str) -> tuple[str, RedetectParams]:
    """``NAME=KEY:VALUE,...`` (``budget:none``, ``scales:1/1.6`` for tuples) as a named :class:`RedetectParams`;
    ``NAME=`` alone is the defaults, ``NAME=plain`` no re-detection (None)."""
    name, _, body = spec.partition("=")
    if body == "plain":
        return name, None
    kw: dict = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition(":")
        if key in ("scales", "confirm_scales"):
            kw[key] = tuple(float(v) for v in value.split("/"))
        elif key == "order":
            kw[key] = value
        elif value == "none":
            kw[key] = None
        elif key in ("cost", "far"):
            kw[key] = float(value)
        else:
            kw[key] = int(value)
    return name, RedetectParams(**kw)


def fps_check(onnx: Path, threads: int, budget: int, rounds: int = 3,
              configs: dict[str, RedetectParams] | None = None) -> None:
    """Update FPS on the bundled clip: without redetect, with it while tracking, with it while lost (thresholds
    no update reaches, so every update after the first three searches), frame by frame in turn so that the
    machine's load falls on all three alike; medians of the update times. ``configs``: more lost trackers, each
    timed the same way, interleaved with the others; the ratio to the plain tracker's median is printed."""
    from ettrack.runtime.data import BUNDLED_CLIP

    frames = list(read_image_files(sorted((BUNDLED_CLIP / "img").glob("*.jpg"))))
    box = [float(v) for v in (BUNDLED_CLIP / "groundtruth_rect.txt").read_text().splitlines()[0].split(",")]
    never = StatusParams(1.0, 1.0, 3, "score")  # a sigmoid below 1 is always "low": lost from update 3 on
    trackers = {"plain": Tracker.from_export(onnx, threads=threads),
                "redetect, tracking": Tracker.from_export(onnx, threads=threads, redetect=RedetectParams(budget)),
                f"redetect budget {budget}, lost": Tracker.from_export(onnx, threads=threads, status=never,
                                                                      redetect=RedetectParams(budget))}
    for name, red in (configs or {}).items():
        trackers[f"{name}, lost"] = Tracker.from_export(onnx, threads=threads, status=never, redetect=red)
    secs: dict[str, list[float]] = {k: [] for k in trackers}
    for _ in range(rounds):
        for t in trackers.values():
            t.init(frames[0], box)
        for i, f in enumerate(frames[1:]):
            for k, t in trackers.items():
                t0 = time.perf_counter()
                r = t.update(f)
                if i >= 3:
                    secs[k].append(time.perf_counter() - t0)
                    assert bool(r.searched) == k.endswith("lost"), (k, i)
    print(f"\nbundled clip, {rounds} x {len(frames) - 4} timed updates each, {threads} thread(s), "
          f"load {os.getloadavg()[0]:.1f}:")
    base = np.median(secs["plain"])
    for k, v in secs.items():
        print(f"  {k}: {1 / np.median(v):.1f} FPS (median update {1000 * np.median(v):.1f} ms, "
              f"{np.median(v) / base:.2f}x plain)")


def paste_reentry(video: Path, boxes: Path, other: Path, out: Path, before: int = 80, away: int = 40,
                  shift: int = 880, back: int | None = None) -> Path:
    """The issue's real-frame re-entry clip, LaSOT layout: ``video``'s frames on a canvas ``shift`` px wider,
    at the left for ``before`` frames, then ``away`` frames of ``other`` (an image folder) where they were, the
    target absent, then the rest of ``video`` ``back`` px to the right (default ``shift``; more puts the
    target back at the canvas's right border, the video's right part cut off, the box clipped to the
    canvas). Grey elsewhere."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    frames = []
    while (f := read_capture(cap)) is not None:
        frames.append(f)
    gt = np.loadtxt(boxes, delimiter=",").reshape(-1, 4)
    h, w = frames[0].shape[:2]
    others = [cv2.resize(cv2.imread(str(p)), (w, h)) for p in sorted((other / "img").glob("*.jpg"))[:away]]
    (out / "img").mkdir(parents=True, exist_ok=True)
    lines, gone = [], []
    k = 0
    for i in range(len(frames) + away):
        canvas = np.full((h, w + shift, 3), 114, np.uint8)
        if before <= i < before + away:
            canvas[:, :w] = others[(i - before) % len(others)]
            lines.append("0,0,0,0")
            gone.append(1)
        else:
            dx = 0 if i < before else (shift if back is None else back)
            keep = min(w, w + shift - dx)
            canvas[:, dx:dx + keep] = frames[k][:, :keep]
            x, y, bw, bh = gt[k]
            x0, x1 = x + dx, min(x + dx + bw, w + shift)
            lines.append(f"{x0:.2f},{y:.2f},{x1 - x0:.2f},{bh:.2f}")
            gone.append(0)
            k += 1
        cv2.imwrite(str(out / "img" / f"{i + 1:04d}.jpg"), canvas, [cv2.IMWRITE_JPEG_QUALITY, 95])
    write_atomic(out / "groundtruth.txt", "\n".join(lines) + "\n")
    write_atomic(out / "out_of_view.txt", ",".join(map(str, gone)) + "\n")
    write_atomic(out / "full_occlusion.txt", ",".join("0" for _ in gone) + "\n")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--onnx", type=Path, required=True)
    ap.add_argument("--fps", action="store_true", help="only the FPS check on the bundled clip")
    ap.add_argument("--out", type=Path, default=Path("reentry_clips"))
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=6000)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--budget", type=int, default=RedetectParams().budget)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--real", type=Path, nargs=2, metavar=("VOT_DIR", "OTHER_DIR"),
                    help="instead of generated clips: the real-frame re-entry clip built from VOT_DIR (a .avi and "
                         "groundtruth_rect.txt, ../shared/data/vot_bag) and OTHER_DIR's frames (otb_crossing)")
    ap.add_argument("--border", action="store_true",
                    help="with --real: the target comes back at the canvas's right border (the video placed "
                         "1120 px right, its right part cut off) instead of 880 px from where it left")
    ap.add_argument("--status", action="append", default=[], metavar="QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES",
                    help="status thresholds to compare (repeatable; default: the export's own)")
    ap.add_argument("--config", action="append", default=[], metavar="NAME=KEY:VALUE,...",
                    help="re-detection settings to compare instead of plain / --budget (repeatable; RedetectParams "
                         "fields, e.g. 'v2=budget:none,scales:1/1.6,order:prior'; NAME=plain: no re-detection)")
    args = ap.parse_args()
    try:
        given = [StatusParams.parse(spec) for spec in args.status]
    except ValueError as e:
        ap.error(f"--status: {e}")
    try:
        named = dict(parse_config(c) for c in args.config)
    except (ValueError, TypeError) as e:
        ap.error(f"--config: {e}")
    if args.fps:
        fps_check(args.onnx, args.threads, args.budget, configs={k: v for k, v in named.items() if v is not None})
        return
    if args.real:
        vot, other = args.real
        paste_reentry(next(vot.glob("*.avi")), vot / "groundtruth_rect.txt", other,
                      args.out / ("bag_border" if args.border else "bag_reentry"), back=1120 if args.border else None)
    else:
        write_reentry_clips(args.out, args.count, args.first_seed, frames=args.frames)
    seqs = list(load_dataset(args.out, "lasot"))
    rows, records = {}, {}
    statuses = [None, *given]
    reds = list(named.items()) or [("plain", None), (f"redetect budget {args.budget}", RedetectParams(args.budget))]
    configs = [(f"{rname}, status "
                f"{'default' if st is None else f'{st.quantity} {st.lost_below}/{st.track_above}/{st.frames}'}", st, red)
               for st in (statuses[1:] or statuses) for rname, red in reds]
    for name, st, red in configs:
        tracker = Tracker.from_export(args.onnx, threads=args.threads, redetect=red, status=st)
        res = [run(tracker, s) for s in seqs]
        total = sum((r["counts"] for r in res), rq.ReacquireCounts())
        secs = np.concatenate([r["secs"] for r in res])
        search = np.concatenate([r["searching"] for r in res])
        fps = (1 / np.median(secs[~search]) if (~search).any() else np.nan,
               1 / np.median(secs[search]) if search.any() else np.nan)
        lt = [r["longterm"] for r in res]
        rows[name] = (float(np.mean([r["auc"] for r in res])), total, fps, precision_recall(lt), quality_auxiliary(lt))
        records[name] = {s.name: r["record"] for s, r in zip(seqs, res, strict=True)}
        write_atomic(args.out / "runs.json", json.dumps(records))  # what was tracked, kept as it comes
        print(row(name, *rows[name]), flush=True)  # each row as soon as it is measured
    load = os.getloadavg()[0]
    print(f"\n{len(seqs)} clips (seeds {args.first_seed}-{args.first_seed + args.count - 1}, {args.frames} frames); "
          f"CPU {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {load:.1f}, "
          f"{args.threads} thread(s)")
    print("\n| tracker | AUC | median frames to re-acquire (never) | re-acquisitions (false) | losses | "
          "lost on absent frames | FPS tracking / lost (median) | VOT-LT F (Pr, Re) | absence quality |"
          "\n|---|---|---|---|---|---|---|---|---|")
    for name, values in rows.items():
        print(row(name, *values))


def row(name: str, auc: float, c: rq.ReacquireCounts, fps: tuple[float, float], lt: dict, q: dict) -> str:
    adq = "n/a" if q["absence_quality"] is None else f"{q['absence_quality']:.3f}"
    return (f"| {name} | {auc:.3f} | {c.median_frames:g} ({c.never} of {len(c.reacquire_frames)}) | "
            f"{c.reacquisitions} ({c.false_reacquisitions}) | {c.losses} | {c.lost_share:.2f} | "
            f"{fps[0]:.0f} / {fps[1]:.0f} | {lt['f_score']:.3f} ({lt['precision']:.3f}, {lt['recall']:.3f}) | "
            f"{adq} |")


if __name__ == "__main__":
    main()
