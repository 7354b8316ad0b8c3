"""The C++ runtime (cpp/, docs/cpp.md) held to the Python runtime: same boxes, statuses, errors, and a package.

Built once per session with CMake into build/cpp (incremental: `make cpp`'s folder), against the
OpenVINO wheel of this environment. Skips, saying why, only where cmake, g++ or the Debian OpenCV /
nlohmann-json development files are absent; with ``ETTRACK_REQUIRE_CPP=1`` (CI) their absence fails.
Frames go to both runtimes as PNG files written by the Python side, so decoding cannot differ.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ettrack.common.geometry import iou
from ettrack.common.params import StatusParams
from ettrack.runtime import Tracker
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.cli import main as track_main
from ettrack.runtime.sources import list_images, read_capture
from ettrack.runtime.status import status_sequence

from . import once
from .conftest import OTB_CROSSING, VOT_BAG
from .cpus import CPU_KINDS, pretend_cpu
from .mjpeg_server import MjpegServer, SilentServer

REPO = Path(__file__).resolve().parents[1]
BUILD = REPO / "build" / "cpp"
TOOL = BUILD / "ettrack-track-cpp"
THREADS = 2  # the same inference thread count on both sides: a thread count can change a kernel's summation order

# Box bound, px per coordinate. Both sides run the same float64 steps in the same order on the same OpenVINO
# graphs compiled with the same configuration, so their boxes agree to the last bit; the tool's box file holds 4
# decimals, which alone puts up to 0.5e-4 px between equal boxes. 1e-3 px (the bound) is 20x that: any
# difference in the crop, the maths or the graph run shows as far more within a few frames.
BOX_TOL_PX = 1e-3
# Scores: the JSON records hold 6 decimals (0.5e-6 of rounding); the scores themselves agree to the last bit.
SCORE_TOL = 1e-6
# K targets in one batched call against one run per target: the same bound as the Python runtime's
# (tests/test_tracker.py MULTI_TOL_PX): OpenVINO's kernels for batch 3 may sum in another order than for batch 1,
# a float32 rounding of the maps (~1e-6 relative) that moves a box by far less than 1e-3 px.
MULTI_TOL_PX = 1e-3
# Against onnxruntime fp32 (the reference) on real clips: OpenVINO fp32 is within 1e-5 of it on the maps, and a
# frame's IoU stays >= 0.99 (tests/test_tracker.py IOU_TOL, the tolerance of the Python backends' comparison).
IOU_TOL = 0.99


def _toolchain_missing() -> str | None:
    """Why the C++ build cannot run here, or None."""
    for exe in ("cmake", "g++"):
        if shutil.which(exe) is None:
            return f"{exe} not found (apt-get install cmake g++)"
    headers = {"OpenCV": ["/usr/include/opencv4/opencv2/imgproc.hpp", "/usr/local/include/opencv4/opencv2/imgproc.hpp"],
               "nlohmann-json": ["/usr/include/nlohmann/json.hpp", "/usr/local/include/nlohmann/json.hpp"]}
    for name, paths in headers.items():
        if not any(Path(p).is_file() for p in paths):
            return (f"{name} development files not found (apt-get install libopencv-core-dev libopencv-imgproc-dev "
                    "libopencv-imgcodecs-dev libopencv-videoio-dev nlohmann-json3-dev)")
    try:
        import openvino  # noqa: F401
    except ImportError:
        return "the openvino wheel is not installed (pip install 'ettrack[openvino]')"
    return None


def _openvino_cmake_dir() -> str:
    import openvino

    return str(Path(openvino.__file__).parent / "cmake")


def _run(cmd: list[str], **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kwargs)


@pytest.fixture(scope="session")
def cpp_tool(request: pytest.FixtureRequest) -> Path:
    """build/cpp/ettrack-track-cpp, configured and built (incrementally) once per run, whichever worker asks first
    (tests/once.py: a checkout has one build folder)."""
    missing = _toolchain_missing()
    if missing:
        if os.environ.get("ETTRACK_REQUIRE_CPP"):
            pytest.fail(f"ETTRACK_REQUIRE_CPP is set but the C++ toolchain is incomplete: {missing}")
        pytest.skip(f"C++ runtime not built: {missing}")

    def build(_folder: Path) -> None:
        conf = _run(["cmake", "-S", REPO / "cpp", "-B", BUILD, "-DCMAKE_BUILD_TYPE=Release",
                     f"-DOpenVINO_DIR={_openvino_cmake_dir()}"])
        assert conf.returncode == 0, conf.stdout[-2000:] + conf.stderr[-2000:]
        made = _run(["cmake", "--build", BUILD, "-j2"])
        assert made.returncode == 0, made.stdout[-3000:] + made.stderr[-3000:]

    once.shared(request.config, "cpp_build", build)
    assert TOOL.is_file()
    return TOOL


def _png_clip(frames: list[np.ndarray], folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"{i + 1:04d}.png"), f)
    return folder


@pytest.fixture(scope="session")
def orbit_png(tmp_path_factory: pytest.TempPathFactory, bundled_clip: Path) -> tuple[Path, list[np.ndarray], tuple]:
    """The bundled clip decoded once by Python's OpenCV and written as PNG: (folder, frames, first box)."""
    frames = [cv2.imread(str(p)) for p in list_images(bundled_clip / "img")]
    folder = _png_clip(frames, tmp_path_factory.mktemp("orbit_png"))
    return folder, frames, read_init_file(bundled_clip / "groundtruth_rect.txt")


