"""The Python API a user meets: one way to make a tracker, one import, one frame shape from every source.

The new path (``Tracker.from_export``) and the 0.2 constructor it replaces
run the same graphs with the same settings, so their boxes are compared for
equality, not within a tolerance: any difference is a bug, not float noise.
Frames come from real sources (a video written here, the bundled clip's
folders, an MJPEG server on 127.0.0.1), never from a mock.
"""

from __future__ import annotations

import subprocess
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from ettrack.common.params import StatusParams

from .conftest import unchanged
from .mjpeg_server import MjpegServer

# What a user needs from ``ettrack.runtime`` (issue 16, point 7), and where each one lives.
API = {
    "Tracker": "ettrack.runtime.tracker", "MultiTracker": "ettrack.runtime.tracker",
    "TrackResult": "ettrack.runtime.tracker", "TargetState": "ettrack.runtime.tracker",
    "StatusParams": "ettrack.common.params", "RedetectParams": "ettrack.common.params",
    "StreamOptions": "ettrack.runtime.live",
    "SessionConfig": "ettrack.runtime.session",
    "load_backend": "ettrack.runtime.session", "Backend": "ettrack.runtime.session",
    "GraphPair": "ettrack.runtime.session", "BACKENDS": "ettrack.runtime.session",
    "PRECISIONS": "ettrack.runtime.session",
    "open_source": "ettrack.runtime.sources", "FrameSource": "ettrack.runtime.sources",
    "Frame": "ettrack.runtime.sources", "LiveStream": "ettrack.runtime.live", "StreamStats": "ettrack.runtime.live",
    "track_sequence": "ettrack.runtime.loop", "track_clip": "ettrack.runtime.loop",
    "FrameRecord": "ettrack.runtime.loop", "TrackedClip": "ettrack.runtime.loop",
    "EttrackError": "ettrack.common.errors", "InputError": "ettrack.common.errors",
    "ModelFileError": "ettrack.common.errors", "BoxError": "ettrack.common.errors",
    "MissingExtraError": "ettrack.common.errors",
}


def first_box(clip: Path) -> tuple[float, ...]:
    return tuple(float(v) for v in (clip / "groundtruth_rect.txt").read_text().splitlines()[0].split(","))


def boxes_of(tracker, frames: list[np.ndarray], boxes: list) -> np.ndarray:
    """Every frame's boxes (T, K, 4) through the one loop."""
    from ettrack.runtime import track_clip

    return track_clip(tracker, frames, boxes).boxes


@pytest.fixture(scope="module")
def clip_frames(bundled_clip: Path) -> list[np.ndarray]:
    from ettrack.runtime import open_source

    with open_source(bundled_clip) as src:
        return list(src.images())


# ----------------------------------------------------------------------------- one way to make a tracker


def test_from_export_and_the_0_2_constructor_track_the_bundled_clip_identically(demo_export, bundled_clip,
                                                                                   clip_frames):
    """Same graphs, same threads: the boxes of every frame are equal; only the 0.2 call warns, naming the new one."""
    from ettrack.runtime import Tracker, load_backend

    box = first_box(bundled_clip)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the new paths never warn
        new = boxes_of(Tracker.from_export(demo_export, threads=1), clip_frames, [box])
        loaded = boxes_of(Tracker(load_backend(demo_export, threads=1)), clip_frames, [box])
    with pytest.warns(DeprecationWarning, match=r"Tracker\.from_export\(onnx_dir, backend=\.\.\."):
        old_tracker = Tracker(demo_export, threads=1)
    old = boxes_of(old_tracker, clip_frames, [box])
    assert len(new) == len(clip_frames) == 60
    np.testing.assert_array_equal(new, old)
    np.testing.assert_array_equal(new, loaded)
    assert np.abs(np.diff(new[:, 0, :2], axis=0)).sum() > 10, "the target moves: the comparison is not of 60 copies"


