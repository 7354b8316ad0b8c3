"""Tracker parity with the reference, MultiTracker batching, and awkward frames and targets.

Only the parity test needs ../shared (the authors' tracks on their weights); the
rest run on the shipped demo weights (``demo_export``) and the bundled clip.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ettrack.common.errors import BoxError, InputError
from ettrack.runtime import resize
from ettrack.runtime.sources import to_bgr
from ettrack.runtime.tracker import MultiTracker, Tracker, prepare_frame

from .bounds import MULTI_BOX_PX, REF_TRACK_IOU_MIN
from .conftest import export_copy


def iou(a, b) -> float:
    ax2, ay2, bx2, by2 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax2, bx2) - max(a[0], b[0]))
    ih = max(0.0, min(ay2, by2) - max(a[1], b[1]))
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def clip_frames(clip, rgb=False):
    """The frames of an OTB-layout clip (``clip/img/*.jpg``), BGR or RGB."""
    frames = [cv2.imread(str(p)) for p in sorted((clip / "img").glob("*.jpg"))]
    return [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames] if rgb else frames


def first_box(clip):
    return [float(v) for v in (clip / "groundtruth_rect.txt").read_text().splitlines()[0].split(",")]


def run(tracker, frames, box):
    tracker.init(frames[0], box)
    return [list(box)] + [list(tracker.update(f).box) for f in frames[1:]]


@pytest.mark.parametrize("color", ["rgb", "bgr"])
def test_tracker_matches_reference(ref_export, dev_orbit, ref_tracks, color):
    """The reference reads frames as RGB; our graphs take BGR, the tracker flips crops when fed RGB."""
    tracker = Tracker.from_export(ref_export, color=color)
    boxes = run(tracker, clip_frames(dev_orbit, rgb=color == "rgb"), first_box(dev_orbit))
    assert tracker.search_size == ref_tracks["instance_size"]
    assert len(boxes) == len(ref_tracks["boxes"]) == 50
    ious = [iou(a, b) for a, b in zip(boxes, ref_tracks["boxes"], strict=True)]
    assert min(ious) >= REF_TRACK_IOU_MIN, (int(np.argmin(ious)), min(ious))


@pytest.mark.skipif(not resize.OPENCV_IS_REFERENCE, reason="cv2.resize is the reference only on x86-64")
def test_the_resize_port_tracks_as_opencv(demo_export, bundled_clip, monkeypatch):
    """The crops ettrack computes off x86 (the port) give x86's boxes, to the bit, over a whole clip."""
    frames, box = clip_frames(bundled_clip), first_box(bundled_clip)
    boxes = run(Tracker.from_export(demo_export), frames, box)
    monkeypatch.setattr(resize, "OPENCV_IS_REFERENCE", False)
    assert run(Tracker.from_export(demo_export), frames, box) == boxes


def test_scores_are_probabilities(demo_export, bundled_clip):
    tracker = Tracker.from_export(demo_export)
    frames = clip_frames(bundled_clip)
    tracker.init(frames[0], first_box(bundled_clip))
    scores = [tracker.update(f).score for f in frames[1:6]]
    assert all(0.0 <= s <= 1.0 for s in scores)


def test_status_is_reported_from_the_scores_and_leaves_the_boxes_alone(demo_export, bundled_clip):
    """TrackResult.status follows its score through the status rule; thresholds are tracker parameters;
    init starts every target afresh; the boxes and scores are the same whatever the thresholds."""
    from ettrack.common.params import StatusParams
    from ettrack.runtime.status import status_sequence

    frames = clip_frames(bundled_clip)[:12]
    box = first_box(bundled_clip)
    default = Tracker.from_export(demo_export)
    strict = Tracker.from_export(demo_export, status=StatusParams(0.9999, 0.99999, 2))
    from ettrack.model import DEMO_STATUS

    assert default.status_params == DEMO_STATUS and strict.status_params.frames == 2  # the export's own, or given
    for attempt in range(2):  # the second init must forget the first clip's statuses
        default.init(frames[0], box)
        strict.init(frames[0], box)
        a = [default.update(f) for f in frames[1:]]
        b = [strict.update(f) for f in frames[1:]]
        assert [r.box for r in a] == [r.box for r in b] and [r.score for r in a] == [r.score for r in b]
        scores = [float("nan")] + [r.score for r in a]
        assert [r.status for r in a] == status_sequence(scores)[1:]
        assert [r.status for r in b] == status_sequence(scores, StatusParams(0.9999, 0.99999, 2))[1:]
        assert b[0].status == "tracking" and {r.status for r in b[1:]} == {"lost"}, attempt
    multi = MultiTracker.from_export(demo_export, status=StatusParams(0.9999, 0.99999, 1))
    multi.init(frames[0], [box, [60.0, 50.0, 80.0, 60.0]])
    assert multi.statuses == ["tracking", "tracking"]
    assert [r.status for r in multi.update(frames[1])] == multi.statuses == ["lost", "lost"]


def test_update_before_init_is_an_error(demo_export):
    with pytest.raises(RuntimeError, match="init"):
        Tracker.from_export(demo_export).update(np.zeros((100, 100, 3), np.uint8))


def test_multitracker_agrees_with_single_trackers(demo_export, bundled_clip):
    """Three targets, one of them tiny (288 search path), in batched calls vs one tracker each."""
    frames = clip_frames(bundled_clip)[:20]
    boxes = [first_box(bundled_clip), [60.0, 50.0, 80.0, 60.0], [300.0, 200.0, 12.0, 10.0]]
    multi = MultiTracker.from_export(demo_export)
    multi.init(frames[0], boxes)
    assert multi.search_sizes == [256, 256, 288]
    got = [[list(b) for b in boxes]]
    for f in frames[1:]:
        got.append([list(r.box) for r in multi.update(f)])
    got = np.array(got)  # (frames, K, 4)
    for k, box in enumerate(boxes):
        single = np.array(run(Tracker.from_export(demo_export), frames, box))
        assert np.abs(got[:, k] - single).max() <= MULTI_BOX_PX, k


def moving_square_frames(n, size=(240, 320), start=(100, 100), step=(12, 0), side=30, gray=False):
    """A bright textured square moving over a noisy background."""
    rng = np.random.default_rng(0)
    h, w = size
    patch = rng.integers(150, 256, (side, side, 3), dtype=np.uint8)
    frames = []
    for i in range(n):
        f = rng.integers(0, 60, (h, w, 3), dtype=np.uint8)
        x, y = start[0] + i * step[0], start[1] + i * step[1]
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + side, w), min(y + side, h)
        if x0 < x1 and y0 < y1:
            f[y0:y1, x0:x1] = patch[y0 - y : y1 - y, x0 - x : x1 - x]
        frames.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) if gray else f)
    return frames


def assert_valid(box, w, h):
    x, y, bw, bh = box
    assert np.isfinite(box).all()
    assert 0 <= x <= w and 0 <= y <= h
    assert 10 <= bw <= w and 10 <= bh <= h


def test_target_leaving_the_frame(demo_export):
    frames = moving_square_frames(30, step=(15, 4))
    tracker = Tracker.from_export(demo_export)
    tracker.init(frames[0], (100, 100, 30, 30))
    for f in frames[1:]:
        assert_valid(tracker.update(f).box, 320, 240)


@pytest.mark.parametrize("size", [(24, 32), (61, 17), (1080, 1920)])
def test_frames_of_any_size(demo_export, size):
    h, w = size
    frames = [np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8) for i in range(3)]
    tracker = Tracker.from_export(demo_export)
    tracker.init(frames[0], (w / 4, h / 4, w / 3, h / 3))
    for f in frames[1:]:
        assert_valid(tracker.update(f).box, w, h)


def test_tiny_target_uses_288(demo_export):
    frames = moving_square_frames(5, size=(480, 640), side=12, step=(3, 2))
    tracker = Tracker.from_export(demo_export)
    tracker.init(frames[0], (100, 100, 12, 12))
    assert tracker.search_size == 288
    for f in frames[1:]:
        assert_valid(tracker.update(f).box, 640, 480)


def test_grayscale_frames_are_converted(demo_export):
    gray = moving_square_frames(6, gray=True)
    colour = [cv2.cvtColor(g, cv2.COLOR_GRAY2BGR) for g in gray]
    a = run(Tracker.from_export(demo_export), gray, (100, 100, 30, 30))
    b = run(Tracker.from_export(demo_export), colour, (100, 100, 30, 30))
    c = run(Tracker.from_export(demo_export), [g[:, :, None] for g in gray], (100, 100, 30, 30))
    assert a == b == c


def test_16_bit_and_bgra_frames_track_like_their_8_bit_bgr(demo_export, bundled_clip):
    """What a frame source would deliver from 16-bit or 4-channel images, the tracker takes directly."""
    frames = clip_frames(bundled_clip)[:6]
    box = first_box(bundled_clip)
    deep = [f.astype(np.uint16) << 8 | 0x7F for f in frames]  # high byte = the 8-bit frame
    alpha = [np.dstack([f, np.full(f.shape[:2], 9, np.uint8)]) for f in frames]
    want = run(Tracker.from_export(demo_export), frames, box)
    assert run(Tracker.from_export(demo_export), deep, box) == want
    assert run(Tracker.from_export(demo_export), alpha, box) == want


def test_bad_boxes_and_frames(demo_export):
    tracker = Tracker.from_export(demo_export)
    frame = np.zeros((100, 120, 3), np.uint8)
    with pytest.raises(BoxError, match="zero or negative"):
        tracker.init(frame, (10, 10, 0, 5))
    with pytest.raises(BoxError, match="outside the frame"):
        tracker.init(frame, (500, 10, 20, 20))
    with pytest.raises(InputError, match="uint8"):
        tracker.init(frame.astype(np.float32), (10, 10, 20, 20))
    with pytest.raises(InputError, match="shape"):
        tracker.init(np.zeros((10, 10, 2), np.uint8), (1, 1, 5, 5))


@pytest.mark.parametrize("shape", [(0, 5), (5, 0, 1), (0, 5, 3), (5, 0, 4)], ids=["gray", "gray1", "bgr", "bgra"])
def test_empty_frames_are_input_errors(shape):
    """Emptiness is checked before any conversion: cv2 never sees an empty frame, no layout slips through."""
    with pytest.raises(InputError, match="empty frame"):
        prepare_frame(np.zeros(shape, np.uint8))
    with pytest.raises(InputError, match="empty frame"):
        to_bgr(np.zeros(shape, np.uint8))


@pytest.mark.parametrize(
    "frame",
    [np.arange(20, dtype=np.uint8).reshape(4, 5), np.arange(20, dtype=np.uint8).reshape(4, 5, 1),
     np.arange(60, dtype=np.uint8).reshape(4, 5, 3), np.arange(80, dtype=np.uint8).reshape(4, 5, 4),
     np.arange(60, dtype=np.uint8).reshape(4, 5, 3)[:, ::-1], np.full((4, 5), 0xAB12, np.uint16),
     np.arange(60, dtype=np.uint16).reshape(4, 5, 3) * 1000],
    ids=["gray", "gray1", "bgr", "bgra", "strided", "gray16", "bgr16"],
)
def test_prepare_frame_is_the_sources_conversion(frame):
    """The tracker accepts exactly what frame sources deliver (to_bgr), 16-bit input included."""
    out = prepare_frame(frame)
    assert out.shape == (4, 5, 3) and out.dtype == np.uint8 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, to_bgr(frame))
    if frame.dtype == np.uint16:
        np.testing.assert_array_equal(out, prepare_frame((frame >> 8).astype(np.uint8)))


@pytest.mark.parametrize(
    "frame, needle",
    [(np.zeros((4, 5, 3), np.float32), "dtype float32"), (np.zeros((4, 5, 3), np.int64), "dtype int64"),
     (np.zeros((4, 5, 2), np.uint8), "shape"), (np.zeros((2, 4, 5, 3), np.uint8), "shape"),
     (np.zeros(5, np.uint8), "shape"), ([[0, 1], [2, 3]], "numpy array")],
    ids=["float32", "int64", "2-channel", "4-d", "1-d", "list"],
)
def test_unusable_frames_are_input_errors(frame, needle):
    for convert in (prepare_frame, to_bgr):
        with pytest.raises(InputError, match=needle):
            convert(frame)


def test_state_and_set_state(demo_export, bundled_clip):
    """set_state continues from another tracker's boxes: both then make the same update; state() is a copy."""
    frames = clip_frames(bundled_clip)[:8]
    box = first_box(bundled_clip)
    a, b = Tracker.from_export(demo_export), Tracker.from_export(demo_export)
    with pytest.raises(RuntimeError, match="init"):
        b.set_state(a.state())
    a.init(frames[0], box)
    b.init(frames[0], box)
    for f in frames[1:4]:
        a.update(f)
    b.update(frames[5])  # b elsewhere
    saved = a.state()
    kept = saved.centers.copy()
    b.set_state(saved)
    ra, rb = a.update(frames[4]), b.update(frames[4])
    assert ra.box == rb.box and ra.score == rb.score
    np.testing.assert_array_equal(saved.centers, kept)  # the updates did not write into the copy
    with pytest.raises(ValueError, match="targets"):
        b.set_state(type(saved)(np.zeros((2, 2)), np.ones((2, 2))))


def test_manifest_of_an_0_1_export_reads_the_authors_size_names(demo_export, tmp_path):
    """0.1 exports stored exemplar_size / instance_size / small_instance_size; 0.2 reads them as the new names."""
    import json

    from ettrack.runtime.manifest import MANIFEST_NAME, load_manifest

    old = export_copy(demo_export, tmp_path / "old")
    raw = json.loads((old / MANIFEST_NAME).read_text())
    t = raw["tracker"]
    t["exemplar_size"], t["instance_size"], t["small_instance_size"] = (
        t.pop("template_size"), t.pop("search_size"), t.pop("small_search_size"))
    t["min_size"] = 12.0  # a value that differs from the default, to see it is read at all
    (old / MANIFEST_NAME).write_text(json.dumps(raw))
    params = load_manifest(old).params
    assert (params.template_size, params.search_size, params.small_search_size) == (127, 256, 288)
    assert params.min_size == 12.0
