"""The ONNX contract: ``manifest.json`` written by ``ettrack-export``, read by the runtime.

The manifest lets a third party run the two graphs without reading our code:
it names every input and output with dtype, shape and layout, the pixel
convention the graphs expect, the crop sizes, the tracker constants, and the
checksums that tie the two graph files to one export.

Nothing in it is taken on trust or silently ignored (:func:`load_manifest`):
every tracker value is checked for type and range, unknown tracker keys are
refused, and the sizes (``template_size``, ``search_sizes``, ``stride``,
``score_sizes``) must agree with ``tracker`` and with the graphs' declared
shapes. A hand-edited value that would break the tracker mid-clip (a
traceback, or boxes from a grid the graph does not produce) is a
:class:`ModelFileError` at load, naming the key, the value and what is allowed.
"""

from __future__ import annotations

import ast
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ettrack.common.errors import ModelFileError
from ettrack.common.params import TrackerParams
from ettrack.common.util import sha256_file, write_atomic

__all__ = ["EXPORT_ID_KEY", "FORMAT_VERSION", "GRAPH_ROLE_KEY", "MANIFEST_NAME", "TRACKER_RULES", "VARIANT_FLAGS",
           "VARIANT_FORMATS", "FileRef", "GraphSpec",
           "Manifest", "TensorSpec", "ValueRule", "check_graph_io", "check_score_side", "declared_side",
           "load_manifest", "write_manifest"]

MANIFEST_NAME = "manifest.json"
FORMAT_VERSION = 1
# Key of the ONNX metadata entry that ties template.onnx and search.onnx to one export.
EXPORT_ID_KEY = "ettrack.export_id"
GRAPH_ROLE_KEY = "ettrack.graph"
#: The ettrack-export flag that adds each variant ettrack builds (named in the error for a missing variant).
VARIANT_FLAGS = {"int8": "--int8", "int8_full": "--int8-full", "openvino_int8": "--openvino-int8"}
# Exports made by ettrack 0.1 stored the tracker's sizes under the authors' names.
LEGACY_PARAM_NAMES = {"exemplar_size": "template_size", "instance_size": "search_size",
                      "small_instance_size": "small_search_size"}


@dataclass(frozen=True)
class ValueRule:
    """What one tracker value may be: a whole number or any real number, within [low, high] (None: unbounded)."""

    whole: bool
    low: float
    high: float | None = None

    def allowed(self) -> str:
        kind = "a whole number" if self.whole else "a number"
        return f"{kind} >= {self.low:g}" if self.high is None else f"{kind} in [{self.low:g}, {self.high:g}]"

    def holds(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False  # JSON true/false or a string ("fast") is no number
        if self.whole and (not isinstance(value, int) and not float(value).is_integer()):
            return False
        return math.isfinite(value) and value >= self.low and (self.high is None or value <= self.high)


#: Every key of ``tracker`` and what it may hold (docs/spec.md, "Constants", gives their meaning). Sizes are in
#: pixels; the blend weights (window influence, learning rate) and the small-target area ratio are fractions; the
#: penalty and context factors are scales that must not turn negative (a negative context makes the crop side the
#: square root of a negative number). The sizes are then held to the graphs (:func:`load_manifest`).
TRACKER_RULES: dict[str, ValueRule] = {
    "template_size": ValueRule(True, 1),
    "search_size": ValueRule(True, 1),
    "small_search_size": ValueRule(True, 1),
    "small_target_ratio": ValueRule(False, 0, 1),
    "stride": ValueRule(True, 1),
    "context_amount": ValueRule(False, 0),
    "penalty_k": ValueRule(False, 0),
    "window_influence": ValueRule(False, 0, 1),
    "lr": ValueRule(False, 0, 1),
    "min_size": ValueRule(False, 0),
}
assert set(TRACKER_RULES) == set(TrackerParams.__dataclass_fields__), "a TrackerParams field without its rule"


@dataclass(frozen=True)
class TensorSpec:
    name: str
    dtype: str
    shape: tuple[int | str, ...]
    layout: str

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TensorSpec":
        return cls(d["name"], d["dtype"], tuple(d["shape"]), d.get("layout", ""))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "dtype": self.dtype, "shape": list(self.shape), "layout": self.layout}


