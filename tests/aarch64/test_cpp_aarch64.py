"""ettrack-track-cpp cross-built for aarch64 (scripts/aarch64/cpp.sh) and run under qemu-user, held to the Python
runtime: its boxes, scores and statuses equal the ARM Python runtime's (the emulated aarch64 Python of
scripts/aarch64/python_env.sh, OpenVINO fp32 of the same version, the same threads, the same frames), and its boxes
are within 1e-3 px of the x86 Python runtime's.

Runs only with ``ETTRACK_AARCH64=1`` (emulation is slow: FRAMES frames, each side run once per test run). The
build is cpp.sh's (cached: seconds when nothing changed), once per run. The clip is ../shared's vot_bag (the
clip tests/bounds.py's AARCH64_BOX_PX is derived for; skipped without ../shared): its first FRAMES frames are
decoded once on x86 and written as PNG, which both runtimes read, so decoding cannot differ. A missing cross
compiler, sysroot or emulator fails with cpp.sh's or the emulator module's one line, and every emulated run has a
deadline.
"""

from __future__ import annotations

import os

import pytest

if os.environ.get("ETTRACK_AARCH64") != "1":
    pytest.skip("the aarch64 checks run with ETTRACK_AARCH64=1 (emulated: slow)", allow_module_level=True)

import json
import signal
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np

from ettrack.runtime import Tracker
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.sources import read_capture

from .. import once
from ..bounds import AARCH64_BOX_PX
from ..conftest import VOT_BAG, need
from ..test_cpp import BOX_TOL_PX, SCORE_TOL, _box_arg, _png_clip
from .emulator import CPU_VAR, DEFAULT_CPU, EmulatorError, emulator, find_qemu

REPO = Path(__file__).resolve().parents[2]
ROOT = REPO / ".aarch64" / "cpp"
SYSROOT = ROOT / "sysroot"
TOOL = ROOT / "build" / "ettrack-track-cpp"
SCRIPT = REPO / "scripts" / "aarch64" / "cpp.sh"

#: The CPU qemu emulates for both aarch64 runtimes: tests/aarch64/emulator.py's (ETTRACK_QEMU_CPU, else Neoverse N1,
#: no SVE). Under qemu's default, ``max``, OpenVINO's CPU plugin picks oneDNN's SVE kernels, which qemu emulates far
#: slower than NEON: the tool's update took ~200 s there against ~16 s on neoverse-n1 (the loaded 2-core AMD EPYC;
#: the same boxes to the 4 decimals of the box file).
EMULATED_CPU = os.environ.get(CPU_VAR) or DEFAULT_CPU
#: Frames tracked on each side: the first (init) and FRAMES - 1 updates, the last of which starts from a box that
#: earlier updates moved.
FRAMES = 3
#: Inference threads, the same on all three sides. One: under qemu-user a second thread made the first update
#: slower, not faster (350 s against 196 s, measured on the loaded 2-core AMD EPYC), and one is what
#: tests/aarch64/test_aarch64.py runs.
THREADS = 1
#: cpp.sh from nothing (the cross compiler installed): 97 s on the 2-core AMD EPYC, 223 s beside an emulated run
#: (apt, the wheel, the cross build); 2400 s is 10x the slower. Cached: ~3 s.
BUILD_TIMEOUT_S = 2400
#: One emulated run (start, both graphs compiled, FRAMES frames), measured on the loaded 2-core AMD EPYC: the C++
#: tool 78 s, the Python runtime 168 s (its imports included); 900 s is 5x the slower.
RUN_TIMEOUT_S = 900

