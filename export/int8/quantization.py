"""Quantization: the configuration, tensor ranges, SmoothQuant, and ``quantize_static`` in QDQ format.

What is quantized, and how, is a :class:`QuantConfig`; :data:`DEFAULT_CONFIG`
is the one ``python -m ettrack.bench.int8_study`` measured best (the figures
and the reasons for each field are in docs/int8.md).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.calibrate import create_calibrator, save_tensors_data
from onnxruntime.quantization.shape_inference import quant_pre_process

from ettrack.runtime.session import SessionConfig

from ..graphs import ExportError, stamp_graph
from .calibration import CalibrationError, FeedReader, chunks_by_shape
from .selection import NODE_GROUPS, node_groups

__all__ = [
    "ACTIVATION_TYPES", "ALL_QUANTIZABLE", "DEFAULT_CONFIG", "FULL_CONFIG", "METHODS", "QuantConfig",
    "QuantizationError", "calibrate", "prepare_graph", "preprocess", "quantize_graph", "smooth_matmul_inputs",
]

CALIBRATION_CHUNK = 8  # feeds per calibrator call (histogram calibrators keep every tensor of a chunk in memory)


class QuantizationError(ExportError):
    """onnxruntime could not quantize or load the int8 graphs, or they produce non-finite outputs."""


METHODS = {
    "minmax": CalibrationMethod.MinMax,
    "percentile": CalibrationMethod.Percentile,
    "entropy": CalibrationMethod.Entropy,
}
ACTIVATION_TYPES = {"uint8": QuantType.QUInt8, "int8": QuantType.QInt8}
# Op types quantize_static would quantize by default in QDQ format (those present in these graphs).
ALL_QUANTIZABLE = ("Conv", "MatMul", "Gemm", "Add", "Mul", "Relu", "Clip", "Sigmoid", "Softmax", "Reshape",
                   "Transpose", "Squeeze", "Slice", "Concat", "LayerNormalization", "BatchNormalization")


@dataclass(frozen=True)
class QuantConfig:
    """How a graph is quantized: what, kept in float, calibrated how, smoothed how much.

    The defaults (:data:`DEFAULT_CONFIG`) are the int8 study's choice; docs/int8.md
    gives the measurement behind each field.
    """

    method: str = "minmax"  # minmax | percentile | entropy
    percentile: float = 99.999
    # quant_pre_process before calibration: measured no effect (same ranges on the MatMul inputs, same
    # latency), so off by default
    preprocess: bool = False
    per_channel: bool = True
    op_types: tuple[str, ...] = ("MatMul",)
    # (with only MatMul quantized, the groups without MatMuls, e.g. heads or se, are float anyway)
    float_groups: tuple[str, ...] = ("attention", "correlation")
    # op types whose outputs stay float: a MatMul fed by DequantizeLinear and not followed by
    # QuantizeLinear becomes onnxruntime's MatMulIntegerToFloat (multi-threaded), not QLinearMatMul
    float_outputs: tuple[str, ...] = ("MatMul",)
    # SmoothQuant migration strength for the feed-forward_in MatMuls (None: off): per input channel c,
    # x_c / s_c and W[c, :] * s_c with s_c = max|x_c|^a / max|W[c, :]|^(1-a), exact in float
    smooth: float | None = 0.5
    # when set, only the nodes of these groups are quantized (then float_groups are taken out of them)
    int8_groups: tuple[str, ...] | None = None
    # The template graph (the backbone alone, run once per target) holds no MatMul: quantizing it means
    # its convs, measured slower than fp32, so it stays fp32 unless asked.
    quantize_template: bool = False
    template_op_types: tuple[str, ...] = ("Conv",)
    # u8s8 saturation on CPUs without VNNI (AVX2's vpmaddubsw adds two u8*s8 products into an int16):
    # onnxruntime's reduce_range (7-bit weights), or int8 activations; both measured in docs/int8.md
    reduce_range: bool = False
    activation_type: str = "uint8"  # uint8 | int8 (per tensor)
    activation_symmetric: bool = False  # zero point 0 (onnxruntime's extra_options ActivationSymmetric)
    weight_symmetric: bool = True  # int8 weights, zero point 0 (WeightSymmetric; onnxruntime's default for int8)

    def for_template(self) -> QuantConfig:
        """The config applied to the template graph: its own op types, nothing smoothed or kept float."""
        return replace(self, op_types=self.template_op_types, float_groups=(), float_outputs=(), smooth=None,
                       int8_groups=None)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown calibration method {self.method!r} (choose from {', '.join(METHODS)})")
        if self.activation_type not in ACTIVATION_TYPES:
            raise ValueError(f"unknown activation type {self.activation_type!r} (choose from "
                             f"{', '.join(ACTIVATION_TYPES)})")
        unknown = (set(self.float_groups) | set(self.int8_groups or ())) - set(NODE_GROUPS)
        if unknown:
            raise ValueError(f"unknown node groups {sorted(unknown)} (known: {', '.join(NODE_GROUPS)})")

    @property
    def float_op_types(self) -> list[str]:
        """Op types of the graphs that quantize_static would quantize by default but this config keeps in float."""
        return [t for t in ALL_QUANTIZABLE if t not in self.op_types]

    def describe_activations(self) -> str:
        """The activations' quantization in words, as the manifest records it."""
        kind = "symmetric" if self.activation_symmetric else "asymmetric"
        return f"{self.activation_type}, {kind}, per tensor" + (", reduce_range" if self.reduce_range else "")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["op_types"], d["float_groups"] = list(self.op_types), list(self.float_groups)
        d["float_outputs"] = list(self.float_outputs)
        d["template_op_types"] = list(self.template_op_types)
        if self.int8_groups is None:
            del d["int8_groups"]
        else:
            d["int8_groups"] = list(self.int8_groups)
        if self.method != "percentile":
            del d["percentile"]
        return d