@dataclass(frozen=True)
class FileRef:
    """A file of an export folder and its checksum (a graph's separate weights: an OpenVINO IR's ``.bin``)."""

    file: str
    sha256: str

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FileRef":
        if not isinstance(d["file"], str) or not isinstance(d["sha256"], str):
            raise TypeError(f"file and sha256 must be strings, got {d!r}")
        return cls(d["file"], d["sha256"])

    def to_dict(self) -> dict[str, str]:
        return {"file": self.file, "sha256": self.sha256}


@dataclass(frozen=True)
class GraphSpec:
    """One graph file: its checksum, its tensors, and (``weights``) a separate weights file where it has one."""

    file: str
    sha256: str
    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]
    weights: FileRef | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GraphSpec":
        return cls(
            d["file"],
            d["sha256"],
            tuple(TensorSpec.from_dict(t) for t in d["inputs"]),
            tuple(TensorSpec.from_dict(t) for t in d["outputs"]),
            FileRef.from_dict(d["weights"]) if d.get("weights") is not None else None,
        )

    def to_dict(self) -> dict[str, Any]:
        out = {
            "file": self.file,
            "sha256": self.sha256,
            "inputs": [t.to_dict() for t in self.inputs],
            "outputs": [t.to_dict() for t in self.outputs],
        }
        if self.weights is not None:
            out["weights"] = self.weights.to_dict()
        return out

    def files(self) -> tuple[FileRef, ...]:
        """Every file this graph is read from, with its checksum: the graph, then its weights if separate."""
        return (FileRef(self.file, self.sha256),) + ((self.weights,) if self.weights is not None else ())


#: The formats a variant's graphs may be stored in (``variants.<name>.format``; absent: ONNX).
VARIANT_FORMATS = ("onnx", "openvino-ir")


@dataclass(frozen=True)
class Manifest:
    """What the runtime needs from an export folder."""

    export_id: str
    template: GraphSpec
    search: GraphSpec
    color: str  # channel order of the uint8 pixels the graphs take: "bgr" or "rgb"
    template_size: int
    search_sizes: tuple[int, ...]
    stride: int
    params: TrackerParams
    raw: dict[str, Any]
    # precision -> (template, search); "fp32" is always there (the top-level "graphs")
    variants: dict[str, tuple[GraphSpec, GraphSpec]] = field(default_factory=dict)

    @property
    def weights_note(self) -> str | None:
        """What the exported checkpoint says of itself (ettrack's demo weights do), else None."""
        note = (self.raw.get("checkpoint") or {}).get("note")
        return note if isinstance(note, str) and note else None

    def score_size(self, search_size: int) -> int:
        return self.params.score_size(search_size)

    def graphs_for(self, precision: str) -> tuple[GraphSpec, GraphSpec]:
        if precision not in self.variants:
            raise ModelFileError(
                f"this export has no {precision!r} graphs (available: {', '.join(sorted(self.variants))}); "
                f"ettrack-export {VARIANT_FLAGS.get(precision, '--int8')} adds the {precision} variant"
            )
        return self.variants[precision]

    def variant_entry(self, name: str) -> dict[str, Any]:
        """The manifest's record of variant ``name`` (``{}`` for fp32, the top-level graphs)."""
        return {} if name == "fp32" else dict(self.raw.get("variants", {}).get(name, {}))

    def format_of(self, name: str) -> str:
        """The format variant ``name``'s graphs are stored in: ``"onnx"`` unless its entry says otherwise."""
        return str(self.variant_entry(name).get("format", "onnx"))


# -- the graphs' declared shapes -------------------------------------------------------------------

_ARITH = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
          ast.FloorDiv: lambda a, b: a // b}


