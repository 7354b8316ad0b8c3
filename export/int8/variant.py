"""Variant bookkeeping: an int8 variant's manifest entry (``int8``, ``int8_full``), its staging folder, installing it.

A new variant is assembled in a staging folder inside the export (its graphs,
links to the fp32 ones and a manifest naming it), opened there by the
runtime's own loader and checked; only then is it moved in, graph first and
manifest last, each by an atomic rename, with the previous variant put back
if anything fails. So a variant that fails leaves a working one, and its
manifest entry, as they were.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import onnxruntime as ort

from ettrack.common.util import write_atomic
from ettrack.runtime.manifest import MANIFEST_NAME
from ettrack.runtime.session import GraphPair, SessionConfig

from ..graphs import graph_spec
from .calibration import CalibrationSet
from .quantization import QuantConfig
from .selection import NODE_GROUPS

__all__ = ["INT8", "INT8_FULL", "INT8_VARIANTS", "SEARCH_INT8_FILE", "TEMPLATE_INT8_FILE", "calibration_summary",
           "install_variant",
           "load_variant", "stage_variant", "variant_entry", "variant_files"]

INT8 = "int8"
#: The full-int8 variant: convs, MatMuls and the element-wise chain between them as QLinear ops (docs/int8.md).
INT8_FULL = "int8_full"
INT8_VARIANTS = (INT8, INT8_FULL)
SEARCH_INT8_FILE = "search.int8.onnx"
TEMPLATE_INT8_FILE = "template.int8.onnx"


def variant_files(name: str) -> tuple[str, str]:
    """(search, template) file names of the quantized graphs of variant ``name``: ``search.<name>.onnx``."""
    return f"search.{name}.onnx", f"template.{name}.onnx"


def variant_entry(
    config: QuantConfig, data: CalibrationSet, calib: CalibrationSet, *, frame_step: int, float_nodes: int,
    name: str = INT8,
) -> dict[str, Any]:
    """``manifest["variants"][name]`` without its graph specs (:func:`stage_variant`) and check figures."""
    return {
        "precision": name,
        "format": "onnx",
        "template": None, "search": None,
        "quantization": {
            "tool": f"onnxruntime.quantization.quantize_static (onnxruntime {ort.__version__})",
            "format": "QDQ",
            "activations": config.describe_activations(),
            "weights": ("int8, " + ("symmetric" if config.weight_symmetric else "asymmetric") + ", "
                        + ("per channel" if config.per_channel else "per tensor")),
            "preprocess": "onnxruntime.quantization.shape_inference.quant_pre_process" if config.preprocess else None,
            "quantized_op_types": list(config.op_types),
            "template_graph": "int8" if config.quantize_template else "fp32 (the template graph runs once per target)",
            "config": config.to_dict(),
        },
        "calibration": {
            **calibration_summary(data, calib, frame_step),
            "method": config.method,
            "excluded_op_types": config.float_op_types,
            "float_node_groups": {g: NODE_GROUPS[g] for g in config.float_groups},
            "float_nodes": float_nodes,
        },
    }


def calibration_summary(data: CalibrationSet, calib: CalibrationSet, frame_step: int) -> dict[str, Any]:
    """What any variant's manifest entry records of its calibration crops: the clips, frames, crops and sizes
    (``data``: everything recorded; ``calib``: the part calibrated on, the rest held out)."""
    return {
        "sources": data.sources,
        "frames": sum(s["frames"] for s in data.sources),
        "frame_step": frame_step,
        "search_crops": len(calib.searches),
        "template_crops": len(calib.templates),
        "search_sizes": data.search_sizes(),
    }


def _json_text(obj: Any) -> str:
    return json.dumps(obj, indent=2) + "\n"


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:  # a file system without hard links
        shutil.copy2(src, dst)


def stage_variant(onnx_dir: str | os.PathLike, folder: str | os.PathLike, entry: dict[str, Any]) -> dict[str, Any]:
    """Make ``folder`` an export the runtime can open with ``precision=entry["precision"]``; returns ``entry`` completed.

    ``folder`` holds the variant's search graph (:func:`variant_files`: ``search.int8.onnx`` for ``int8``; and
    its template graph when the entry says the template graph is int8); ``onnx_dir``'s fp32 graphs are
    linked in and its manifest written with ``entry`` as ``variants.<name>`` (the other variants kept),
    the graph specs (sha256, inputs, outputs) read off the files.
    """
    onnx_dir, folder = Path(onnx_dir), Path(folder)
    name = entry["precision"]
    search_file, template_file = variant_files(name)
    raw = json.loads((onnx_dir / MANIFEST_NAME).read_text())
    for role in ("template", "search"):
        fp32_file = raw["graphs"][role]["file"]
        if not (folder / fp32_file).exists():
            _link_or_copy(onnx_dir / fp32_file, folder / fp32_file)
    int8_template = entry["quantization"]["template_graph"] == INT8
    entry["template"] = graph_spec(folder / (template_file if int8_template else raw["graphs"]["template"]["file"]))
    entry["search"] = graph_spec(folder / search_file)
    raw["variants"] = {name: entry}  # the other variants' graphs are not staged here
    write_atomic(folder / MANIFEST_NAME, _json_text(raw))
    return entry


def load_variant(folder: str | os.PathLike, threads: int | None = None, name: str = INT8) -> GraphPair:
    """Variant ``name`` of an export folder (or a staging one) through the runtime's loader, which checks it."""
    return GraphPair.load(folder, SessionConfig(threads=threads), precision=name)


def install_variant(onnx_dir: str | os.PathLike, staged: str | os.PathLike, entry: dict[str, Any]) -> None:
    """Move a staged, checked variant into ``onnx_dir`` and record ``entry`` (as ``variants[entry["precision"]]``,
    the other variants left as they are); on any failure put the old one back.

    The int8 graphs replace the old ones by atomic renames (the old files are
    kept under a second name meanwhile), then the manifest is replaced, then
    the runtime's loader must open the variant in place.
    """
    onnx_dir, staged = Path(onnx_dir), Path(staged)
    manifest_path = onnx_dir / MANIFEST_NAME
    before = manifest_path.read_text()
    raw = json.loads(before)
    name = entry["precision"]
    raw.setdefault("variants", {})[name] = entry
    search_file, template_file = variant_files(name)
    names = [search_file] + ([template_file] if entry["template"]["file"] == template_file else [])
    moved: list[tuple[Path, Path | None]] = []  # (installed file, the previous file's second name or None)
    try:
        for file in names:
            final = onnx_dir / file
            previous = None
            if final.exists():
                previous = staged / f"{file}.previous"
                _link_or_copy(final, previous)
            os.replace(staged / file, final)
            moved.append((final, previous))
        write_atomic(manifest_path, _json_text(raw))
        load_variant(onnx_dir, name=name)
    except BaseException:
        for final, previous in reversed(moved):
            if previous is not None:
                os.replace(previous, final)
            else:
                final.unlink(missing_ok=True)
        write_atomic(manifest_path, before)
        raise
