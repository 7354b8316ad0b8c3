"""The OpenVINO backend (issue 13): parity with onnxruntime, tracking, bf16, int8, no network, error paths.

Parity is on real crops: those the onnxruntime tracker feeds its network on
the bundled clip (recorded at both search sizes), stacked to N=1 and N=3; and
at the lowest ISA OpenVINO can be capped to here (``ONEDNN_MAX_CPU_ISA=AVX2``,
an AMD Zen 3's vector ISA), in a child process since oneDNN reads the cap once
per process. Skips cleanly where openvino is not installed
(``pip install 'ettrack[openvino]'``), except the tests of what happens without it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ettrack.common import cpu
from ettrack.common.errors import InputError, ModelFileError
from ettrack.common.geometry import iou
from ettrack.common.parity import FP32_BOUND
from ettrack.runtime.boxes import read_ground_truth
from ettrack.runtime.loop import read_image_files, track_clip
from ettrack.runtime.openvino_backend import (
    INSTALL_HINT,
    BackendUnavailableError,
    OpenVINOBackend,
    bf16_refusal,
    compare_backends,
    onednn_isa_cap,
)
from ettrack.runtime.session import GraphPair, SessionConfig
from ettrack.runtime.tracker import Tracker

from .conftest import export_copy
from .cpus import CPU_KINDS

# The export's bound (manifest "parity.tolerance"), derived in ettrack.common.parity: features, cls logits, reg / 16.
BOUND = FP32_BOUND
# Box-for-box agreement of two fp32 trackers, as the fp32 rows of the bench hold them.
FP32_IOU = 0.99
PARITY_FRAMES = 12
HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
needs_openvino = pytest.mark.skipif(not HAS_OPENVINO, reason=f"openvino not installed ({INSTALL_HINT})")


def _frames(clip: Path) -> list[np.ndarray]:
    return list(read_image_files(sorted((clip / "img").glob("*.jpg"))))


@pytest.fixture(scope="module")
def clip(bundled_clip):
    return _frames(bundled_clip), read_ground_truth(bundled_clip / "groundtruth_rect.txt")


@pytest.fixture(scope="module")
def reference(demo_export) -> GraphPair:
    return GraphPair.load(demo_export, SessionConfig(threads=1))


@pytest.fixture(scope="module")
def real_crops(reference, clip):
    """Three template crops (inits at frames 0, 20, 40) and, per search size, three search crops of one run."""
    from ettrack.export.recording import RecordingBackend

    frames, gt = clip
    templates = []
    for start in (0, 20, 40):
        rec = RecordingBackend(reference)
        track_clip(Tracker(backend=rec), frames[start:start + 2], [gt[start]])
        templates.append(rec.templates[0])
    searches = {}
    for size in (256, 288):
        rec = RecordingBackend(reference, force_size=size)
        track_clip(Tracker(backend=rec), frames[:PARITY_FRAMES], [gt[0]])
        picked = [rec.searches[i][1] for i in (0, PARITY_FRAMES // 2, PARITY_FRAMES - 2)]
        assert all(c.shape == (size, size, 3) for c in picked)
        searches[size] = np.stack(picked)
    return np.stack(templates), searches


@pytest.fixture(scope="module")
def ov_fp32(demo_export):
    # never pytest.importorskip("openvino"): a plain `import openvino` sends its telemetry (see the backend)
    if not HAS_OPENVINO:
        pytest.skip(f"openvino not installed ({INSTALL_HINT})")
    return OpenVINOBackend.load(demo_export, precision="fp32", threads=1)


@pytest.fixture(scope="module")
def fp32_track(demo_export, bundled_clip, clip):
    """The onnxruntime fp32 tracker on the bundled clip: the reference every OpenVINO tracker is held to."""
    frames, gt = clip
    return track_clip(Tracker.from_export(demo_export, threads=1), frames, [gt[0]]).first_target


def _parity(reference, candidate, real_crops, n):
    templates, searches = real_crops
    return compare_backends(reference, candidate, templates[:n], {s: c[:n] for s, c in searches.items()}, stride=16)


@needs_openvino
@pytest.mark.parametrize("n", [1, 3])
def test_fp32_matches_onnxruntime_within_the_export_bound(reference, ov_fp32, real_crops, n):
    figures = _parity(reference, ov_fp32, real_crops, n)
    assert {(c["batch"], c["search_size"]) for c in figures["cases"]} == {(n, 256), (n, 288)}
    assert figures["max_abs"] <= BOUND, figures
    # compiled once per shape and kept
    assert ((n, 96, 8, 8), (n, 288, 288, 3)) in ov_fp32.search.compiled_shapes


@needs_openvino
def test_dynamic_shapes_compute_the_same(demo_export, reference, real_crops):
    dyn = OpenVINOBackend.load(demo_export, precision="fp32", threads=1, shapes="dynamic")
    assert _parity(reference, dyn, real_crops, 3)["max_abs"] <= BOUND
    assert dyn.search.compiled_shapes == [()]


@needs_openvino
def test_tracker_on_openvino_matches_onnxruntime_box_for_box(ov_fp32, clip, fp32_track):
    frames, gt = clip
    boxes = track_clip(Tracker(backend=ov_fp32), frames, [gt[0]]).first_target
    overlap = iou(boxes, fp32_track)
    assert overlap.min() >= FP32_IOU, (overlap.argmin(), overlap.min())


@needs_openvino
def test_bf16_reports_differences_and_tracks(demo_export, reference, real_crops, clip, fp32_track):
    if not cpu.has_native_bf16():
        pytest.skip(f"no native bf16 on this CPU ({cpu.features_summary()})")
    b = OpenVINOBackend.load(demo_export, precision="bf16", threads=1)
    assert b.describe()["precision"] == "bf16"
    figures = _parity(reference, b, real_crops, 3)
    print("bf16 vs onnxruntime fp32:", json.dumps(figures["cases"]))
    # bf16 keeps 8 bits of mantissa: a difference shows (it is not fp32 under another label), a small one
    assert BOUND < figures["max_abs"] < 0.5
    frames, gt = clip
    boxes = track_clip(Tracker(backend=b), frames, [gt[0]]).first_target
    overlap = iou(boxes, fp32_track)
    print(f"bf16 tracker vs fp32: mean IoU {overlap.mean():.3f}, min {overlap.min():.3f}")
    assert np.isfinite(boxes).all() and overlap.mean() > 0.5


def test_bf16_refused_without_native_support():
    no_bf16 = bf16_refusal(False, {"FP32", "INT8", "BF16"}, "AMD EPYC 7B13")
    assert "AMX-BF16 or AVX512-BF16" in no_bf16 and "AMD EPYC 7B13" in no_bf16 and "\n" not in no_bf16
    assert "no BF16 capability" in bf16_refusal(True, {"FP32", "INT8"}, "some Xeon")
    assert bf16_refusal(None, {"FP32"}, "?") is not None
    assert bf16_refusal(True, {"FP32", "BF16"}, "Xeon") is None
    # under a oneDNN cap below AVX512_CORE_BF16 OpenVINO still lists BF16, yet cannot run it natively
    capped = bf16_refusal(True, {"FP32", "BF16"}, "Xeon", "AVX2")
    assert "capped to AVX2" in capped and "ONEDNN_MAX_CPU_ISA" in capped and "\n" not in capped
    assert bf16_refusal(True, {"FP32", "BF16"}, "Xeon", "AVX512_CORE_VNNI") is not None  # emulated there: 30x slower
    assert bf16_refusal(True, {"FP32", "BF16"}, "Xeon", "AVX512_CORE_BF16") is None
    assert bf16_refusal(True, {"FP32", "BF16"}, "Xeon", "AVX512_CORE_AMX") is None


def test_the_isa_cap_is_read_as_onednn_reads_it():
    assert onednn_isa_cap({}) is None
    assert onednn_isa_cap({"ONEDNN_MAX_CPU_ISA": "avx2"}) == "AVX2"  # any case
    assert onednn_isa_cap({"DNNL_MAX_CPU_ISA": "AVX512_CORE_VNNI"}) == "AVX512_CORE_VNNI"  # the older name
    assert onednn_isa_cap({"ONEDNN_MAX_CPU_ISA": "AVX512_CORE_AMX", "DNNL_MAX_CPU_ISA": "AVX2"}) == "AVX512_CORE_AMX"
    for uncapped in ("DEFAULT", "all", "FOO"):  # an unknown value caps nothing in oneDNN either
        assert onednn_isa_cap({"ONEDNN_MAX_CPU_ISA": uncapped}) is None


def test_cpu_flags_are_read_from_cpuinfo_text():
    text = "processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu avx2 avx512f\n\nprocessor\t: 1\nflags\t: x\n"
    fields = cpu._cpuinfo_fields(text)
    assert fields["model name"] == "AMD EPYC 7B13" and fields["flags"] == "fpu avx2 avx512f"
    summary = cpu.features_summary()
    assert summary.startswith(cpu.cpu_model()) and ("native bf16" in summary or "unknown" in summary)


# ---- at the lowest ISA: oneDNN capped to AVX2 (what an AMD Zen 3 has), in a child process ----

_CAPPED = textwrap.dedent("""
    import json, os, sys
    import numpy as np
    from ettrack.common.geometry import iou
    from ettrack.runtime import verification
    from ettrack.runtime.boxes import read_ground_truth
    from ettrack.runtime.loop import read_image_files, track_clip
    from ettrack.runtime.openvino_backend import BackendUnavailableError, OpenVINOBackend, compare_backends
    from ettrack.runtime.session import GraphPair, SessionConfig, load_backend
    from ettrack.runtime.tracker import Tracker
    export, crops, clip = sys.argv[1], np.load(sys.argv[2]), sys.argv[3]
    ref = GraphPair.load(export, SessionConfig(threads=1))
    ov = OpenVINOBackend.load(export, precision="fp32", threads=1)
    searches = {int(k[1:]): crops[k] for k in crops.files if k.startswith("s")}
    real = [compare_backends(ref, ov, crops["z"][:n], {s: c[:n] for s, c in searches.items()}, 16) for n in (1, 3)]
    m = ov.manifest
    export_crops = [compare_backends(ref, ov, z, s, 16) for z, s in verification.verification_crops((1, 3), (256, 288))]
    frames = list(read_image_files(sorted(__import__("pathlib").Path(clip, "img").glob("*.jpg"))))
    gt = read_ground_truth(clip + "/groundtruth_rect.txt")
    a = track_clip(Tracker(backend=ref), frames, [gt[0]]).first_target
    b = track_clip(Tracker(backend=ov), frames, [gt[0]]).first_target
    def bf16_refusal_here():
        try:
            load_backend(export, "openvino", "bf16", threads=1, verify=False)
            return None
        except BackendUnavailableError as e:
            return str(e)
    bf16 = bf16_refusal_here()
    # both CPU kinds' answers under the cap, their cpuinfo injected (tests/cpus.py), whichever CPU this is
    from ettrack.common import cpu
    injected = {}
    for kind, path in zip(sys.argv[5::2], sys.argv[4::2]):
        os.environ[cpu.CPUINFO_VAR] = path
        cpu._fields.cache_clear()
        injected[kind] = bf16_refusal_here()
    os.environ.pop(cpu.CPUINFO_VAR, None)
    cpu._fields.cache_clear()
    import openvino
    core = openvino.Core()
    caps = core.get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    # proof that oneDNN took the cap in this process: with native bf16 uncapped, the bf16 hint compiles; under AVX2
    # OpenVINO cannot compile it (straight through OpenVINO, not through the runtime's refusal)
    model = core.read_model(export + "/template.onnx")
    model.reshape({"template": [1, 127, 127, 3]})
    try:
        core.compile_model(model, "CPU", {"INFERENCE_PRECISION_HINT": "bf16"})
        bf16_compiles = True
    except Exception:
        bf16_compiles = False
    print(json.dumps({"real": real, "export_crops": export_crops, "iou_min": float(iou(b, a).min()), "bf16": bf16, "injected": injected,
                      "capabilities": list(caps), "cap": verification.environment("openvino", ov)["onednn_max_cpu_isa"],
                      "bf16_compiles": bf16_compiles, "versions": ov.versions}))