def declared_side(dim: int | str | None, search_size: int) -> int | None:
    """A declared output dimension at spatial input side ``S = search_size``: an int as it is, a symbolic one
    (the exporter's ``"(((S - 1)//16)) + 1"``) evaluated, else None (a shape that cannot be read this way).

    Only integers, ``S`` and ``+ - * //`` are evaluated (no ``eval``): anything else is None.
    """
    if isinstance(dim, bool):
        return None
    if isinstance(dim, int):
        return dim
    if not isinstance(dim, str):
        return None

    def value(node: ast.AST) -> int:
        if isinstance(node, ast.Expression):
            return value(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.Name) and node.id == "S":
            return int(search_size)
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITH:
            b = value(node.right)
            if isinstance(node.op, ast.FloorDiv) and b == 0:
                raise ValueError("division by zero")
            return _ARITH[type(node.op)](value(node.left), b)
        raise ValueError(f"not evaluated: {ast.dump(node)[:60]}")

    try:
        return value(ast.parse(dim, mode="eval"))
    except (SyntaxError, ValueError, RecursionError):
        return None


_DTYPES = {"tensor(float)": "float32", "float": "float32", "f32": "float32", "tensor(uint8)": "uint8", "u8": "uint8"}


def _dtype(name: str) -> str:
    return _DTYPES.get(str(name), str(name))


def check_graph_io(role: str, path: str | Path, got_inputs: Sequence[tuple[str, str, Sequence[Any]]],
                   got_outputs: Sequence[tuple[str, str, Sequence[Any]]], spec: GraphSpec) -> None:
    """Hold a graph as a runtime read it to the manifest: names and order, dtypes, and every fixed dimension.

    ``got_inputs`` / ``got_outputs``: ``(name, dtype, shape)`` per tensor as
    the runtime reports them (onnxruntime's ``tensor(float)`` / OpenVINO's
    ``f32`` dtype names are understood; a symbolic or dynamic dimension is a
    string or None). A dimension fixed on one side must be the same number on
    the other; two symbolic dimensions given as text must read the same (a
    runtime that drops the names, OpenVINO, gives None and is not compared).
    The one check for both backends (onnxruntime session, OpenVINO reader).
    """
    names = [[g[0] for g in got_inputs], [g[0] for g in got_outputs]]
    want = [[t.name for t in spec.inputs], [t.name for t in spec.outputs]]
    if names != want:
        raise ModelFileError(
            f"{role} graph {path} does not match the manifest: inputs {names[0]} vs {want[0]}, "
            f"outputs {names[1]} vs {want[1]}"
        )
    for got, declared in ((got_inputs, spec.inputs), (got_outputs, spec.outputs)):
        for (name, dtype, shape), t in zip(got, declared, strict=True):
            if _dtype(dtype) != _dtype(t.dtype):
                raise ModelFileError(f"{role} graph {path}: {name} is {_dtype(dtype)}, the manifest says {t.dtype}")
            if len(shape) != len(t.shape) or not all(map(_dims_agree, shape, t.shape)):
                raise ModelFileError(
                    f"{role} graph {path}: {name} has shape {list(shape)}, the manifest says {list(t.shape)}"
                )


def _dims_agree(got: Any, declared: Any) -> bool:
    """A fixed dimension on either side must be the same number; two names must be the same name; a dynamic
    dimension without a name (None) agrees with any symbolic one."""
    if isinstance(got, int) or isinstance(declared, int):
        return got == declared and not isinstance(got, bool)
    if isinstance(got, str) and isinstance(declared, str):
        return got == declared
    return True


def check_score_side(path: str | Path, manifest: Manifest, search_size: int, side: tuple[int, int] | int) -> None:
    """The score map the search graph produced (or declares) for ``search_size`` must be the tracker's grid,
    ``score_size(search_size)``: otherwise the tracker's window and grid would not fit the graph's maps."""
    sides = (side, side) if isinstance(side, int) else tuple(side)
    want = manifest.score_size(search_size)
    if sides != (want, want):
        raise ModelFileError(
            f"search graph {path} gives a {sides[0]}x{sides[1]} score map for search size {search_size}, the "
            f"manifest's stride {manifest.stride} a {want}x{want} grid (round({search_size}/{manifest.stride})): "
            "the manifest's search_sizes or stride do not match the graph"
        )


# -- load --------------------------------------------------------------------------------------------


