"""Measure the choices behind the int8 variant (``ettrack-export --int8``, :mod:`ettrack.export.int8`).

For every candidate :class:`~ettrack.export.int8.QuantConfig` this measures, in
one run: the search graph's latency at N=1 on 1 and 2 threads (fp32 and every
candidate interleaved), parity against fp32 on held-out real crops, and the
int8 tracker against the fp32 tracker on held-out clips (free-running and
teacher-forced, with noise baselines). Calibration crops come from the
calibration clips, never the test clips. What was measured and chosen:
docs/int8.md. Defaults: calibrate on the bundled clip and
``../shared/data/otb_crossing``, test on ``../shared/data/vot_bag`` (when present).

Usage: ``python -m ettrack.bench.int8_study ONNX_DIR --json FILE
[--calibration SPEC]... [--test SPEC]... [--configs a,b,...] [--repeats 30]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ettrack.common.util import timing_stats, write_atomic
from ettrack.runtime.data import BUNDLED_CLIP

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def candidates() -> dict[str, Any]:
    """The configurations compared: from quantize_static's defaults to the MatMul-only, smoothed default."""
    from ettrack.export.int8 import ALL_QUANTIZABLE, DEFAULT_CONFIG, QuantConfig

    keep = ("attention", "se", "heads")
    keep_dw = keep + ("exemplar_dw",)
    mm_groups = ("feedforward", "dynamic_pw", "correlation")
    # The conv-quantizing rows are about latency; they run without smoothing, as first measured.
    # (these rows ran with quant_pre_process, as first measured; the default does without: no effect)
    conv = dict(smooth=None, float_outputs=(), preprocess=True)
    mm = dict(op_types=("MatMul",), float_groups=keep_dw, smooth=None, preprocess=True)
    pre = dict(preprocess=True)
    d = DEFAULT_CONFIG
    return {
        # everything quantize_static quantizes by default (every supported op type), nothing kept in float
        "all_ops": QuantConfig(op_types=ALL_QUANTIZABLE, float_groups=(), **conv),
        # the compute ops only
        "conv_matmul": QuantConfig(op_types=("Conv", "MatMul"), float_groups=(), **conv),
        "conv_matmul_keep": QuantConfig(op_types=("Conv", "MatMul"), float_groups=keep, **conv),
        # + the exemplar depthwise conv (E outputs per channel: a slow int8 kernel) in float
        "conv_matmul_keep_dw": QuantConfig(op_types=("Conv", "MatMul"), float_groups=keep_dw, **conv),
        # + MatMul outputs float (-> MatMulIntegerToFloat, multi-threaded; QLinearMatMul is not)
        "conv_matmul_keep_dw_mmf": QuantConfig(op_types=("Conv", "MatMul"), float_groups=keep_dw, smooth=None, **pre),
        # pointwise convs only (every depthwise conv float)
        "pwconv_matmul_mmf": QuantConfig(op_types=("Conv", "MatMul"), float_groups=keep_dw + ("depthwise",),
                                         smooth=None, **pre),
        # the whole backbone int8 (SiLU, SE gates, adds as QLinear ops) + the MatMuls
        "backbone_all_ops": QuantConfig(op_types=ALL_QUANTIZABLE, float_groups=keep_dw, smooth=None, **pre,
                                        int8_groups=mm_groups + ("backbone",)),
        # MatMuls + the separable conv blocks of both branches
        "matmul_branch_convs": QuantConfig(op_types=("Conv", "MatMul"), float_groups=keep_dw, smooth=None, **pre,
                                           int8_groups=mm_groups + ("branch_convs",)),
        # MatMul only (feed-forward, dynamic pointwise, correlation), every conv fp32
        "matmul": QuantConfig(**mm),
        "matmul_qlinear": QuantConfig(**{**mm, "float_outputs": ()}),
        "matmul_ff_only": QuantConfig(**{**mm, "float_groups": keep_dw + ("dynamic_pw", "correlation")}),
        # + SmoothQuant on the feed-forward's first MatMul
        "matmul_smooth": QuantConfig(**{**mm, "smooth": 0.5}),
        # + the (tiny, 1.6 M MACs) correlation MatMul float: the default
        "default": d,
        "default_smooth0.3": replace(d, smooth=0.3),
        "default_smooth0.8": replace(d, smooth=0.8),
        "default_attention_int8": replace(d, float_groups=("correlation",)),
        "default_per_tensor": replace(d, per_channel=False),
        "default_preprocess": replace(d, preprocess=True),
        "default_percentile": replace(d, method="percentile"),
        "default_entropy": replace(d, method="entropy"),
        "default_int8_template": replace(d, quantize_template=True),
        **full_int8_candidates(),
    }