DEFAULT_CONFIG = QuantConfig()
#: The full-int8 variant (``int8_full``): every conv and MatMul and the element-wise chain between them (the
#: residual Adds, the Swish's Sigmoid and Mul, Relu / Clip folded into their producers' ranges) int8, so that
#: onnxruntime runs QLinearConv -> QLinearSigmoid -> QLinearMul -> ... -> QLinearAdd chains without a float round
#: trip; the exemplar depthwise conv (E outputs per channel: int8 measured slower than fp32), the exemplar
#: attention and the correlation float, as for int8. quant_pre_process first (it folds the neck's BN and gives the
#: quantizer the shapes). Measured on the Intel Xeon with AMX (docs/int8.md): no faster than DEFAULT_CONFIG and
#: ~7x its reg error, so it is a variant beside int8, not the int8 variant.
FULL_CONFIG = QuantConfig(op_types=("Conv", "MatMul", "Add", "Mul", "Relu", "Clip", "Sigmoid"), preprocess=True,
                          float_groups=("attention", "correlation", "exemplar_dw"), float_outputs=())


@contextlib.contextmanager
def _quiet_ort() -> Iterator[None]:
    """quantize_static logs a pre-processing hint and prints calibration chatter: keep the progress lines clean."""
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            yield
    finally:
        root.setLevel(level)


def preprocess(src: Path, dst: Path) -> Path:
    """``quant_pre_process``: symbolic shape inference and onnxruntime's basic optimisations."""
    with _quiet_ort():
        quant_pre_process(str(src), str(dst))
    return dst


def calibrate(
    model_path: Path,
    feeds: Sequence[dict[str, np.ndarray]],
    method: str,
    cache_path: Path,
    work_dir: Path,
    *,
    op_types: Sequence[str] = ALL_QUANTIZABLE,
    percentile: float = 99.999,
) -> Path:
    """Tensor ranges of ``model_path`` on ``feeds`` (by ``method``), saved as an onnxruntime calibration cache.

    The calibrator is fed chunk by chunk, each chunk of one input shape (the
    256 and 288 crops are both calibrated; histogram calibrators stack a chunk).
    """
    if not feeds:
        raise CalibrationError("no calibration crops")
    options: dict[str, Any] = {}
    if method == "percentile":
        options = {"percentile": percentile, "symmetric": False}
    with _quiet_ort():
        calibrator = create_calibrator(
            model_path, list(op_types), augmented_model_path=str(work_dir / "augmented.onnx"),
            calibrate_method=METHODS[method], extra_options=options,
        )
        # onnxruntime's calibrator opens its session with default options, whose threads spin between runs; the
        # same session as the runtime's (SessionConfig: no spinning, nothing optimized away, as the calibrator has
        # it): the same ranges, bit for bit, and no core burnt waiting on this Python loop or on a busy machine
        # (measured on a busy 2-core AMD EPYC: a 10-frame int8 variant 15.1 -> 13.0 s of CPU, the graph identical).
        calibrator.infer_session = ort.InferenceSession(
            calibrator.augmented_model_path, SessionConfig(optimization="none").options(),
            providers=calibrator.execution_providers)
        for chunk in chunks_by_shape(feeds, CALIBRATION_CHUNK):
            calibrator.collect_data(FeedReader(chunk))
        ranges = calibrator.compute_data()
    save_tensors_data(ranges, cache_path)
    return cache_path


