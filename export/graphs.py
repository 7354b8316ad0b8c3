"""The exported graph files without torch: their tensor names and layouts, the export-id stamp, the manifest spec.

What the fp32 exporter and the int8 variant both write about a graph lives
here, so ``ettrack.export.int8`` (onnx and onnxruntime only) can quantize and
record an existing export where torch is not installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import onnx

from ettrack.common.errors import EttrackError
from ettrack.common.util import atomic_path, sha256_file
from ettrack.runtime.manifest import EXPORT_ID_KEY, GRAPH_ROLE_KEY

__all__ = [
    "CLS_OUT", "LAYOUTS", "REG_OUT", "SEARCH_FEATURES_IN", "SEARCH_FILE", "SEARCH_IN", "TEMPLATE_FILE", "TEMPLATE_IN",
    "TEMPLATE_OUT", "ExportError", "graph_spec", "stamp_graph", "tensor_specs",
]

TEMPLATE_FILE, SEARCH_FILE = "template.onnx", "search.onnx"
TEMPLATE_IN, TEMPLATE_OUT = "template", "template_features"
SEARCH_FEATURES_IN, SEARCH_IN = "template_features", "search"
CLS_OUT, REG_OUT = "cls", "reg"

#: Memory layout of every graph input and output, recorded in the manifest beside its dtype and shape.
LAYOUTS = {
    TEMPLATE_IN: "NHWC", SEARCH_IN: "NHWC", TEMPLATE_OUT: "NCHW", SEARCH_FEATURES_IN: "NCHW",
    CLS_OUT: "NCHW", REG_OUT: "NCHW",
}


class ExportError(EttrackError):
    """Export could not be completed (unwritable folder, failed checks, parity over tolerance)."""


def _dims(value_info: onnx.ValueInfoProto) -> list[int | str]:
    return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]


def stamp_graph(path: Path, export_id: str, role: str) -> None:
    """Record the export id in the graph's metadata so a mixed template/search pair is caught.

    The stamped graph replaces the file by a rename (:func:`atomic_path`),
    never in place: a reader never sees half a graph, and a hard-linked copy
    of an export keeps its own file.
    """
    model = onnx.load(path)
    del model.metadata_props[:]
    for k, v in ((EXPORT_ID_KEY, export_id), (GRAPH_ROLE_KEY, role)):
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    model.producer_name = "ettrack"
    with atomic_path(path) as tmp:
        onnx.save(model, tmp)


def tensor_specs(model: onnx.ModelProto, which: str, layouts: dict[str, str] = LAYOUTS) -> list[dict[str, Any]]:
    """``name``, ``dtype``, ``shape`` (symbolic dims by name) and ``layout`` of the graph's ``"inputs"`` or ``"outputs"``."""
    items = model.graph.input if which == "inputs" else model.graph.output
    out = []
    for vi in items:
        dtype = onnx.helper.tensor_dtype_to_np_dtype(vi.type.tensor_type.elem_type).name
        out.append({"name": vi.name, "dtype": dtype, "shape": _dims(vi), "layout": layouts[vi.name]})
    return out


def graph_spec(path: Path) -> dict[str, Any]:
    """The manifest entry of one graph file: name, sha256, inputs and outputs (dtype, shape, layout)."""
    m = onnx.load(path, load_external_data=False)
    return {
        "file": path.name,
        "sha256": sha256_file(path),
        "inputs": tensor_specs(m, "inputs"),
        "outputs": tensor_specs(m, "outputs"),
    }
