"""The OpenVINO-native int8 variant: the search graph quantized by NNCF for OpenVINO's CPU plugin, as OpenVINO IR.

Why a variant of its own: the QDQ graph of ``ettrack-export --int8`` is made
for onnxruntime (MatMuls only, Q/DQ pairs around them); OpenVINO runs it with
the convolutions in fp32 and pays for the pairs (issue 19). NNCF, OpenVINO's
post-training quantizer, places FakeQuantize where the CPU plugin fuses it
into int8 kernels (convolutions and MatMuls).

What made the exported graph quantizable: NNCF 3.4 failed on it with a
KeyError at ``node_select`` (the "Select" node of the report). That node is
no Select op: it is ``aten.select`` of the exemplar kernel bank,
``self.dw_kernels[e]`` in :class:`ettrack.export.rewrite.BatchedExemplarTransformer`,
exported as a ``Gather`` whose data is a weight. OpenVINO's ONNX frontend
keeps such Gathers (24 of them), and NNCF takes a Gather with constant data
for an embedding ("weights as outputs"), then finds no weight quantizer for
it when its output reaches the convolution through a Reshape. OpenVINO's
``ConstantFolding`` pass folds the 24 Gathers (and the shape arithmetic of
the ``ShapeOf`` chains that only depend on constants) into plain constants,
on the dynamic model itself: no static shapes, no change to the export. The
quantized model keeps N and S dynamic because activations are quantized per
tensor (NNCF's default for this model puts a ``[1, tokens, 1]`` range on the
LayerNorm outputs, which ties the model to one S and fails calibration on
crops of both sizes).

:func:`build_openvino_int8` records calibration crops with the fp32 tracker
(:func:`~.calibration.collect_calibration`, the onnxruntime int8 path's
source), quantizes, checks the result through the runtime's own OpenVINO
backend against the fp32 graphs (:mod:`ettrack.common.parity`, the int8
variant's relative rule, :data:`RELATIVE_BOUND`), and only then writes the
IR and ``manifest["variants"]["openvino_int8"]`` (:func:`record_variant`).
nncf and openvino are imported inside the functions (``pip install
'ettrack[nncf]'``). Figures and choices: docs/openvino.md, "The NNCF int8 model".
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ettrack.common import parity
from ettrack.common.util import atomic_path, optional_import, sha256_file
from ettrack.runtime.manifest import MANIFEST_NAME, load_manifest, write_manifest
from ettrack.runtime.openvino_backend import OPENVINO_INT8, OpenVINOBackend, import_openvino
from ettrack.runtime.session import Backend, GraphPair, SessionConfig

from ..progress import Progress, progress_step, stderr_progress
from .calibration import (
    CalibrationSet,
    CalibrationSource,
    collect_calibration,
    default_calibration_sources,
    search_feeds,
)
from .checks import tracking_agreement
from .quantization import QuantizationError
from .selection import NODE_GROUPS, node_groups

__all__ = ["DEFAULT_NNCF_CONFIG", "OPENVINO_INT8", "require_nncf", "RELATIVE_BOUND", "SEARCH_IR_STEM", "NNCFConfig",
           "build_openvino_int8", "fold_constants", "int8_op_counts", "quantize_search", "record_variant",
           "relative_parity"]

#: File names of the IR: ``<stem>.<first 12 hex of the xml's sha256>.xml`` / ``.bin``. Content-named, so a new
#: build never overwrites the files the manifest names: the manifest's rename is the one step that switches.
SEARCH_IR_STEM = "search.openvino_int8"
#: int8 against fp32, each search output's max abs difference on the held-out crops as a fraction of the fp32
#: output's own largest magnitude: the rule tests/test_int8.py holds the QDQ variant to (its INT8_RELATIVE_BOUND,
#: 0.1, whose derivation is restated here for this model). Weights are int8 per output channel (7 bits with the
#: overflow fix: a step of range / 127, rounding <= 0.4% of a channel's range), activations uint8 per tensor
#: (range / 255, <= 0.2%). Here the convolutions are quantized too, so ~60 quantized layers (not ~40) lie on the
#: path from the crop to the heads; their roundings add up in quadrature (layer norms and BNs keep the scales ~1):
#: sqrt(60) * ~0.3% ~ 2.3%, and the worst element of ~1000 outputs per crop sits at ~3 sigma: ~7% of the range.
#: 0.1 leaves 1.4x over that. A model quantized wrong (saturated u8 x s8 products on a CPU without VNNI, measured:
#: cls off by 2.3 of 7.3 under ONEDNN_MAX_CPU_ISA=AVX2 without the overflow fix) is off by a good part of the scale.
RELATIVE_BOUND = 0.1


@dataclass(frozen=True)
class NNCFConfig:
    """How ``nncf.quantize`` is called (docs/openvino.md says why each choice; names are NNCF's, lower case).

    ``float_groups``: :data:`~.selection.NODE_GROUPS` kept in fp32 (NNCF's
    ignored scope, by the exported nodes' names); ``float_op_types``:
    OpenVINO op types kept in fp32 (``"MatMul"``, ``"GroupConvolution"``).
    ``overflow_fix="enable"`` quantizes every weight to 7 bits, so u8 x s8
    products cannot saturate on CPUs without VNNI (AVX2's ``vpmaddubsw``).
    ``activations_per_tensor`` keeps the model's N and S dynamic (module docstring).

    The defaults are measured (demo weights, bundled clip, held-out crops;
    docs/openvino.md): ``mixed`` (asymmetric activations) cut the cls / reg max
    error from 0.52 / 11.7 px (``performance``) to 0.37 / 7.7 px, the
    ``transformer`` model type from 0.76 / 15.6 px (none); keeping a group in
    fp32 is the rule of the QDQ variant's selection, by measured gain: of the
    groups tried one at a time, ``branch_convs`` (16 nodes) cut the mean errors
    most (cls 0.063 -> 0.044, reg 1.22 -> 0.93 px), ``depthwise`` (32) next;
    both together give 0.041 / 0.92 px (max 0.27 / 6.3 px), while the whole
    backbone in fp32 (291 nodes) gains less (0.058 / 1.14 px).
    """

    preset: str = "mixed"
    model_type: str | None = "transformer"
    overflow_fix: str = "enable"
    activations_per_tensor: bool = True
    float_groups: tuple[str, ...] = ("branch_convs", "depthwise")
    float_op_types: tuple[str, ...] = ()
    fast_bias_correction: bool = True
    subset_size: int = 300
    extra: dict[str, Any] = field(default_factory=dict)  # recorded with the variant (e.g. the study's label)

    def __post_init__(self) -> None:
        unknown = set(self.float_groups) - set(NODE_GROUPS)
        if unknown:
            raise QuantizationError(f"unknown node group(s) {', '.join(sorted(unknown))}: "
                                    f"choose from {', '.join(NODE_GROUPS)}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["float_groups"], d["float_op_types"] = list(self.float_groups), list(self.float_op_types)
        return d


DEFAULT_NNCF_CONFIG = NNCFConfig()


def _nncf() -> Any:
    return optional_import("nncf", "nncf", "the OpenVINO int8 model (NNCF)")


def require_nncf() -> None:
    """Raise :class:`~ettrack.common.errors.MissingExtraError`, naming the ``nncf`` extra, where NNCF is not
    installed: ``ettrack-export --openvino-int8`` asks before the fp32 export, not minutes after it."""
    _nncf()


def fold_constants(model: Any) -> Any:
    """``model`` (an ``openvino.Model``, changed in place and returned) with OpenVINO's ``ConstantFolding`` run.

    Folds the Gathers that select from a weight (the exemplar kernel bank's
    ``aten.select``) into constants, the change that lets NNCF quantize the
    graph (module docstring); the model's dynamic N and S stay dynamic.
    """
    from openvino import passes

    manager = passes.Manager()
    manager.register_pass(passes.ConstantFolding())
    manager.run_passes(model)
    return model


def _ignored_names(model: Any, onnx_path: Path, config: NNCFConfig) -> list[str]:
    """The OpenVINO op names of ``config.float_groups``: an exported node ``n`` is ``n`` or ``n/...`` there (the
    frontend splits a Conv with bias into ``n/WithoutBiases`` + ``n``)."""
    if not config.float_groups:
        return []
    import onnx

    groups = node_groups(onnx.load(str(onnx_path), load_external_data=False))
    wanted = {n for g in config.float_groups for n in groups.get(g, [])}
    return sorted(op.get_friendly_name() for op in model.get_ops()
                  if op.get_friendly_name() in wanted or op.get_friendly_name().split("/")[0] in wanted)


def quantize_search(onnx_path: str | os.PathLike, feeds: Sequence[dict[str, np.ndarray]],
                    config: NNCFConfig = DEFAULT_NNCF_CONFIG) -> tuple[Any, dict[str, Any]]:
    """The fp32 search graph at ``onnx_path`` quantized by NNCF on ``feeds`` (N=1, either search size).

    Returns the quantized ``openvino.Model`` (its rt_info, the export id
    included, kept) and what was kept in fp32 (``float_nodes``).
    """
    nncf = _nncf()
    from nncf.quantization.advanced_parameters import (
        AdvancedQuantizationParameters,
        OverflowFix,
        QuantizationParameters,
    )

    ov = import_openvino()
    onnx_path = Path(onnx_path)
    model = fold_constants(ov.Core().read_model(str(onnx_path)))
    names = _ignored_names(model, onnx_path, config)
    advanced = AdvancedQuantizationParameters(
        overflow_fix=OverflowFix(config.overflow_fix),
        activations_quantization_params=QuantizationParameters(per_channel=False)
        if config.activations_per_tensor else None,
    )
    from nncf.common.logging import nncf_logger

    level = nncf_logger.level
    nncf_logger.setLevel(logging.ERROR)  # its INFO lines list every node it skips, on stdout
    try:
        quantized = nncf.quantize(
            model, nncf.Dataset(list(feeds)), preset=nncf.QuantizationPreset(config.preset),
            model_type=nncf.ModelType(config.model_type) if config.model_type else None,
            subset_size=min(config.subset_size, len(feeds)), fast_bias_correction=config.fast_bias_correction,
            ignored_scope=nncf.IgnoredScope(names=names, types=list(config.float_op_types), validate=False),
            advanced_parameters=advanced)
    except (KeyError, ValueError, RuntimeError) as e:  # NNCF's failures inside its graph passes
        raise QuantizationError(f"NNCF could not quantize {onnx_path}: {type(e).__name__}: {str(e)[:300]}") from None
    finally:
        nncf_logger.setLevel(level)
    return quantized, {"float_nodes": len(names)}


def int8_op_counts(model: Any) -> dict[str, int]:
    """FakeQuantize ops and int8 / uint8 constants of an ``openvino.Model``: what makes it an int8 model.

    NNCF stores weights as int8 constants with their scale (``compress_to_fp16`` off); a
    model that counts neither was not quantized."""
    counts = {"fake_quantize": 0, "int8_constants": 0}
    for op in model.get_ops():
        kind = op.get_type_name()
        if kind == "FakeQuantize":
            counts["fake_quantize"] += 1
        elif kind == "Constant" and op.get_output_element_type(0).get_type_name() in ("i8", "u8"):
            counts["int8_constants"] += 1
    return counts


def _save_ir(model: Any, folder: Path) -> tuple[str, str]:
    """Write ``model`` into ``folder`` as ``<stem>.<sha12>.xml/.bin``; returns the two file names."""
    ov = import_openvino()
    work = folder / f"{SEARCH_IR_STEM}.xml"
    ov.save_model(model, str(work), compress_to_fp16=False)
    digest = sha256_file(work)[:12]
    xml, bin_ = f"{SEARCH_IR_STEM}.{digest}.xml", f"{SEARCH_IR_STEM}.{digest}.bin"
    os.replace(work, folder / xml)
    os.replace(work.with_suffix(".bin"), folder / bin_)
    return xml, bin_


def relative_parity(reference: Backend, candidate: Backend, data: CalibrationSet, stride: int,
                    batch: int = 3) -> dict[str, Any]:
    """``candidate``'s search outputs vs ``reference``'s on ``data``'s crops, by :mod:`ettrack.common.parity`.

    One case per crop (N=1) and, per search size, one batched case of
    ``batch`` crops (the MultiTracker's call shape; a size with fewer crops
    repeats them). Beside ``max_abs``
    (network units) and the cases: ``<out>_max_abs``, ``<out>_mean_abs`` and
    ``<out>_fp32_max_abs_value`` over all cases, ``<out>_relative`` = max abs /
    the fp32 output's largest magnitude, the bound :data:`RELATIVE_BOUND` and ``passed``.
    """
    cases: list[dict[str, Any]] = []
    scale = {"cls": 0.0, "reg": 0.0}
    total = {"cls": 0.0, "reg": 0.0}
    count = {"cls": 0, "reg": 0}
    finite = True
    by_size: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    for f, c in data.searches:
        by_size.setdefault(int(c.shape[0]), []).append((f, c))
    calls = [([p], 1) for p in data.searches]
    # a size with fewer crops than ``batch`` repeats them: the batched call shape is what is checked
    calls += [((pairs * batch)[:batch], batch) for pairs in by_size.values()] if batch > 1 else []
    for pairs, n in calls:
        features = np.stack([f for f, _ in pairs]).astype(np.float32)
        crops = np.stack([c for _, c in pairs])
        want = dict(zip(("cls", "reg"), reference.search_maps(features, crops), strict=True))
        got = dict(zip(("cls", "reg"), candidate.search_maps(features, crops), strict=True))
        for k in ("cls", "reg"):
            finite = finite and bool(np.isfinite(got[k]).all())
            scale[k] = max(scale[k], float(np.abs(want[k]).max()))
            total[k] += float(np.abs(got[k].astype(np.float64) - want[k]).sum())
            count[k] += want[k].size
        cases.append(parity.case_figures(want, got, batch=n, search_size=int(crops.shape[1])))
    out = parity.summarise(cases, stride)
    out["finite"] = finite
    out["count"] = len(cases)
    for k in ("cls", "reg"):
        worst = max(c[f"{k}_max_abs"] for c in cases)
        out[f"{k}_max_abs"] = worst
        out[f"{k}_mean_abs"] = total[k] / max(count[k], 1)
        out[f"{k}_fp32_max_abs_value"] = scale[k]
        out[f"{k}_relative"] = worst / scale[k] if scale[k] > 0 else float("inf")
    out["relative_bound"] = RELATIVE_BOUND
    out["passed"] = finite and all(out[f"{k}_relative"] <= RELATIVE_BOUND for k in ("cls", "reg"))
    return out


def record_variant(export_dir: str | os.PathLike, entry: dict[str, Any], name: str = OPENVINO_INT8) -> None:
    """Write ``entry`` as ``manifest["variants"][name]`` of ``export_dir`` (atomically, the rest kept as it is).

    The IR files it names must already be in ``export_dir``; the manifest is
    then checked as the runtime will read it (checksums included), and put back
    as it was if that fails. Until ``ettrack-export`` calls
    :func:`build_openvino_int8` itself, this is how a build is recorded.
    """
    export_dir = Path(export_dir)
    path = export_dir / MANIFEST_NAME
    before = path.read_text()
    raw = json.loads(before)
    raw.setdefault("variants", {})[name] = entry
    write_manifest(export_dir, raw)
    try:
        load_manifest(export_dir, precision=name)
        weights = entry["search"]["weights"]
        if sha256_file(export_dir / weights["file"]) != weights["sha256"]:
            raise QuantizationError(f"{export_dir / weights['file']} does not match its entry (sha256 differs)")
    except BaseException:
        with atomic_path(path) as tmp:
            tmp.write_text(before)
        raise


def _entry(manifest: Any, xml: str, bin_: str, folder: Path, config: NNCFConfig, data: CalibrationSet,
           calib: CalibrationSet, frame_step: int, info: dict[str, Any], counts: dict[str, int]) -> dict[str, Any]:
    """``manifest["variants"]["openvino_int8"]`` without its check figures: graph specs, quantization, calibration."""
    nncf, ov = _nncf(), import_openvino()
    search = manifest.raw["graphs"]["search"]
    return {
        "precision": "int8",
        "backend": "openvino",
        "format": "openvino-ir",  # runtime.manifest's VARIANT_FORMATS; the search graph's .bin is its "weights"
        "layout": "OpenVINO IR with FakeQuantize (int8 weights), N and S dynamic",
        # the template graph runs once per target: the fp32 one, as in the QDQ variant
        "template": dict(manifest.raw["graphs"]["template"]),
        "search": {"file": xml, "sha256": sha256_file(folder / xml), "inputs": search["inputs"],
                   "outputs": search["outputs"], "weights": {"file": bin_, "sha256": sha256_file(folder / bin_)}},
        "quantization": {
            "tool": f"nncf.quantize (nncf {nncf.__version__}, OpenVINO {ov.get_version()})",
            "graph_fix": "OpenVINO ConstantFolding on the read model: folds the Gathers of the exemplar kernel bank "
                         "(aten.select of dw_kernels) that NNCF 3.4 takes for embeddings (KeyError at node_select)",
            "activations": "uint8, per tensor" if config.activations_per_tensor else "NNCF's default",
            "weights": "int8, symmetric, per channel" + (", 7 bits (overflow fix)" if config.overflow_fix == "enable"
                                                         else ""),
            "float_node_groups": {g: NODE_GROUPS[g] for g in config.float_groups},
            "float_nodes": info["float_nodes"],
            **counts,
            "config": config.to_dict(),
        },
        "calibration": {
            "sources": data.sources,
            "frames": sum(s["frames"] for s in data.sources),
            "frame_step": frame_step,
            "search_crops": len(calib.searches),
            "search_sizes": data.search_sizes(),
        },
    }


def build_openvino_int8(
    export_dir: str | os.PathLike,
    calibration_sources: Sequence[CalibrationSource | str | os.PathLike] | None = None,
    config: NNCFConfig = DEFAULT_NNCF_CONFIG,
    *,
    max_frames: int | None = None,
    frame_step: int = 1,
    holdout_every: int = 5,
    check_tracking: bool = True,
    check_sources: Sequence[CalibrationSource | str | os.PathLike] = (),
    threads: int | None = None,
    record: bool = True,
    progress: Progress = stderr_progress,
) -> dict[str, Any]:
    """Quantize the export's search graph with NNCF, check it, write its IR and (``record``) its manifest entry.

    ``calibration_sources`` (default: the bundled clip), ``max_frames``,
    ``frame_step`` and ``holdout_every`` as for ``add_int8_variant``: the crops
    the fp32 tracker feeds its search graph on the clips, both search sizes,
    every ``holdout_every``-th kept out for the parity figures. A variant
    outside :data:`RELATIVE_BOUND` or with non-finite outputs is a
    :class:`QuantizationError` and nothing is written. Returns the variant
    entry (``record=False``: the IR is written and the entry returned, the
    manifest left to the caller: pass it to :func:`record_variant`). ``check_sources``:
    clips the calibration never saw, tracked by both and recorded apart
    (``tracking_held_out``), as ``add_int8_variant`` records them.
    """
    _nncf(), import_openvino()  # a missing extra is named before any work
    export_dir = Path(export_dir)
    manifest = load_manifest(export_dir)
    specs = list(calibration_sources) if calibration_sources else default_calibration_sources()
    sources = [s if isinstance(s, CalibrationSource) else CalibrationSource.parse(s) for s in specs]
    if max_frames is not None:
        sources = [s if s.max_frames is not None else replace(s, max_frames=max_frames) for s in sources]
    held_out = [s if isinstance(s, CalibrationSource) else CalibrationSource.parse(s) for s in check_sources]
    names = [t.name for t in manifest.search.inputs]
    fp32 = GraphPair.load(export_dir, SessionConfig(threads=threads))
    steps, total = iter(range(1, 5)), 4
    with tempfile.TemporaryDirectory(prefix=".openvino-int8-", dir=export_dir) as tmp:
        stage = Path(tmp)
        with progress_step(progress, f"openvino int8 {next(steps)}", total, "recording calibration crops with the "
                           f"fp32 tracker ({', '.join(s.label for s in sources)})"):
            data = collect_calibration(export_dir, sources, frame_step=frame_step, backend=fp32)
            calib, held = data.split(holdout_every)
        with progress_step(progress, f"openvino int8 {next(steps)}", total,
                           f"quantizing the search graph with NNCF ({len(calib.searches)} crops, {config.preset}, "
                           f"{config.model_type or 'default'} model type)"):
            model, info = quantize_search(export_dir / manifest.search.file, search_feeds(calib, names), config)
            counts = int8_op_counts(model)
            xml, bin_ = _save_ir(model, stage)
            del model
        with progress_step(progress, f"openvino int8 {next(steps)}", total,
                           "checking it against fp32 through the OpenVINO backend (held-out crops, tracking)"):
            template = manifest.raw["graphs"]["template"]["file"]  # the stage is an export the runtime can open
            (stage / template).symlink_to((export_dir / template).resolve())
            shutil.copy2(export_dir / MANIFEST_NAME, stage / MANIFEST_NAME)
            entry = _entry(manifest, xml, bin_, stage, config, data, calib, frame_step, info, counts)
            record_variant(stage, entry)
            candidate = OpenVINOBackend.load(stage, precision="int8", threads=threads, int8_variant=OPENVINO_INT8)
            check = held if held.searches else calib
            figures = relative_parity(fp32, candidate, check, manifest.stride)
            entry["parity"] = {
                "reference": "the fp32 graphs of this export on onnxruntime (equal to PyTorch within the fp32 parity)",
                "crops": "held-out" if held.searches else "calibration (too few crops to hold any out)",
                **figures,
            }
            if not figures["passed"]:
                raise QuantizationError(
                    f"the NNCF int8 search graph is outside the int8 bound on real crops: cls {figures['cls_relative']:.3f}, "
                    f"reg {figures['reg_relative']:.3f} of the fp32 outputs' range (bound {RELATIVE_BOUND})"
                    + ("" if figures["finite"] else ", non-finite outputs"))
            if check_tracking:
                entry["tracking"] = {"note": "NNCF int8 vs fp32 tracker on the calibration clips (not held out); "
                                     "mean/min_iou: free-running, step_*: one update from the fp32 tracker's state",
                                     **tracking_agreement(fp32, candidate, sources)}
            if held_out:
                entry["tracking_held_out"] = {"note": "NNCF int8 vs fp32 tracker on clips not used for calibration "
                                              "(--int8-check); mean/min_iou: free-running, step_*: one update from "
                                              "the fp32 tracker's state",
                                              **tracking_agreement(fp32, candidate, held_out)}
            del candidate
        progress(f"      NNCF int8 vs fp32 on {figures['count']} cases: cls max abs {figures['cls_max_abs']:.3g} "
                 f"({figures['cls_relative']:.1%} of fp32's range), reg {figures['reg_max_abs']:.3g} px "
                 f"({figures['reg_relative']:.1%}); {counts['fake_quantize']} FakeQuantize")
        with progress_step(progress, f"openvino int8 {next(steps)}", total, f"writing {xml} and its entry"):
            for name in (bin_, xml):  # the weights first: a manifest never names an IR that is not all there
                with atomic_path(export_dir / name) as out:
                    shutil.copyfile(stage / name, out)
            if record:
                old = manifest.raw.get("variants", {}).get(OPENVINO_INT8)
                record_variant(export_dir, entry)
                _remove_replaced(export_dir, old, entry)
    return entry


def _remove_replaced(export_dir: Path, old: dict[str, Any] | None, new: dict[str, Any]) -> None:
    """Delete the IR files of the entry ``new`` replaced (content-named, so they are not the new ones)."""
    if not old:
        return
    keep = {new["search"]["file"], new["search"]["weights"]["file"]}
    for name in (old.get("search", {}).get("file"), (old.get("search", {}).get("weights") or {}).get("file")):
        if name and name not in keep and name.startswith(SEARCH_IR_STEM):
            (export_dir / name).unlink(missing_ok=True)