""")


@needs_openvino
@pytest.mark.slow
def test_fp32_parity_at_the_lowest_isa(demo_export, reference, ov_fp32, real_crops, bundled_clip, tmp_path):
    """OpenVINO fp32 with oneDNN capped to AVX2 vs onnxruntime fp32 (MLAS, not capped by it): within the fp32
    bound (common.parity.FP32_BOUND, whose derivation covers other kernels' summation orders), box for box on the
    bundled clip; bf16 refused under the cap. The uncapped figures on the same crops are printed beside."""
    templates, searches = real_crops
    crops = tmp_path / "crops.npz"
    np.savez(crops, z=templates, **{f"s{s}": c for s, c in searches.items()})
    env = {**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"}
    kinds = []
    for kind in CPU_KINDS:
        (tmp_path / kind.name).write_text(kind.cpuinfo())
        kinds += [str(tmp_path / kind.name), kind.name]
    env.pop(cpu.CPUINFO_VAR, None)  # the child's first answer is the real CPU's
    done = subprocess.run([sys.executable, "-c", _CAPPED, str(demo_export), str(crops), str(bundled_clip), *kinds],
                          capture_output=True, text=True, env=env, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    capped = json.loads(done.stdout.splitlines()[-1])
    uncapped = [_parity(reference, ov_fp32, real_crops, n) for n in (1, 3)]
    print("OpenVINO fp32 vs onnxruntime fp32, max abs (network units), real crops N=1/N=3: uncapped",
          [f["max_abs"] for f in uncapped], "capped to AVX2", [f["max_abs"] for f in capped["real"]],
          "; export crops capped", [f["max_abs"] for f in capped["export_crops"]])
    print("capped cases:", json.dumps(capped["real"][1]["cases"]))
    print("capabilities under the cap:", capped["capabilities"], "versions:", capped["versions"])
    assert capped["cap"] == "AVX2"
    if cpu.has_native_bf16():  # the cap was honoured: what compiles uncapped here does not under it
        assert capped["bf16_compiles"] is False
    for figures in capped["real"] + capped["export_crops"]:
        assert figures["max_abs"] <= FP32_BOUND, figures
    assert capped["iou_min"] >= FP32_IOU, capped["iou_min"]
    # bf16 refused under the cap, for the reason that holds on this CPU: the cap where it has native bf16, else the
    # CPU itself (an AMD Zen 3 has none, and that refusal comes first); both answers through the injected kinds
    native = cpu.has_native_bf16()
    assert capped["bf16"] is not None and "\n" not in capped["bf16"], capped["bf16"]
    assert ("capped to AVX2" if native else "has neither") in capped["bf16"], (native, capped["bf16"])
    for kind in CPU_KINDS:
        refusal = capped["injected"][kind.name]
        assert refusal is not None, kind.name
        assert ("capped to AVX2" if kind.native_bf16 else "has neither") in refusal, (kind.name, refusal)


# ---- int8 (QDQ variant of an ettrack-export --int8 run) ----


@needs_openvino
@pytest.mark.slow
def test_int8_qdq_graph_runs_and_tracks(demo_int8_export, real_crops, clip):
    int8_export = demo_int8_export
    ref = GraphPair.load(int8_export, SessionConfig(threads=1))
    ort_int8 = GraphPair.load(int8_export, SessionConfig(threads=1), precision="int8")
    b = OpenVINOBackend.load(int8_export, precision="int8", threads=1)
    vs_fp32 = _parity(ref, b, real_crops, 3)
    vs_ort_int8 = _parity(ort_int8, b, real_crops, 3)
    print("OpenVINO int8 vs onnxruntime fp32:", json.dumps(vs_fp32["cases"]))
    print("OpenVINO int8 vs onnxruntime int8:", json.dumps(vs_ort_int8["cases"]))
    # the template graph of the int8 variant is the fp32 one: held to the fp32 bound
    assert all(c["template_features_max_abs"] <= BOUND for c in vs_fp32["cases"])
    assert BOUND < vs_fp32["max_abs"] < 1.0
    frames, gt = clip
    fp32 = track_clip(Tracker(backend=ref), frames, [gt[0]]).first_target
    boxes = track_clip(Tracker(backend=b), frames, [gt[0]]).first_target
    overlap = iou(boxes, fp32)
    print(f"OpenVINO int8 tracker vs fp32: mean IoU {overlap.mean():.3f}, min {overlap.min():.3f}")
    assert np.isfinite(boxes).all() and overlap.mean() > 0.5


# ---- error paths ----

def test_openvino_missing_names_the_extra(demo_export, monkeypatch):
    monkeypatch.setitem(sys.modules, "openvino", None)  # what `import openvino` meets when it is not installed
    with pytest.raises(BackendUnavailableError) as e:
        OpenVINOBackend.load(demo_export)
    assert INSTALL_HINT in str(e.value) and "\n" not in str(e.value) and e.value.exit_code == 2


@pytest.mark.parametrize("kwargs, match", [
    ({"precision": "fp16"}, "unknown precision 'fp16'"),
    ({"threads": 0}, "threads must be"),
    ({"shapes": "auto"}, "unknown shape mode"),
])
def test_bad_arguments_are_input_errors(demo_export, kwargs, match):
    with pytest.raises(InputError, match=match):
        OpenVINOBackend.load(demo_export, **kwargs)


def test_int8_without_the_variant_says_how_to_make_it(demo_export):
    with pytest.raises(ModelFileError, match="--int8"):
        OpenVINOBackend.load(demo_export, precision="int8")


def _copy_with(demo_export: Path, dest: Path, role: str, data: bytes) -> Path:
    """A copy of the export whose ``role`` graph is ``data``, the manifest's checksum updated to match."""
    from ettrack.common.util import sha256_file

    export_copy(demo_export, dest)
    raw = json.loads((dest / "manifest.json").read_text())
    path = dest / raw["graphs"][role]["file"]
    path.unlink()  # a hard link to the session's graph: replaced, never written through
    path.write_bytes(data)
    raw["graphs"][role]["sha256"] = sha256_file(path)
    (dest / "manifest.json").write_text(json.dumps(raw))
    return dest


@needs_openvino
def test_export_openvino_cannot_load_is_one_line(demo_export, tmp_path):
    broken = _copy_with(demo_export, tmp_path / "broken", "search", (demo_export / "search.onnx").read_bytes()[:100000])
    with pytest.raises(ModelFileError) as e:
        OpenVINOBackend.load(broken)
    msg = str(e.value)
    assert msg.startswith("OpenVINO cannot load search graph") and "\n" not in msg and "src/" not in msg, msg


@needs_openvino
def test_graph_of_another_export_is_refused(demo_export, tmp_path):
    onnx = pytest.importorskip("onnx")
    model = onnx.load(str(demo_export / "template.onnx"))
    for p in model.metadata_props:
        if p.key == "ettrack.export_id":
            p.value = "another-export"
    other = _copy_with(demo_export, tmp_path / "other", "template", model.SerializeToString())
    with pytest.raises(ModelFileError, match="belongs to export 'another-export'"):
        OpenVINOBackend.load(other)


@needs_openvino
def test_bad_crops_are_input_errors(ov_fp32):
    with pytest.raises(InputError, match="uint8"):
        ov_fp32.template_features(np.zeros((1, 127, 127, 3), np.float32))
    with pytest.raises(InputError, match=r"\(N,256,256,3\) or \(N,288,288,3\)"):
        ov_fp32.search_maps(np.zeros((1, 96, 8, 8), np.float32), np.zeros((1, 200, 200, 3), np.uint8))
    with pytest.raises(InputError, match="one per search crop"):
        ov_fp32.search_maps(np.zeros((2, 96, 8, 8), np.float32), np.zeros((1, 256, 256, 3), np.uint8))


# ---- no network, no telemetry ----
# Every child below runs with a fresh HOME and, where `unshare --net` works, in a network namespace of its own,
# so that even a regression cannot reach the network from a test. Besides OpenVINO's, onnxruntime 1.32 has a
# telemetry of its own (1DS: a lookup of mobile.events.data.microsoft.com ~9 s after import, a device id under
# ~/.cache/Microsoft) that only ORT_DISABLE_TELEMETRY=1 set before the import stops: the OpenVINO tests set it
# to look at OpenVINO alone, the last test holds the runtime as a whole to it.

_WATCH = textwrap.dedent("""
    import os, sys
    events = []
    sys.addaudithook(lambda ev, args: events.append(f"{ev} {args!r}"[:200]) if ev.startswith("socket.") else None)
    {body}
    print("SOCKET_EVENTS", len(events))
    for e in events: print(e)
""")
TELEMETRY_VARS = ("OPENVINO_TELEMETRY_OPTOUT", "ORT_DISABLE_TELEMETRY", "CI")


def _isolation() -> list[str]:
    ok = shutil.which("unshare") and subprocess.run(["unshare", "--net", "true"], capture_output=True).returncode == 0
    return ["unshare", "--net"] if ok else []


def _strace(log: Path) -> list[str]:
    if not shutil.which("strace") or subprocess.run(["strace", "-o", "/dev/null", "true"],
                                                    capture_output=True).returncode != 0:
        pytest.skip("strace not available (or ptrace not permitted)")
    return ["strace", "-f", "-qq", "-e", "trace=socket,connect", "-o", str(log)]


def _watched(body: str, home: Path, prefix: list[str] | None = None,
             env_extra: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """Run ``body`` in a fresh interpreter with HOME=``home``, no telemetry opt-out but ``env_extra``, sockets
    audited (Python level), isolated from the network where possible."""
    env = {k: v for k, v in os.environ.items() if k not in TELEMETRY_VARS}
    env.update({"HOME": str(home), **(env_extra or {})})
    code = _WATCH.replace("{body}", textwrap.dedent(body))
    return subprocess.run([*_isolation(), *(prefix or []), sys.executable, "-c", code], capture_output=True,
                          text=True, env=env, timeout=600)


def test_socket_watch_sees_a_lookup(tmp_path):
    """The watch below would see a network call: a name lookup made on purpose is reported."""
    done = _watched("import socket; socket.getaddrinfo('localhost', 80)", tmp_path)
    assert "SOCKET_EVENTS 1" in done.stdout and "socket.getaddrinfo" in done.stdout, done.stdout + done.stderr


_INFER = """
    import time
    import numpy as np
    from ettrack.runtime.openvino_backend import OpenVINOBackend
    b = OpenVINOBackend.load({export!r}, threads=1)
    z = b.template_features(np.zeros((1, 127, 127, 3), np.uint8))
    cls_, reg = b.search_maps(z, np.zeros((1, 256, 256, 3), np.uint8))
    assert np.isfinite(cls_).all() and np.isfinite(reg).all()
    time.sleep({sleep})  # time for a telemetry thread to have tried
"""
ORT_OFF = {"ORT_DISABLE_TELEMETRY": "1"}


@needs_openvino
def test_openvino_backend_makes_no_network_call(demo_export, tmp_path):
    """Loading and running the backend opens no socket from Python (the telemetry `import openvino` would send is
    opted out) and writes no client id to ~/intel, with no opt-out in the environment."""
    done = _watched(_INFER.format(export=str(demo_export), sleep=1), tmp_path, env_extra=ORT_OFF)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "SOCKET_EVENTS 0" in done.stdout, done.stdout
    assert not (tmp_path / "intel").exists()


@needs_openvino
def test_no_inet_socket_at_the_system_call_level(demo_export, tmp_path):
    """strace sees what the audit hook cannot (the C++ runtime): no AF_INET/AF_INET6 socket is created."""
    log = tmp_path / "strace.txt"
    done = _watched(_INFER.format(export=str(demo_export), sleep=3), tmp_path, prefix=_strace(log), env_extra=ORT_OFF)
    assert done.returncode == 0, done.stderr[-2000:]
    inet = [ln for ln in log.read_text().splitlines() if "AF_INET" in ln]
    assert not inet, inet[:5]


@pytest.mark.slow
def test_runtime_sends_no_telemetry_at_all(tmp_path):
    """The runtime as a user runs it, no opt-out in the environment: no AF_INET socket over 12 s, nothing under
    HOME (onnxruntime's telemetry thread starts ~9 s after import)."""
    log = tmp_path / "strace.txt"
    home = tmp_path / "home"
    home.mkdir()
    done = _watched("import time, ettrack.runtime, ettrack.runtime.session; time.sleep(12)", home, prefix=_strace(log))
    assert done.returncode == 0, done.stderr[-2000:]
    inet = [ln for ln in log.read_text().splitlines() if "AF_INET" in ln]
    assert not inet and not any(home.iterdir()), (inet[:3], list(home.rglob("*"))[:3])


def test_runtime_imports_without_openvino():
    """The slim runtime (and this module) import no openvino until a backend is loaded."""
    code = ("import sys, ettrack.runtime, ettrack.runtime.openvino_backend, ettrack.common.cpu; "
            "print('openvino' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.strip() == "False", done.stdout + done.stderr
