"""The OpenVINO backend: the same exported ONNX graphs and manifest, run by OpenVINO's CPU plugin.

Why a second runtime: on CPUs with native bf16 (AMX, AVX512-BF16) OpenVINO's
bf16 kernels run the search graph ~1.9x faster than onnxruntime fp32, closer
to fp32 than our int8 variant (issue 13). It loads the very files
``ettrack-export`` writes (no second export format), with the manifest's
checks (checksums, export id, tensor names), and offers:

* ``fp32``: the fp32 graphs with ``INFERENCE_PRECISION_HINT=f32`` set
  explicitly: on AMX CPUs OpenVINO's *default* is bf16, which would run
  bf16 under an fp32 label;
* ``bf16``: the fp32 graphs with the bf16 hint, only where the CPU has
  AMX-BF16 or AVX512-BF16 (else refused: emulated bf16 is slower and less
  exact than fp32), and checked on the compiled model;
* ``int8``: the export's OpenVINO-native int8 model when it has one
  (``variants.openvino_int8``: the search graph quantized by NNCF for this
  plugin, OpenVINO IR; :mod:`ettrack.export.int8.openvino_int8`), else the
  ``variants.int8`` graphs (onnxruntime's QDQ), both with the f32 hint, so the
  label means "int8 where quantized, fp32 elsewhere", as in onnxruntime. Which
  one runs is :attr:`OpenVINOBackend.variant` (and ``describe()["variant"]``);
  ``int8_variant=`` picks one explicitly.

Shapes: one model compiled per input shape (N, S), cached, beat one
dynamic-shape model in every run of bench/openvino_study.py (search graph,
N=1, S=256, 1 thread, interleaved medians on a loaded 2-core Xeon with AMX:
fp32 98 vs 142 ms, bf16 56 vs 99 ms; S=256 then S=288 back to back, fp32
229 vs 302 ms). A tracker's shapes are fixed at ``init``, so compiles
(~2-4 s each) happen there, the single-target shapes already at load.
The NNCF int8 model keeps N and S dynamic (activations quantized per tensor),
so it is compiled per shape like the ONNX graphs: a MultiTracker's N > 1 and
the small-target S = 288 run the same model, no fallback.

No network: ``import openvino`` imports its model converter, which sends a
usage event (a lookup of www.google-analytics.com, then HTTPS) and writes a client id to
``~/intel`` unless ``OPENVINO_TELEMETRY_OPTOUT=1``; this module sets that
variable before its (lazy) import, so nothing is sent or written (checked
with an audit hook and strace in tests/test_openvino.py). A host program that
imports openvino itself before us must set the variable in its environment.

ISA caps: OpenVINO's CPU plugin runs oneDNN, which reads ``ONEDNN_MAX_CPU_ISA``
(or the older ``DNNL_MAX_CPU_ISA``; case-insensitive, an unknown value is no
cap) from the environment at its first ISA query, i.e. when the plugin loads
in this process; it then generates no kernel above that ISA. The cap is how a
test runs OpenVINO as on an older CPU (``AVX2``: an AMD Zen 3's ISA), and it
changes what bf16 can do without changing what OpenVINO *reports*: under
``AVX2`` the plugin still lists ``BF16`` in ``OPTIMIZATION_CAPABILITIES`` but
fails to compile the graphs with the bf16 hint; under ``AVX512_CORE_VNNI`` it
compiles them and runs bf16 emulated (30x slower than fp32). So bf16 is
refused under any cap below ``AVX512_CORE_BF16`` (:func:`onednn_isa_cap`,
:func:`bf16_refusal`), as on a CPU without native bf16.

openvino is imported only inside :func:`import_openvino`: the runtime imports
without it (``pip install 'ettrack[openvino]'`` adds it).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from ettrack.common.cpu import cpu_model, features_summary, has_native_bf16
from ettrack.common.errors import InputError, ModelFileError
from ettrack.common.params import TrackerParams
from ettrack.common.parity import case_figures, summarise
from ettrack.common.util import optional_import, sha256_file

from .manifest import EXPORT_ID_KEY, GraphSpec, Manifest, check_graph_io, check_score_side, load_manifest

__all__ = ["BF16_ISAS", "INT8_VARIANTS", "ONEDNN_ISAS", "OPENVINO_INT8", "PRECISIONS", "SHAPE_MODES",
           "BackendUnavailableError", "OpenVINOBackend", "bf16_refusal", "compare_backends", "import_openvino",
           "int8_variant_of", "onednn_isa_cap"]

PRECISIONS = ("fp32", "bf16", "int8")
SHAPE_MODES = ("static", "dynamic")
# precision -> (manifest variant whose graphs are loaded, OpenVINO inference precision hint)
_PLAN = {"fp32": ("fp32", "f32"), "bf16": ("fp32", "bf16"), "int8": ("int8", "f32")}
#: The manifest variant of the OpenVINO-native int8 model (NNCF, OpenVINO IR): written by
#: ettrack.export.int8.openvino_int8, preferred by ``precision="int8"`` here.
OPENVINO_INT8 = "openvino_int8"
#: The variants ``precision="int8"`` may run, in the order of preference: OpenVINO's own model, then the QDQ graph.
INT8_VARIANTS = (OPENVINO_INT8, "int8")
# Compiled shapes kept per graph: a MultiTracker uses at most two search shapes between inits.
MAX_COMPILED = 8
TELEMETRY_OPTOUT = "OPENVINO_TELEMETRY_OPTOUT"
INSTALL_HINT = "pip install 'ettrack[openvino]'"
#: The variables oneDNN reads its ISA cap from, the first one set wins (oneDNN's own order).
ISA_CAP_VARS = ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")
#: oneDNN ISA levels with native bf16 dot products (AVX512-BF16, then AVX10.1 and AMX above it).
BF16_ISAS = frozenset({"AVX512_CORE_BF16", "AVX10_1_512", "AVX512_CORE_FP16", "AVX10_1_512_AMX", "AVX512_CORE_AMX",
                       "AVX10_1_512_AMX_FP16", "AVX512_CORE_AMX_FP16"})
#: Every value oneDNN takes for its cap (docs: "CPU Dispatcher Control"); DEFAULT / ALL cap nothing.
ONEDNN_ISAS = frozenset({"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI",
                         *BF16_ISAS, "DEFAULT", "ALL"})


class BackendUnavailableError(InputError):
    """The backend or precision asked for cannot run here (package missing, CPU lacks the instructions)."""


def import_openvino() -> Any:
    """``import openvino`` with its telemetry opted out first; a clear error when it is not installed."""
    os.environ[TELEMETRY_OPTOUT] = "1"  # forced, not defaulted: the runtime sends nothing, whatever the shell says
    return optional_import("openvino", "openvino", "the OpenVINO backend", name="the openvino package",
                           error=BackendUnavailableError)


def onednn_isa_cap(environ: dict[str, str] | None = None) -> str | None:
    """The ISA oneDNN (so OpenVINO's CPU plugin) is capped to in this process's environment, upper case, or None.

    As oneDNN reads it: the first of :data:`ISA_CAP_VARS` that is set, any
    case; an unknown value, ``DEFAULT`` or ``ALL`` caps nothing (checked on
    OpenVINO 2026.5: ``FOO`` compiles bf16 as uncapped, ``avx2`` caps).
    """
    env = os.environ if environ is None else environ
    for var in ISA_CAP_VARS:
        value = env.get(var)
        if value:
            value = value.strip().upper()
            return value if value in ONEDNN_ISAS and value not in ("DEFAULT", "ALL") else None
    return None


def one_line(exc: BaseException) -> str:
    """OpenVINO's multi-line exception text reduced to what it says (its source locations dropped)."""
    noise = ("Exception from src/", "Check '", "FrontEnd API failed with")
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    kept = [ln for ln in lines if not ln.startswith(noise)]
    text = " ".join(kept or lines[-1:]) or type(exc).__name__
    return text[:300]


def int8_variant_of(manifest: Manifest, asked: str | None = None) -> str:
    """The manifest variant ``precision="int8"`` runs: ``asked`` (one of :data:`INT8_VARIANTS`) if given, else the
    first of them the export has (``ettrack-export --int8`` names the error when it has none)."""
    if asked is not None:
        if asked not in INT8_VARIANTS:
            raise InputError(f"unknown int8 variant {asked!r}: choose from {', '.join(INT8_VARIANTS)}")
        return asked
    return next((v for v in INT8_VARIANTS if v in manifest.variants), "int8")


class _Graph:
    """One ONNX graph read once, compiled per input shape (or once, dynamic) with one infer request each."""

    def __init__(self, core: Any, model: Any, role: str, path: Path, config: dict[str, Any], mode: str,
                 check: Any = None) -> None:
        self.core, self.model, self.role, self.path, self.config, self.mode = core, model, role, path, config, mode
        self.check = check  # called with (input shapes, compiled model) for every static shape compiled
        self.input_names = [p.get_any_name() for p in model.inputs]
        self.output_names = [p.get_any_name() for p in model.outputs]
        self._compiled: OrderedDict[tuple, tuple[Any, Any]] = OrderedDict()

    def compiled(self, shapes: tuple[tuple[int, ...], ...]) -> tuple[Any, Any]:
        """(compiled model, infer request) for these input shapes; compiles on the first call for a shape."""
        key = shapes if self.mode == "static" else ()
        hit = self._compiled.get(key)
        if hit is not None:
            self._compiled.move_to_end(key)
            return hit
        model = self.model
        if self.mode == "static":
            model = self.model.clone()
            model.reshape(dict(zip(self.input_names, [list(s) for s in shapes], strict=True)))
        try:
            compiled = self.core.compile_model(model, "CPU", self.config)
        except Exception as e:  # OpenVINO raises RuntimeError and its own types
            raise ModelFileError(f"OpenVINO cannot compile the {self.role} graph {self.path}: {one_line(e)}") from None
        if self.mode == "static" and self.check is not None:
            self.check(shapes, compiled)
        hit = (compiled, compiled.create_infer_request())
        self._compiled[key] = hit
        if len(self._compiled) > MAX_COMPILED:
            self._compiled.popitem(last=False)
        return hit

    def run(self, inputs: list[np.ndarray]) -> list[np.ndarray]:
        _, request = self.compiled(tuple(a.shape for a in inputs))
        request.infer(dict(zip(self.input_names, inputs, strict=True)))
        # The request's output buffers are reused by its next call: hand out copies.
        return [np.array(request.get_tensor(name).data, dtype=np.float32, copy=True) for name in self.output_names]

    @property
    def compiled_shapes(self) -> list[tuple]:
        return list(self._compiled)


def _read(core: Any, frontend: Any, path: Path, spec: GraphSpec, role: str, export_id: str,
          weights: dict[str, Any] | None = None) -> Any:
    """Read one graph and hold it to the manifest, as the onnxruntime backend does.

    An ONNX file goes through the ONNX frontend; an OpenVINO IR (``.xml``,
    the NNCF int8 model) through ``Core.read_model`` with its ``.bin``, whose
    checksum (``weights``: the spec's ``{"file", "sha256"}``) is checked first:
    the manifest's sha256 covers the ``.xml`` only.
    """
    try:
        if path.suffix == ".xml":
            if not weights or "file" not in weights or "sha256" not in weights:
                raise ModelFileError(f"{role} graph {path}: the manifest names no weights file (.bin) for this IR")
            bin_path = path.parent / weights["file"]
            if not bin_path.is_file():
                raise ModelFileError(f"{role} graph weights missing: {bin_path}")
            if sha256_file(bin_path) != weights["sha256"]:
                raise ModelFileError(f"{role} graph weights {bin_path} do not match the manifest (sha256 differs): "
                                     "the file was changed or comes from another build")
            model = core.read_model(str(path), str(bin_path))
        else:
            model = frontend.convert(frontend.load(str(path)))
    except ModelFileError:
        raise
    except Exception as e:  # OpenVINO's own exception types (GeneralFailure, OpConversionFailure, ...)
        raise ModelFileError(f"OpenVINO cannot load {role} graph {path}: {one_line(e)}") from None
    key = ["framework", EXPORT_ID_KEY]
    found_id = model.get_rt_info(key).astype(str) if model.has_rt_info(key) else None
    if found_id != export_id:
        raise ModelFileError(
            f"{role} graph {path} belongs to export {found_id!r}, the manifest to {export_id!r}: "
            "template and search graphs must come from the same ettrack-export run"
        )
    check_graph_io(role, path, [_port(p) for p in model.inputs], [_port(p) for p in model.outputs], spec)
    return model


def _port(port: Any) -> tuple[str, str, list[int | None]]:
    """(name, dtype, shape) of an OpenVINO model port, a dynamic dimension as None (OpenVINO keeps no names)."""
    dims = [d.get_length() if d.is_static else None for d in port.get_partial_shape()]
    return port.get_any_name(), port.get_element_type().get_type_name(), dims


def bf16_refusal(native: bool | None, capabilities: set[str], model: str, isa_cap: str | None = None) -> str | None:
    """Why bf16 must be refused here, or None: the CPU must compute it natively (its flags say so, or cannot
    be read), oneDNN must not be capped below it (``isa_cap``, :func:`onednn_isa_cap`: the plugin's
    capability list does not follow the cap) and OpenVINO's CPU plugin must list it (``OPTIMIZATION_CAPABILITIES``)."""
    if native is False:
        return (f"--precision bf16 needs a CPU with native bf16 (AMX-BF16 or AVX512-BF16); this {model} has "
                "neither, and emulated bf16 would be slower and less exact than fp32: use fp32 (or int8)")
    if isa_cap is not None and isa_cap not in BF16_ISAS:
        return (f"--precision bf16 needs native bf16, and OpenVINO's oneDNN is capped to {isa_cap} here "
                f"({'/'.join(ISA_CAP_VARS)}), below AVX512_CORE_BF16: under the cap bf16 fails to compile or runs "
                "emulated; use fp32 (or int8), or lift the cap")
    if "BF16" not in capabilities:
        why = "lists no CPU flags and" if native is None else "has AMX-BF16/AVX512-BF16 but"
        return (f"--precision bf16: this CPU ({model}) {why} OpenVINO's CPU plugin reports no BF16 capability "
                f"({', '.join(sorted(capabilities)) or 'none'}): use fp32")
    return None


class OpenVINOBackend:
    """The runtime's backend interface (``params``, ``color``, ``template_features``, ``search_maps``) on OpenVINO.

    Build it with :meth:`load`; give it to ``Tracker(backend=...)`` /
    ``MultiTracker(backend=...)``.
    """

    name = "openvino"

    def __init__(self, manifest: Manifest, template: _Graph, search: _Graph, precision: str,
                 threads: int | None, versions: dict[str, str], variant: str | None = None) -> None:
        self.manifest, self.template, self.search = manifest, template, search
        self.precision, self.threads, self.versions = precision, threads, versions
        #: the manifest variant whose graphs run (``fp32`` for fp32 and bf16; for int8 :func:`int8_variant_of`)
        self.variant = variant or _PLAN[precision][0]

    @classmethod
    def load(cls, onnx_dir: str | os.PathLike, precision: str = "fp32", threads: int | None = None,
             shapes: str = "static", pin_threads: bool = False, int8_variant: str | None = None) -> OpenVINOBackend:
        """Read and compile an ``ettrack-export`` folder's graphs of ``precision``.

        ``threads=None`` lets OpenVINO pick. ``shapes`` is ``"static"`` (a
        model compiled per input shape, the faster; see the module docstring)
        or ``"dynamic"`` (one model, any shape). ``pin_threads`` pins the
        worker threads to cores (OpenVINO's default; off here: no gain measured,
        103 vs 98 ms, and onnxruntime does not pin either). ``int8_variant``
        (int8 only): ``"openvino_int8"`` (NNCF's model) or ``"int8"`` (the QDQ
        graph); default the NNCF model where the export has it
        (:func:`int8_variant_of`).
        """
        if precision not in PRECISIONS:
            raise InputError(f"unknown precision {precision!r} for the OpenVINO backend: choose from {', '.join(PRECISIONS)}")
        if shapes not in SHAPE_MODES:
            raise InputError(f"unknown shape mode {shapes!r}: choose from {', '.join(SHAPE_MODES)}")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise InputError(f"threads must be a whole number >= 1, got {threads!r}")
        if int8_variant is not None and precision != "int8":
            raise InputError(f"int8_variant={int8_variant!r} is for precision int8, not {precision}")
        variant, hint = _PLAN[precision]
        onnx_dir = Path(onnx_dir)
        if precision == "int8":
            variant = int8_variant_of(load_manifest(onnx_dir, verify_files=False), int8_variant)
        manifest = load_manifest(onnx_dir, precision=variant)
        t_spec, s_spec = manifest.graphs_for(variant)
        ov = import_openvino()
        from openvino.frontend import FrontEndManager

        core = ov.Core()
        isa_cap = onednn_isa_cap()
        if precision == "bf16":
            reason = bf16_refusal(has_native_bf16(), set(core.get_property("CPU", "OPTIMIZATION_CAPABILITIES")),
                                  cpu_model(), isa_cap)
            if reason:
                raise BackendUnavailableError(reason)
        config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": hint, "PERFORMANCE_HINT": "LATENCY",
                                  "NUM_STREAMS": 1, "ENABLE_CPU_PINNING": bool(pin_threads)}
        if threads is not None:
            config["INFERENCE_NUM_THREADS"] = threads
        frontend = FrontEndManager().load_by_framework("onnx")
        raw_variant = manifest.raw.get("variants", {}).get(variant, {}) if variant != "fp32" else {}
        graphs = [
            _Graph(core, _read(core, frontend, onnx_dir / spec.file, spec, role, manifest.export_id,
                               (raw_variant.get(role) or {}).get("weights")),
                   role, onnx_dir / spec.file, config, shapes)
            for role, spec in (("template", t_spec), ("search", s_spec))
        ]
        search_path = onnx_dir / s_spec.file

        def score_map(shapes: tuple[tuple[int, ...], ...], compiled: Any) -> None:
            # the score map of every search shape compiled is held to the tracker's grid (free: the shape is static)
            dims = compiled.outputs[0].get_partial_shape()
            check_score_side(search_path, manifest, shapes[1][1], (dims[2].get_length(), dims[3].get_length()))

        graphs[1].check = score_map
        versions = {"openvino": ov.get_version(), "cpu": features_summary(), "onednn_max_cpu_isa": isa_cap}
        backend = cls(manifest, graphs[0], graphs[1], precision, threads, versions, variant)
        backend._warm_up()
        return backend

    def _warm_up(self) -> None:
        """Compile the single-target shapes now (a load error shows here, not mid-clip) and check the precision."""
        p = self.manifest
        self.template.compiled(((1, p.template_size, p.template_size, 3),))
        compiled, _ = self.search.compiled(((1, *self._feature_shape), (1, p.params.search_size, p.params.search_size, 3)))
        got = compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()
        want = _PLAN[self.precision][1]
        if got != want:
            raise BackendUnavailableError(
                f"OpenVINO compiled the {self.precision} graphs with {got} arithmetic, not {want}: refusing to run "
                f"them under the {self.precision} label on this CPU ({cpu_model()})"
            )

    @property
    def _feature_shape(self) -> tuple[int, ...]:
        return tuple(int(d) for d in self.manifest.template.outputs[0].shape[1:])

    @property
    def params(self) -> TrackerParams:
        return self.manifest.params

    @property
    def color(self) -> str:
        """Channel order of the pixels the graphs take."""
        return self.manifest.color

    def describe(self) -> dict[str, Any]:
        """What a report or manifest records of this backend: name, precision, the variant run, threads, versions,
        CPU."""
        return {"backend": self.name, "precision": self.precision, "variant": self.variant, "threads": self.threads,
                "shapes": self.search.mode, **self.versions}

    def _crops(self, crops: Any, sides: tuple[int, ...], what: str) -> np.ndarray:
        if not isinstance(crops, np.ndarray) or crops.dtype != np.uint8 or crops.ndim != 4 or crops.shape[0] < 1 \
                or crops.shape[3] != 3 or crops.shape[1] != crops.shape[2] or crops.shape[1] not in sides:
            got = f"{crops.dtype} {crops.shape}" if isinstance(crops, np.ndarray) else type(crops).__name__
            want = " or ".join(f"(N,{s},{s},3)" for s in sides)
            raise InputError(f"{what} crops must be uint8 {want} with N >= 1, got {got}")
        return np.ascontiguousarray(crops)

    def template_features(self, crops: np.ndarray) -> np.ndarray:
        """(N,127,127,3) uint8 crops -> (N,96,8,8) float32 features."""
        crops = self._crops(crops, (self.manifest.template_size,), "template")
        (features,) = self.template.run([crops])
        return features

    def search_maps(self, features: np.ndarray, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features (N,96,8,8) + (N,S,S,3) uint8 crops -> cls (N,1,s,s), reg (N,4,s,s)."""
        crops = self._crops(crops, self.manifest.search_sizes, "search")
        want = (crops.shape[0], *self._feature_shape)
        if not isinstance(features, np.ndarray) or features.dtype != np.float32 or features.shape != want:
            got = f"{features.dtype} {features.shape}" if isinstance(features, np.ndarray) else type(features).__name__
            raise InputError(f"template features must be float32 {want} (one per search crop), got {got}")
        cls_, reg = self.search.run([np.ascontiguousarray(features), crops])
        return cls_, reg


def compare_backends(reference: Any, candidate: Any, templates: np.ndarray,
                     searches: dict[int, np.ndarray], stride: int) -> dict[str, Any]:
    """Max abs differences of ``candidate`` vs ``reference`` on the same crops, in the network's units.

    ``templates`` (N,127,127,3) and ``searches`` {S: (N,S,S,3)}: the search
    calls take the *reference's* features, so each figure is that graph's own
    difference. The figures are :mod:`ettrack.common.parity`'s (the one
    comparison: template features, cls logits, reg / stride; reg is also
    given in search px), in the record format the manifest and the cache keep
    (``max_abs``, ``units``, ``cases``).
    """
    zf_ref = reference.template_features(templates)
    zf = candidate.template_features(templates)
    cases = []
    for size, crops in sorted(searches.items()):
        cls_ref, reg_ref = reference.search_maps(zf_ref, crops)
        cls_, reg = candidate.search_maps(zf_ref, crops)
        cases.append(case_figures({"template_features": zf_ref, "cls": cls_ref, "reg": reg_ref},
                                  {"template_features": zf, "cls": cls_, "reg": reg},
                                  batch=int(crops.shape[0]), search_size=int(size)))
    return summarise(cases, stride)