def _box_arg(box) -> str:
    return ",".join(repr(float(v)) for v in box)


def _track_cpp(tool: Path, export: Path, folder: Path, boxes, out: Path, *extra: str) -> tuple[np.ndarray, list]:
    """The tool's boxes (frames, K*4) and JSON records on ``folder``."""
    bbox_args = [a for b in boxes for a in ("--bbox", _box_arg(b))]
    r = _run([tool, "--onnx", export, folder, *bbox_args, "--output", out.with_suffix(".txt"),
              "--json", out.with_suffix(".jsonl"), "--threads", str(THREADS), *extra])
    assert r.returncode == 0, r.stderr
    boxes_out = np.loadtxt(out.with_suffix(".txt"), delimiter=",", ndmin=2)
    assert r.stdout.startswith(f"frames {len(boxes_out)}, mean FPS "), r.stdout
    records = [json.loads(line) for line in out.with_suffix(".jsonl").read_text().splitlines()]
    return boxes_out, records


def _recorded_status(export: Path) -> StatusParams:
    """The status thresholds ``export``'s manifest records (the demo export: ``ettrack.model.DEMO_STATUS``)."""
    return StatusParams.from_dict(json.loads((export / "manifest.json").read_text())["status"])


def test_boxes_scores_and_statuses_equal_the_python_runtime(cpp_tool, demo_export, orbit_png, tmp_path):
    """ettrack-track-cpp against Tracker on OpenVINO fp32, the same frames and threads, and neither given status
    thresholds: both must run with the export's recorded ones (docs/cpp.md, "Status thresholds")."""
    from ettrack.model import DEMO_STATUS  # torch: demo_export has skipped where it is absent

    folder, frames, box = orbit_png
    recorded = _recorded_status(demo_export)
    assert recorded == DEMO_STATUS
    got, records = _track_cpp(cpp_tool, demo_export, folder, [box], tmp_path / "cpp")
    tracker = Tracker.from_export(demo_export, backend="openvino", precision="fp32", threads=THREADS, verify=False)
    assert tracker.status_params == recorded
    tracker.init(frames[0], box)
    results = [tracker.update(f) for f in frames[1:]]
    want = np.array([box] + [r.box for r in results])
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= BOX_TOL_PX
    scores = np.array([rec["scores"][0] for rec in records[1:]])
    assert np.abs(scores - np.array([r.score for r in results])).max() <= SCORE_TOL
    statuses = [rec["statuses"][0] for rec in records]
    assert statuses == ["tracking"] + [r.status for r in results]
    values = [float("nan")] + [r.score for r in results]
    assert statuses == status_sequence(values, recorded)
    # the demo weights' scores on this clip make the recorded rule change the status, and the compiled-in
    # defaults (0.85/0.95/3) would give another sequence: a tool that ignored the record fails here
    assert len(set(statuses)) > 1, "the recorded thresholds should make the status change on this clip"
    assert statuses != status_sequence(values, StatusParams()), "the defaults cannot be told from the record here"
    assert [rec["frame"] for rec in records] == list(range(len(frames)))