def full_int8_candidates() -> dict[str, Any]:
    """Issue 19's candidates: convs int8 as QLinear chains, the activation choices, and one group at a time.

    ``full_*``: every conv, MatMul and the element-wise chain between them (Add, Mul, Sigmoid, Relu, Clip) int8,
    so onnxruntime fuses QLinearConv -> QLinearSigmoid / QLinearMul -> QLinearAdd without a float round trip;
    ``pw_*``: pointwise convs and MatMuls only (depthwise convs float); ``only_*``: the default's MatMuls plus one
    conv group int8 (the sensitivity of each group). All pre-processed (quant_pre_process) and smoothed.
    """
    from ettrack.export.int8 import FULL_CONFIG, QuantConfig

    chain = ("Conv", "MatMul", "Add", "Mul", "Relu", "Clip", "Sigmoid")
    keep = ("attention", "correlation")
    full = QuantConfig(op_types=chain, float_outputs=(), preprocess=True, float_groups=keep)
    pw = QuantConfig(op_types=("Conv", "MatMul", "Relu", "Clip"), preprocess=True,
                     float_groups=keep + ("depthwise", "exemplar_dw"))
    mm = ("feedforward", "dynamic_pw")
    out: dict[str, Any] = {
        "full_qlinear": full,
        "full_qlinear_float_exemplar_dw": replace(full, float_groups=keep + ("exemplar_dw",)),
        "full_qlinear_float_dw": replace(full, float_groups=keep + ("exemplar_dw", "depthwise")),
        "full_qlinear_s8_symmetric": replace(full, activation_type="int8", activation_symmetric=True),
        "full_qlinear_reduce_range": replace(full, reduce_range=True),
        "int8_full": FULL_CONFIG,
        "pw_matmul": pw,
        "pw_matmul_add": replace(pw, op_types=pw.op_types + ("Add",)),
        "pw_matmul_qlinear": replace(pw, float_outputs=()),
        "pw_matmul_reduce_range": replace(pw, reduce_range=True),
        "pw_matmul_s8": replace(pw, activation_type="int8"),
        "pw_matmul_u8_symmetric": replace(pw, activation_symmetric=True),
        "pw_matmul_percentile": replace(pw, method="percentile"),
        "pw_matmul_entropy": replace(pw, method="entropy"),
        "pw_matmul_keep_stem_heads_se": replace(pw, float_groups=pw.float_groups + ("stem", "heads", "se")),
    }
    for group in ("stem", "backbone", "se", "branch_convs", "heads", "pw_expand", "pw_project"):
        out[f"only_{group}"] = replace(pw, int8_groups=mm + (group,))
    out["only_pw_expand_project"] = replace(pw, int8_groups=mm + ("pw_expand", "pw_project"))
    return out


