"""Frame sources: layouts, conversions, errors and early-stop reporting."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ettrack.common.errors import EttrackError, InputError
from ettrack.runtime.sources import (
    CameraSource,
    ImageFolderSource,
    VideoSource,
    is_stream_url,
    natural_key,
    open_source,
    read_capture,
    read_image,
    to_bgr,
)

from . import conftest

SHARED = conftest.SHARED / "data"
W, H = 64, 48


def _frame(i: int) -> np.ndarray:
    """A frame whose mean brightness encodes ``i`` (survives lossy codecs)."""
    return np.full((H, W, 3), 10 + 20 * i, np.uint8)


def _write_images(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(names):
        assert cv2.imwrite(str(folder / name), _frame(i))


def _write_video(path: Path, n: int, fourcc: str) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10.0, (W, H))
    assert w.isOpened()
    for i in range(n):
        w.write(_frame(i % 12))
    w.release()


def _check_frame(frame: np.ndarray) -> None:
    assert frame.dtype == np.uint8 and frame.shape == (H, W, 3) and frame.flags.c_contiguous


# --- image folders -----------------------------------------------------------


def test_folder_natural_order(tmp_path: Path) -> None:
    names = ["1.jpg", "2.png", "10.jpg", "3.BMP", "20.jpeg"]
    _write_images(tmp_path / "seq", names)
    (tmp_path / "seq" / "notes.txt").write_text("ignored")
    (tmp_path / "seq" / "._1.jpg").write_bytes(b"mac litter")
    with open_source(str(tmp_path / "seq")) as src:
        assert isinstance(src, ImageFolderSource)
        assert [p.name for p in src.files] == ["1.jpg", "2.png", "3.BMP", "10.jpg", "20.jpeg"]
        assert src.name == "seq" and src.fps is None and src.length == 5
        assert src.frame_size == (W, H)
        items = list(src)
    assert [f.index for f in items] == [0, 1, 2, 3, 4]
    # written order 1,2,10,3,20 -> brightness index 0,1,2,3,4; read order 1,2,3,10,20
    means = [round((float(f.image.mean()) - 10) / 20) for f in items]
    assert means == [0, 1, 3, 2, 4]
    for f in items:
        _check_frame(f.image)
    assert src.stopped_early is None and src.frames_read == 5


def test_natural_key_mixed() -> None:
    names = ["img10.jpg", "img2.jpg", "img1.jpg", "a.jpg", "10.jpg", "9.jpg"]
    assert sorted(names, key=natural_key) == ["9.jpg", "10.jpg", "a.jpg", "img1.jpg", "img2.jpg", "img10.jpg"]


def test_otb_layout_uses_img_subfolder(tmp_path: Path) -> None:
    seq = tmp_path / "Crossing"
    _write_images(seq / "img", ["0001.jpg", "0002.jpg"])
    (seq / "groundtruth_rect.txt").write_text("1,2,3,4\n")
    src = open_source(seq)
    assert src.name == "Crossing" and src.length == 2
    assert len(list(src)) == 2


def test_gray_and_rgba_images_become_bgr(tmp_path: Path) -> None:
    folder = tmp_path / "mixed"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), np.full((H, W), 77, np.uint8))
    rgba = np.zeros((H, W, 4), np.uint8)
    rgba[..., 2] = 200
    rgba[..., 3] = 128
    cv2.imwrite(str(folder / "1.png"), rgba)
    frames = list(open_source(folder).images())
    for f in frames:
        _check_frame(f)
    assert (frames[0] == 77).all()
    assert (frames[1][..., 2] == 200).all() and (frames[1][..., :2] == 0).all()


def test_first_frame_does_not_consume(tmp_path: Path) -> None:
    _write_images(tmp_path / "s", ["a1.png", "a2.png", "a3.png"])
    src = open_source(tmp_path / "s")
    first = src.first_frame()
    _check_frame(first)
    items = list(src)
    assert len(items) == 3
    assert np.array_equal(items[0].image, first)
    assert np.array_equal(src.first_frame(), first)  # still available afterwards
    assert list(src) == []  # single pass


def test_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("x")
    with pytest.raises(InputError, match=r"no images in .*empty"):
        open_source(tmp_path / "empty")


def test_corrupt_first_image(tmp_path: Path) -> None:
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "0001.jpg").write_bytes(b"\xff\xd8 this is not really a jpeg")
    _write_images(folder, ["0002.jpg"])
    with pytest.raises(InputError, match=r"cannot decode image .*0001\.jpg"):
        open_source(folder)


def test_corrupt_image_mid_sequence_stops_early(tmp_path: Path) -> None:
    folder = tmp_path / "mid"
    _write_images(folder, ["0001.jpg", "0002.jpg", "0004.jpg"])
    (folder / "0003.jpg").write_bytes(np.random.default_rng(0).bytes(500))
    src = open_source(folder)
    assert src.length == 4
    items = list(src)  # must not raise
    assert [f.index for f in items] == [0, 1]
    assert src.stopped_early is not None and "0003.jpg" in src.stopped_early
    assert src.frames_read == 2


# --- videos ------------------------------------------------------------------


@pytest.mark.parametrize("ext,fourcc", [("avi", "MJPG"), ("mp4", "mp4v")])
def test_video(tmp_path: Path, ext: str, fourcc: str) -> None:
    path = tmp_path / f"clip.{ext}"
    _write_video(path, 12, fourcc)
    with open_source(str(path)) as src:
        assert isinstance(src, VideoSource)
        assert src.name == "clip" and src.fps == pytest.approx(10.0) and src.length == 12
        items = list(src)
    assert [f.index for f in items] == list(range(12))
    for f in items:
        _check_frame(f.image)
        assert abs(float(f.image.mean()) - (10 + 20 * f.index)) < 6
    assert src.stopped_early is None


def test_empty_video_file(tmp_path: Path) -> None:
    path = tmp_path / "video.mp4"
    path.write_bytes(b"")
    with pytest.raises(InputError, match=r"empty or unreadable video: .*video\.mp4"):
        open_source(path)


def test_garbage_video_file(tmp_path: Path) -> None:
    path = tmp_path / "video.avi"
    path.write_bytes(np.random.default_rng(1).bytes(4000))
    with pytest.raises(InputError, match=r"empty or unreadable video: .*video\.avi"):
        open_source(path)


def test_truncated_mp4_is_unreadable(tmp_path: Path) -> None:
    full = tmp_path / "full.mp4"
    _write_video(full, 12, "mp4v")
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])  # index (moov) is lost
    with pytest.raises(InputError, match="empty or unreadable video"):
        open_source(cut)


def test_truncated_avi_stops_early(tmp_path: Path) -> None:
    full = tmp_path / "full.avi"
    _write_video(full, 20, "MJPG")
    data = full.read_bytes()
    movi = data.find(b"movi")  # frame data starts here, after a fixed-size header
    assert movi > 0
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: movi + (len(data) - movi) // 2])  # lose half the frames and the index
    src = open_source(cut)
    assert src.length == 20  # from the header
    items = list(src)  # must not raise
    assert 1 <= len(items) < 20
    assert src.stopped_early is not None
    assert "cut.avi" in src.stopped_early and f"after {len(items)} of the 20" in src.stopped_early


def test_close_stops_iteration(tmp_path: Path) -> None:
    path = tmp_path / "c.avi"
    _write_video(path, 5, "MJPG")
    src = open_source(path)
    it = iter(src)
    next(it)
    src.close()
    src.close()  # idempotent
    assert list(it) == []
    assert src.stopped_early is None


def test_read_capture_is_the_one_read_check(tmp_path: Path) -> None:
    """Frames until the end, then None (never an empty array): what videos, cameras and live streams read through."""
    path = tmp_path / "r.avi"
    _write_video(path, 3, "MJPG")
    cap = cv2.VideoCapture(str(path))
    try:
        got = [read_capture(cap) for _ in range(5)]
    finally:
        cap.release()
    assert [g is None for g in got] == [False, False, False, True, True]
    assert all(g.shape == (H, W, 3) for g in got[:3])
    assert read_capture(cap) is None  # a released capture reads nothing


def test_read_image_decodes_or_gives_none(tmp_path: Path) -> None:
    _write_images(tmp_path, ["ok.png"])
    (tmp_path / "bad.png").write_bytes(b"not a png")
    (tmp_path / "empty.png").write_bytes(b"")
    assert read_image(tmp_path / "ok.png").shape == (H, W, 3)
    for name in ("bad.png", "empty.png", "missing.png"):
        assert read_image(tmp_path / name) is None, name


# --- paths and cameras -------------------------------------------------------


def test_missing_path(tmp_path: Path) -> None:
    missing = tmp_path / "nope.mp4"
    with pytest.raises(InputError, match=r"no such file or folder: .*nope\.mp4"):
        open_source(str(missing))


def test_blank_spec() -> None:
    with pytest.raises(InputError, match="no source"):
        open_source("  ")


def test_camera_that_cannot_be_opened() -> None:
    with pytest.raises(InputError, match="camera 97"):
        open_source("97")


def test_stream_urls_are_recognised() -> None:
    for url in ("rtsp://cam/live", "http://127.0.0.1:8080/stream", "https://x/y.m3u8", "udp://@:5000",
                "rtmp://a/b", " rtsp://cam/live "):
        assert is_stream_url(url)
    for spec in ("0", "video.mp4", "/data/seq", "C:/clips/a.mp4", "c:\\clips\\a.mp4", "", "://x", "1http://x"):
        assert not is_stream_url(spec)


def test_a_stream_url_is_not_a_file_source() -> None:
    """open_source says where a URL goes; ettrack.runtime.live reads URLs with this module's one test of them."""
    from ettrack.runtime import live

    with pytest.raises(InputError, match=r"^rtsp://\.\.\. is a stream URL: ettrack\.runtime\.live\.LiveStream reads it"):
        open_source("rtsp://127.0.0.1:1/none")
    assert live.is_stream_url is is_stream_url


