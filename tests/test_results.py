"""Result writers: incremental box/JSONL files, video output and drawing."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from ettrack.common.errors import InputError
from ettrack.runtime.boxes import parse_box
from ettrack.runtime.results import (
    COLORS,
    LOST_COLOR,
    BoxWriter,
    JsonlWriter,
    VideoWriter,
    draw_boxes,
    format_box_line,
)

from .bounds import FPS_REL

# --- BoxWriter ---------------------------------------------------------------


def test_box_writer_single_target(tmp_path: Path) -> None:
    p = tmp_path / "out" / "deeper" / "bag.txt"  # parents are created when asked
    with BoxWriter(p, 1, mkdirs=True) as w:
        w.write([(1, 2, 3, 4)])
        w.write([(1.23456, -0.00001, 100.5, 7.0)])
        assert w.lines_written == 2
    assert p.read_text() == "1.0000,2.0000,3.0000,4.0000\n1.2346,0.0000,100.5000,7.0000\n"
    # the lines read back as boxes
    assert parse_box(p.read_text().splitlines()[1]) == (1.2346, 0.0, 100.5, 7.0)


def test_box_writer_multi_target(tmp_path: Path) -> None:
    p = tmp_path / "multi.txt"
    with BoxWriter(p, 2) as w:
        w.write([(1, 2, 3, 4), (5, 6, 7, 8)])
        w.write(np.array([[1.5, 2, 3, 4], [5, 6, 7, 8.25]]))
        with pytest.raises(ValueError):
            w.write([(1, 2, 3, 4)])
    lines = p.read_text().splitlines()
    assert lines == [
        "1.0000,2.0000,3.0000,4.0000,5.0000,6.0000,7.0000,8.0000",
        "1.5000,2.0000,3.0000,4.0000,5.0000,6.0000,7.0000,8.2500",
    ]


def test_box_writer_flushes_each_line(tmp_path: Path) -> None:
    """Another reader sees every line before close (what survives a crash)."""
    p = tmp_path / "live.txt"
    w = BoxWriter(p)
    for i in range(3):
        w.write([(i, i, 10, 10)])
        assert len(p.read_text().splitlines()) == i + 1
    w.close()
    w.close()
    with pytest.raises(ValueError):
        w.write([(0, 0, 1, 1)])


def test_format_box_line_rejects_bad_box() -> None:
    with pytest.raises(ValueError):
        format_box_line([(1, 2, 3)])


# --- JsonlWriter -------------------------------------------------------------


def test_jsonl_writer(tmp_path: Path) -> None:
    p = tmp_path / "sub" / "track.jsonl"
    with JsonlWriter(p, mkdirs=True) as w:
        w.write(0, [(1, 2, 3, 4)])
        assert len(p.read_text().splitlines()) == 1  # flushed
        w.write(np.int64(1), [np.array([1.123456, 2, 3, 4])], scores=[np.float32(0.5)], time_ms=12.34567)
        w.write(2, [(1, 2, 3, 4), (5, 6, 7, 8)], scores=[float("nan"), 0.9], time_ms=3.0, extra={"lost": [True, False]})
        with pytest.raises(ValueError):
            w.write(3, [(1, 2, 3, 4)], extra={"frame": 9})
    recs = [json.loads(line) for line in p.read_text().splitlines()]
    assert recs[0] == {"frame": 0, "boxes": [[1.0, 2.0, 3.0, 4.0]], "scores": None, "time_ms": None}
    assert recs[1] == {"frame": 1, "boxes": [[1.1235, 2.0, 3.0, 4.0]], "scores": [0.5], "time_ms": 12.346}
    assert recs[2]["scores"] == [None, 0.9] and recs[2]["lost"] == [True, False]
    assert len(recs) == 3


# --- output path errors ------------------------------------------------------


def test_output_parent_is_a_file(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "out.txt"
    for make in (lambda: BoxWriter(target), lambda: JsonlWriter(target), lambda: VideoWriter(blocker / "v.avi", 10, (32, 32))):
        with pytest.raises(InputError, match=str(blocker)):
            make()


WRITERS = {
    "BoxWriter": lambda path, mkdirs: BoxWriter(path, mkdirs=mkdirs),
    "JsonlWriter": lambda path, mkdirs: JsonlWriter(path, mkdirs=mkdirs),
    "VideoWriter": lambda path, mkdirs: VideoWriter(path, 10, (32, 32), mkdirs=mkdirs),
}


@pytest.mark.parametrize("writer", sorted(WRITERS))
def test_missing_folder_is_created_only_when_asked(tmp_path: Path, writer: str) -> None:
    """The API's rule is the tools': a missing folder is an error naming it (nothing created), mkdirs=True makes it."""
    make = WRITERS[writer]
    target = tmp_path / "new" / "dir" / ("v.avi" if writer == "VideoWriter" else "out.txt")
    with pytest.raises(InputError) as info:
        make(target, False)
    assert str(info.value) == (f"cannot write output {target}: folder {target.parent} does not exist "
                               "(create it, or pass mkdirs=True)")
    assert not (tmp_path / "new").exists()
    w = make(target, True)
    w.close()
    assert target.is_file()


def test_one_folder_rule_for_the_writers_and_the_tools(tmp_path: Path) -> None:
    """check_output_folders (the tools, before any work) and the writers refuse and create alike."""
    from ettrack.runtime.cli_options import check_output_folders

    target = tmp_path / "a" / "b" / "out.txt"
    with pytest.raises(InputError) as tool:
        check_output_folders({"--output": target})
    with pytest.raises(InputError) as api:
        BoxWriter(target)
    assert str(tool.value) == str(api.value).replace("output", "--output", 1).replace("pass mkdirs=True",
                                                                                     "give --mkdirs")
    check_output_folders({"--output": target}, mkdirs=True)
    assert target.parent.is_dir() and not target.exists()
    (tmp_path / "file").write_text("x")
    under_file = tmp_path / "file" / "sub" / "out.txt"
    for call in (lambda: check_output_folders({"--output": under_file}, mkdirs=True),
                 lambda: BoxWriter(under_file, mkdirs=True)):
        with pytest.raises(InputError, match=f"{tmp_path / 'file'} is a file, not a folder"):
            call()


def test_output_is_a_folder(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"cannot write output file"):
        BoxWriter(tmp_path)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores permissions")
def test_output_not_writable(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(InputError, match=str(ro)):
            BoxWriter(ro / "a.txt")
        with pytest.raises(InputError, match=str(ro)):
            BoxWriter(ro / "new" / "a.txt")
        with pytest.raises(InputError, match=f"cannot create folder {ro / 'new'}"):
            BoxWriter(ro / "new" / "a.txt", mkdirs=True)
        with pytest.raises(InputError, match=str(ro)):
            VideoWriter(ro / "a.avi", 10, (32, 32))
    finally:
        ro.chmod(0o700)


# --- VideoWriter -------------------------------------------------------------


@pytest.mark.parametrize("ext", ["avi", "mp4"])
def test_video_writer_round_trip(tmp_path: Path, ext: str) -> None:
    p = tmp_path / "vis" / f"out.{ext}"
    with VideoWriter(p, 12.0, (64, 48), mkdirs=True) as vw:
        assert vw.fourcc == ("MJPG" if ext == "avi" else "mp4v")
        for i in range(6):
            vw.write(np.full((48, 64, 3), 20 * i, np.uint8))
        vw.write(np.full((96, 128, 3), 200, np.uint8))  # other size: resized, not dropped
        vw.write(np.full((48, 64), 220, np.uint8))  # gray: converted
        assert vw.frames_written == 8
    cap = cv2.VideoCapture(str(p))
    assert cap.isOpened()
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(12.0, rel=FPS_REL)
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    assert len(frames) == 8 and frames[0].shape == (48, 64, 3)
    assert abs(float(frames[-1].mean()) - 220) < 6


def test_video_writer_fps_fallback(tmp_path: Path) -> None:
    with VideoWriter(tmp_path / "a.avi", None, (32, 32)) as vw:
        assert vw.fps == 30.0
    with VideoWriter(tmp_path / "b.avi", 0.0, (32, 32), default_fps=15) as vw:
        assert vw.fps == 15.0


@pytest.mark.parametrize("name", ["out.gif", "out"])
def test_video_writer_bad_extension(tmp_path: Path, name: str) -> None:
    with pytest.raises(InputError, match="unsupported extension"):
        VideoWriter(tmp_path / name, 10, (32, 32))


# --- draw_boxes --------------------------------------------------------------


def test_draw_boxes_colours_and_copy() -> None:
    frame = np.zeros((120, 160, 3), np.uint8)
    out = draw_boxes(frame, [(10, 20, 30, 40), (80, 60, 50, 40)], scores=[0.91, 0.42])
    assert out is not frame and not frame.any()  # input untouched
    assert out.shape == frame.shape and out.dtype == np.uint8
    # left edge of each rectangle carries its colour
    assert tuple(int(c) for c in out[40, 10]) == COLORS[0]
    assert tuple(int(c) for c in out[80, 80]) == COLORS[1]
    # score text was drawn (pixels in the target colour above box 2, outside the rectangle)
    band = out[40:58, 80:130]
    assert (band == np.array(COLORS[1], np.uint8)).all(axis=-1).any()


def test_draw_boxes_shows_the_status() -> None:
    """A lost box is grey and dashed, tagged "lost"; an uncertain one thin, tagged "?"; tracking as before."""
    frame = np.zeros((120, 160, 3), np.uint8)
    box = [(40, 40, 60, 50)]
    tracking = draw_boxes(frame, box, scores=[0.99], statuses=["tracking"])
    assert np.array_equal(tracking, draw_boxes(frame, box, scores=[0.99])), "tracking: drawn as without statuses"
    lost = draw_boxes(frame, box, scores=[0.2], statuses=["lost"])
    left_edge = lost[40:91, 40]
    grey = (left_edge == np.array(LOST_COLOR, np.uint8)).all(axis=-1)
    assert grey.any() and not grey.all(), "a dashed grey edge: segments and gaps"
    assert not (lost[40:91, 40] == np.array(COLORS[0], np.uint8)).all(axis=-1).any(), "never the tracking colour"
    assert not np.array_equal(lost[40:91, 40], tracking[40:91, 40])
    band = lost[20:40, 40:160]  # the tag above the box: score and "lost", wider than the score alone
    just_score = draw_boxes(frame, box, scores=[0.2], statuses=["tracking"])[20:40, 40:160]
    assert band.any(axis=(0, 2)).sum() > just_score.any(axis=(0, 2)).sum()
    uncertain = draw_boxes(np.zeros((480, 640, 3), np.uint8), [(100, 100, 200, 150)], statuses=["uncertain"])
    thick = draw_boxes(np.zeros((480, 640, 3), np.uint8), [(100, 100, 200, 150)], statuses=["tracking"])
    assert (uncertain[150, 95:106] != 0).any(axis=-1).sum() < (thick[150, 95:106] != 0).any(axis=-1).sum()


def test_draw_boxes_edge_cases() -> None:
    gray = np.zeros((50, 60), np.uint8)
    out = draw_boxes(gray, [(float("nan"), 0, 1, 1), (-20, -20, 200, 200), (0, 0, 10, 10)], scores=[None, 0.5, math.inf])
    assert out.shape == (50, 60, 3)
    out2 = draw_boxes(np.zeros((50, 60, 3), np.uint8), [])
    assert not out2.any()
    out3 = draw_boxes(np.zeros((50, 60, 3), np.uint8), [(5, 5, 20, 20)], labels=["car"])
    assert out3.any()