class NoisyBackend:
    """fp32 outputs + Gaussian noise of std ``sigma`` on cls and reg: how sensitive the tracking metric is."""

    def __init__(self, inner: Any, sigma: float, seed: int = 0) -> None:
        self.inner, self.sigma = inner, sigma
        self.params, self.color = inner.params, inner.color
        self.rng = np.random.default_rng(seed)

    def template_features(self, crops: np.ndarray) -> np.ndarray:
        return self.inner.template_features(crops)

    def search_maps(self, features: np.ndarray, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cls_, reg = self.inner.search_maps(features, crops)
        noise = [self.rng.normal(0, self.sigma, a.shape).astype(np.float32) for a in (cls_, reg)]
        return cls_ + noise[0], reg + noise[1]


def interleaved_latency(sessions: dict[str, Any], feed: dict[str, np.ndarray], repeats: int,
                        warmup: int = 3) -> dict[str, dict[str, float]]:
    """Every session once per round, the order rotated each round, so machine noise hits all alike."""
    for s in sessions.values():
        for _ in range(warmup):
            s.run(None, feed)
    times: dict[str, list[float]] = {k: [] for k in sessions}
    names = list(sessions)
    for r in range(repeats):
        for k in names[r % len(names):] + names[:r % len(names)]:
            t0 = time.perf_counter()
            sessions[k].run(None, feed)
            times[k].append(time.perf_counter() - t0)
    return {k: timing_stats(v) for k, v in times.items()}


def lockstep_tracking(backends: dict[str, Any], frames: list[np.ndarray], box: Sequence[float]) -> dict[str, Any]:
    """All trackers through one clip frame by frame (order rotated per frame); ``backends["fp32"]`` is the reference.

    Free-running: each tracker follows its own boxes (per-frame IoU vs fp32,
    end-to-end time per frame). Teacher-forced: a second tracker per backend is
    put back on the fp32 tracker's state before every frame, so its IoU is that
    of one step from the same state (no compounding of earlier differences).
    Both through the runtime's :func:`~ettrack.runtime.loop.track_lockstep`.
    """
    from ettrack.common.geometry import iou
    from ettrack.runtime.loop import track_lockstep
    from ettrack.runtime.tracker import Tracker

    names = list(backends)
    forced_names = [k for k in names if k != "fp32"]
    trackers = [Tracker(backend=backends[k]) for k in (*names, *forced_names)]
    runs = track_lockstep(trackers, frames, [box], teacher=names.index("fp32"),
                          forced=range(len(names), len(trackers)))
    free = dict(zip(names, runs[:len(names)], strict=True))
    forced = dict(zip(forced_names, runs[len(names):], strict=True))
    ref = free["fp32"].first_target[1:]
    fp32_med = float(np.median(free["fp32"].seconds[1:]))
    out: dict[str, Any] = {}
    for k in names:
        overlap = iou(free[k].first_target[1:], ref)
        seconds = free[k].seconds[1:]
        out[k] = {"mean_iou": float(overlap.mean()), "min_iou": float(overlap.min()),
                  "frames_iou_below_0.5": int((overlap < 0.5).sum()), "frame_ms": timing_stats(seconds),
                  "speedup": fp32_med / float(np.median(seconds))}
        if k in forced:
            step = iou(forced[k].first_target[1:], ref)
            out[k]["step_mean_iou"], out[k]["step_min_iou"] = float(step.mean()), float(step.min())
    return out


def make_proxy_checkpoint(src: Path, dst: Path, bias: float = 2.0) -> None:
    """A random checkpoint on which the tracking metric can tell configurations apart.

    With the fixture's random weights the regression head predicts boxes of
    0-5 px (distances near 0): the size penalty turns 0/0 and the peak choice
    flips on perturbations of 1e-4 (the free-running IoU vs fp32 of fp32 plus
    N(0, 1e-4) noise is ~0). Raising the bias of ``reg_pred_head.bbox_pred``
    by ``bias`` gives boxes of a plausible size and keeps everything else.
    """
    import torch

    from ettrack.model import load_model, save_checkpoint

    model = load_model(src)
    with torch.no_grad():
        model.reg_pred_head.bbox_pred.bias += bias
    save_checkpoint(model, dst, note=f"int8 study proxy: {src.name} with reg_pred_head bias +{bias:g}")
    print(f"wrote {dst}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m ettrack.bench.int8_study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("onnx_dir", type=Path, nargs="?", help="an ettrack-export folder (fp32 graphs)")
    ap.add_argument("--make-proxy", nargs=2, type=Path, metavar=("CKPT", "OUT"),
                    help="write OUT: CKPT's weights with the regression head's bias raised by 2 (see "
                         "make_proxy_checkpoint), then stop")
    ap.add_argument("--calibration", action="append", default=None, metavar="SPEC",
                    help="calibration clip: sequence folder or PATH@x,y,w,h (repeatable)")
    ap.add_argument("--test", action="append", default=None, metavar="SPEC", help="held-out clip (repeatable)")
    ap.add_argument("--configs", default=None, help="comma-separated candidate names (default: all)")
    ap.add_argument("--repeats", type=int, default=30, help="latency rounds per thread count (>= 30)")
    ap.add_argument("--threads", default="1,2", help="thread counts for the latency table")
    ap.add_argument("--noise", default="1e-4,1e-3,1e-2",
                    help="noise baselines: fp32 trackers with N(0, sigma) added to cls and reg")
    ap.add_argument("--track-threads", type=int, default=1, help="threads of the trackers in the tracking runs")
    ap.add_argument("--calibration-frames", type=int, default=None, help="frames per calibration clip")
    ap.add_argument("--frame-step", type=int, default=2, help="record every k-th calibration frame")
    ap.add_argument("--test-frames", type=int, default=None, help="frames per test clip")
    ap.add_argument("--parity-crops", type=int, default=120,
                    help="held-out crops for the parity figures (evenly spaced over the recorded ones)")
    ap.add_argument("--work", type=Path, default=None, help="keep the quantized graphs here")
    ap.add_argument("--json", type=Path, default=None)
    return ap


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def study_sources(args: argparse.Namespace, ap: argparse.ArgumentParser) -> tuple[list, list]:
    """The calibration and test clips: as given, else the bundled clip + otb_crossing and vot_bag from ../shared."""
    from ettrack.export.int8 import CalibrationSource

    calib_specs = args.calibration or [s for s in (BUNDLED_CLIP, SHARED_DATA / "otb_crossing") if s.exists()]
    test_specs = args.test or [s for s in (SHARED_DATA / "vot_bag",) if s.exists()]
    if not calib_specs or not test_specs:
        ap.error("give --calibration and --test clips (the defaults under ../shared/data are absent)")
    return ([CalibrationSource.parse(s, args.calibration_frames) for s in calib_specs],
            [CalibrationSource.parse(s, args.test_frames) for s in test_specs])


def select_configs(names: str | None, ap: argparse.ArgumentParser) -> dict[str, Any]:
    all_configs = candidates()
    chosen = names.split(",") if names else list(all_configs)
    unknown = [n for n in chosen if n not in all_configs]
    if unknown:
        ap.error(f"unknown configs {unknown}; known: {', '.join(all_configs)}")
    return {n: all_configs[n] for n in chosen}


def machine_info() -> dict[str, Any]:
    import onnx
    import onnxruntime as ort

    model = None
    try:
        model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("model name")), None)
    except OSError:
        pass
    return {"cpu": platform.processor() or platform.machine(), "cpu_model": model, "cores": os.cpu_count(),
            "python": platform.python_version(), "onnxruntime": ort.__version__, "onnx": onnx.__version__}


