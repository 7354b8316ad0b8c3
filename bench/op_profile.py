"""Per-op profile of an export's graphs: where each variant spends its time, by op type and by kind of work.

``python -m ettrack.bench.op_profile EXPORT_DIR --out DIR [--threads 1,2] [--runs 20]``

For every onnxruntime variant of the export (fp32 and each manifest variant
stored as ONNX: ``int8``, ``int8_full``, ...) and, where the ``openvino`` extra
is installed, OpenVINO fp32, bf16 (native bf16 only) and int8, the template
graph (N=1) and the search graph (N=1, S=256) are run on a real crop of the
bundled clip with the runtime's profiler on: onnxruntime's
``enable_profiling`` (kernel time of each node, read off its trace) and
OpenVINO's per-layer counters (``PERF_COUNT=YES``,
``infer_request.profiling_info``). Profiling slows every kernel a little and
alike, so the shares, not the sums, are compared across variants; beside each
profile the wall time of the same graph without profiling (median, interleaved
with the other variants) says what it costs.

Every op type is also put in one *kind* (:data:`KINDS`: fp32 conv, int8 conv,
fp32 / int8 MatMul, Q/DQ, element-wise, layout), the question the int8 work
asks: which part of a graph bounds it. Writes ``DIR/op_profile.json`` (every
figure) and ``DIR/op_profile.md`` (the tables). Why the figures matter and
what they showed: docs/int8.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from ettrack.common.cpu import features_summary, has_native_bf16
from ettrack.common.errors import EttrackError, InputError
from ettrack.common.util import timing_stats, write_atomic
from ettrack.export.recording import RecordingBackend
from ettrack.runtime.boxes import find_ground_truth, read_init_file
from ettrack.runtime.data import BUNDLED_CLIP
from ettrack.runtime.loop import track_clip
from ettrack.runtime.manifest import GraphSpec, load_manifest
from ettrack.runtime.session import GraphPair, SessionConfig
from ettrack.runtime.sources import open_source
from ettrack.runtime.tracker import Tracker

__all__ = ["KINDS", "Profile", "kind_of", "last_runs", "main", "ort_trace_ops", "profile_onnxruntime",
           "profile_openvino", "summarise"]

SEARCH_SIZE = 256

#: Kind of work of each op type (onnxruntime's fused kernels and OpenVINO's layer types). The first matching
#: rule wins; anything unnamed is "other".
KINDS: tuple[tuple[str, frozenset[str]], ...] = (
    ("int8 conv", frozenset({"QLinearConv", "ConvInteger", "NhwcQLinearConv"})),
    ("fp32 conv", frozenset({"Conv", "FusedConv", "NchwcConv", "Convolution", "GroupConvolution"})),
    ("int8 MatMul", frozenset({"MatMulIntegerToFloat", "QLinearMatMul", "MatMulInteger", "DynamicQuantizeMatMul",
                               "QGemm"})),
    ("fp32 MatMul", frozenset({"MatMul", "FusedMatMul", "Gemm", "FullyConnected"})),
    ("Q/DQ", frozenset({"QuantizeLinear", "DequantizeLinear", "DynamicQuantizeLinear", "FakeQuantize"})),
    ("int8 element-wise", frozenset({"QLinearAdd", "QLinearMul", "QLinearSigmoid", "QLinearLeakyRelu",
                                     "QLinearGlobalAveragePool", "QLinearAveragePool", "QLinearConcat",
                                     "QLinearSoftmax", "QLinearReduceMean", "QLinearWhere"})),
    ("layout", frozenset({"ReorderInput", "ReorderOutput", "Transpose", "Reshape", "Reorder", "Concat", "Slice",
                          "Squeeze", "Unsqueeze", "Gather", "Split", "Flatten", "Expand", "Shape", "Pad",
                          "Transpose_", "StridedSlice", "Broadcast"})),
)
#: The rest of the float work: activations, norms, arithmetic, pooling (listed so that a new op type shows as
#: "other" and gets looked at, rather than vanishing into a catch-all).
ELEMENTWISE = frozenset({
    "Add", "Mul", "Sub", "Div", "QuickGelu", "Sigmoid", "Swish", "HardSigmoid", "HardSwish", "Relu", "Clip", "Gelu",
    "SkipLayerNormalization", "LayerNormalization", "BatchNormalization", "Softmax", "SoftMax", "ReduceMean",
    "GlobalAveragePool", "AveragePool", "ReduceSum", "Where", "Cast", "Sqrt", "Pow", "Erf", "Eltwise", "MVN",
    "Multiply", "Subtract", "Divide", "Convert", "Math", "Subgraph", "Pooling", "Reduce", "Exp", "Neg",
})


#: Suffix of the op label of a depthwise conv kernel (group > 1), so the conv time splits into depthwise and the rest
DEPTHWISE = " (depthwise)"


def kind_of(op_type: str) -> str:
    """The kind of work (:data:`KINDS`, else "element-wise" for the float arithmetic, else "other") of an op type;
    a depthwise conv's label (``"QLinearConv (depthwise)"``) is its own kind (``"int8 depthwise conv"``)."""
    if op_type.endswith(DEPTHWISE):
        return kind_of(op_type.removesuffix(DEPTHWISE)).replace(" conv", " depthwise conv")
    for kind, ops in KINDS:
        if op_type in ops:
            return kind
    return "element-wise" if op_type in ELEMENTWISE else "other"


