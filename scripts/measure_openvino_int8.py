"""OpenVINO fp32 vs OpenVINO int8 (the QDQ graph) vs OpenVINO int8 (the NNCF model): speed and agreement (issue 19).

For each ISA setting asked (``--isa none,AVX2``: uncapped, then oneDNN
capped with ``ONEDNN_MAX_CPU_ISA=AVX2`` to run as on an AVX2-only CPU; the cap
is read once per process, so each setting runs in a child process) and every
row (onnxruntime fp32, the reference and the issue's baseline, whose MLAS
kernels no variable caps; OpenVINO fp32; OpenVINO int8 on the QDQ graph;
OpenVINO int8 on the NNCF model), interleaved round robin within each round:

* the search call, N=1, S=256 and S=288, on real crops the fp32 tracker fed
  its graph on the bundled clip (median, p10, p90 over the calls);
* end-to-end tracking FPS (``Tracker.update`` over frames decoded beforehand,
  the same frames for every row) on the bundled clip and ``../shared`` vot_bag;
* per-frame IoU of each tracker against the onnxruntime fp32 tracker (frame 0
  left out; mean / min) on ``../shared`` vot_bag and otb_crossing.

Ratios are to onnxruntime fp32 and to OpenVINO fp32 of the same round, and
their spread over rounds is given, since the machine may be shared. Needs an
export with both int8 variants: ``ettrack-export --int8 OUT`` then
``build_openvino_int8(OUT)`` (ettrack.export.int8.openvino_int8). Writes JSON
(``--out``) and prints a markdown table. docs/openvino.md has the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ETTRACK_SHARED") or REPO.parent / "shared")
ROWS = ("onnxruntime fp32", "OpenVINO fp32", "OpenVINO int8 (QDQ)", "OpenVINO int8 (NNCF)")


def fail(message: str) -> None:
    print(f"measure_openvino_int8: {message}", file=sys.stderr)
    sys.exit(2)


def load_rows(export: Path, threads: int) -> dict[str, Any]:
    from ettrack.runtime.openvino_backend import OPENVINO_INT8, OpenVINOBackend
    from ettrack.runtime.session import GraphPair, SessionConfig

    return {
        ROWS[0]: GraphPair.load(export, SessionConfig(threads=threads)),
        ROWS[1]: OpenVINOBackend.load(export, "fp32", threads=threads),
        ROWS[2]: OpenVINOBackend.load(export, "int8", threads=threads, int8_variant="int8"),
        ROWS[3]: OpenVINOBackend.load(export, "int8", threads=threads, int8_variant=OPENVINO_INT8),
    }


def clips(names: list[str]) -> dict[str, tuple[list[np.ndarray], Any]]:
    from ettrack.export.int8.calibration import CalibrationSource
    from ettrack.runtime.data import BUNDLED_CLIP

    where = {"bundled": BUNDLED_CLIP, "vot_bag": SHARED / "data" / "vot_bag",
             "otb_crossing": SHARED / "data" / "otb_crossing"}
    out = {}
    for name in names:
        if not where[name].exists():
            print(f"measure_openvino_int8: {where[name]} not found, {name} left out", file=sys.stderr)
            continue
        out[name] = CalibrationSource(where[name]).read_frames()
    return out


def child(args: argparse.Namespace) -> dict[str, Any]:
    """One ISA setting, in this process (the parent set or cleared ONEDNN_MAX_CPU_ISA before starting it)."""
    from ettrack.common.cpu import cpu_model, features_summary
    from ettrack.common.geometry import iou
    from ettrack.common.util import timing_stats
    from ettrack.export.int8.calibration import collect_calibration, default_calibration_sources
    from ettrack.runtime.loop import track_clip
    from ettrack.runtime.openvino_backend import onednn_isa_cap
    from ettrack.runtime.tracker import Tracker

    export = Path(args.export)
    rows = load_rows(export, args.threads)
    data = collect_calibration(export, default_calibration_sources(), frame_step=6, backend=rows[ROWS[0]])
    pairs = {}
    for f, c in data.searches:
        pairs.setdefault(int(c.shape[0]), (f[None].astype(np.float32), c[None]))
    for b in rows.values():  # compile every shape used and warm the caches outside the timings
        for f, c in pairs.values():
            b.search_maps(f, c)
    search: dict[str, dict[int, list[float]]] = {r: {s: [] for s in pairs} for r in rows}
    for _ in range(args.rounds):
        for r, b in rows.items():
            for s, (f, c) in pairs.items():
                for _ in range(args.search_calls):
                    t = time.perf_counter()
                    b.search_maps(f, c)
                    search[r][s].append(time.perf_counter() - t)
    frames = clips(args.clips)
    e2e: dict[str, dict[str, list[float]]] = {c: {r: [] for r in rows} for c in frames}
    boxes: dict[str, dict[str, np.ndarray]] = {c: {} for c in frames}
    for clip, (images, box) in frames.items():
        rounds = args.rounds if clip in args.fps_clips else 1
        for _ in range(rounds):
            for r, b in rows.items():
                result = track_clip(Tracker(backend=b), images, [box])
                e2e[clip][r].append(result.update_fps)
                boxes[clip].setdefault(r, result.first_target)
    out: dict[str, Any] = {
        "cpu": cpu_model(), "features": features_summary(), "onednn_max_cpu_isa": onednn_isa_cap(),
        "threads": args.threads, "rounds": args.rounds, "search_calls_per_round": args.search_calls,
        "versions": rows[ROWS[1]].versions, "search_ms": {}, "fps": {}, "iou": {},
    }
    for r in rows:
        out["search_ms"][r] = {str(s): timing_stats(v) for s, v in search[r].items()}
    for clip in frames:
        out["fps"][clip] = {r: {"median": statistics.median(v), "all": v} for r, v in e2e[clip].items()}
        ref = boxes[clip][ROWS[0]]
        out["iou"][clip] = {}
        for r in rows:
            overlap = iou(boxes[clip][r][1:], ref[1:])
            out["iou"][clip][r] = {"mean": float(overlap.mean()), "min": float(overlap.min()), "frames": len(ref)}
    for clip in frames:  # per-round ratios: the spread of the speed-ups, not of the machine's load
        out["fps"][clip]["ratios"] = {
            r: {"vs_ort_fp32": [a / b for a, b in zip(e2e[clip][r], e2e[clip][ROWS[0]], strict=True)],
                "vs_ov_fp32": [a / b for a, b in zip(e2e[clip][r], e2e[clip][ROWS[1]], strict=True)]}
            for r in rows}
    return out


def table(results: list[dict[str, Any]]) -> str:
    lines = []
    for res in results:
        cap = res["onednn_max_cpu_isa"]
        lines.append(f"\n{res['cpu']}, {res['threads']} thread(s), "
                     + (f"OpenVINO capped to {cap} (ONEDNN_MAX_CPU_ISA; onnxruntime uncapped)" if cap else "uncapped")
                     + f", {res['rounds']} interleaved rounds")
        fps_clips = [c for c in res["fps"] if len(next(iter(res["fps"][c].values()))["all"]) > 1]
        head = "| row | search S=256 ms (p10-p90) | S=288 ms | " + " | ".join(f"{c} FPS (x ort fp32, x OV fp32)"
                                                                             for c in fps_clips)
        head += " | " + " | ".join(f"IoU {c} mean / min" for c in res["iou"] if c != "bundled") + " |"
        lines += [head, "|" + " --- |" * (head.count("|") - 1)]
        for r in ROWS:
            s = res["search_ms"][r]
            cells = [r, "%.1f (%.1f-%.1f)" % (s["256"]["median_ms"], s["256"]["p10_ms"], s["256"]["p90_ms"]),
                     "%.1f" % s.get("288", {"median_ms": float("nan")})["median_ms"]]
            for c in fps_clips:
                f = res["fps"][c]
                q = f["ratios"][r]
                cells.append("%.1f (%.2f [%.2f-%.2f], %.2f)" % (f[r]["median"], statistics.median(q["vs_ort_fp32"]),
                                                                 min(q["vs_ort_fp32"]), max(q["vs_ort_fp32"]),
                                                                 statistics.median(q["vs_ov_fp32"])))
            for c, v in res["iou"].items():
                if c != "bundled":
                    cells.append("%.3f / %.3f" % (v[r]["mean"], v[r]["min"]))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("export", help="an export folder with the int8 (QDQ) and openvino_int8 (NNCF) variants")
    p.add_argument("--isa", default="none,AVX2", help="ISA settings, comma separated: none (uncapped) or a "
                   "ONEDNN_MAX_CPU_ISA value (default: none,AVX2)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--search-calls", type=int, default=10, help="search calls per row, size and round")
    p.add_argument("--clips", default="bundled,vot_bag,otb_crossing")
    p.add_argument("--fps-clips", default="bundled,vot_bag", help="clips tracked every round (the others once)")
    p.add_argument("--out", default="openvino_int8_study.json")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    args.clips = [c for c in args.clips.split(",") if c]
    args.fps_clips = [c for c in args.fps_clips.split(",") if c]
    known = {"bundled", "vot_bag", "otb_crossing"}
    if set(args.clips) - known or set(args.fps_clips) - known:
        fail(f"unknown clip in --clips/--fps-clips (choose from {', '.join(sorted(known))})")
    if args.threads < 1 or args.rounds < 1 or args.search_calls < 1:
        fail("--threads, --rounds and --search-calls must be >= 1")
    export = Path(args.export)
    if args.child:
        json.dump(child(args), sys.stdout)
        return
    from ettrack.common.errors import EttrackError
    from ettrack.runtime.manifest import load_manifest

    try:
        variants = load_manifest(export).variants
    except EttrackError as e:
        fail(str(e))
    missing = [v for v in ("int8", "openvino_int8") if v not in variants]
    if missing:
        fail(f"{export} has no {' or '.join(missing)} variant: ettrack-export --int8 adds int8, "
             "ettrack.export.int8.openvino_int8.build_openvino_int8 adds openvino_int8")
    results = []
    for isa in [s.strip() for s in args.isa.split(",") if s.strip()]:
        env = {k: v for k, v in os.environ.items() if k not in ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")}
        if isa.lower() != "none":
            env["ONEDNN_MAX_CPU_ISA"] = isa
        cmd = [sys.executable, __file__, str(export), "--child", "--threads", str(args.threads), "--rounds",
               str(args.rounds), "--search-calls", str(args.search_calls), "--clips", ",".join(args.clips),
               "--fps-clips", ",".join(args.fps_clips)]
        done = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, check=False)
        if done.returncode != 0:
            fail(f"the run with ISA setting {isa} failed (exit {done.returncode})")
        results.append(json.loads(done.stdout))
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")
    print(table(results))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