def quantize_candidates(onnx_dir: Path, manifest: Any, configs: dict[str, Any], calib: Any, work: Path,
                        frame_step: int) -> tuple[dict[str, Path], dict[str, Any]]:
    """Each config's variant staged in ``work/NAME`` (openable by the runtime); returns the folders and records.

    The prepared (pre-processed / smoothed) graphs and the calibration caches
    are shared between configs that differ only after calibration.
    """
    from ettrack.export.int8 import (
        SEARCH_INT8_FILE,
        TEMPLATE_INT8_FILE,
        calibrate,
        prepare_graph,
        quantize_graph,
        search_feeds,
        stage_variant,
        template_feeds,
        variant_entry,
    )

    t_fp32, s_fp32 = onnx_dir / manifest.template.file, onnx_dir / manifest.search.file
    feeds = search_feeds(calib, [t.name for t in manifest.search.inputs])
    caches: dict[tuple, Path] = {}
    prepared: dict[tuple, tuple[Path, int]] = {}
    folders: dict[str, Path] = {}
    records: dict[str, Any] = {}
    for name, config in configs.items():
        t1 = time.perf_counter()
        folder = work / name
        folder.mkdir(parents=True, exist_ok=True)
        for role, src, out in (("search", s_fp32, SEARCH_INT8_FILE), ("template", t_fp32, TEMPLATE_INT8_FILE)):
            if role == "template" and not config.quantize_template:
                continue
            cfg = config if role == "search" else config.for_template()
            role_feeds = feeds if role == "search" else template_feeds(calib, manifest.template.inputs[0].name)
            pkey = (cfg.preprocess, cfg.smooth, role)
            if pkey not in prepared:
                prepared[pkey] = prepare_graph(src, work, cfg, role_feeds, role)
            key = (*pkey, cfg.method)
            if key not in caches:
                log(f"calibrating {role} ({cfg.method}, {'pre-processed' if cfg.preprocess else 'raw'}, "
                    f"smooth {cfg.smooth}) ...")
                caches[key] = calibrate(prepared[pkey][0], role_feeds, cfg.method,
                                        work / f"{role}.{cfg.method}.{int(cfg.preprocess)}.{cfg.smooth}.json", work,
                                        percentile=cfg.percentile)
            info = quantize_graph(src, folder / out, cfg, work, cache_path=caches[key], export_id=manifest.export_id,
                                  role=role, prepared=prepared[pkey])
            if role == "search":
                records[name] = {"config": cfg.to_dict(), "float_nodes": info["float_nodes"],
                                 "smoothed_matmuls": info["smoothed_matmuls"]}
        stage_variant(onnx_dir, folder, variant_entry(config, calib, calib, frame_step=frame_step,
                                                      float_nodes=records[name]["float_nodes"]))
        folders[name] = folder
        records[name]["quantize_s"] = round(time.perf_counter() - t1, 1)
        log(f"quantized {name} ({time.perf_counter() - t1:.0f} s)")
    return folders, records


