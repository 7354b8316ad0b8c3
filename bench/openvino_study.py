"""Measure the OpenVINO backend beside onnxruntime (issue 13): latency, parity, tracking, and its design choices.

In one run, on real crops and clips:

* **latency** of the search and template graphs at N=1 (S=256), 1 and 2
  threads, for onnxruntime fp32/int8 and OpenVINO fp32/bf16/int8, all rows
  interleaved round robin (:func:`ettrack.bench.measure.time_interleaved`),
  median with p10/p90;
* **parity**: max abs of template features, cls and reg vs onnxruntime fp32
  on crops the fp32 tracker fed its network on the test clips;
* **tracking**: end-to-end FPS (crops + network + decoding) and mean / min
  per-frame IoU vs the onnxruntime fp32 tracker on each test clip (default
  ``../shared/data/vot_bag`` and ``../shared/data/otb_crossing``), the
  trackers stepping through the clip in round robin;
* **design**: OpenVINO static (a model per shape, cached) vs dynamic shapes,
  at a fixed shape and alternating S=256/288 (a MultiTracker with targets of
  both sizes), and thread pinning on/off.

Precisions the CPU cannot run natively (bf16 without AMX-BF16/AVX512-BF16)
are left out with the reason; int8 rows need an export with ``--int8``.

Usage: ``python -m ettrack.bench.openvino_study ONNX_DIR [--clip PATH]... [--repeats 30]
[--threads 1,2] [--e2e-threads 1] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ettrack.common.cpu import features_summary, has_native_bf16
from ettrack.common.errors import EttrackError
from ettrack.common.geometry import iou
from ettrack.common.parity import units, worst
from ettrack.common.util import timing_stats, write_atomic
from ettrack.export.recording import RecordingBackend
from ettrack.runtime.loop import track_clip
from ettrack.runtime.openvino_backend import BackendUnavailableError, OpenVINOBackend, compare_backends
from ettrack.runtime.session import GraphPair, SessionConfig
from ettrack.runtime.tracker import Tracker

from . import measure as M

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
DEFAULT_CLIPS = (SHARED_DATA / "vot_bag" / "bag.avi", SHARED_DATA / "otb_crossing")
PARITY_CROPS = 8

Factory = Callable[[int], Any]


def variants(onnx_dir: Path, has_int8: bool) -> tuple[dict[str, Factory], dict[str, str]]:
    """Row name -> backend factory (threads -> backend), and the rows left out with why."""
    rows: dict[str, Factory] = {
        "onnxruntime fp32": lambda t: GraphPair.load(onnx_dir, SessionConfig(threads=t)),
    }
    skipped: dict[str, str] = {}
    if has_int8:
        rows["onnxruntime int8"] = lambda t: GraphPair.load(onnx_dir, SessionConfig(threads=t), precision="int8")
    else:
        skipped["onnxruntime int8"] = skipped["OpenVINO int8"] = "the export has no int8 variant (ettrack-export --int8)"
    rows["OpenVINO fp32"] = lambda t: OpenVINOBackend.load(onnx_dir, "fp32", threads=t)
    if has_native_bf16() is False:
        skipped["OpenVINO bf16"] = f"no native bf16 on this CPU ({features_summary()})"
    else:
        rows["OpenVINO bf16"] = lambda t: OpenVINOBackend.load(onnx_dir, "bf16", threads=t)
    if has_int8:
        rows["OpenVINO int8"] = lambda t: OpenVINOBackend.load(onnx_dir, "int8", threads=t)
    return rows, skipped


def record_crops(reference: GraphPair, clip: M.Clip, frames: int = 40) -> RecordingBackend:
    """The crops the fp32 tracker feeds its network on the first ``frames`` frames of ``clip`` (S=256)."""
    rec = RecordingBackend(reference, force_size=reference.params.search_size)
    track_clip(Tracker(backend=rec), clip.frames[:frames], [clip.init_box])
    return rec


def parity_crops(rec: RecordingBackend) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The clip's template repeated and :data:`PARITY_CROPS` of its search crops spread over the run, as one batch."""
    step = max(1, len(rec.searches) // PARITY_CROPS)
    searches = np.stack([c for _, c in rec.searches[::step][:PARITY_CROPS]])
    return np.repeat(rec.templates[0][None], len(searches), axis=0), {int(searches.shape[1]): searches}


def latency(backends: dict[str, Any], z: np.ndarray, x: np.ndarray, repeats: int) -> dict[str, dict]:
    """Template and search latency of every backend, all calls interleaved round robin."""
    names = list(backends)
    features = {n: b.template_features(z) for n, b in backends.items()}
    calls = [(lambda b=backends[n]: b.template_features(z)) for n in names]
    calls += [(lambda b=backends[n], f=features[n]: b.search_maps(f, x)) for n in names]
    seconds = M.time_interleaved(calls, repeats)
    k = len(names)
    return {n: {"template": timing_stats(seconds[i]), "search": timing_stats(seconds[k + i])} for i, n in enumerate(names)}


def shape_design(onnx_dir: Path, z: np.ndarray, x256: np.ndarray, x288: np.ndarray, repeats: int) -> dict:
    """Static (per-shape compiled) vs dynamic OpenVINO models, and pinning, search graph at 1 thread.

    "fixed": the same shape every call (a single-target tracker); "alternating": S=256 then S=288 on
    every call (targets of both sizes in one MultiTracker): a dynamic model re-plans its kernels on a
    shape change.
    """
    rows = {
        ("fp32", "static"): dict(precision="fp32", shapes="static"),
        ("fp32", "dynamic"): dict(precision="fp32", shapes="dynamic"),
        ("fp32", "static, pinned"): dict(precision="fp32", shapes="static", pin_threads=True),
    }
    if has_native_bf16() is not False:
        rows[("bf16", "static")] = dict(precision="bf16", shapes="static")
        rows[("bf16", "dynamic")] = dict(precision="bf16", shapes="dynamic")
    backends, compile_s = {}, {}
    for key, kw in rows.items():
        t0 = time.perf_counter()
        backends[key] = OpenVINOBackend.load(onnx_dir, threads=1, **kw)
        compile_s[key] = time.perf_counter() - t0
    feats = {k: b.template_features(z) for k, b in backends.items()}
    keys = list(backends)
    calls = [(lambda b=backends[k], f=feats[k]: b.search_maps(f, x256)) for k in keys]

    def alternate(b: Any, f: np.ndarray) -> None:
        b.search_maps(f, x256)
        b.search_maps(f, x288)

    calls += [(lambda b=backends[k], f=feats[k]: alternate(b, f)) for k in keys]
    seconds = M.time_interleaved(calls, repeats)
    n = len(keys)
    return {f"{p} {mode}": {"load_s": compile_s[(p, mode)], "fixed": timing_stats(seconds[i]),
                            "alternating_pair": timing_stats(seconds[n + i])}
            for i, (p, mode) in enumerate(keys)}


def tracking(factories: dict[str, Factory], clip: M.Clip, threads: int) -> dict[str, dict]:
    """End-to-end FPS and per-frame IoU vs the onnxruntime fp32 tracker, every tracker in round robin."""
    names = list(factories)
    trackers = [Tracker(backend=factories[n](threads)) for n in names]
    runs = M.track_interleaved(trackers, clip.frames, [clip.init_box])
    ref = runs[names.index("onnxruntime fp32")].first_target
    out = {}
    for n, run in zip(names, runs, strict=True):
        overlap = iou(run.first_target[1:], ref[1:])
        out[n] = {**M.tracking_figures(run), "iou_mean": float(overlap.mean()), "iou_min": float(overlap.min())}
    return out


def _ms(s: dict) -> str:
    return f"{s['median_ms']:.1f} ({s['p10_ms']:.1f}-{s['p90_ms']:.1f})"


def markdown(result: dict) -> str:
    lines = [f"CPU: {result['cpu']}", f"versions: {json.dumps(result['versions'])}", ""]
    clips = list(result["tracking"])
    head = ["runtime, precision"] + [f"search ms {t}T" for t in result["threads"]] + \
           [f"template ms {t}T" for t in result["threads"]] + ["max abs vs ort fp32 (feat / cls / reg px)"] + \
           [f"{c}: FPS, IoU mean/min" for c in clips]
    lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    base = {t: result["latency"][str(t)]["onnxruntime fp32"]["search"]["median_ms"] for t in result["threads"]}
    for name in result["rows"]:
        cells = [name]
        for t in result["threads"]:
            s = result["latency"][str(t)][name]["search"]
            cells.append(f"{_ms(s)} x{base[t] / s['median_ms']:.2f}")
        cells += [_ms(result["latency"][str(t)][name]["template"]) for t in result["threads"]]
        p = result["parity"][name]
        cells.append("reference" if name == "onnxruntime fp32" else
                     f"{p['template_features_max_abs']:.2g} / {p['cls_max_abs']:.2g} / {p['reg_max_abs']:.2g}")
        for c in clips:
            r = result["tracking"][c][name]
            cells.append(f"{r['fps']:.1f}, {r['iou_mean']:.3f} / {r['iou_min']:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    for name, why in result["skipped"].items():
        lines.append(f"| {name} | left out: {why} |")
    lines += ["", "Search latency ms (median, p10-p90) in brackets; xN = onnxruntime fp32 median / this median.",
              "", "| OpenVINO design, search N=1, 1 thread | load s | S=256 every call | S=256 + S=288 pair |",
              "| --- | --- | --- | --- |"]
    for name, d in result["design"].items():
        lines.append(f"| {name} | {d['load_s']:.1f} | {_ms(d['fixed'])} | {_ms(d['alternating_pair'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("onnx_dir", type=Path)
    ap.add_argument("--clip", action="append", type=Path, help="test clip (repeatable); default vot_bag, otb_crossing")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", default="1,2", help="thread counts of the latency rows")
    ap.add_argument("--e2e-threads", type=int, default=1, help="threads of the end-to-end tracking rows")
    ap.add_argument("--max-frames", type=int, default=None, help="frames of each test clip (default all)")
    ap.add_argument("--no-design", action="store_true", help="skip the static/dynamic/pinning comparison")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    try:
        return _run(args)
    except EttrackError as e:
        print(f"openvino_study: error: {e}", file=sys.stderr)
        return e.exit_code


def _run(args: argparse.Namespace) -> int:
    import onnxruntime as ort

    from ettrack.runtime.manifest import load_manifest
    from ettrack.runtime.openvino_backend import import_openvino

    threads = [int(t) for t in args.threads.split(",")]
    ov = import_openvino()
    manifest = load_manifest(args.onnx_dir, verify_files=False)
    factories, skipped = variants(args.onnx_dir, "int8" in manifest.variants)
    clips = [M.load_clip(c, max_frames=args.max_frames) for c in (args.clip or [c for c in DEFAULT_CLIPS if c.exists()])]
    if not clips:
        raise BackendUnavailableError("no test clip: give --clip (../shared/data is absent)")
    reference = GraphPair.load(args.onnx_dir, SessionConfig(threads=1))
    recs = {c.name: record_crops(reference, c) for c in clips}
    first = recs[clips[0].name]
    z, x = first.templates[0][None], first.searches[0][1][None]

    result: dict[str, Any] = {"cpu": features_summary(), "threads": threads, "repeats": args.repeats,
                              "versions": {"openvino": ov.get_version(), "onnxruntime": ort.__version__},
                              "machine": M.machine(), "rows": list(factories), "skipped": skipped,
                              "latency": {}, "parity": {}, "tracking": {}, "design": {}}
    for t in threads:
        print(f"latency, {t} thread(s) ...", file=sys.stderr)
        backends = {n: f(t) for n, f in factories.items()}
        result["latency"][str(t)] = latency(backends, z, x, args.repeats)
        if t == threads[0]:
            for n, b in backends.items():
                cases = [case for rec in recs.values() for case in compare_backends(
                    backends["onnxruntime fp32"], b, *parity_crops(rec), manifest.stride)["cases"]]
                result["parity"][n] = {**M.output_maxima(cases), "max_abs": worst(cases, manifest.stride),
                                       "units": units(manifest.stride)}
        del backends
    for c in clips:
        print(f"tracking {c.name} ({len(c.frames)} frames) ...", file=sys.stderr)
        result["tracking"][c.name] = tracking(factories, c, args.e2e_threads)
    if not args.no_design:
        print("static vs dynamic shapes ...", file=sys.stderr)
        x288 = RecordingBackend(reference, force_size=reference.params.small_search_size)
        track_clip(Tracker(backend=x288), clips[0].frames[:2], [clips[0].init_box])
        result["design"] = shape_design(args.onnx_dir, z, x, x288.searches[0][1][None], args.repeats)
    text = markdown(result)
    print(text)
    if args.json:
        write_atomic(args.json, json.dumps({**result, "markdown": text}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