# Frames of the bundled clip the --status-frames test tracks: the demo weights' first dip below the recorded
# track_above (0.934) is at frame 11 (0.835, also below the default lost_below 0.85), so 20 frames hold a run that
# frames=1 reports and frames=3 does not, and that the defaults' levels call lost; the asserts check it.
STATUS_FRAMES_CLIP = 20


def test_one_status_option_keeps_the_other_recorded_values(cpp_tool, demo_export, orbit_png, tmp_path):
    """``--status-frames 1`` alone replaces only the run length (ettrack-track's status_over): the same option
    given to ettrack-track (OpenVINO fp32, the same frames and threads) gives the same statuses, frame by frame."""
    folder, _frames, box = orbit_png
    _got, records = _track_cpp(cpp_tool, demo_export, folder, [box], tmp_path / "cpp", "--status-frames", "1",
                               "--max-frames", str(STATUS_FRAMES_CLIP))
    py_json = tmp_path / "py.jsonl"
    r = CliRunner().invoke(track_main, ["--onnx", str(demo_export), str(folder), "--bbox", _box_arg(box), "--json",
                                        str(py_json), "--backend", "openvino", "--precision", "fp32", "--threads",
                                        str(THREADS), "--status-frames", "1", "--max-frames", str(STATUS_FRAMES_CLIP),
                                        "--no-verify", "--no-progress"])
    assert r.exit_code == 0, r.output
    py = [json.loads(line) for line in py_json.read_text().splitlines()]
    statuses = [rec["statuses"][0] for rec in records]
    assert statuses == [rec["statuses"][0] for rec in py]
    values = [float("nan")] + [rec["scores"][0] for rec in records[1:]]
    recorded = _recorded_status(demo_export)
    one = StatusParams(recorded.lost_below, recorded.track_above, 1)
    assert statuses == status_sequence(values, one)
    # the option took effect, and the levels are the recorded ones, not the defaults'
    assert statuses != status_sequence(values, recorded)
    assert statuses != status_sequence(values, StatusParams(frames=1))


def test_three_targets_equal_three_single_runs(cpp_tool, demo_export, orbit_png, tmp_path):
    """K = 3 (one tiny: the 288 search size) in batched calls vs one run per target, as the Python test does."""
    folder, frames, box = orbit_png
    boxes = [box, (60.0, 50.0, 80.0, 60.0), (300.0, 200.0, 12.0, 10.0)]
    multi, _ = _track_cpp(cpp_tool, demo_export, folder, boxes, tmp_path / "multi", "--max-frames", "20")
    assert multi.shape == (20, 12)
    for k, b in enumerate(boxes):
        single, _ = _track_cpp(cpp_tool, demo_export, folder, [b], tmp_path / f"single{k}", "--max-frames", "20")
        assert np.abs(multi[:, 4 * k: 4 * k + 4] - single).max() <= MULTI_TOL_PX, k


def _real_clip(path: Path, tmp: Path) -> tuple[Path, list[np.ndarray], tuple]:
    if not path.exists():
        pytest.skip(f"{path} not available (../shared is absent)")
    video = sorted(path.glob("*.avi"))
    if video:
        cap = cv2.VideoCapture(str(video[0]))
        frames = []
        while (f := read_capture(cap)) is not None:
            frames.append(f)
        cap.release()
    else:
        frames = [cv2.imread(str(p)) for p in list_images(path / "img")]
    return _png_clip(frames, tmp / path.name), frames, read_init_file(path / "groundtruth_rect.txt")


@pytest.mark.parametrize("clip", [VOT_BAG, OTB_CROSSING], ids=["vot_bag", "otb_crossing"])
def test_real_clips_against_onnxruntime_fp32(cpp_tool, demo_export, tmp_path, clip):
    folder, frames, box = _real_clip(clip, tmp_path)
    got, _ = _track_cpp(cpp_tool, demo_export, folder, [box], tmp_path / "cpp")
    tracker = Tracker.from_export(demo_export, threads=THREADS)  # onnxruntime fp32, the reference
    tracker.init(frames[0], box)
    want = np.array([box] + [tracker.update(f).box for f in frames[1:]])
    overlap = iou(got, want)
    assert overlap.min() >= IOU_TOL, (int(np.argmin(overlap)), float(overlap.min()))