def measure_parity(onnx_dir: Path, folders: dict[str, Path], configs: dict[str, Any], held_feeds: list,
                   template_held: list) -> dict[str, dict[str, Any]]:
    """Output differences of every candidate vs fp32 on the held-out crops (and template crops if int8)."""
    from ettrack.export.int8 import in_network_units, load_variant, output_difference
    from ettrack.runtime.session import GraphPair

    ref = GraphPair.load(onnx_dir)
    out: dict[str, dict[str, Any]] = {}
    for name, folder in folders.items():
        cand = load_variant(folder)
        out[name] = output_difference(ref, cand, held_feeds)
        if configs[name].quantize_template:
            tp = output_difference(ref, cand, template_held, graph="template")
            out[name]["template_features_max_abs"] = tp[f"{ref.specs[0].outputs[0].name}_max_abs"]
            out[name] = in_network_units(out[name], ref.params.stride)
    return out


def measure_latency(onnx_dir: Path, folders: dict[str, Path], configs: dict[str, Any], feed: dict[str, np.ndarray],
                    template_feed: dict[str, np.ndarray], threads: list[int], repeats: int) -> dict[str, Any]:
    """Search-graph latency of fp32 and every candidate, interleaved, per thread count; template graphs if int8."""
    from ettrack.export.int8 import load_variant
    from ettrack.runtime.session import GraphPair, SessionConfig

    search: dict[str, Any] = {}
    template: dict[str, Any] = {}
    int8_templates = [n for n in folders if configs[n].quantize_template]
    for th in threads:
        log(f"latency, {th} thread(s), {repeats} interleaved rounds of {len(folders) + 1} graphs ...")
        pairs = {"fp32": GraphPair.load(onnx_dir, SessionConfig(threads=th)),
                 **{n: load_variant(f, th) for n, f in folders.items()}}
        search[str(th)] = interleaved_latency({k: p.search for k, p in pairs.items()}, feed, repeats)
        if int8_templates:
            template[str(th)] = interleaved_latency({k: pairs[k].template for k in ("fp32", *int8_templates)},
                                                    template_feed, repeats)
    return {"search": search, "template": template}