#: Run in the emulated aarch64 Python: the Python runtime (OpenVINO fp32) on the PNG frames; prints one JSON line.
ARM_PYTHON = """
import json, platform, sys
from pathlib import Path
import cv2
import openvino
from ettrack.runtime import Tracker
from ettrack.runtime.sources import list_images
export, folder, box, threads = sys.argv[1], Path(sys.argv[2]), json.loads(sys.argv[3]), int(sys.argv[4])
frames = [cv2.imread(str(p)) for p in list_images(folder)]
tracker = Tracker.from_export(export, backend="openvino", precision="fp32", threads=threads, verify=False)
tracker.init(frames[0], box)
results = [tracker.update(f) for f in frames[1:]]
print(json.dumps({"machine": platform.machine(), "openvino": openvino.get_version(), "boxes": [list(box)] + [list(map(float, r.box)) for r in results],
                  "scores": [float(r.score) for r in results], "statuses": ["tracking"] + [r.status for r in results]}))
"""


def _bounded(cmd: list[str], timeout_s: float, what: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``cmd`` run to its end within ``timeout_s`` (else killed with its whole session, and the test fails saying so)."""
    proc = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"{what} did not finish within {timeout_s:.0f} s and was killed")
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@pytest.fixture(scope="session")
def aarch64_tool(request: pytest.FixtureRequest) -> Path:
    """.aarch64/cpp/build/ettrack-track-cpp made (or found current) by cpp.sh, once per run."""

    def build(_folder: Path) -> None:
        r = _bounded(["bash", SCRIPT], BUILD_TIMEOUT_S, "scripts/aarch64/cpp.sh")
        if r.returncode != 0:
            lines = [ln for ln in (r.stderr.strip() or r.stdout.strip()).splitlines() if ln.strip()]
            pytest.fail(f"scripts/aarch64/cpp.sh failed (exit {r.returncode}): {' | '.join(lines[-3:])}")

    once.shared(request.config, "cpp_aarch64_build", build, timeout=BUILD_TIMEOUT_S)
    assert TOOL.is_file(), f"cpp.sh succeeded but left no {TOOL}"
    return TOOL


@pytest.fixture(scope="session")
def qemu() -> Path:
    try:
        return find_qemu()
    except EmulatorError as e:
        pytest.fail(str(e))


@pytest.fixture(scope="session")
def clip_png(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[np.ndarray], tuple]:
    """vot_bag's first FRAMES frames, decoded on x86 and written as PNG: (folder, frames, first box)."""
    clip = need(VOT_BAG)
    cap = cv2.VideoCapture(str(clip / "bag.avi"))
    frames = []
    while len(frames) < FRAMES and (f := read_capture(cap)) is not None:
        frames.append(f)
    cap.release()
    assert len(frames) == FRAMES, f"{clip / 'bag.avi'}: {len(frames)} frames decoded, the test needs {FRAMES}"
    return _png_clip(frames, tmp_path_factory.mktemp("clip_png")), frames, read_init_file(clip / "groundtruth_rect.txt")


@pytest.fixture(scope="session")
def arm_cpp(aarch64_tool: Path, qemu: Path, demo_export: Path, clip_png, tmp_path_factory) -> dict:
    """The aarch64 tool's boxes, scores and statuses on the clip, under the emulator."""
    folder, _frames, box = clip_png
    out = tmp_path_factory.mktemp("arm_cpp")
    # the emulated CPU is EMULATED_CPU for both runtimes (the Python one: Emulator.env): QEMU_CPU and the like are
    # not passed on
    env = {k: v for k, v in os.environ.items() if not k.startswith(("QEMU_", "LD_"))}
    t0 = time.monotonic()
    r = _bounded([qemu, "-cpu", EMULATED_CPU, "-L", SYSROOT, aarch64_tool, "--onnx", demo_export, folder, "--bbox", _box_arg(box),
                  "--output", out / "boxes.txt", "--json", out / "track.jsonl", "--threads", str(THREADS)],
                 RUN_TIMEOUT_S, f"the aarch64 ettrack-track-cpp under {qemu}", env=env)
    assert r.returncode == 0, f"the aarch64 tool exited {r.returncode} under {qemu}: {r.stderr.strip()[-2000:]}"
    assert r.stdout.startswith(f"frames {FRAMES}, mean FPS "), r.stdout
    records = [json.loads(line) for line in (out / "track.jsonl").read_text().splitlines()]
    return {"boxes": np.loadtxt(out / "boxes.txt", delimiter=",", ndmin=2),
            "scores": np.array([rec["scores"][0] for rec in records[1:]]),
            "statuses": [rec["statuses"][0] for rec in records], "seconds": time.monotonic() - t0}


@pytest.fixture(scope="session")
def arm_python(aarch64_tool: Path, demo_export: Path, clip_png) -> dict:
    """The Python runtime's boxes on the same frames, in the emulated aarch64 Python (scripts/aarch64/python_env.sh's;
    tests/aarch64/emulator.py runs it, on EMULATED_CPU)."""
    folder, _frames, box = clip_png
    try:
        emu = emulator()  # the folder checked, and one smoke run
        t0 = time.monotonic()
        r = emu.run(["-c", ARM_PYTHON, str(demo_export), str(folder), json.dumps(list(box)), str(THREADS)],
                    RUN_TIMEOUT_S)
    except EmulatorError as e:
        pytest.fail(str(e))
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["machine"] == "aarch64", got["machine"]
    # the same OpenVINO on both aarch64 sides: cpp.sh unpacks the wheel of the x86 venv's version
    built = (ROOT / "stamps" / "openvino").read_text().strip()
    assert got["openvino"].startswith(built), (f"the emulated Python has OpenVINO {got['openvino']}, the aarch64 tool "
                                               f"was built on {built}: rerun scripts/aarch64/python_env.sh")
    return {"boxes": np.array(got["boxes"]), "scores": np.array(got["scores"]), "statuses": got["statuses"],
            "seconds": time.monotonic() - t0}


def test_boxes_equal_the_arm_python_runtime(arm_cpp, arm_python):
    """The same OpenVINO ARM plugin, graphs, threads and frames on both sides, the same float64 steps (the tool is
    built with -ffp-contract=off, as numpy rounds): equal boxes, up to the box file's 4 decimals (BOX_TOL_PX, the
    native test's bound), equal scores (6 decimals) and statuses."""
    assert arm_cpp["boxes"].shape == arm_python["boxes"].shape == (FRAMES, 4)
    boxes = float(np.abs(arm_cpp["boxes"] - arm_python["boxes"]).max())
    scores = float(np.abs(arm_cpp["scores"] - arm_python["scores"]).max())
    print(f"aarch64 C++ against ARM Python: boxes {boxes:.1e} px, scores {scores:.1e} apart; emulated runs "
          f"{arm_cpp['seconds']:.0f} s (C++) and {arm_python['seconds']:.0f} s (Python)")
    assert boxes <= BOX_TOL_PX, (arm_cpp["boxes"], arm_python["boxes"])
    assert scores <= SCORE_TOL, (arm_cpp["scores"], arm_python["scores"])
    assert arm_cpp["statuses"] == arm_python["statuses"]


def test_boxes_within_a_thousandth_of_a_pixel_of_x86(arm_cpp, demo_export, clip_png):
    """The x86 Python runtime (OpenVINO fp32, the same threads) on the same frames: within AARCH64_BOX_PX
    (tests/bounds.py: the crops are bit-identical on both CPUs, runtime/resize.py and cpp/src/crop.cpp; OpenVINO's
    ARM kernels give fp32 maps ~1e-5 off x86's, which moves a box by <= 7e-4 px over two updates)."""
    _folder, frames, box = clip_png
    tracker = Tracker.from_export(demo_export, backend="openvino", precision="fp32", threads=THREADS, verify=False)
    tracker.init(frames[0], box)
    want = np.array([box] + [tracker.update(f).box for f in frames[1:]])
    assert arm_cpp["boxes"].shape == want.shape
    worst = float(np.abs(arm_cpp["boxes"] - want).max())
    print(f"aarch64 C++ against x86 Python: boxes {worst:.1e} px apart")
    assert worst <= AARCH64_BOX_PX, f"aarch64 C++ boxes {worst:.2e} px from x86 Python's:\n{arm_cpp['boxes']}\n{want}"
    # the tracker moved: a tool that echoed the first box would not pass
    assert np.abs(want[1:] - want[0]).max() > 0.1