@dataclass(frozen=True)
class Profile:
    """One graph of one variant at one thread count: kernel milliseconds per run, by op type, and its wall time."""

    backend: str
    variant: str
    graph: str
    threads: int
    runs: int
    op_ms: dict[str, float]  # op type -> kernel ms per run
    op_count: dict[str, int]  # op type -> nodes (kernels) of that type that ran
    wall: dict[str, float]  # timing_stats of the unprofiled run

    @property
    def total_ms(self) -> float:
        return float(sum(self.op_ms.values()))

    def kinds(self) -> dict[str, float]:
        out: dict[str, float] = defaultdict(float)
        for op, ms in self.op_ms.items():
            out[kind_of(op)] += ms
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))

    def to_dict(self) -> dict[str, Any]:
        return {"backend": self.backend, "variant": self.variant, "graph": self.graph, "threads": self.threads,
                "runs": self.runs, "total_kernel_ms": self.total_ms,
                "op_ms": dict(sorted(self.op_ms.items(), key=lambda kv: -kv[1])), "op_count": self.op_count,
                "kinds_ms": self.kinds(), "wall": self.wall}


def ort_trace_ops(trace: Sequence[dict[str, Any]], depthwise: frozenset[str] = frozenset()
                  ) -> tuple[dict[str, float], dict[str, int]]:
    """Kernel microseconds and node count per op type from an onnxruntime profile trace (its JSON list); the
    nodes named in ``depthwise`` are counted under ``<op type> (depthwise)``."""
    us: dict[str, float] = defaultdict(float)
    nodes: dict[str, set[str]] = defaultdict(set)
    for ev in trace:
        if ev.get("cat") != "Node" or not str(ev.get("name", "")).endswith("_kernel_time"):
            continue
        op = ev.get("args", {}).get("op_name", "?")
        if ev["name"].removesuffix("_kernel_time") in depthwise:
            op += DEPTHWISE
        us[op] += float(ev.get("dur", 0))
        nodes[op].add(ev["name"])
    return dict(us), {k: len(v) for k, v in nodes.items()}


def last_runs(trace: Sequence[dict[str, Any]], runs: int) -> list[dict[str, Any]]:
    """The events of a trace's last ``runs`` session runs (onnxruntime's ``model_run`` events mark each run)."""
    starts = sorted(float(ev["ts"]) for ev in trace if ev.get("cat") == "Session" and ev.get("name") == "model_run")
    if len(starts) < runs:
        raise ValueError(f"the trace holds {len(starts)} runs, not {runs}")
    first = starts[-runs]
    return [ev for ev in trace if float(ev.get("ts", 0)) >= first]