def _tracker_params(path: Path, tracker: Any) -> TrackerParams:
    """``tracker``'s values, each held to :data:`TRACKER_RULES`; unknown or duplicated keys refused."""
    if not isinstance(tracker, dict):
        raise ModelFileError(f"{path}: tracker must be an object of the tracker's constants, got {tracker!r}")
    values: dict[str, Any] = {}
    for key, value in tracker.items():
        name = LEGACY_PARAM_NAMES.get(key, key)
        if name not in TRACKER_RULES:
            raise ModelFileError(f"{path}: unknown key tracker.{key} (allowed: {', '.join(TRACKER_RULES)})")
        if name in values:
            raise ModelFileError(f"{path}: tracker.{key} given twice (as {key} and {name})")
        rule = TRACKER_RULES[name]
        if not rule.holds(value):
            raise ModelFileError(f"{path}: tracker.{key} = {json.dumps(value)} is not allowed: {rule.allowed()}")
        values[name] = int(value) if rule.whole else float(value)
    missing = [k for k in TRACKER_RULES if k not in values]
    if missing:
        raise ModelFileError(f"{path}: tracker is missing {', '.join(missing)}")
    return TrackerParams(**values)


def _whole(path: Path, key: str, value: Any) -> int:
    if not ValueRule(True, 1).holds(value):
        raise ModelFileError(f"{path}: {key} = {json.dumps(value)} is not allowed: a whole number >= 1")
    return int(value)


def _check_sizes(path: Path, m: Manifest) -> None:
    """The top-level sizes agree with ``tracker`` and with the shapes the manifest declares for the graphs."""
    p = m.params
    for key, top, tracked in (("template_size", m.template_size, p.template_size), ("stride", m.stride, p.stride)):
        if top != tracked:
            raise ModelFileError(f"{path}: {key} = {top} disagrees with tracker.{key} = {tracked}")
    want_sizes = {p.search_size, p.small_search_size}
    if len(set(m.search_sizes)) != len(m.search_sizes) or set(m.search_sizes) != want_sizes:
        raise ModelFileError(
            f"{path}: search_sizes = {list(m.search_sizes)} disagrees with tracker.search_size = {p.search_size} "
            f"and tracker.small_search_size = {p.small_search_size} (allowed: exactly those two sizes)"
        )
    for variant, (t, s) in m.variants.items():
        where = f"{path}: graphs{'' if variant == 'fp32' else ' of variant ' + variant}"
        t_in, t_out = t.inputs[0].shape, t.outputs[0].shape
        if len(t_in) != 4 or t_in[1:3] != (m.template_size, m.template_size):
            raise ModelFileError(f"{where}: the template graph takes {list(t_in)}, not the template_size "
                                 f"{m.template_size} (the template graph's input side is fixed)")
        feature_side = (m.template_size - 1) // m.stride + 1  # the backbone's output side, as for the search crop
        if len(t_out) != 4 or t_out[2:] != (feature_side, feature_side):
            raise ModelFileError(
                f"{where}: the template graph gives {list(t_out)} features, a stride of {m.stride} on "
                f"{m.template_size} px would give {feature_side}x{feature_side}: stride = {m.stride} does not "
                "match the graphs"
            )
        if len(s.inputs) < 1 or tuple(s.inputs[0].shape[1:]) != tuple(t_out[1:]):
            raise ModelFileError(f"{where}: the search graph takes features {list(s.inputs[0].shape)}, the template "
                                 f"graph gives {list(t_out)}")
        for out in s.outputs:
            for size in m.search_sizes:
                sides = [declared_side(d, size) for d in out.shape[2:4]]
                if len(sides) == 2 and None not in sides:
                    check_score_side(f"{s.file} as declared in {path}", m, size, (sides[0], sides[1]))

    declared = m.raw.get("score_sizes")
    if declared is not None:
        want = {str(s): p.score_size(s) for s in m.search_sizes}
        if declared != want:
            raise ModelFileError(f"{path}: score_sizes = {json.dumps(declared)} disagrees with the search sizes and "
                                 f"stride (allowed: {json.dumps(want)}, round(S / stride))")


