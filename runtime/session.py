"""onnxruntime sessions for the template and search graphs, checked against the manifest."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Protocol

import numpy as np
import onnxruntime as ort

from ettrack.common.errors import InputError, ModelFileError
from ettrack.common.params import TrackerParams

from .manifest import EXPORT_ID_KEY, GraphSpec, Manifest, check_graph_io, check_score_side, declared_side, load_manifest
from .verification import ensure_verified


@dataclass(frozen=True)
class SessionConfig:
    """onnxruntime settings.

    ``threads=None`` lets onnxruntime pick (one per physical core).
    ``spinning`` keeps worker threads busy-waiting between runs: it lowers
    latency a little at the cost of burning CPU while the tracker waits for
    frames, so it is off by default (see bench/ for the measurement).
    """

    threads: int | None = None
    spinning: bool = False
    optimization: str = "all"

    def options(self) -> ort.SessionOptions:
        so = ort.SessionOptions()
        so.log_severity_level = 3
        levels = {
            "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
            "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
            "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
            "none": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
        }
        so.graph_optimization_level = levels[self.optimization]
        if self.threads is not None:
            if self.threads < 1:
                raise ValueError(f"threads must be >= 1, got {self.threads}")
            so.intra_op_num_threads = self.threads
        so.inter_op_num_threads = 1
        so.add_session_config_entry("session.intra_op.allow_spinning", "1" if self.spinning else "0")
        return so


def _open(path: Path, spec: GraphSpec, role: str, options: ort.SessionOptions, export_id: str) -> ort.InferenceSession:
    try:
        sess = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types for corrupt files
        first = str(e).strip().splitlines()[0][:300] if str(e).strip() else type(e).__name__
        raise ModelFileError(f"cannot load {role} graph {path}: {first}") from None
    found_id = sess.get_modelmeta().custom_metadata_map.get(EXPORT_ID_KEY)
    if found_id != export_id:
        raise ModelFileError(
            f"{role} graph {path} belongs to export {found_id!r}, the manifest to {export_id!r}: "
            "template and search graphs must come from the same ettrack-export run"
        )
    check_graph_io(role, path, [(i.name, i.type, i.shape) for i in sess.get_inputs()],
                   [(o.name, o.type, o.shape) for o in sess.get_outputs()], spec)
    return sess


def _check_score_sides(sess: ort.InferenceSession, path: Path, spec: GraphSpec, manifest: Manifest) -> None:
    """The score map the search graph gives at each of the manifest's search sizes is the tracker's grid.

    Read from the graph's own declared output shape (the exporter's symbolic
    ``(((S - 1)//16)) + 1``, evaluated for S: free); where the shape cannot be
    read that way, one probe run at N=1 says it. Measured on the 2-core Xeon
    (1 thread, load average ~9 from other jobs): the evaluation 31 us, a
    probe 150-180 ms per search size.
    """
    out = sess.get_outputs()[0]
    for size in manifest.search_sizes:
        sides = [declared_side(d, size) for d in out.shape[2:4]]
        if len(sides) != 2 or None in sides:
            features = np.zeros((1, *(int(d) for d in spec.inputs[0].shape[1:])), np.float32)
            crops = np.zeros((1, size, size, 3), np.uint8)
            (cls_,) = sess.run([out.name], {spec.inputs[0].name: features, spec.inputs[1].name: crops})
            sides = list(cls_.shape[2:4])
        check_score_side(path, manifest, size, (int(sides[0]), int(sides[1])))


class Backend(Protocol):
    """What a tracker needs from its network: the two halves, the constants, the pixel order.

    :class:`GraphPair` (onnxruntime) is the runtime's backend; the benchmark
    adds a PyTorch one with the same interface to compare trackers end to end.
    """

    params: TrackerParams
    color: str

    def template_features(self, crops: np.ndarray) -> np.ndarray: ...

    def search_maps(self, features: np.ndarray, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass
class GraphPair:
    """The template and search sessions of one export, plus its manifest."""

    manifest: Manifest
    template: ort.InferenceSession
    search: ort.InferenceSession
    precision: str = "fp32"

    @classmethod
    def load(
        cls, onnx_dir: str | os.PathLike, config: SessionConfig | None = None, precision: str = "fp32"
    ) -> "GraphPair":
        onnx_dir = Path(onnx_dir)
        manifest = load_manifest(onnx_dir, precision=precision)
        t_spec, s_spec = manifest.graphs_for(precision)
        if manifest.format_of(precision) != "onnx":
            raise ModelFileError(f"the {precision} variant of {onnx_dir} is stored as {manifest.format_of(precision)}, "
                                 "which onnxruntime cannot run: use --backend openvino")
        options = (config or SessionConfig()).options()
        t = _open(onnx_dir / t_spec.file, t_spec, "template", options, manifest.export_id)
        s = _open(onnx_dir / s_spec.file, s_spec, "search", options, manifest.export_id)
        _check_score_sides(s, onnx_dir / s_spec.file, s_spec, manifest)
        return cls(manifest, t, s, precision)

    @property
    def specs(self) -> tuple[GraphSpec, GraphSpec]:
        return self.manifest.graphs_for(self.precision)

    @property
    def params(self):
        return self.manifest.params

    @property
    def color(self) -> str:
        """Channel order of the pixels the graphs take."""
        return self.manifest.color

    def template_features(self, crops: np.ndarray) -> np.ndarray:
        """(N,127,127,3) uint8 crops -> (N,96,8,8) float32 features."""
        spec = self.specs[0]
        (out,) = self.template.run([spec.outputs[0].name], {spec.inputs[0].name: crops})
        return out

    def search_maps(self, features: np.ndarray, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features (N,96,8,8) + (N,S,S,3) uint8 crops -> cls (N,1,s,s), reg (N,4,s,s)."""
        spec = self.specs[1]
        names = [o.name for o in spec.outputs]
        cls_, reg = self.search.run(names, {spec.inputs[0].name: features, spec.inputs[1].name: crops})
        return cls_, reg


#: The runtimes that can run an export's graphs, and the precisions each offers. A precision other than fp32
#: and bf16 is a variant of the export (its manifest's ``variants.<name>``): ``int8`` (MatMuls int8),
#: ``int8_full`` (convs and MatMuls int8 as QLinear ops; docs/int8.md).
BACKENDS = ("onnxruntime", "openvino")
PRECISIONS = ("fp32", "bf16", "int8", "int8_full")
BACKEND_PRECISIONS = {"onnxruntime": ("fp32", "int8", "int8_full"), "openvino": ("fp32", "bf16", "int8")}
OPENVINO_EXTRA = "pip install 'ettrack[openvino]'"


def load_backend(
    onnx_dir: str | os.PathLike,
    backend: str = "onnxruntime",
    precision: str = "fp32",
    threads: int | None = None,
    session: SessionConfig | None = None,
    verify: bool = True,
    notify: Callable[[str], None] | None = None,
) -> Backend:
    """The one way to open an export by backend and precision names: what ``Tracker(backend=...)`` and the CLIs use.

    ``onnxruntime`` (the base install) runs fp32, int8 and int8_full (:meth:`GraphPair.load`);
    ``openvino`` (``pip install 'ettrack[openvino]'``, imported only here)
    fp32, bf16 and int8 (:meth:`~.openvino_backend.OpenVINOBackend.load`).
    ``threads`` (or ``session.threads``, never two different counts: an
    :class:`InputError`) sets either runtime's thread count; ``session`` the
    rest of onnxruntime's settings (OpenVINO has none of them: a ``session``
    that sets them is refused there). With ``verify``, any combination but
    onnxruntime fp32 (the reference) is checked against it once per export,
    backend, precision, CPU and library versions, and the figures recorded in
    the user's cache, never in the export folder (:mod:`.verification`);
    ``verify=False`` runs nothing. ``notify`` gets that step's one-line
    messages (else they go to stderr). A name that is not offered is an
    :class:`InputError`.
    """
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}: choose from {', '.join(BACKENDS)}")
    if precision not in PRECISIONS:
        raise InputError(f"unknown precision {precision!r}: choose from {', '.join(PRECISIONS)}")
    if precision not in BACKEND_PRECISIONS[backend]:
        others = [b for b in BACKENDS if precision in BACKEND_PRECISIONS[b]]
        where = ", ".join(f"--backend {b}" + (f" ({OPENVINO_EXTRA})" if b == "openvino" else "") for b in others)
        raise InputError(
            f"the {backend} backend has no {precision} precision (it runs {', '.join(BACKEND_PRECISIONS[backend])}): "
            f"{precision} is offered by {where}"
        )
    if session is not None:
        if threads is not None and session.threads is not None and threads != session.threads:
            raise InputError(f"threads={threads} and session=SessionConfig(threads={session.threads}) disagree: "
                             "give the thread count once")
        if threads is None:
            threads = session.threads
        session = replace(session, threads=threads)
        if backend != "onnxruntime" and replace(session, threads=None) != SessionConfig():
            raise InputError(f"session= holds onnxruntime's settings ({session}), which the {backend} backend "
                             "does not have: give it threads= only")
    if backend == "onnxruntime":
        loaded: Backend = GraphPair.load(onnx_dir, session or SessionConfig(threads=threads), precision=precision)
    else:
        from .openvino_backend import OpenVINOBackend

        loaded = OpenVINOBackend.load(onnx_dir, precision=precision, threads=threads)
    if verify:
        # the reference is opened only if the check runs (not for a record that holds)
        ensure_verified(partial(GraphPair.load, onnx_dir, SessionConfig(threads=threads)), loaded, backend, precision,
                        notify=notify)
    return loaded