def test_digit_name_that_exists_is_a_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _write_images(tmp_path / "0", ["1.png"])
    monkeypatch.chdir(tmp_path)
    src = open_source("0")
    assert isinstance(src, ImageFolderSource) and not isinstance(src, CameraSource)


def test_errors_are_ettrack_errors(tmp_path: Path) -> None:
    with pytest.raises(EttrackError):
        open_source(tmp_path / "missing")


def test_to_bgr_conversions() -> None:
    assert to_bgr(np.zeros((4, 5), np.uint8)).shape == (4, 5, 3)
    assert to_bgr(np.zeros((4, 5, 1), np.uint8)).shape == (4, 5, 3)
    assert to_bgr(np.zeros((4, 5, 4), np.uint8)).shape == (4, 5, 3)
    out = to_bgr(np.full((2, 2, 3), 65535, np.uint16))
    assert out.dtype == np.uint8 and (out == 255).all()
    with pytest.raises(InputError, match="shape"):
        to_bgr(np.zeros((4, 5, 2), np.uint8))


# --- shared real sequences ---------------------------------------------------

BAG = SHARED / "vot_bag" / "bag.avi"
CROSSING = SHARED / "otb_crossing"


@pytest.mark.skipif(not BAG.is_file(), reason="shared vot_bag/bag.avi not present")
def test_shared_vot_bag_video() -> None:
    with open_source(BAG) as src:
        assert src.name == "bag" and src.frame_size == (480, 360)
        assert src.fps == pytest.approx(25.0) and src.length == 196
        n = sum(1 for _ in src)
    assert n == 196 and src.stopped_early is None


@pytest.mark.skipif(not CROSSING.is_dir(), reason="shared otb_crossing not present")
def test_shared_otb_crossing() -> None:
    with open_source(CROSSING) as src:
        assert src.name == "otb_crossing" and src.length == 120
        assert src.files[0].name == "0001.jpg" and src.files[-1].name == "0120.jpg"
        f = next(iter(src)).image
        assert f.ndim == 3 and f.shape[2] == 3 and f.dtype == np.uint8