def measure_tracking(onnx_dir: Path, folders: dict[str, Path], test_sources: list, noise: list[float],
                     threads: int) -> dict[str, Any]:
    """Each test clip tracked by the fp32 tracker, every candidate's and the noise baselines, in lockstep."""
    from ettrack.export.int8 import load_variant
    from ettrack.runtime.session import GraphPair, SessionConfig

    out: dict[str, Any] = {}
    for source in test_sources:
        frames, box = source.read_frames()
        backends: dict[str, Any] = {"fp32": GraphPair.load(onnx_dir, SessionConfig(threads=threads))}
        backends.update({n: load_variant(f, threads) for n, f in folders.items()})
        for sigma in noise:
            backends[f"fp32+noise{sigma:g}"] = NoisyBackend(backends["fp32"], sigma)
        out[source.label] = {"frames": len(frames), **lockstep_tracking(backends, frames, box)}
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from ettrack.export.int8 import collect_calibration, search_feeds, template_feeds
    from ettrack.runtime.manifest import load_manifest

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.make_proxy:
        make_proxy_checkpoint(*args.make_proxy)
        return {}
    if args.onnx_dir is None:
        ap.error("ONNX_DIR is required")
    calib_sources, test_sources = study_sources(args, ap)
    configs = select_configs(args.configs, ap)
    manifest = load_manifest(args.onnx_dir)
    s_names, t_name = [t.name for t in manifest.search.inputs], manifest.template.inputs[0].name
    work = args.work or Path(tempfile.mkdtemp(prefix="int8_study-"))
    work.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    log(f"recording calibration crops on {', '.join(s.label for s in calib_sources)} ...")
    calib = collect_calibration(args.onnx_dir, calib_sources, threads=2, frame_step=args.frame_step)
    log(f"recording held-out crops on {', '.join(s.label for s in test_sources)} ...")
    held = collect_calibration(args.onnx_dir, test_sources, threads=2)
    log(f"  {len(calib.searches)} calibration / {len(held.searches)} held-out search crops "
        f"({time.perf_counter() - t0:.0f} s)")
    held_feeds = search_feeds(held, s_names)
    if len(held_feeds) > args.parity_crops:
        pick = np.linspace(0, len(held_feeds) - 1, args.parity_crops).round().astype(int)
        held_feeds = [held_feeds[i] for i in pick]

    folders, records = quantize_candidates(args.onnx_dir, manifest, configs, calib, work, args.frame_step)
    log("parity on held-out crops ...")
    for name, parity in measure_parity(args.onnx_dir, folders, configs, held_feeds,
                                       template_feeds(held, t_name)).items():
        records[name]["parity"] = parity
    f, x = next((f, c) for f, c in held.searches if c.shape[0] == manifest.params.search_size)
    latency = measure_latency(args.onnx_dir, folders, configs, {s_names[0]: f[None], s_names[1]: x[None]},
                              {t_name: held.templates[0][None]}, [int(t) for t in args.threads.split(",")],
                              args.repeats)
    for th, lat in latency["search"].items():
        for name in configs:
            records[name].setdefault("latency", {})[th] = {
                **lat[name], "speedup": lat["fp32"]["median_ms"] / lat[name]["median_ms"]}
    log("tracking the held-out clips (int8 trackers vs the fp32 tracker, lockstep) ...")
    noise = [float(v) for v in args.noise.split(",")] if args.noise else []
    tracks = measure_tracking(args.onnx_dir, folders, test_sources, noise, args.track_threads)
    for label, track in tracks.items():
        for name in configs:
            records[name].setdefault("tracking", {})[label] = track[name]

    result: dict[str, Any] = {
        "machine": machine_info(),
        "onnx_dir": str(args.onnx_dir),
        "checkpoint": manifest.raw.get("checkpoint"),
        "calibration": {"sources": calib.sources, "search_crops": len(calib.searches),
                        "template_crops": len(calib.templates)},
        "held_out": {"sources": held.sources, "search_crops": len(held.searches), "parity_crops": len(held_feeds)},
        "configs": records,
        "fp32_latency": {th: v["fp32"] for th, v in latency["search"].items()},
    }
    if latency["template"]:
        result["template_latency"] = latency["template"]
    result["tracking"] = {label: {"frames": t["frames"], "fp32": t["fp32"],
                                  "noise_baselines": {f"{s:g}": t[f"fp32+noise{s:g}"] for s in noise}}
                          for label, t in tracks.items()}
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    print_table(result)
    if args.json:
        write_atomic(args.json, json.dumps(result, indent=2) + "\n")
    return result


