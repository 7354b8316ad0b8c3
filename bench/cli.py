"""``ettrack-bench``: PyTorch vs ONNX parity and speed, side by side, in one run.

Rows: the PyTorch model (eager) and every backend x precision that runs here
(onnxruntime fp32 and int8; OpenVINO fp32, bf16 on CPUs with native bf16 and
int8, when the openvino extra is installed; int8 when the export has it),
each at every thread count (1 and 2 by default). ``--backend`` /
``--precision`` keep only the rows named (onnxruntime fp32 stays: the baseline);
a row named that cannot run here is an error, one not named is left out with
a note saying why. The machine line names the CPU and the instruction sets that
decide which rows to expect (AVX-512, VNNI, AMX, AVX512-BF16).

Columns: template and search latency (median, p10-p90), search latency as a
multiple of the roofline time, pre/post-processing per frame, end-to-end
tracking FPS on a real clip, batched multi-target throughput, and parity
against the reference row (PyTorch with --checkpoint, else onnxruntime fp32:
max abs of cls and reg on the clip's real crops; per-frame IoU of the tracked boxes).
The rows (and the peers) are measured interleaved, see :mod:`.measure`.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import click

from ettrack.common.errors import EttrackError, InputError
from ettrack.common.util import timing_stats, write_atomic
from ettrack.eval.metrics import iou
from ettrack.eval.peers import PeerSpec, PeerTracker, parse_peer
from ettrack.export.recording import RecordingBackend
from ettrack.runtime.boxes import parse_box
from ettrack.runtime.cli_options import check_output_folders, mkdirs_option, verify_option, version_option
from ettrack.runtime.data import BUNDLED_CLIP
from ettrack.runtime.manifest import load_manifest
from ettrack.runtime.openvino_backend import OPENVINO_INT8, BackendUnavailableError, import_openvino
from ettrack.runtime.session import BACKEND_PRECISIONS, BACKENDS, PRECISIONS, load_backend
from ettrack.runtime.tracker import MultiTracker, Tracker

from . import measure as M


@dataclass(frozen=True)
class Plan:
    repeats: int
    clip_frames: int | None
    batch_sizes: tuple[int, ...]
    batch_frames: int
    threads: tuple[int, ...] = (1, 2)
    backends: tuple[str, ...] = ()  # only these backends' rows (empty: all that run here)
    precisions: tuple[str, ...] = ()  # only these precisions (empty: all)
    verify: bool = True  # the first-use check of each backend/precision (--no-verify skips it)
    track_only: bool = False  # only the interleaved end-to-end tracking (FPS, IoU vs onnx-fp32): --track-only

    @classmethod
    def quick(cls) -> "Plan":
        return cls(repeats=6, clip_frames=16, batch_sizes=(1, 4), batch_frames=3)

    @classmethod
    def full(cls) -> "Plan":
        return cls(repeats=40, clip_frames=None, batch_sizes=(1, 4, 16), batch_frames=20)


@dataclass
class Variant:
    """One row: a backend at a thread count, and the recorder that keeps the crops its tracker fed it."""

    name: str
    threads: int
    backend: object
    recorder: RecordingBackend

    def activate(self) -> None:
        """Untimed switch before each of this row's calls (PyTorch's thread count is process-wide)."""
        switch = getattr(self.backend, "activate", None)
        if switch is not None:
            switch()


def torch_available() -> bool:
    try:
        import torch  # noqa: F401

        from . import torch_backend  # noqa: F401
    except ImportError:
        return False
    return True


def _cell(stats: dict) -> str:
    return f"{stats['median_ms']:.1f} ({stats['p10_ms']:.1f}-{stats['p90_ms']:.1f})"


def markdown(result: dict) -> str:
    lines = [
        f"ettrack-bench on {result['machine']['cpu_summary']}, "
        f"clip {result['clip']['name']} ({result['clip']['frames']} frames), mode {result['mode']}, "
        "rows interleaved round robin; timings median (p10-p90)",
        "",
        "| variant | thr | template ms | search ms | x roofline | pre+post ms | frame ms | track FPS | "
        + " | ".join(f"K={k} tgt/s" for k in result["batch_sizes"]) + " | max abs cls / reg | IoU mean / min |",
        "|---|---|---|---|---|---|---|---|" + "---|" * len(result["batch_sizes"]) + "---|---|",
    ]
    if result["rows"] and "search" not in result["rows"][0]:  # --track-only: the summary holds every figure
        lines = lines[:1] + ["", "--track-only: end-to-end tracking only (no latency, batching or parity columns)"]
    for r in (r for r in result["rows"] if "search" in r):
        roof = f"{r['roofline']['multiple']:.2f}" if "roofline" in r else "n/a"
        par = r.get("parity")
        cr = f"{par['cls_max_abs']:.2g} / {par['reg_max_abs']:.2g}" if par else "reference"
        iou_ = f"{par['iou_mean']:.4f} / {par['iou_min']:.4f}" if par else "reference"
        multi = " | ".join(f"{r['multi_target'][str(k)]:.1f}" for k in result["batch_sizes"])
        t = r["track"]
        lines.append(
            f"| {r['variant']} | {r['threads']} | {_cell(r['template'])} | {_cell(r['search'])} | {roof} | "
            f"{t['pre_ms'] + t['post_ms']:.2f} | {_cell(t['frame'])} | {t['fps']:.1f} | {multi} | {cr} | {iou_} |"
        )
    summary = result.get("summary")
    if summary:
        threads = summary["threads"]
        lines += ["", "Every variant against onnxruntime fp32 (end-to-end tracking, the rows above): track FPS (x onnx-fp32 "
                  "at the same thread count) and the per-frame IoU of its tracker's boxes vs the onnx-fp32 tracker's",
                  "", "| variant | " + " | ".join(f"FPS {t} thr (x fp32)" for t in threads) + " | best (x fp32) | "
                  "IoU vs fp32 tracker, mean / min |", "|---|" + "---|" * len(threads) + "---|---|"]
        for name, s_ in summary["variants"].items():
            cells = [f"{s_['fps'][str(t)]:.1f} ({s_['ratio'][str(t)]:.2f}x)" if str(t) in s_["fps"] else "n/a"
                     for t in threads]
            iou_ = "reference" if s_["iou_mean"] is None else f"{s_['iou_mean']:.4f} / {s_['iou_min']:.4f}"
            lines.append(f"| {name} | " + " | ".join(cells) + f" | {s_['best_ratio']:.2f}x | {iou_} |")
    for note in result["notes"]:
        lines.append(f"\n* {note}")
    if "ratios" in result:
        lines.append("\n" + ", ".join(f"{k}: {v:.2f}x" for k, v in result["ratios"].items()))
    if "roofline" in result:
        rates = ", ".join(f"{t} thr {v['best']:.0f} GFLOP/s" for t, v in result["roofline"].items())
        lines.append(f"\nBest fp32 MatMul in onnxruntime: {rates}.")
    if "soak" in result:
        s = result["soak"]
        lines.append(f"\nSoak: {s['frames']} frames, RSS {s['rss_start_mb']:.1f} -> {s['rss_end_mb']:.1f} MB "
                     f"(growth {s['growth_mb']:+.2f} MB), {s['fps']:.1f} FPS.")
    for name, p in result.get("peers", {}).items():
        lines.append(f"\nPeer {name}: {p['fps']:.1f} FPS (frame ms {p['median_ms']:.1f}, p10-p90 "
                     f"{p['p10_ms']:.1f}-{p['p90_ms']:.1f}) on the same clip, interleaved with the rows.")
    return "\n".join(lines) + "\n"


def _variants(onnx_dir: Path, manifest, checkpoint: Path | None, plan: Plan, notes: list[str], log) -> list[Variant]:
    out: list[Variant] = []
    if checkpoint is not None and torch_available():
        from .torch_backend import TorchBackend

        for t in plan.threads:
            log(f"loading PyTorch eager, {t} thread(s) ...")
            backend = TorchBackend(checkpoint, t, manifest.params)
            out.append(Variant("pytorch-eager", t, backend, RecordingBackend(backend)))
    elif checkpoint is None:
        notes.append("PyTorch rows skipped: give --checkpoint")
    else:
        notes.append("PyTorch rows need the export extra: pip install 'ettrack[export]'")
    return out + _backend_variants(onnx_dir, manifest, plan, notes, log)


def row_name(backend: str, precision: str) -> str:
    return f"{'onnx' if backend == 'onnxruntime' else backend}-{precision}"


def _backend_variants(onnx_dir: Path, manifest, plan: Plan, notes: list[str], log) -> list[Variant]:
    """Every backend x precision x thread count that runs here (or those ``plan`` names), onnxruntime fp32 first.

    Each is opened by the runtime's :func:`load_backend`, so one run new to the
    export is checked against onnxruntime fp32 and recorded in its manifest
    first (at the first thread count; the record serves the others).
    """
    named_b, named_p = set(plan.backends), set(plan.precisions)
    unusable: dict[str, str] = {}
    if not named_b or "openvino" in named_b:
        try:
            import_openvino()
        except BackendUnavailableError as e:
            if "openvino" in named_b or named_p - set(BACKEND_PRECISIONS["onnxruntime"]):
                raise
            unusable["openvino"] = str(e)
            notes.append(f"OpenVINO rows left out: {e}")
    out: list[Variant] = []
    for backend in BACKENDS:
        for precision in BACKEND_PRECISIONS[backend]:
            baseline = (backend, precision) == ("onnxruntime", "fp32")
            if backend in unusable or not (baseline or ((not named_b or backend in named_b)
                                                        and (not named_p or precision in named_p))):
                continue
            if precision not in manifest.variants and precision != "bf16" and precision not in named_p:
                continue  # int8 without an int8 variant: nothing to measure unless asked for
            for i, t in enumerate(plan.threads):
                log(f"loading {backend} {precision}, {t} thread(s) ...")
                try:
                    backend_obj = load_backend(onnx_dir, backend, precision, threads=t, verify=plan.verify and i == 0,
                                               notify=log)
                except BackendUnavailableError as e:  # bf16 on a CPU without native bf16
                    if precision in named_p:
                        raise
                    notes.append(f"{row_name(backend, precision)} rows left out: {e}")
                    break
                out.append(Variant(row_name(backend, precision), t, backend_obj, RecordingBackend(backend_obj)))
    return out


def check_plan(manifest, plan: Plan) -> None:
    """``--backend`` / ``--precision`` against the backends and the export, before anything is measured.

    A named backend that is not installed, a precision no named backend
    offers, or a variant the export lacks (the loader's own error) is refused
    in a second, not after the machine record and the MatMul probe (~5 s of
    CPU on a 2-core AMD EPYC). The same checks as the loads would make.
    """
    named_b = set(plan.backends)
    if "openvino" in named_b:
        import_openvino()  # a missing extra named by its install line
    for p in sorted(set(plan.precisions)):
        if not any(p in BACKEND_PRECISIONS[b] for b in (named_b or BACKENDS)):
            raise InputError(f"--precision {p}: no backend named offers it ({p} is offered by "
                             f"{', '.join(b for b in BACKENDS if p in BACKEND_PRECISIONS[b])})")
        if p == "bf16":
            continue  # the fp32 graphs, converted by OpenVINO
        # int8 on OpenVINO also runs the export's NNCF model (runtime.openvino_backend.int8_variant_of)
        usable = {p} | ({OPENVINO_INT8} if p == "int8" and "openvino" in (named_b or set(BACKENDS)) else set())
        if not usable & set(manifest.variants):
            manifest.graphs_for(p)  # the loader's own error, as the first load would raise it


def _reference(variants: Sequence[Variant], rows: Sequence[dict]) -> int:
    """Index of the row the others are compared with: the fastest PyTorch row, else the first fp32 one."""
    torch_rows = [i for i, v in enumerate(variants) if v.name == "pytorch-eager"]
    if torch_rows:
        return max(torch_rows, key=lambda i: rows[i]["track"]["fps"])
    return next(i for i, v in enumerate(variants) if v.name == "onnx-fp32")


def run_bench(onnx_dir: Path, checkpoint: Path | None, clip: M.Clip, clip_path: Path, plan: Plan, mode: str,
              peers: Sequence[PeerSpec], soak_frames: int | None, log: Callable[[str], None]) -> dict:
    manifest = load_manifest(onnx_dir)
    check_plan(manifest, plan)
    result: dict = {"mode": mode, "machine": M.machine(), "onnx_dir": str(onnx_dir),
                    "clip": {"name": clip.name, "path": str(clip_path), "frames": len(clip.frames),
                             "init_box": list(clip.init_box)},
                    "batch_sizes": list(plan.batch_sizes), "interleaved": True, "rows": [], "notes": []}
    macs = manifest.raw.get("macs")
    rates = None
    try:
        if plan.track_only:
            raise ImportError("not measured")
        from .roofline import matmul_gflops

        rates = {t: matmul_gflops(t, repeats=max(3, plan.repeats // 4)) for t in plan.threads}
        result["roofline"] = {str(t): v for t, v in rates.items()}
    except ImportError:
        result["notes"].append("roofline skipped: " + ("--track-only" if plan.track_only else
                                                       "building the MatMul probe needs the onnx package (export extra)"))
    variants = _variants(onnx_dir, manifest, checkpoint, plan, result["notes"], log)
    activate = [v.activate for v in variants]
    rows: list[dict] = [{"variant": v.name, "threads": v.threads} for v in variants]

    log(f"tracking {len(clip.frames)} frames, {len(variants)} rows and {len(peers)} peer(s) interleaved ...")
    trackers = [Tracker(v.recorder) for v in variants] + [PeerTracker(spec) for spec in peers]
    runs = M.track_interleaved(trackers, clip.frames, [clip.init_box], [*activate, *([None] * len(peers))])
    for v, row, run in zip(variants, rows, runs[: len(variants)], strict=True):
        row["track"] = {"search_size": int(v.recorder.searches[0][1].shape[0]), **M.tracking_figures(run)}
    for spec, run in zip(peers, runs[len(variants):], strict=True):
        fig = M.tracking_figures(run)
        result.setdefault("peers", {})[spec.kind] = {"fps": fig["fps"], **fig["frame"]}
    for v in variants:
        v.recorder.recording = False
    if plan.track_only:
        result["rows"] = rows
        result["summary"] = summary(variants, rows, runs, plan.threads)
        return result

    log(f"template and search latency, {plan.repeats} repeats interleaved ...")
    z = [v.recorder.templates[0][None] for v in variants]
    fx = [tuple(a[None] for a in v.recorder.searches[0]) for v in variants]
    template_s = M.time_interleaved(
        [lambda v=v, z=z_: v.backend.template_features(z) for v, z_ in zip(variants, z, strict=True)],
        plan.repeats, before=activate)
    search_s = M.time_interleaved(
        [lambda v=v, a=a: v.backend.search_maps(*a) for v, a in zip(variants, fx, strict=True)],
        plan.repeats, before=activate)
    for v, row, ts, ss, (_, x) in zip(variants, rows, template_s, search_s, fx, strict=True):
        row["template"], row["search"] = timing_stats(ts), timing_stats(ss)
        size = str(x.shape[1])
        if macs and rates:
            ideal_ms = 2.0 * macs["search"][size]["total"] / (rates[v.threads]["best"] * 1e9) * 1000.0
            row["roofline"] = {"search_macs": macs["search"][size]["total"], "matmul_gflops": rates[v.threads]["best"],
                               "ideal_ms": ideal_ms, "multiple": row["search"]["median_ms"] / ideal_ms}

    for k in plan.batch_sizes:
        log(f"multi-target throughput, K={k}, interleaved ...")
        figs = M.multi_target_throughput([lambda b=v.backend: MultiTracker(b) for v in variants], clip, k,
                                         plan.batch_frames, activate)
        for row, fig in zip(rows, figs, strict=True):
            row.setdefault("multi_target", {})[str(k)] = fig["targets_per_s"]
            row.setdefault("multi_target_frame", {})[str(k)] = fig["frame"]

    ref = _reference(variants, rows)
    ref_boxes = runs[ref].first_target
    for i, (v, row) in enumerate(zip(variants, rows, strict=True)):
        if v.name == "pytorch-eager" or (i == ref and v.name == "onnx-fp32"):
            continue
        variants[ref].activate()
        boxes = runs[i].first_target
        row["parity"] = {"against": f"{variants[ref].name} ({variants[ref].threads} thr)",
                         **M.parity(v.backend, variants[ref].backend, variants[ref].recorder)}
        ious = iou(boxes, ref_boxes[: len(boxes)])
        row["parity"].update({"iou_mean": float(ious.mean()), "iou_min": float(ious.min())})
    result["rows"] = rows

    result["summary"] = summary(variants, rows, runs, plan.threads)
    best_fps: dict[str, float] = {}
    for r in rows:
        best_fps[r["variant"]] = max(best_fps.get(r["variant"], 0.0), r["track"]["fps"])
    if "pytorch-eager" in best_fps and "onnx-fp32" in best_fps:
        result.setdefault("ratios", {})["onnx-fp32 / pytorch-eager track FPS (best threads each)"] = (
            best_fps["onnx-fp32"] / best_fps["pytorch-eager"])
    for name, fps in best_fps.items():
        if name not in ("pytorch-eager", "onnx-fp32"):
            result.setdefault("ratios", {})[f"{name} / onnx-fp32 track FPS (best threads each)"] = (
                fps / best_fps["onnx-fp32"])
    if soak_frames:
        log(f"soak: {soak_frames} frames ...")
        result["soak"] = M.soak(Tracker.from_export(onnx_dir), clip, soak_frames)
    return result


def summary(variants: Sequence[Variant], rows: Sequence[dict], runs: Sequence, threads: Sequence[int]) -> dict:
    """Each variant's track FPS per thread count as a ratio to onnx-fp32 at that count, its best-thread-count ratio,
    and its tracker's per-frame IoU vs the onnx-fp32 tracker (the first thread count's): the figures issue 19
    asks of every variant, from the rows already measured (interleaved, one run)."""
    fps = {(v.name, v.threads): r["track"]["fps"] for v, r in zip(variants, rows, strict=True)}
    base_i = next(i for i, v in enumerate(variants) if v.name == "onnx-fp32")
    base_boxes = runs[base_i].first_target
    out: dict = {"threads": list(threads), "baseline": "onnx-fp32", "variants": {}}
    best_base = max(f for (n, _), f in fps.items() if n == "onnx-fp32")
    for i, v in enumerate(variants):
        entry = out["variants"].setdefault(v.name, {"fps": {}, "ratio": {}, "iou_mean": None, "iou_min": None})
        entry["fps"][str(v.threads)] = fps[(v.name, v.threads)]
        if ("onnx-fp32", v.threads) in fps:
            entry["ratio"][str(v.threads)] = fps[(v.name, v.threads)] / fps[("onnx-fp32", v.threads)]
        entry["best_ratio"] = max(entry["fps"].values()) / best_base
        if v.name != "onnx-fp32" and entry["iou_mean"] is None:
            boxes = runs[i].first_target
            ious = iou(boxes, base_boxes[: len(boxes)])
            entry["iou_mean"], entry["iou_min"] = float(ious.mean()), float(ious.min())
    return out


def parse_threads(text: str) -> tuple[int, ...]:
    try:
        threads = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise InputError(f"--threads takes numbers like 1,2, got {text!r}") from None
    if not threads or min(threads) < 1:
        raise InputError(f"--threads takes positive numbers, got {text!r}")
    return threads


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("ettrack-bench")
@click.option("--onnx", "onnx_dir", required=True, type=click.Path(path_type=Path), help="ettrack-export folder.")
@click.option("--checkpoint", type=click.Path(path_type=Path), help="The checkpoint, for the PyTorch rows.")
@click.option("--clip", type=click.Path(path_type=Path), help="Video or sequence folder (default: the bundled clip "
              "ettrack.runtime.data.BUNDLED_CLIP). Without a ground-truth file beside it, give --bbox.")
@click.option("--bbox", metavar="x,y,w,h", help="First frame's box (default: the clip's ground truth, first row).")
@click.option("--quick", is_flag=True, help="Short mode for CI: fewer repeats, frames and batch sizes.")
@click.option("--track-only", is_flag=True,
              help="Only the interleaved end-to-end tracking of every row: track FPS per thread count and the IoU vs "
                   "the onnx-fp32 tracker (the summary), no latency, batching or parity columns.")
@click.option("--clip-frames", type=click.IntRange(min=0), default=None,
              help="Track this many frames of the clip (0: all); default 16 with --quick, else all. With --quick 0 "
                   "gives every variant's speed and IoU on a whole clip in minutes.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), help="Write every figure here.")
@click.option("--markdown", "md_path", type=click.Path(path_type=Path), help="Write the table here too.")
@mkdirs_option
@click.option("--soak", "soak_frames", type=click.IntRange(min=1),
              help="Also run N frames through one tracker and report memory.")
@click.option("--threads", "threads_csv", default="1,2", show_default=True,
              help="Thread counts to run, comma separated.")
@click.option("--peer", "peer_specs", multiple=True,
              help="nanotrack=DIR or vittrack=FILE: OpenCV's trackers on the same clip.")
@click.option("--backend", "backends", multiple=True, type=click.Choice(BACKENDS),
              help="Only this backend's rows (repeatable; default: every backend installed; onnxruntime fp32 always "
                   "runs, the baseline).")
@click.option("--precision", "precisions", multiple=True, type=click.Choice(PRECISIONS),
              help="Only this precision's rows (repeatable; default: every one the backends, the export and the CPU "
                   "offer).")
@verify_option
def main(onnx_dir: Path, checkpoint: Path | None, clip: Path | None, bbox: str | None, quick: bool,
         track_only: bool, clip_frames: int | None,
         json_path: Path | None, md_path: Path | None, mkdirs: bool, soak_frames: int | None, threads_csv: str,
         peer_specs: tuple[str, ...], backends: tuple[str, ...], precisions: tuple[str, ...], no_verify: bool) -> None:
    """Benchmark PyTorch vs the ONNX variants: parity and speed, side by side."""
    try:
        check_output_folders({"--json": json_path, "--markdown": md_path}, mkdirs)  # before minutes of measuring
        peers = list({spec.kind: spec for spec in map(parse_peer, peer_specs)}.values())  # one per kind, the last
        if checkpoint is not None and not checkpoint.is_file():
            raise InputError(f"checkpoint not found: {checkpoint}")
        plan = dataclasses.replace(Plan.quick() if quick else Plan.full(), threads=parse_threads(threads_csv),
                                   backends=backends, precisions=precisions, verify=not no_verify)
        if clip_frames is not None:
            plan = dataclasses.replace(plan, clip_frames=clip_frames or None)
        plan = dataclasses.replace(plan, track_only=track_only)
        load_manifest(onnx_dir)  # a bad export folder is reported before the clip is decoded
        clip_path = clip or BUNDLED_CLIP
        loaded = M.load_clip(clip_path, parse_box(bbox) if bbox else None, max_frames=plan.clip_frames)
        result = run_bench(onnx_dir, checkpoint, loaded, clip_path, plan, "quick" if quick else "full", peers,
                           soak_frames, lambda m: click.echo(m, err=True))
    except EttrackError as e:
        click.echo(f"ettrack-bench: error: {e}", err=True)
        sys.exit(e.exit_code)
    text = markdown(result)
    click.echo(text)
    for path, content in ((json_path, json.dumps(result, indent=2) + "\n"), (md_path, text)):
        if path is not None:
            try:
                write_atomic(path, content)
            except OSError as e:  # the table is on stdout above: the figures are not lost
                click.echo(f"ettrack-bench: error: cannot write {path}: {e.strerror or e}", err=True)
                sys.exit(2)


if __name__ == "__main__":
    main()