def _input_absmax(model_path: Path, tensors: Sequence[str], feeds: Sequence[dict[str, np.ndarray]]) -> list[np.ndarray]:
    """Per-channel (last axis) max |value| of ``tensors`` of the float model over ``feeds``."""
    model = onnx.load(model_path)
    for t in tensors:
        model.graph.output.append(onnx.helper.make_empty_tensor_value_info(t))
    options = SessionConfig(optimization="none").options()  # the float values as exported, nothing fused away
    sess = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    amax = [np.zeros(0, np.float32) for _ in tensors]
    for f in feeds:
        for i, v in enumerate(sess.run(list(tensors), f)):
            m = np.abs(v).reshape(-1, v.shape[-1]).max(0)
            amax[i] = m if amax[i].size == 0 else np.maximum(amax[i], m)
    return amax


def smooth_matmul_inputs(
    model_path: Path, dst: Path, nodes: Sequence[str], feeds: Sequence[dict[str, np.ndarray]], alpha: float
) -> int:
    """SmoothQuant (Xiao et al. 2023) for MatMuls with an initializer weight: exact in float.

    The activation x (..., C) of each MatMul in ``nodes`` gets a Mul by 1/s
    (a new float node; x may have other consumers, e.g. the residual) and the
    weight rows are multiplied by s, with s_c = max|x_c|^alpha / max|W_c|^(1-alpha).
    Per-tensor activation quantization then sees the channel ranges evened
    out, and per-channel weight quantization absorbs the rest. Returns the
    number of MatMuls smoothed.
    """
    model = onnx.load(model_path)
    inits = {i.name: i for i in model.graph.initializer}
    uses: dict[str, int] = {}
    for n in model.graph.node:
        for i in n.input:
            uses[i] = uses.get(i, 0) + 1
    targets = [n for n in model.graph.node if n.name in set(nodes) and n.op_type == "MatMul"
               and n.input[1] in inits and uses.get(n.input[1], 0) == 1]
    if not targets:
        onnx.save(model, dst)
        return 0
    amax = _input_absmax(model_path, [n.input[0] for n in targets], feeds)
    for n, a in zip(targets, amax, strict=True):
        w = onnx.numpy_helper.to_array(inits[n.input[1]])
        if w.ndim != 2 or a.shape[0] != w.shape[0]:
            continue
        scale = np.clip(np.maximum(a, 1e-8) ** alpha / np.maximum(np.abs(w).max(1), 1e-8) ** (1 - alpha), 1e-4, 1e4)
        scale = scale.astype(np.float32)
        inits[n.input[1]].CopyFrom(onnx.numpy_helper.from_array((w * scale[:, None]).astype(w.dtype), n.input[1]))
        inv = onnx.numpy_helper.from_array((1.0 / scale).astype(np.float32), f"{n.name}_smooth_inv_scale")
        model.graph.initializer.append(inv)
        smoothed = f"{n.input[0]}_smoothed_for_{n.name}"
        mul = onnx.helper.make_node("Mul", [n.input[0], inv.name], [smoothed], name=f"{n.name}_smooth")
        model.graph.node.insert(list(model.graph.node).index(n), mul)
        n.input[0] = smoothed
    onnx.save(model, dst)
    return len(targets)