def print_table(result: dict[str, Any]) -> None:
    """One row per config: latency (1 and 2 threads), parity, and per clip the free-running IoU, the
    teacher-forced (one-step) IoU and the end-to-end speed-up; then the noise baselines."""
    clips = list(result["tracking"])
    head = ["config", "lat1 ms", "x1", "lat2 ms", "x2", "cls max", "cls mean", "reg max", "reg mean"]
    for c in clips:
        head += [f"IoU {Path(c.split('@')[0]).name}", "min", "step IoU", "e2e x"]
    fp = result["fp32_latency"]
    rows = [["fp32"] + sum([[f"{fp[th]['median_ms']:.1f}" if th in fp else "-", "1.00"] for th in ("1", "2")], [])
            + ["0"] * 4 + sum([["1.000", "1.000", "1.000", "1.00"] for _ in clips], [])]
    for name, r in result["configs"].items():
        lat = r.get("latency", {})
        row = [name]
        for th in ("1", "2"):
            row += [f"{lat[th]['median_ms']:.1f}", f"{lat[th]['speedup']:.2f}"] if th in lat else ["-", "-"]
        par = r["parity"]
        row += [f"{par[k]:.3g}" for k in ("cls_max_abs", "cls_mean_abs", "reg_max_abs", "reg_mean_abs")]
        for c in clips:
            t = r["tracking"][c]
            row += [f"{t['mean_iou']:.3f}", f"{t['min_iou']:.3f}", f"{t['step_mean_iou']:.3f}", f"{t['speedup']:.2f}"]
        rows.append(row)
    sigmas = list(result["tracking"][clips[0]].get("noise_baselines", {})) if clips else []
    for sigma in sigmas:
        row = [f"fp32+N(0,{sigma})", "-", "-", "-", "-", "-", sigma, "-", sigma]
        for c in clips:
            t = result["tracking"][c]["noise_baselines"][sigma]
            row += [f"{t['mean_iou']:.3f}", f"{t['min_iou']:.3f}", f"{t['step_mean_iou']:.3f}", "-"]
        rows.append(row)
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    for row in [head] + rows:
        print("  ".join(str(x).rjust(w) if i else str(x).ljust(w)
                        for i, (x, w) in enumerate(zip(row, widths, strict=True))))
    for th, lat in result.get("template_latency", {}).items():
        print(f"template graph, {th} thread(s): " + ", ".join(f"{k} {v['median_ms']:.2f} ms" for k, v in lat.items()))


if __name__ == "__main__":
    main()
