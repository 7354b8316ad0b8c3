"""``ettrack-vot``: TraX server for the VOT toolkit.

Fast tests: region and image conversions (on stand-ins, and on real ``trax``
objects where vot-trax is installed), the request loop against a scripted
server, and the error exits (bad --onnx, no vot-trax) in a real process.
Slow tests: the real toolkit (vot-toolkit 0.9.0) runs ``vot test ettrack`` on
its generated dummy sequence against the exported demo weights, its Python
runtime starts the tracker on a rectangle, a polygon and a mask, and
``ettrack-track``, ``ettrack-eval`` and ``ettrack-vot`` start one rotated-polygon
sequence from the same box.
"""

from __future__ import annotations

import math
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from ettrack.common.errors import InputError
from ettrack.common.geometry import polygon_to_box
from ettrack.eval.vot import (
    EXIT_PROTOCOL,
    ProtocolError,
    confidence,
    image_to_frame,
    mask_to_box,
    memory_to_frame,
    region_to_box,
    serve,
)
from ettrack.runtime.tracker import Tracker, TrackResult

from .bounds import RESULT_4_DECIMALS_ABS, TOOLS_TRACK_ABS

BIN = Path(sys.executable).parent
ETTRACK_VOT = BIN / "ettrack-vot"
VOT = BIN / "vot"
SUCCESS = "Test concluded successfuly"  # the toolkit's own spelling (vot/tracker/tests.py)


def have_trax() -> bool:
    try:
        import trax  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


needs_trax = pytest.mark.skipif(not have_trax(), reason="vot-trax (module trax) is not installed")


# -- stand-ins for TraX objects (vot-trax 4: Region.type is a property, Image.type a method) -------


class FakeRectangle:
    type = "rectangle"

    def __init__(self, x, y, w, h):
        self._b = (x, y, w, h)

    def bounds(self):
        return self._b


class FakePolygon:
    type = "polygon"

    def __init__(self, points):
        self._points = points

    def __iter__(self):
        return iter(self._points)


class FakeMask:
    type = "mask"

    def __init__(self, mask, offset=(0, 0)):
        self._mask, self._offset = mask, offset

    def array(self):
        return self._mask

    def offset(self):
        return self._offset


class FakeSpecial:
    type = "special"


class FakePathImage:
    def __init__(self, path):
        self._path = str(path)

    def type(self):
        return "path"

    def path(self):
        return self._path


# -- region conversions -----------------------------------------------------------------------------


def test_rectangle_is_kept():
    assert region_to_box(FakeRectangle(10.5, 20, 30, 40.25)) == (10.5, 20.0, 30.0, 40.25)


def test_polygon_becomes_pysots_area_preserving_box():
    # a diamond around (50, 50) with half-diagonals 40: |p1p2| = |p2p3| = 40 sqrt(2), A1 = 3200, min/max
    # rectangle 80 x 80 = 6400 -> s = sqrt(1/2); w = h = 80 s + 1; x = y = 50 - (w - 1) / 2
    rotated = [(50.0, 10.0), (90.0, 50.0), (50.0, 90.0), (10.0, 50.0)]
    w = 80 / math.sqrt(2) + 1
    assert region_to_box(FakePolygon(rotated)) == pytest.approx((50 - (w - 1) / 2, 50 - (w - 1) / 2, w, w))
    # an axis-aligned polygon through pixel centres 397..497 x 183..296 covers 101 x 114 pixels
    axis_aligned = [(397.0, 183.0), (497.0, 183.0), (497.0, 296.0), (397.0, 296.0)]
    assert region_to_box(FakePolygon(axis_aligned)) == pytest.approx((397.0, 183.0, 101.0, 114.0))


def test_mask_becomes_its_pixel_bounding_box():
    mask = np.zeros((40, 50), np.uint8)
    mask[5:15, 7:27] = 1  # rows 5..14, columns 7..26
    assert mask_to_box(mask) == (7.0, 5.0, 20.0, 10.0)
    assert region_to_box(FakeMask(mask, offset=(100, 200))) == (107.0, 205.0, 20.0, 10.0)