def test_video_file_input(cpp_tool, demo_export, orbit_png, tmp_path):
    """A video file is read frame by frame, to its end (an MJPG .avi written here from the clip)."""
    _folder, frames, box = orbit_png
    video = tmp_path / "orbit.avi"
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25, (w, h))
    for f in frames[:12]:
        writer.write(f)
    writer.release()
    r = _run([cpp_tool, "--onnx", demo_export, video, "--bbox", _box_arg(box), "--threads", str(THREADS)])
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("frames 12, mean FPS ")
    assert "mean score " in r.stdout


def _broken_exports(export_copy, demo_export: Path, tmp: Path) -> dict[str, Path]:
    """Export folders that must be refused, each one way broken."""
    out: dict[str, Path] = {"missing": tmp / "nothing_here"}
    corrupt = export_copy(demo_export, tmp / "corrupt")
    (corrupt / "manifest.json").write_text("{not json")
    out["corrupt manifest"] = corrupt
    sha = export_copy(demo_export, tmp / "sha")
    raw = json.loads((sha / "manifest.json").read_text())
    raw["graphs"]["search"]["sha256"] = "0" * 64
    (sha / "manifest.json").write_text(json.dumps(raw))
    out["sha256"] = sha
    ident = export_copy(demo_export, tmp / "ident")
    raw = json.loads((ident / "manifest.json").read_text())
    raw["export_id"] = "another-export"
    (ident / "manifest.json").write_text(json.dumps(raw))
    out["export id"] = ident
    names = export_copy(demo_export, tmp / "names")
    raw = json.loads((names / "manifest.json").read_text())
    raw["graphs"]["search"]["inputs"][1]["name"] = "frame"
    (names / "manifest.json").write_text(json.dumps(raw))
    out["tensor names"] = names
    tracker_key = export_copy(demo_export, tmp / "tracker")
    raw = json.loads((tracker_key / "manifest.json").read_text())
    raw["tracker"]["lr"] = "fast"
    (tracker_key / "manifest.json").write_text(json.dumps(raw))
    out["tracker value"] = tracker_key
    record_key = export_copy(demo_export, tmp / "status_key")
    raw = json.loads((record_key / "manifest.json").read_text())
    raw["status"]["speed"] = 1
    (record_key / "manifest.json").write_text(json.dumps(raw))
    out["status record key"] = record_key
    record_range = export_copy(demo_export, tmp / "status_range")
    raw = json.loads((record_range / "manifest.json").read_text())
    raw["status"]["lost_below"] = raw["status"]["track_above"] + 0.01
    (record_range / "manifest.json").write_text(json.dumps(raw))
    out["status record range"] = record_range
    missing_graph = export_copy(demo_export, tmp / "nograph")
    (missing_graph / "search.onnx").unlink()
    out["graph missing"] = missing_graph
    return out