def real_crops(onnx_dir: Path, frames: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A template crop (1,127,127,3), its features and a 256 search crop (1,256,256,3) the fp32 tracker fed its
    graphs on the bundled clip: the pixels a tracker sees, not noise (int8 kernels do not care, the activations'
    saturation does)."""
    rec = RecordingBackend(GraphPair.load(onnx_dir, SessionConfig(threads=1)), force_size=SEARCH_SIZE)
    gt = find_ground_truth(BUNDLED_CLIP)
    assert gt is not None, BUNDLED_CLIP
    with open_source(str(BUNDLED_CLIP)) as src:
        images = [f.image for _, f in zip(range(frames), src, strict=False)]
    track_clip(Tracker(backend=rec), images, [read_init_file(gt)])
    z = rec.templates[0][None]
    feats, x = rec.searches[0]
    return z, feats[None], x[None]


def _ort_session(path: Path, threads: int, profile_dir: Path | None) -> ort.InferenceSession:
    so = SessionConfig(threads=threads).options()  # the runtime's settings: what ettrack-track runs
    if profile_dir is not None:
        so.enable_profiling = True
        so.profile_file_prefix = str(profile_dir / path.stem)
        so.optimized_model_filepath = str(profile_dir / f"{path.stem}.optimized.onnx")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def depthwise_nodes(optimized: Path) -> frozenset[str]:
    """Names of the conv nodes with group > 1 in onnxruntime's optimized graph (empty without the onnx package)."""
    try:
        import onnx
    except ImportError:
        return frozenset()
    model = onnx.load(str(optimized), load_external_data=False)
    return frozenset(n.name for n in model.graph.node if "Conv" in n.op_type
                     and any(a.name == "group" and a.i > 1 for a in n.attribute))


def optimized_op_counts(optimized: Path) -> dict[str, int]:
    """Node count per op type of onnxruntime's optimized graph: which chains it fused (QLinearConv, ...)."""
    import onnx

    model = onnx.load(str(optimized), load_external_data=False)
    counts: dict[str, int] = defaultdict(int)
    for n in model.graph.node:
        counts[n.op_type] += 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def _interleaved_wall(calls: Sequence[Callable[[], object]], runs: int, warmup: int = 3) -> list[dict[str, float]]:
    """Seconds of each call, round robin (the order rotated each round), as timing_stats."""
    for _ in range(warmup):
        for c in calls:
            c()
    times: list[list[float]] = [[] for _ in calls]
    for r in range(runs):
        for j in range(len(calls)):
            i = (r + j) % len(calls)
            t0 = time.perf_counter()
            calls[i]()
            times[i].append(time.perf_counter() - t0)
    return [timing_stats(t) for t in times]


def ort_graphs(onnx_dir: Path) -> dict[str, tuple[GraphSpec, GraphSpec]]:
    """The onnxruntime variants of an export: fp32 and every manifest variant whose graphs are ONNX files."""
    manifest = load_manifest(onnx_dir)
    out = {}
    for name, (t, s) in manifest.variants.items():
        entry = manifest.raw.get("variants", {}).get(name, {})
        if entry.get("format", "onnx") == "onnx" and t.file.endswith(".onnx") and s.file.endswith(".onnx"):
            out[name] = (t, s)
    return out


def profile_onnxruntime(onnx_dir: Path, feeds: dict[str, dict[str, np.ndarray]], threads: int, runs: int,
                        variants: Sequence[str] | None = None) -> list[Profile]:
    """Every onnxruntime variant's template and search graph at ``threads``: unprofiled wall time, then the
    profiled runs, each with all graphs of the same role interleaved round robin (a busy spell of a shared machine
    lands on every variant alike; each session keeps its own trace)."""
    graphs = ort_graphs(onnx_dir)
    names = [v for v in graphs if variants is None or v in variants]
    out: list[Profile] = []
    with tempfile.TemporaryDirectory(prefix="ettrack-profile-") as tmp:
        for role_index, role in enumerate(("template", "search")):
            plain = {v: _ort_session(onnx_dir / graphs[v][role_index].file, threads, None) for v in names}
            walls = _interleaved_wall([lambda s=plain[v], f=feeds[role]: s.run(None, f) for v in names], runs)
            del plain
            profiled = {}
            for v in names:  # one folder per session: the optimized graphs of two variants may share a file stem
                folder = Path(tmp) / f"{role}-{v}"
                folder.mkdir()
                profiled[v] = (_ort_session(onnx_dir / graphs[v][role_index].file, threads, folder), folder)
            _interleaved_wall([lambda s=profiled[v][0], f=feeds[role]: s.run(None, f) for v in names], runs)
            for v, wall in zip(names, walls, strict=True):
                sess, folder = profiled[v]
                trace = last_runs(json.loads(Path(sess.end_profiling()).read_text()), runs)  # warm-up runs left out
                stem = Path(graphs[v][role_index].file).stem
                us, count = ort_trace_ops(trace, depthwise_nodes(folder / f"{stem}.optimized.onnx"))
                out.append(Profile("onnxruntime", v, role, threads, runs, {k: u / runs / 1000.0 for k, u in us.items()},
                                   count, wall))
    return out


def _openvino_plan(onnx_dir: Path) -> dict[str, tuple[str, str]]:
    """OpenVINO row -> (manifest variant whose files are read, inference precision hint), as its backend runs them."""
    manifest = load_manifest(onnx_dir)
    plan = {"fp32": ("fp32", "f32")}
    if has_native_bf16():
        plan["bf16"] = ("fp32", "bf16")
    for name in manifest.variants:
        entry = manifest.raw.get("variants", {}).get(name, {})
        if name == "int8" or entry.get("format") == "openvino-ir":
            plan[name if name != "int8" else "int8"] = (name, "f32")
    return plan


def profile_openvino(onnx_dir: Path, feeds: dict[str, dict[str, np.ndarray]], threads: int,
                     runs: int) -> list[Profile]:
    """OpenVINO fp32 / bf16 / int8 (and any OpenVINO IR variant): per-layer counters by layer type, shapes static
    as its backend compiles them; wall time interleaved as for onnxruntime."""
    from ettrack.runtime.openvino_backend import import_openvino

    ov = import_openvino()
    core = ov.Core()
    manifest = load_manifest(onnx_dir)
    plan = _openvino_plan(onnx_dir)
    out: list[Profile] = []
    for role_index, role in enumerate(("template", "search")):
        compiled: dict[str, Any] = {}
        for row, (variant, hint) in plan.items():
            spec = manifest.variants[variant][role_index]
            model = core.read_model(str(onnx_dir / spec.file))
            model.reshape({i.get_any_name(): list(feeds[role][i.get_any_name()].shape) for i in model.inputs})
            config = {"INFERENCE_PRECISION_HINT": hint, "PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1,
                      "ENABLE_CPU_PINNING": False, "INFERENCE_NUM_THREADS": threads, "PERF_COUNT": True}
            compiled[row] = core.compile_model(model, "CPU", config)
        requests = {row: c.create_infer_request() for row, c in compiled.items()}
        walls = _interleaved_wall([lambda r=requests[row], f=feeds[role]: r.infer(f) for row in plan], runs)
        ms: dict[str, dict[str, float]] = {row: defaultdict(float) for row in plan}
        count: dict[str, dict[str, int]] = {row: defaultdict(int) for row in plan}
        rows = list(plan)
        for r in range(runs):  # profiled runs, interleaved round robin as the wall times
            for j in range(len(rows)):
                row = rows[(r + j) % len(rows)]
                requests[row].infer(feeds[role])
                for p in requests[row].profiling_info:
                    if str(p.status).endswith("EXECUTED") and not str(p.status).endswith("NOT_RUN"):
                        name = p.node_type if "I8" not in p.exec_type.upper() else f"{p.node_type} (i8)"
                        ms[row][name] += p.real_time.total_seconds() * 1000.0 / runs
                        count[row][name] += 1
        for row, wall in zip(rows, walls, strict=True):
            out.append(Profile("openvino", row, role, threads, runs, dict(ms[row]),
                               {k: v // runs for k, v in count[row].items()}, wall))
    return out


def _openvino_kind(op: str) -> str:
    """OpenVINO's layer types, with ``(i8)`` marking an int8 kernel (its exec type), into :data:`KINDS`."""
    base = op.removesuffix(" (i8)")
    kind = kind_of(base + DEPTHWISE if base == "GroupConvolution" else base)  # OpenVINO's depthwise convs
    if op.endswith(" (i8)") and kind in ("fp32 conv", "fp32 depthwise conv", "fp32 MatMul"):
        return kind.replace("fp32", "int8")
    return kind


def summarise(profiles: Sequence[Profile], top: int = 12) -> str:
    """Markdown: per graph and thread count, one table of kinds (share of the kernel total) across variants, then
    each profile's largest op types."""
    lines: list[str] = []
    keys = sorted({(p.graph, p.threads) for p in profiles}, key=lambda k: (k[0] != "search", k[1]))
    for graph, threads in keys:
        group = [p for p in profiles if (p.graph, p.threads) == (graph, threads)]
        kinds: list[str] = []
        for p in group:
            for k in (p.kinds() if p.backend == "onnxruntime" else _ov_kinds(p)):
                if k not in kinds:
                    kinds.append(k)
        lines += [f"### {graph} graph (N=1{', S=%d' % SEARCH_SIZE if graph == 'search' else ''}), {threads} "
                  f"thread{'s' if threads > 1 else ''}", "",
                  "| variant | wall ms, unprofiled (p10-p90) | kernel ms, profiled | " + " | ".join(kinds) + " |",
                  "|---|---|---|" + "---|" * len(kinds)]
        for p in group:
            k = p.kinds() if p.backend == "onnxruntime" else _ov_kinds(p)
            total = p.total_ms or 1.0
            cells = [f"{k.get(name, 0.0):.1f} ({100 * k.get(name, 0.0) / total:.0f}%)" for name in kinds]
            lines.append(f"| {_label(p)} | {p.wall['median_ms']:.1f} ({p.wall['p10_ms']:.1f}-{p.wall['p90_ms']:.1f}) "
                         f"| {p.total_ms:.1f} | " + " | ".join(cells) + " |")
        lines.append("")
        for p in group:
            ops = sorted(p.op_ms.items(), key=lambda kv: -kv[1])[:top]
            total = p.total_ms or 1.0
            lines.append(f"* {_label(p)}: " + ", ".join(f"{op} {ms:.1f} ({100 * ms / total:.0f}%, {p.op_count.get(op, 0)})"
                                                          for op, ms in ops))
        lines.append("")
    return "\n".join(lines)


def _ov_kinds(p: Profile) -> dict[str, float]:
    out: dict[str, float] = defaultdict(float)
    for op, ms in p.op_ms.items():
        out[_openvino_kind(op)] += ms
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _label(p: Profile) -> str:
    return f"{'onnx' if p.backend == 'onnxruntime' else 'openvino'}-{p.variant}"


def run(onnx_dir: Path, out_dir: Path, threads: Sequence[int], runs: int, openvino: bool = True,
        log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> dict[str, Any]:
    """Profile every variant at every thread count; write ``op_profile.json`` and ``op_profile.md`` in ``out_dir``."""
    z, feats, x = real_crops(onnx_dir)
    manifest = load_manifest(onnx_dir)
    t_in = manifest.template.inputs[0].name
    s_in = [i.name for i in manifest.search.inputs]
    feeds = {"template": {t_in: z}, "search": {s_in[0]: feats, s_in[1]: x}}
    profiles: list[Profile] = []
    notes: list[str] = []
    for t in threads:
        log(f"onnxruntime, {t} thread(s) ...")
        profiles += profile_onnxruntime(onnx_dir, feeds, t, runs)
        if openvino:
            try:
                log(f"openvino, {t} thread(s) ...")
                profiles += profile_openvino(onnx_dir, feeds, t, runs)
            except EttrackError as e:  # the extra is not installed
                notes.append(f"OpenVINO left out: {e}")
                openvino = False
    from ettrack.bench.measure import machine

    result = {"onnx_dir": str(onnx_dir), "machine": machine(), "search_size": SEARCH_SIZE, "runs": runs,
              "note": "kernel ms per run with profiling on (inflated alike); wall ms without, interleaved",
              "notes": notes, "profiles": [p.to_dict() for p in profiles]}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "op_profile.json", json.dumps(result, indent=2) + "\n")
    md = (f"Per-op profile of {onnx_dir} on {features_summary()}; {runs} runs per profile, kernel ms per run "
          "with profiling on (every figure inflated alike: compare shares), wall ms without profiling (median, "
          "interleaved). Kinds: share of the kernel total; then the largest op types (ms, share, kernels).\n\n"
          + summarise(profiles) + "".join(f"\n* {n}" for n in notes))
    write_atomic(out_dir / "op_profile.md", md)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ettrack.bench.op_profile", description=__doc__.split("\n")[0])
    parser.add_argument("export_dir", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="folder for op_profile.json and op_profile.md")
    parser.add_argument("--threads", default="1,2", help="thread counts, comma separated (default 1,2)")
    parser.add_argument("--runs", type=int, default=20, help="profiled runs per graph (default 20)")
    parser.add_argument("--no-openvino", action="store_true", help="onnxruntime only")
    args = parser.parse_args(argv)
    try:
        try:
            threads = [int(t) for t in args.threads.split(",")]
        except ValueError:
            raise InputError(f"--threads takes numbers like 1,2, got {args.threads!r}") from None
        if not threads or min(threads) < 1 or args.runs < 1:
            raise InputError("--threads and --runs take positive numbers")
        result = run(args.export_dir, args.out, threads, args.runs, openvino=not args.no_openvino)
    except EttrackError as e:
        print(f"op_profile: error: {e}", file=sys.stderr)
        return e.exit_code
    print((args.out / "op_profile.md").read_text())
    del result
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")
    sys.exit(main())