def test_unusable_regions():
    with pytest.raises(InputError, match="empty mask"):
        region_to_box(FakeMask(np.zeros((4, 4), np.uint8)))
    with pytest.raises(InputError, match="special region"):
        region_to_box(FakeSpecial())
    with pytest.raises(InputError, match="polygon"):
        region_to_box(FakePolygon([(0.0, 0.0), (1.0, 1.0)]))


@needs_trax
def test_real_trax_regions():
    import trax

    assert region_to_box(trax.Rectangle.create(397, 183, 100, 113)) == (397.0, 183.0, 100.0, 113.0)
    poly = trax.Polygon.create([(50.0, 10.0), (90.0, 50.0), (50.0, 90.0), (10.0, 50.0)])
    w = 80 / math.sqrt(2) + 1  # pysot's area-preserving box of the diamond
    assert region_to_box(poly) == pytest.approx((50 - (w - 1) / 2, 50 - (w - 1) / 2, w, w))
    mask = np.zeros((30, 40), np.uint8)
    mask[3:13, 4:24] = 1
    assert region_to_box(trax.Mask.create(mask, x=100, y=200)) == (104.0, 203.0, 20.0, 10.0)


# -- image conversions ------------------------------------------------------------------------------


def _bgr_image() -> np.ndarray:
    img = np.zeros((24, 32, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 10, 120, 250  # B, G, R
    return img


def test_path_image(tmp_path):
    path = tmp_path / "f.png"
    cv2.imwrite(str(path), _bgr_image())
    np.testing.assert_array_equal(image_to_frame(FakePathImage(path)), _bgr_image())
    with pytest.raises(InputError, match="does not exist"):
        image_to_frame(FakePathImage(tmp_path / "missing.jpg"))
    (tmp_path / "junk.jpg").write_bytes(b"not an image")
    with pytest.raises(InputError, match="not a readable image"):
        image_to_frame(FakePathImage(tmp_path / "junk.jpg"))


def test_memory_images_are_rgb():
    bgr = _bgr_image()
    np.testing.assert_array_equal(memory_to_frame(bgr[..., ::-1]), bgr)
    gray16 = np.full((5, 6, 1), 0xAB00, np.uint16)
    out = memory_to_frame(gray16)
    assert out.shape == (5, 6) and out.dtype == np.uint8 and int(out[0, 0]) == 0xAB


@needs_trax
def test_real_trax_images(tmp_path):
    import trax

    bgr = _bgr_image()
    path = tmp_path / "f.png"
    cv2.imwrite(str(path), bgr)
    np.testing.assert_array_equal(image_to_frame(trax.FileImage.create(str(path))), bgr)
    np.testing.assert_array_equal(image_to_frame(trax.BufferImage.create(path.read_bytes())), bgr)
    np.testing.assert_array_equal(image_to_frame(trax.MemoryImage.create(bgr[..., ::-1].copy())), bgr)


def test_confidence_is_finite_and_bounded():
    assert confidence(0.25) == 0.25
    assert confidence(float("nan")) == 0.0
    assert confidence(1.5) == 1.0


# -- the request loop, against a scripted server ----------------------------------------------------


class FakeTraxModule:
    class TraxException(Exception):
        pass

    class Rectangle:
        @staticmethod
        def create(x, y, w, h):
            return FakeRectangle(x, y, w, h)


class ScriptedServer:
    def __init__(self, requests):
        self._requests = list(requests)
        self.replies = []

    def wait(self):
        if not self._requests:
            raise FakeTraxModule.TraxException("no more requests")
        return self._requests.pop(0)

    def status(self, objects, properties=None):
        self.replies.append(objects)


class StubTracker:
    def __init__(self, scores=(0.5,)):
        self.inits = []
        self._scores = list(scores)
        self._n = 0

    def init(self, frame, box):
        self.inits.append((frame.shape, box))
        self._n = 0

    def update(self, frame):
        self._n += 1
        return TrackResult((1.0 * self._n, 2.0, 3.0, 4.0), self._scores[(self._n - 1) % len(self._scores)])


def _request(kind, image=None, objects=None):
    return SimpleNamespace(type=kind, image=image, objects=objects, properties={})


@pytest.fixture
def frame_path(tmp_path):
    path = tmp_path / "f.png"
    cv2.imwrite(str(path), _bgr_image())
    return {"color": FakePathImage(path)}


def test_serve_initialize_frames_quit(frame_path):
    poly = FakePolygon([(5.0, 6.0), (15.0, 6.0), (15.0, 16.0), (5.0, 16.0)])
    server = ScriptedServer([
        _request("initialize", frame_path, [(poly, {})]),
        _request("frame", frame_path),
        _request("frame", frame_path, []),
        _request("initialize", frame_path, [(FakeRectangle(1, 1, 4, 4), {})]),  # re-initialisation
        _request("frame", frame_path),
        _request("quit"),
    ])
    tracker = StubTracker(scores=(0.75, float("nan")))
    assert serve(server, tracker, FakeTraxModule) == 3
    # the polygon's corners are pixel centres 5..15 x 6..16: pysot's box covers 11 x 11 pixels
    assert tracker.inits == [((24, 32, 3), (5.0, 6.0, 11.0, 11.0)), ((24, 32, 3), (1.0, 1.0, 4.0, 4.0))]
    assert server.replies[0] == [(poly, {})]  # initialize is answered with the region given
    (rect, props), = server.replies[1]
    assert rect.bounds() == (1.0, 2.0, 3.0, 4.0) and props == {"confidence": 0.75}
    assert server.replies[2][0][1] == {"confidence": 0.0}  # a NaN score is reported as 0
    assert len(server.replies) == 5


def test_serve_answers_a_lost_frame_with_the_box_and_its_confidence(frame_path):
    """The VOT-LT convention (docs/eval.md, "Long-term results and scores"): a box every frame with its
    confidence, a lost target's too; absence is said by the low confidence, which the analysis thresholds. An
    empty region there would be scored as overlap 1 on absent frames, in recall's sum (toolkit issue 122)."""

    class LostTracker(StubTracker):
        def update(self, frame):
            r = super().update(frame)
            return TrackResult(r.box, r.score, "lost" if self._n > 1 else "tracking")

    server = ScriptedServer([_request("initialize", frame_path, [(FakeRectangle(1, 1, 4, 4), {})]),
                             _request("frame", frame_path), _request("frame", frame_path), _request("quit")])
    assert serve(server, LostTracker(scores=(0.9, 0.05)), FakeTraxModule) == 2
    (rect, props), = server.replies[2]  # the lost frame
    assert isinstance(rect, FakeRectangle) and rect.bounds() == (2.0, 2.0, 3.0, 4.0)
    assert props == {"confidence": 0.05}


@pytest.mark.parametrize("requests, match", [
    ([_request("frame", None)], "before initialize"),
    ([_request("initialize", {"color": None}, [])], "0 objects"),
    ([_request("initialize", {"color": None}, [(FakeRectangle(0, 0, 1, 1), {})] * 2)], "2 objects"),
    ([_request("initialize", {"depth": None}, [(FakeRectangle(0, 0, 1, 1), {})])], "no color image"),
    ([], "TraX session broke"),
])
def test_serve_protocol_errors(requests, match):
    with pytest.raises(ProtocolError, match=match) as info:
        serve(ScriptedServer(requests), StubTracker(), FakeTraxModule)
    assert info.value.exit_code == EXIT_PROTOCOL


def test_serve_new_objects_mid_sequence(frame_path):
    server = ScriptedServer([
        _request("initialize", frame_path, [(FakeRectangle(1, 1, 4, 4), {})]),
        _request("frame", frame_path, [(FakeRectangle(2, 2, 4, 4), {})]),
    ])
    with pytest.raises(ProtocolError, match="new objects"):
        serve(server, StubTracker(), FakeTraxModule)


def test_serve_unreadable_image(tmp_path):
    server = ScriptedServer([
        _request("initialize", {"color": FakePathImage(tmp_path / "nope.jpg")}, [(FakeRectangle(1, 1, 4, 4), {})]),
    ])
    with pytest.raises(InputError, match="does not exist"):
        serve(server, StubTracker(), FakeTraxModule)


# -- the command's error exits, in a real process ----------------------------------------------------


def _run(args, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(args, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120, **kwargs)


def test_script_is_installed():
    assert ETTRACK_VOT.is_file(), f"{ETTRACK_VOT} missing: run `pip install --no-deps -e .`"


def test_bad_onnx_folder_exits_2_without_traceback(tmp_path):
    proc = _run([str(ETTRACK_VOT), "--onnx", str(tmp_path / "no_such_export")])
    assert proc.returncode == 2, proc
    assert "Traceback" not in proc.stderr + proc.stdout
    assert proc.stderr.startswith("ettrack-vot: error: "), proc.stderr
    assert proc.stdout == ""  # nothing on the TraX channel: the server never started
    if have_trax():
        assert str(tmp_path / "no_such_export") in proc.stderr


def test_broken_session_exits_3(demo_export):
    if not have_trax():
        pytest.skip("vot-trax (module trax) is not installed")
    proc = _run([str(ETTRACK_VOT), "--onnx", str(demo_export), "--threads", "1"])  # stdin is empty: no client
    assert proc.returncode == EXIT_PROTOCOL, proc
    assert "Traceback" not in proc.stderr
    assert "ettrack-vot: error: the TraX session broke" in proc.stderr
    assert proc.stdout.startswith("@@TRAX:hello")


def test_no_verify_skips_the_first_use_check(demo_export, tmp_path):
    """``--no-verify`` reaches the backend: OpenVINO opens without its first-use check (none said, none recorded)."""
    if not have_trax():
        pytest.skip("vot-trax (module trax) is not installed")
    pytest.importorskip("openvino")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    proc = _run([str(ETTRACK_VOT), "--onnx", str(demo_export), "--threads", "1", "--backend", "openvino",
                 "--no-verify"], env=env)
    assert proc.returncode == EXIT_PROTOCOL, proc  # stdin is empty: no client, after the backend was opened
    assert "checking" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "cache" / "ettrack" / "backend-checks").exists()


BLOCK_TRAX = r"""
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "trax":
            raise ImportError(f"No module named {name!r}")
        return None

sys.meta_path.insert(0, Block())
import ettrack.runtime, ettrack.eval.vot
assert "trax" not in sys.modules, "importing the runtime must not import trax"
sys.argv = ["ettrack-vot", "--onnx", sys.argv[1]]
ettrack.eval.vot.main()
"""


def test_missing_trax_exits_2_with_install_hint(tmp_path):
    proc = _run([sys.executable, "-c", BLOCK_TRAX, str(tmp_path)])
    assert proc.returncode == 2, proc
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("ettrack-vot: error: the TraX protocol needs the TraX bindings (vot-trax), "
                                  "which is not installed here"), proc.stderr
    assert "ettrack[vot]" in proc.stderr


# -- the real VOT toolkit -----------------------------------------------------------------------------


def _toolkit():
    try:
        import vot.tracker.trax  # noqa: F401  (vot-toolkit with its TraX runtime; not PyPI's unrelated 'vot')
    except Exception as exc:  # ImportError, or the toolkit failing at import (e.g. a wrong attributee)
        pytest.skip(f"the VOT toolkit cannot be imported: {exc!r}")
    if not VOT.is_file():
        pytest.skip(f"{VOT} not found")


def write_workspace(workspace: Path, onnx_dir: Path) -> Path:
    """A workspace whose trackers.ini runs ettrack-vot on ``onnx_dir`` over TraX."""
    workspace.mkdir(parents=True, exist_ok=True)
    command = shlex.join([str(ETTRACK_VOT), "--onnx", str(onnx_dir), "--threads", "1"])
    ini = workspace / "trackers.ini"
    ini.write_text(
        "[ettrack]\n"
        "label = E.T.Track (ONNX)\n"
        "protocol = trax\n"
        f"command = {command}\n"
        "timeout = 60\n"
    )
    return ini


def _toolkit_env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VOT_", "TRAX"))}
    env["TMPDIR"] = str(tmp)  # the toolkit's dummy sequence and tracker workdirs go here
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.slow
def test_vot_test_runs_the_dummy_sequence(demo_export, tmp_path):
    _toolkit()
    workspace = tmp_path / "workspace"
    write_workspace(workspace, demo_export)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.run([str(VOT), "test", "ettrack"], cwd=workspace, env=_toolkit_env(tmp),
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert SUCCESS in out, out
    assert "Error during tracker execution" not in out and "Traceback" not in out, out
    assert "Unable to connect" not in out, out
    # The toolkit logs the protocol: one state per frame (50-frame dummy), each frame's with a confidence.
    states = re.findall(r"^@@TRAX:state (.*)$", out, re.M)
    assert len(states) == 50, out
    scores = [float(m) for m in re.findall(r'"confidence=([^"]+)"', "\n".join(states))]
    assert len(scores) == 49 and all(0.0 <= s <= 1.0 for s in scores), states


@pytest.mark.slow
def test_toolkit_runtime_rectangle_polygon_mask(demo_export, tmp_path, monkeypatch):
    """The toolkit's own TraX runtime: the same track from a rectangle, its polygon and its mask."""
    _toolkit()
    import tempfile

    from vot.dataset.dummy import generate_dummy
    from vot.region import Mask, Polygon, Rectangle
    from vot.tracker import ObjectStatus, Registry

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for key in [k for k in os.environ if k.startswith(("VOT_", "TRAX"))]:
        monkeypatch.delenv(key)
    ini = write_workspace(tmp_path / "workspace", demo_export)
    tracker = Registry([str(ini.parent)])["ettrack"]
    sequence = generate_dummy(6)
    first = sequence.frame(0)
    gt = sequence.groundtruth(0)
    x, y, w, h = gt.x, gt.y, gt.width, gt.height
    mask = np.zeros((sequence.size[1], sequence.size[0]), np.uint8)
    mask[int(y):int(y + h), int(x):int(x + w)] = 1
    inits = {
        "rectangle": Rectangle(x, y, w, h),
        # corners on the first and last pixel centres: pysot's box of this polygon is the rectangle itself
        "polygon": Polygon([(x, y), (x + w - 1, y), (x + w - 1, y + h - 1), (x, y + h - 1)]),
        "mask": Mask(mask),
    }
    tracks = {}
    with tracker.runtime(log=False) as runtime:
        for name, region in inits.items():  # one tracker process, re-initialised per region
            states, _ = runtime.initialize(first, [ObjectStatus(region, {})])
            assert len(states) == 1
            track = []
            for i in range(1, len(sequence)):
                states, _ = runtime.update(sequence.frame(i), [])
                (state,) = states
                assert isinstance(state.region, Rectangle)
                score = float(state.properties["confidence"])
                assert 0.0 <= score <= 1.0 and math.isfinite(score)
                track.append((state.region.x, state.region.y, state.region.width, state.region.height, score))
            tracks[name] = track
    np.testing.assert_allclose(tracks["polygon"], tracks["rectangle"], atol=TOOLS_TRACK_ABS)
    np.testing.assert_allclose(tracks["mask"], tracks["rectangle"], atol=TOOLS_TRACK_ABS)


def rotated_box(box, degrees: float) -> list[float]:
    """The corners x1,y1,...,x4,y4 of ``box`` (x, y, w, h) turned by ``degrees`` about its centre."""
    x, y, w, h = box
    a = math.radians(degrees)
    corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    turn = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return [round(float(v), 4) for v in (corners @ turn.T + [x + w / 2, y + h / 2]).ravel()]


@pytest.mark.slow
def test_track_eval_and_vot_start_a_polygon_sequence_from_the_same_box(demo_export, bundled_clip, tmp_path,
                                                                        monkeypatch):
    """One VOT sequence with rotated-polygon ground truth: the three tools start from pysot's box of it.

    ettrack-track (--init-file) and ettrack-eval (--format vot) write the start box as their frame-0 line;
    ettrack-vot answers initialize with the region it was given, so its start shows in the boxes it
    tracks, which must be the other two tools' (same graphs, one thread each, same JPEG files).
    """
    _toolkit()
    from vot.dataset import load_sequence
    from vot.region import Polygon
    from vot.tracker import ObjectStatus, Registry

    n = 6
    seq = tmp_path / "vot" / "orbit"
    (seq / "color").mkdir(parents=True)
    for i, f in enumerate(sorted((bundled_clip / "img").glob("*.jpg"))[:n], start=1):
        shutil.copy(f, seq / "color" / f"{i:08d}.jpg")
    rects = np.loadtxt(bundled_clip / "groundtruth_rect.txt", delimiter=",")[:n]
    polygons = [rotated_box(r, 25.0) for r in rects]
    (seq / "groundtruth.txt").write_text("".join(",".join(f"{v:.4f}" for v in p) + "\n" for p in polygons))
    (seq / "sequence").write_text("channels.color=color/%08d.jpg\nformat=default\nfps=30\n")  # the toolkit's

    start = polygon_to_box(polygons[0])
    xs, ys = polygons[0][0::2], polygons[0][1::2]
    min_max = np.array([min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)])
    assert np.abs(start - min_max).max() > 5  # the two rules differ here by far more than any tolerance below

    # ettrack-track on the colour frames, its box from the polygon file
    track_out = tmp_path / "track.txt"
    proc = subprocess.run([str(BIN / "ettrack-track"), "--no-progress", "--threads", "1", "--onnx", str(demo_export),
                           str(seq / "color"), "--init-file", str(seq / "groundtruth.txt"), "--output", str(track_out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    track = np.loadtxt(track_out, delimiter=",")

    # ettrack-eval on the VOT-layout dataset
    results = tmp_path / "RESULTS"
    proc = subprocess.run([str(BIN / "ettrack-eval"), "--no-progress", "--threads", "1", "--onnx", str(demo_export),
                           "--dataset", str(tmp_path / "vot"), "--format", "vot", "--results", str(results)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    evaluated = np.loadtxt(results / "ettrack" / "orbit.txt", delimiter=",")

    # ettrack-vot over TraX, driven by the toolkit's runtime on the toolkit's own reading of the sequence
    monkeypatch.setattr(__import__("tempfile"), "tempdir", str(tmp_path))
    for key in [k for k in os.environ if k.startswith(("VOT_", "TRAX"))]:
        monkeypatch.delenv(key)
    ini = write_workspace(tmp_path / "workspace", demo_export)
    sequence = load_sequence(str(seq))
    assert len(sequence) == n and isinstance(sequence.groundtruth(0), Polygon)
    served = []
    with Registry([str(ini.parent)])["ettrack"].runtime(log=False) as runtime:
        runtime.initialize(sequence.frame(0), [ObjectStatus(sequence.groundtruth(0), {})])
        for i in range(1, n):
            (state,), _ = runtime.update(sequence.frame(i), [])
            r = state.region
            served.append((r.x, r.y, r.width, r.height))

    assert track.shape == evaluated.shape == (n, 4)
    np.testing.assert_allclose(track[0], start, atol=RESULT_4_DECIMALS_ABS)  # the box files keep 4 decimals
    np.testing.assert_allclose(evaluated[0], start, atol=RESULT_4_DECIMALS_ABS)
    np.testing.assert_allclose(evaluated[1:], track[1:], atol=TOOLS_TRACK_ABS)
    np.testing.assert_allclose(np.array(served), track[1:], atol=TOOLS_TRACK_ABS)
    # the check tells the rules apart: started from the min/max rectangle, frame 1 lands pixels away (~11 px)
    other = Tracker.from_export(demo_export, threads=1)
    other.init(cv2.imread(str(seq / "color" / "00000001.jpg")), tuple(min_max))
    assert np.abs(np.array(other.update(cv2.imread(str(seq / "color" / "00000002.jpg"))).box) - track[1]).max() > 1.0
