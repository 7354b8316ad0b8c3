"""The resize port (ettrack.runtime.resize) against x86 OpenCV's ``cv2.resize``: the same bytes, or it is a bug.

The port is what ettrack runs on ARM; here, on x86-64, ``cv2.resize`` is the
reference it must equal. Every crop side up to 700 px into the template (127)
and search (256, 288) sides, random shapes of 1-6 channels, the 2x area path,
and real crops of the shared clips. The aarch64 side of the same check is
``make test-aarch64``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ettrack.runtime import resize
from ettrack.runtime.crop import crop_patch
from ettrack.runtime.resize import resize_linear, resize_linear_port

from .conftest import OTB_CROSSING, VOT_BAG

pytestmark = pytest.mark.skipif(not resize.OPENCV_IS_REFERENCE,
                                reason="cv2.resize is the reference only on x86-64 (make test-aarch64 checks the port)")


def reference(src: np.ndarray, width: int, height: int) -> np.ndarray:
    return cv2.resize(src, (width, height)).reshape(height, width, src.shape[2])


def differing(a: np.ndarray, b: np.ndarray) -> int:
    assert a.shape == b.shape and a.dtype == b.dtype == np.uint8
    return int(np.count_nonzero(a != b))


@pytest.mark.parametrize(("out", "largest"), [(127, 700), (256, 700), (288, 300)])
def test_every_crop_side_equals_opencv(out, largest):
    """Every side the tracker crops from frames up to 720p (the 2x area path at 2*out included).

    288 is the search side of targets under 0.4 % of the frame, whose crops stay small.
    """
    big = np.random.default_rng(out).integers(0, 256, (largest, largest, 3), dtype=np.uint8)
    bad = []
    for side in range(1, largest + 1):
        src = big[:side, :side]  # a strided view, as crop_patch passes a window inside the frame
        if n := differing(resize_linear_port(src, (out, out)), reference(src, out, out)):
            bad.append((side, n))
    assert bad == [], bad[:10]


@settings(max_examples=300, deadline=None)
@given(h=st.integers(1, 320), w=st.integers(1, 320), c=st.integers(1, 6), dh=st.integers(1, 320),
       dw=st.integers(1, 320), half=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_any_shape_equals_opencv(h, w, c, dh, dw, half, seed):
    if half:  # OpenCV's area path: exactly half on both axes
        h, w, dh, dw = 2 * dh, 2 * dw, dh, dw
    src = np.random.default_rng(seed).integers(0, 256, (h, w, c), dtype=np.uint8)
    assert differing(resize_linear_port(src, (dw, dh)), reference(src, dw, dh)) == 0


@pytest.mark.parametrize("value", [0, 255])
def test_extremes_and_non_contiguous_views(value):
    """Saturated images (the fixed-point sums at their largest) and a strided view, as a crop of a frame is."""
    frame = np.full((300, 400, 3), value, np.uint8)
    frame[::7, ::3] = 255 - value
    view = frame[17:250, 33:266]
    assert not view.flags["C_CONTIGUOUS"]
    for out in (127, 256, 466):
        assert differing(resize_linear_port(view, (out, out)), reference(np.ascontiguousarray(view), out, out)) == 0


def test_single_channel_keeps_its_axis():
    src = np.arange(50 * 60, dtype=np.uint8).reshape(50, 60, 1)
    assert resize_linear(src, (30, 20)).shape == resize_linear_port(src, (30, 20)).shape == (20, 30, 1)


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3), np.float32), np.zeros((0, 4, 3), np.uint8)])
def test_bad_input_is_a_value_error(bad):
    with pytest.raises(ValueError, match="resize"):
        resize_linear_port(bad, (2, 2))


def _video_frames(path, count):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while len(frames) < count:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def _boxes(path, count):
    rows = path.read_text().splitlines()[:count]
    return [[float(v) for v in r.replace("\t", ",").split(",")[:4]] for r in rows]


def test_real_crops_equal_opencv(monkeypatch):
    """Template and search crops of the shared clips around their ground truth, as the tracker takes them."""
    clips = []
    if VOT_BAG.is_dir():
        clips.append((_video_frames(VOT_BAG / "bag.avi", 20), _boxes(VOT_BAG / "groundtruth_rect.txt", 20)))
    if OTB_CROSSING.is_dir():
        paths = sorted((OTB_CROSSING / "img").glob("*.jpg"))[:20]
        clips.append(([cv2.imread(str(p)) for p in paths], _boxes(OTB_CROSSING / "groundtruth_rect.txt", 20)))
    if not clips:
        pytest.skip("../shared's clips are absent")
    crops = 0
    for frames, boxes in clips:
        pad = frames[0].reshape(-1, 3).mean(axis=0)
        for frame, (x, y, w, h) in zip(frames, boxes, strict=False):
            context = (w + h) / 2
            s_z = np.sqrt((w + context) * (h + context))
            for side, out in ((round(s_z), 127), (round(s_z * 256 / 127), 256), (round(s_z * 2.2), 256)):
                centre = (x + w / 2, y + h / 2)
                monkeypatch.setattr(resize, "OPENCV_IS_REFERENCE", True)
                ref = crop_patch(frame, centre, side, out, pad)
                monkeypatch.setattr(resize, "OPENCV_IS_REFERENCE", False)
                assert differing(crop_patch(frame, centre, side, out, pad), ref) == 0, (side, out)
                crops += 1
    assert crops >= 60