def _assert_refused(r: subprocess.CompletedProcess, what: str, output: Path) -> None:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (what, r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("ettrack-track-cpp: error: "), (what, r.stderr)
    assert not output.exists(), f"{what}: a partial output file was left"


def test_bad_input_is_one_line_and_exit_2(cpp_tool, demo_export, export_copy, orbit_png, tmp_path):
    folder, _frames, box = orbit_png
    out = tmp_path / "out" / "boxes.txt"
    good = ["--bbox", _box_arg(box), "--output", out]
    for what, export in _broken_exports(export_copy, demo_export, tmp_path).items():
        _assert_refused(_run([cpp_tool, "--onnx", export, folder, *good]), what, out)
    garbage = tmp_path / "garbage.avi"
    garbage.write_bytes(os.urandom(4096))
    empty = tmp_path / "empty.avi"
    empty.write_bytes(b"")
    no_images = tmp_path / "no_images"
    no_images.mkdir()
    cases = {
        "unreadable video": [garbage, *good],
        "empty video": [empty, *good],
        "no such input": [tmp_path / "absent.mp4", *good],
        "folder without images": [no_images, *good],
        "box with 3 numbers": [folder, "--bbox", "1,2,3", "--output", out],
        "box of negative size": [folder, "--bbox", "10,10,-5,5", "--output", out],
        "box outside the frame": [folder, "--bbox", "5000,5000,10,10", "--output", out],
        "box not numbers": [folder, "--bbox", "a,b,c,d", "--output", out],
        "no box": [folder, "--output", out],
        "int8 the export lacks": [folder, *good, "--precision", "int8"],
        "unknown precision": [folder, *good, "--precision", "fp16"],
        "unknown option": [folder, *good, "--fast"],
        "bad thread count": [folder, *good, "--threads", "0"],
        # past int (and long): refused, not wrapped to a negative or small number
        "--status-frames past int": [folder, *good, "--status-frames", "99999999999"],
        "--threads past int": [folder, *good, "--threads", "4294967297"],
        "--max-frames past long": [folder, *good, "--max-frames", "99999999999999999999"],
        "no such camera": ["7", *good],
    }
    for what, args in cases.items():
        _assert_refused(_run([cpp_tool, "--onnx", demo_export, *args]), what, out)
    # the recorded track_above (0.934) and a --lost-below above it: the combined values are refused, as ettrack-track
    recorded = _recorded_status(demo_export)
    _assert_refused(_run([cpp_tool, "--onnx", demo_export, folder, *good, "--lost-below",
                          str(recorded.track_above + 0.01)]), "--lost-below above the recorded track_above", out)
    # a valid record for a quantity the C++ runtime does not compute: refused, naming the Python runtime
    logit = export_copy(demo_export, tmp_path / "logit")
    raw = json.loads((logit / "manifest.json").read_text())
    raw["status"] = {"lost_below": -2.0, "track_above": 1.5, "frames": 3, "quantity": "logit"}
    (logit / "manifest.json").write_text(json.dumps(raw))
    for extra in ([], ["--lost-below", "-1", "--track-above", "2"]):  # the options keep the recorded quantity
        r = _run([cpp_tool, "--onnx", logit, folder, *good, *extra])
        _assert_refused(r, "a logit status record", out)
        assert "'logit'" in r.stderr and "Python runtime" in r.stderr, r.stderr
    # bf16 where the CPU (here: oneDNN capped to AVX2, as on an AMD Zen 3) has no native bf16
    env = {**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"}
    r = _run([cpp_tool, "--onnx", demo_export, folder, *good, "--precision", "bf16"], env=env)
    _assert_refused(r, "bf16 without native bf16", out)
    assert "bf16" in r.stderr


@pytest.mark.parametrize("kind", CPU_KINDS, ids=lambda k: k.name)
def test_bf16_refusal_follows_the_cpu(cpp_tool, demo_export, orbit_png, kind, tmp_path, monkeypatch):
    """The C++ runtime's bf16 refusal for both CPU kinds (their cpuinfo injected), under the AVX2 cap: without native
    bf16 the CPU is named as having neither; with it, the cap is named. As ettrack-track says (test_cpu_kinds)."""
    folder, _frames, box = orbit_png
    out = tmp_path / "boxes.txt"
    with pretend_cpu(kind, tmp_path, monkeypatch):
        env = {**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"}
        r = _run([cpp_tool, "--onnx", demo_export, folder, "--bbox", _box_arg(box), "--output", out,
                  "--precision", "bf16"], env=env)
    _assert_refused(r, f"bf16 on {kind.name} capped to AVX2", out)
    if kind.native_bf16:
        assert "capped to AVX2" in r.stderr and "ONEDNN_MAX_CPU_ISA" in r.stderr, r.stderr
    else:
        assert "has neither" in r.stderr and kind.model in r.stderr, r.stderr


STREAM_LINE = re.compile(r"stream frames read (\d+), tracked (\d+), dropped (\d+) \((\d+)%\)(?:, not reached (\d+))?, "
                         r"latency median (\d+) ms, p90 (\d+) ms")
STREAM_BOX = "200,140,60,60"  # tests/test_cli_live.py's: away from the index blocks of the server's frames


def test_stream_url_tracks_the_newest_frame(cpp_tool, demo_export, tmp_path):
    """A 60 FPS MJPEG stream (tests/mjpeg_server.py, read by OpenCV's FFmpeg) and a slower tracker: frames are
    dropped and counted, the stream index only grows, and read = tracked + dropped + not reached."""
    js = tmp_path / "live.jsonl"
    with MjpegServer(60.0, size=(320, 240)) as srv:
        r = _run([cpp_tool, "--onnx", demo_export, srv.url, "--bbox", STREAM_BOX, "--json", js, "--threads", "1",
                  "--max-frames", "20"], timeout=120)
    assert r.returncode == 0, r.stderr
    recs = [json.loads(line) for line in js.read_text().splitlines()]
    frames = [rec["stream_frame"] for rec in recs]
    assert len(recs) == 20 and frames[0] == 0
    assert all(b > a for a, b in zip(frames, frames[1:], strict=False)), frames
    m = STREAM_LINE.search(r.stdout)
    assert m, r.stdout
    read, tracked, dropped, _share, unreached = (int(g or 0) for g in m.groups()[:5])
    assert tracked == 20 and dropped > 0 and read == tracked + dropped + unreached, r.stdout
    assert all(rec["latency_ms"] > 0 and rec["statuses"][0] in ("tracking", "uncertain", "lost") for rec in recs)


def test_silent_stream_exits_2_within_the_open_timeout(cpp_tool, demo_export):
    with SilentServer() as srv:
        t0 = time.monotonic()
        r = _run([cpp_tool, "--onnx", demo_export, srv.url, "--bbox", STREAM_BOX, "--open-timeout", "1",
                  "--read-timeout", "1"], timeout=60)
        elapsed = time.monotonic() - t0
    _assert_refused(r, "silent stream", Path("/nonexistent/none"))
    assert elapsed < 1 + 1 + 10, f"took {elapsed:.1f} s"


def test_ctrl_c_keeps_the_results(cpp_tool, demo_export, tmp_path):
    js = tmp_path / "c.jsonl"
    with MjpegServer(30.0, size=(320, 240)) as srv:
        proc = subprocess.Popen([str(cpp_tool), "--onnx", str(demo_export), srv.url, "--bbox", STREAM_BOX, "--json",
                                 str(js)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline and proc.poll() is None:
                if js.is_file() and len(js.read_text().splitlines()) >= 3:
                    break
                time.sleep(0.1)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted; the results so far are written" in err
    lines = js.read_text().splitlines()
    assert len(lines) >= 3 and all(json.loads(line)["frame"] == i for i, line in enumerate(lines))
    assert out.startswith(f"frames {len(lines)}, mean FPS "), out


def test_consumer_project_builds_against_the_installed_package(cpp_tool, demo_export, orbit_png, tmp_path):
    """cmake --install to a prefix, then cpp/examples/consumer with find_package(ettrack) from it, tracking."""
    folder, _frames, box = orbit_png
    prefix, build = tmp_path / "prefix", tmp_path / "consumer"
    r = _run(["cmake", "--install", BUILD, "--prefix", prefix])
    assert r.returncode == 0, r.stderr
    for part in ("include/ettrack/tracker.hpp", "include/ettrack/errors.hpp", "bin/ettrack-track-cpp",
                 "lib/cmake/ettrack/ettrackConfig.cmake"):
        assert (prefix / part).exists(), part
    r = _run(["cmake", "-S", REPO / "cpp" / "examples" / "consumer", "-B", build, f"-DCMAKE_PREFIX_PATH={prefix}"])
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    r = _run(["cmake", "--build", build])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    pngs = sorted(folder.glob("*.png"))[:6]
    r = _run([build / "consumer", demo_export, _box_arg(box), *pngs])
    assert r.returncode == 0, r.stderr
    got = np.array([[float(v) for v in line.split()[0].split(",")] for line in r.stdout.splitlines()])
    want, _ = _track_cpp(prefix / "bin" / "ettrack-track-cpp", demo_export, folder, [box], tmp_path / "tool",
                         "--max-frames", "6")
    assert got.shape == (5, 4)
    assert np.abs(got - want[1:]).max() <= BOX_TOL_PX
    r = _run([build / "consumer", tmp_path / "no_export", _box_arg(box), *pngs])
    assert r.returncode == 2 and r.stderr.startswith("consumer: ONNX folder not found"), r.stderr


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