def test_multitracker_from_export_and_0_2_agree(demo_export, bundled_clip, clip_frames):
    from ettrack.runtime import MultiTracker

    boxes = [first_box(bundled_clip), (60.0, 50.0, 80.0, 60.0)]
    status = StatusParams(0.5, 0.6, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        new = MultiTracker.from_export(demo_export, threads=1, status=status)
    with pytest.warns(DeprecationWarning, match=r"MultiTracker\.from_export"):
        old = MultiTracker(demo_export, threads=1, status=status)
    assert new.status_params == old.status_params == status
    np.testing.assert_array_equal(boxes_of(new, clip_frames[:10], boxes), boxes_of(old, clip_frames[:10], boxes))


def test_every_0_2_form_still_opens_and_warns(demo_export):
    """Positional, keyword, a backend name, a backend object with 0.2's extra arguments: all open, all warn."""
    from ettrack.runtime import GraphPair, SessionConfig, Tracker

    pair = GraphPair.load(demo_export, SessionConfig(threads=1))
    forms = [
        lambda: Tracker(demo_export),
        lambda: Tracker(onnx_dir=demo_export, threads=1),
        lambda: Tracker(str(demo_export), None, "rgb"),  # 0.2's positional order: onnx_dir, threads, color
        lambda: Tracker(demo_export, backend="onnxruntime", precision="fp32", session=SessionConfig(threads=1)),
        lambda: Tracker(backend=pair, threads=1),  # 0.2 took (and ignored) threads beside a loaded backend
    ]
    for i, make in enumerate(forms):
        with pytest.warns(DeprecationWarning, match="deprecated since ettrack 0.3"):
            tracker = make()
        assert tracker.params == pair.params, i
    assert forms[2]().color == "rgb" and forms[0]().color == "bgr"


def test_a_loaded_backend_goes_to_the_constructor_without_a_warning(demo_export):
    from ettrack.runtime import GraphPair, MultiTracker, Tracker

    pair = GraphPair.load(demo_export)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        single, keyword = Tracker(pair, color="rgb"), Tracker(backend=pair)
        multi = MultiTracker(pair, status=StatusParams(0.5, 0.6, 2))
    assert single.backend is keyword.backend is multi.backend is pair
    assert single.color == "rgb" and multi.status_params.frames == 2
    assert single.params is pair.params  # the export's constants, read from its manifest
    with pytest.warns(DeprecationWarning, match="MultiTracker.backend"):
        assert multi.graphs is pair


def test_wrong_calls_name_the_right_one(demo_export):
    from ettrack.runtime import Tracker

    with pytest.raises(TypeError, match=r"Tracker\.from_export\(onnx_dir"):
        Tracker()
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'treads'.*Tracker\.from_export"):
        Tracker(demo_export, treads=2)
    with pytest.raises(TypeError):
        Tracker.from_export(demo_export, 2)  # options are keywords only
    with pytest.raises(ValueError, match="color"):
        Tracker.from_export(demo_export, color="bgra")


@pytest.mark.slow
def test_verify_passes_through_to_load_backend(export_copy, demo_export, tmp_path, monkeypatch):
    """``verify=False`` skips the first-use check of OpenVINO fp32 (no message, nothing written); ``True`` runs it."""
    pytest.importorskip("openvino")
    from ettrack.runtime import Tracker

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # wherever the check records, not the user's
    export = export_copy(demo_export, tmp_path / "export")
    said: list[str] = []
    with unchanged(export):
        Tracker.from_export(export, backend="openvino", threads=1, verify=False, notify=said.append)
    assert said == [] and not (tmp_path / "cache").exists()
    Tracker.from_export(export, backend="openvino", threads=1, verify=True, notify=said.append)
    assert said, "verify=True runs the first-use check, which says what it does"


# ----------------------------------------------------------------------------- one import


@pytest.mark.parametrize("name", sorted(API))
def test_each_name_imports_from_ettrack_runtime(name):
    """``from ettrack.runtime import NAME`` gives the object of its home module (no copy, no wrapper)."""
    import importlib

    scope: dict = {}
    exec(f"from ettrack.runtime import {name}", scope)  # the statement a user writes
    assert scope[name] is getattr(importlib.import_module(API[name]), name)


def test_all_is_the_api_and_imports_in_a_fresh_interpreter():
    import ettrack.runtime

    assert sorted(ettrack.runtime.__all__) == sorted(API)
    code = "from ettrack.runtime import *; import sys; print(len([n for n in dir() if not n.startswith('_')]))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert int(out.stdout.split()[-1]) >= len(API) and "Traceback" not in out.stderr


def test_tracker_params_are_not_offered_as_an_input():
    """The constants come from the export; 0.2's import still works, with a warning saying where they come from."""
    import ettrack.runtime
    from ettrack.common.params import TrackerParams

    assert "TrackerParams" not in ettrack.runtime.__all__
    with pytest.warns(DeprecationWarning, match="tracker.params"):
        from ettrack.runtime import TrackerParams as old
    assert old is TrackerParams


# ----------------------------------------------------------------------------- one frame shape


def check_frames(frames: list, size: tuple[int, int], started: float) -> None:
    """Every item is a Frame: increasing int index from 0, an HxWx3 uint8 contiguous BGR image, capture times."""
    from ettrack.runtime import Frame

    w, h = size
    assert frames and all(type(f) is Frame for f in frames)
    assert frames[0].index == 0 and all(b.index > a.index for a, b in zip(frames, frames[1:], strict=False))
    for f in frames:
        assert isinstance(f.index, int)
        assert f.image.shape == (h, w, 3) and f.image.dtype == np.uint8 and f.image.flags.c_contiguous
        assert started <= f.captured_at <= time.time()
        assert 0.0 <= f.latency_s() < 60.0


def test_one_frame_shape_from_a_video_an_image_folder_an_otb_folder_and_a_live_stream(bundled_clip, tmp_path):
    from ettrack.runtime import LiveStream, StreamOptions, open_source

    images = sorted((bundled_clip / "img").glob("*.jpg"))[:6]
    first = cv2.imread(str(images[0]))
    h, w = first.shape[:2]
    video = tmp_path / "clip.avi"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    assert out.isOpened()
    for p in images:
        out.write(cv2.imread(str(p)))
    out.release()

    started = time.time()
    got = {}
    for name, spec in (("video", video), ("image folder", bundled_clip / "img"), ("otb folder", bundled_clip)):
        with open_source(spec) as src:
            got[name] = list(src)[:6]
        check_frames(got[name], (w, h), started)
    assert [f.index for f in got["video"]] == list(range(6))
    for a, b in zip(got["image folder"], got["otb folder"], strict=True):  # the same files: the same pixels
        np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(got["otb folder"][0].image, first)

    if "FFMPEG:                      YES" not in cv2.getBuildInformation():
        pytest.skip("OpenCV built without FFmpeg: no live stream to read")
    opts = StreamOptions(realtime=False, open_timeout_s=3.0, read_timeout_s=3.0, reconnects=0)
    with MjpegServer(30.0) as srv, LiveStream(srv.url, opts) as stream:
        live = []
        for f in stream:
            live.append(f)
            if len(live) == 4:
                break
    check_frames(live, (160, 120), started)
    assert [f.index for f in live] == [0, 1, 2, 3]  # every-frame mode: no drops, the stream's own numbers


def test_0_2_pair_unpacking_and_names_still_work(bundled_clip):
    """``for index, frame in source`` and ``LiveFrame`` are 0.2's: they keep working, with a warning."""
    from ettrack.runtime import Frame, open_source
    from ettrack.runtime.live import LiveFrame

    assert LiveFrame is Frame
    with open_source(bundled_clip) as src:
        with pytest.warns(DeprecationWarning, match="frame.index and frame.image"):
            index, image = next(src)
        assert index == 0 and image.shape[2] == 3
        f = next(src)
        with pytest.warns(DeprecationWarning, match="Frame.image"):
            assert f.frame is f.image
        with pytest.warns(DeprecationWarning, match="Frame.captured_at"):
            assert f.captured == f.captured_at


def test_a_frame_given_to_the_tracker_says_to_pass_its_image(bundled_clip):
    from ettrack.runtime import InputError, open_source
    from ettrack.runtime.sources import to_bgr

    with open_source(bundled_clip) as src:
        f = next(src)
    with pytest.raises(InputError, match=r"pass frame\.image"):
        to_bgr(f)