def prepare_graph(
    src: Path, work_dir: Path, config: QuantConfig, feeds: Sequence[dict[str, np.ndarray]] | None, role: str = "search"
) -> tuple[Path, int]:
    """The float model that is calibrated and quantized: ``quant_pre_process`` and SmoothQuant if configured.

    Returns the path and the number of smoothed MatMuls. Smoothing needs ``feeds``
    (its statistics use at most 48 of them, evenly spread).
    """
    path = preprocess(src, work_dir / f"{role}.pre.onnx") if config.preprocess else src
    smoothed = 0
    if config.smooth is not None:
        groups = node_groups(onnx.load(src, load_external_data=False))
        if groups["feedforward_in"]:
            if not feeds:
                raise ValueError("smoothing needs calibration feeds")
            pick = np.linspace(0, len(feeds) - 1, min(48, len(feeds))).round().astype(int)
            out = work_dir / f"{role}.{'pre.' if config.preprocess else ''}smooth{config.smooth:g}.onnx"
            smoothed = smooth_matmul_inputs(path, out, groups["feedforward_in"], [feeds[i] for i in pick],
                                            config.smooth)
            path = out
    return path, smoothed


def _restore_io(quantized: Path, original: onnx.ModelProto) -> None:
    """Give the quantized graph the exported graph's input/output declarations (symbolic N and S as exported)."""
    model = onnx.load(quantized)
    for mine, theirs in ((model.graph.input, original.graph.input), (model.graph.output, original.graph.output)):
        by_name = {v.name: v for v in theirs}
        for i, v in enumerate(mine):
            if v.name in by_name:
                mine[i].CopyFrom(by_name[v.name])
    onnx.save(model, quantized)


def quantize_graph(
    src: Path,
    dst: Path,
    config: QuantConfig,
    work_dir: Path,
    *,
    feeds: Sequence[dict[str, np.ndarray]] | None = None,
    cache_path: Path | None = None,
    export_id: str | None = None,
    role: str = "search",
    prepared: tuple[Path, int] | None = None,
) -> dict[str, Any]:
    """Quantize ``src`` into ``dst`` (QDQ, uint8 activations, int8 weights) and stamp it with ``export_id``.

    Give ``feeds`` (calibrated here) or ``cache_path`` (a calibration cache of
    the same method made by :func:`calibrate` on ``prepared``, the output of
    :func:`prepare_graph` for this config). Returns what was done: the nodes
    kept in float, per group, and the number of smoothed MatMuls.
    """
    original = onnx.load(src)
    groups = node_groups(original)
    if prepared is None:
        prepared = prepare_graph(src, work_dir, config, feeds, role)
    model_path, smoothed = prepared
    if cache_path is None:
        if feeds is None:
            raise ValueError("give feeds or cache_path")
        cache_path = calibrate(model_path, feeds, config.method, work_dir / f"{role}.{config.method}.calib.json",
                               work_dir, percentile=config.percentile)
    kept = sorted({n for g in config.float_groups for n in groups.get(g, [])})
    present = {n.name for n in onnx.load(model_path, load_external_data=False).graph.node}
    excluded = [n for n in kept if n in present]
    only: list[str] = []
    if config.int8_groups is not None:
        only = sorted({n for g in config.int8_groups for n in groups.get(g, []) if n in present} - set(kept))
        if not only:
            raise QuantizationError(f"no node of the groups {list(config.int8_groups)} is left to quantize")
    try:
        with _quiet_ort():
            quantize_static(
                str(model_path), str(dst), calibration_data_reader=None, quant_format=QuantFormat.QDQ,
                op_types_to_quantize=list(config.op_types), per_channel=config.per_channel,
                reduce_range=config.reduce_range, activation_type=ACTIVATION_TYPES[config.activation_type],
                weight_type=QuantType.QInt8,
                nodes_to_exclude=excluded, nodes_to_quantize=only or None, calibrate_method=METHODS[config.method],
                calibration_cache_path=str(cache_path),
                extra_options={"OpTypesToExcludeOutputQuantization": list(config.float_outputs),
                               "ActivationSymmetric": config.activation_symmetric,
                               "WeightSymmetric": config.weight_symmetric},
            )
    except Exception as e:  # onnxruntime raises plain exceptions of many types
        raise QuantizationError(f"onnxruntime could not quantize {src.name}: {type(e).__name__}: {e}") from None
    _restore_io(dst, original)
    if export_id is not None:
        stamp_graph(dst, export_id, role)
    counts = {g: sum(n in present for n in groups.get(g, [])) for g in config.float_groups}
    return {"float_nodes": len(excluded), "float_nodes_per_group": counts, "smoothed_matmuls": smoothed}