def load_manifest(onnx_dir: str | Path, verify_files: bool = True, precision: str = "fp32") -> Manifest:
    """Read and check ``onnx_dir/manifest.json`` (see the module docstring); with ``verify_files`` also the
    checksums of the graphs of ``precision`` (the variant that will be loaded)."""
    onnx_dir = Path(onnx_dir)
    if not onnx_dir.is_dir():
        raise ModelFileError(f"ONNX folder not found: {onnx_dir}")
    path = onnx_dir / MANIFEST_NAME
    if not path.is_file():
        raise ModelFileError(f"no {MANIFEST_NAME} in {onnx_dir}: is this an ettrack-export output folder?")
    try:
        raw = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ModelFileError(f"corrupt manifest {path}: {e}") from None
    if not isinstance(raw, dict):
        raise ModelFileError(f"corrupt manifest {path}: not a JSON object")
    if raw.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: format_version {raw.get('format_version')!r} is not supported (expected {FORMAT_VERSION})"
        )
    try:
        params = _tracker_params(path, raw["tracker"])
        search_sizes = raw["search_sizes"]
        if not isinstance(search_sizes, list) or not search_sizes:
            raise ModelFileError(f"{path}: search_sizes = {json.dumps(search_sizes)} is not allowed: a list of "
                                 "whole numbers >= 1")
        manifest = Manifest(
            export_id=raw["export_id"],
            template=GraphSpec.from_dict(raw["graphs"]["template"]),
            search=GraphSpec.from_dict(raw["graphs"]["search"]),
            color=raw["pixels"]["color"],
            template_size=_whole(path, "template_size", raw["template_size"]),
            search_sizes=tuple(_whole(path, "search_sizes[]", s) for s in search_sizes),
            stride=_whole(path, "stride", raw["stride"]),
            params=params,
            raw=raw,
        )
        manifest.variants["fp32"] = (manifest.template, manifest.search)
        for name, v in raw.get("variants", {}).items():
            if name == "fp32":
                raise ModelFileError(f"{path}: variants.fp32 is not allowed (the fp32 graphs are the top-level graphs)")
            if v.get("format", "onnx") not in VARIANT_FORMATS:
                raise ModelFileError(f"{path}: variants.{name}.format = {json.dumps(v.get('format'))} is not allowed "
                                     f"(allowed: {', '.join(VARIANT_FORMATS)})")
            manifest.variants[name] = (GraphSpec.from_dict(v["template"]), GraphSpec.from_dict(v["search"]))
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
        raise ModelFileError(f"manifest {path} is missing or has a malformed entry: {e!r}") from None
    if manifest.color not in ("bgr", "rgb"):
        raise ModelFileError(f"{path}: unknown pixel colour order {manifest.color!r}")
    try:
        _check_sizes(path, manifest)
    except (TypeError, ValueError, IndexError) as e:
        raise ModelFileError(f"manifest {path} has a malformed graph shape: {e!r}") from None
    if verify_files:
        for role, spec in zip(("template", "search"), manifest.graphs_for(precision), strict=True):
            for ref in spec.files():
                f = onnx_dir / ref.file
                if Path(ref.file).name != ref.file:
                    raise ModelFileError(f"{path}: {role} file {ref.file!r} is not a file name inside the export folder")
                if not f.is_file():
                    raise ModelFileError(f"{role} graph missing: {f}")
                if sha256_file(f) != ref.sha256:
                    raise ModelFileError(
                        f"{role} graph {f} does not match the manifest (sha256 differs): "
                        "the file was changed or comes from another export"
                    )
    return manifest


def write_manifest(onnx_dir: str | Path, raw: dict[str, Any]) -> None:
    """Replace ``onnx_dir/manifest.json`` with ``raw`` atomically, keeping the old file's permissions.

    Only ``ettrack-export`` writes an export folder (at export time,
    ``--verify-backend`` included): loading never does. Through
    :func:`ettrack.common.util.write_atomic`: a reader sees the old manifest or
    the new one, never half of one. Raises ``OSError`` where the folder cannot
    be written.
    """
    write_atomic(Path(onnx_dir) / MANIFEST_NAME, json.dumps(raw, indent=2) + "\n")
