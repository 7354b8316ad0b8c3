"""Benchmark dataset readers: every layout built in tmp_path, the OTB/UAV/NfS quirks, and the bundled real clips."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from ettrack.common.errors import InputError
from ettrack.common.geometry import polygon_to_box
from ettrack.eval.datasets import (
    FORMATS,
    DatasetLoad,
    LoadFailure,
    Sequence,
    load_dataset,
)
from ettrack.runtime.boxes import read_ground_truth

from . import conftest
from .bounds import (
    DECIMALS_6_ABS,
    DECIMALS_8_ABS,
    F64_CHAIN,
    F64_FEW_ULPS,
    VOT_BAG_AREA_REL,
    VOT_RECT_CENTRE_ABS,
    VOT_RECT_SIDE_ABS,
)

SHARED_DATA = conftest.SHARED / "data"

_JPG = cv2.imencode(".jpg", np.full((8, 8, 3), 127, np.uint8))[1].tobytes()


def frames(folder: Path, n: int, *, start: int = 1, digits: int = 4, ext: str = ".jpg") -> list[Path]:
    """n tiny jpgs named start.., zero-padded (one cv2-encoded image written n times: fast)."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(start, start + n):
        p = folder / f"{i:0{digits}d}{ext}"
        p.write_bytes(_JPG)
        out.append(p)
    return out


def gt_lines(n: int, sep: str = ",", x0: int = 10) -> str:
    """n lines 'x,y,w,h' with x = x0 + i so a row tells which frame it belongs to."""
    return "".join(f"{x0 + i}{sep}20{sep}30{sep}40\n" for i in range(n))


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def only(load: DatasetLoad, name: str) -> Sequence:
    matches = [s for s in load.sequences if s.name == name]
    assert len(matches) == 1, (name, load.names, load.failures)
    return matches[0]


# --------------------------------------------------------------------------- #
# read_ground_truth
# --------------------------------------------------------------------------- #


def test_read_ground_truth_separators_and_nan(tmp_path: Path) -> None:
    f = write(
        tmp_path / "gt.txt",
        "1,2,3,4\n5\t6\t7\t8\n9 10  11 12\n13, 14 ,15,16\n\nNaN,NaN,NaN,NaN\n17,18,19,20,\n# comment\nnan nan nan nan\n",
    )
    gt = read_ground_truth(f)
    assert gt.dtype == np.float64 and gt.shape == (7, 4)
    np.testing.assert_array_equal(gt[:4], [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [13, 14, 15, 16]])
    assert np.isnan(gt[4]).all() and np.isnan(gt[6]).all()
    np.testing.assert_array_equal(gt[5], [17, 18, 19, 20])


@pytest.mark.parametrize(
    "text, match",
    [
        ("1,2,3\n", "3 numbers"),
        ("1,2,3,4\n1,2,x,4\n", "line 2"),
        ("1,,3,4\n", "line 1"),
        ("1,2,3,1e999\n", "out of range"),
        ("\n\n", "empty"),
    ],
)
def test_read_ground_truth_errors(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(InputError, match=match):
        read_ground_truth(write(tmp_path / "gt.txt", text))


def test_read_ground_truth_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        read_ground_truth(tmp_path / "nope.txt")


def test_polygon_axis_aligned_rectangle_by_hand() -> None:
    # rectangle (10,20)-(40,60) as a polygon: cx = 25, cy = 40; min/max rectangle 30 x 40;
    # A1 = |p1p2| * |p2p3| = 30 * 40 = 1200 = A2 -> s = 1; w = 30 + 1 = 31, h = 40 + 1 = 41
    poly = [10, 20, 40, 20, 40, 60, 10, 60]
    # pysot: x = cx - (w - 1) / 2 = 25 - 15 = 10, y = 40 - 20 = 20
    np.testing.assert_allclose(polygon_to_box(poly), [10, 20, 31, 41], rtol=F64_CHAIN)


def test_polygon_rotated_square_by_hand() -> None:
    # a 45-degree diamond around (50, 50): vertices (50,40), (60,50), (50,60), (40,50)
    # A1 = sqrt(200) * sqrt(200) = 200; min/max rectangle 20 x 20 -> A2 = 400; s = sqrt(1/2)
    # w = h = 20 / sqrt(2) + 1 = 15.1421356...; pysot x = y = 50 - (w - 1) / 2 = 50 - 7.0710678 = 42.9289322
    w = 20 / math.sqrt(2) + 1
    box = polygon_to_box([50, 40, 60, 50, 50, 60, 40, 50])
    np.testing.assert_allclose(box, [50 - (w - 1) / 2, 50 - (w - 1) / 2, w, w], rtol=F64_CHAIN)
    np.testing.assert_allclose(box, [42.92893219, 42.92893219, 15.14213562, 15.14213562], atol=DECIMALS_8_ABS)


def test_read_ground_truth_polygons(tmp_path: Path) -> None:
    f = write(tmp_path / "groundtruth.txt", "10,20,40,20,40,60,10,60\n1,2,3,4\n")
    np.testing.assert_allclose(read_ground_truth(f), [[10, 20, 31, 41], [1, 2, 3, 4]], rtol=F64_CHAIN)
    with pytest.raises(ValueError):
        polygon_to_box([1, 2, 3, 4])


# --------------------------------------------------------------------------- #
# OTB
# --------------------------------------------------------------------------- #


def test_otb_basic_and_multi_target(tmp_path: Path) -> None:
    root = tmp_path / "OTB100"
    frames(root / "Basketball" / "img", 4)
    write(root / "Basketball" / "groundtruth_rect.txt", gt_lines(4, sep="\t"))
    frames(root / "Jogging" / "img", 3)
    write(root / "Jogging" / "groundtruth_rect.1.txt", gt_lines(3))
    write(root / "Jogging" / "groundtruth_rect.2.txt", gt_lines(3, x0=100))
    frames(root / "Human4" / "img", 2)
    write(root / "Human4" / "groundtruth_rect.1.txt", "\n")  # empty in the official download
    write(root / "Human4" / "groundtruth_rect.2.txt", gt_lines(2))
    load = load_dataset(root, "otb")
    assert load.names == ["Basketball", "Human4-2", "Jogging-1", "Jogging-2"]
    assert load.failures == []
    b = only(load, "Basketball")
    assert [p.name for p in b.frames] == ["0001.jpg", "0002.jpg", "0003.jpg", "0004.jpg"]
    assert b.init_box == (10.0, 20.0, 30.0, 40.0) and b.ground_truth.shape == (4, 4)
    assert b.tags == [] and b.attributes == {} and b.visible is None and b.path == root / "Basketball"
    assert only(load, "Jogging-2").init_box[0] == 100.0
    assert only(load, "Jogging-1").frames == only(load, "Jogging-2").frames
    # the folder name selects both targets
    assert load_dataset(root, "otb", ["Jogging"]).names == ["Jogging-1", "Jogging-2"]
    assert load_dataset(root, "OTB", ["Jogging-2", "Basketball"]).names == ["Basketball", "Jogging-2"]


def test_otb_frame_range_david(tmp_path: Path) -> None:
    root = tmp_path / "otb"
    frames(root / "David" / "img", 770)  # 0001..0770; the annotation covers 300..770
    write(root / "David" / "groundtruth_rect.txt", gt_lines(471))
    seq = only(load_dataset(root, "otb"), "David")
    assert len(seq) == 471
    assert seq.frames[0].name == "0300.jpg" and seq.frames[-1].name == "0770.jpg"
    assert seq.init_box[0] == 10.0  # first annotation line belongs to frame 300


def test_otb_frame_range_blurcar1_and_tiger1(tmp_path: Path) -> None:
    root = tmp_path / "otb"
    frames(root / "BlurCar1" / "img", 988)
    write(root / "BlurCar1" / "groundtruth_rect.txt", gt_lines(742))
    frames(root / "Tiger1" / "img", 354)
    write(root / "Tiger1" / "groundtruth_rect.txt", gt_lines(354))
    load = load_dataset(root, "otb")
    car = only(load, "BlurCar1")
    assert len(car) == 742 and car.frames[0].name == "0247.jpg" and car.frames[-1].name == "0988.jpg"
    tiger = only(load, "Tiger1")
    # initOmit 5: frames 1-5 and their boxes dropped, tracking starts at frame 6
    assert len(tiger) == 349 and tiger.frames[0].name == "0006.jpg"
    assert tiger.init_box[0] == 15.0  # line 6 (x0 + 5)


def test_otb_count_mismatch_is_a_failure_not_an_abort(tmp_path: Path) -> None:
    root = tmp_path / "otb"
    frames(root / "Good" / "img", 3)
    write(root / "Good" / "groundtruth_rect.txt", gt_lines(3))
    frames(root / "Bad" / "img", 5)
    write(root / "Bad" / "groundtruth_rect.txt", gt_lines(4))
    frames(root / "David" / "img", 500)  # too few images for the 300..770 range
    write(root / "David" / "groundtruth_rect.txt", gt_lines(471))
    (root / "Empty" / "img").mkdir(parents=True)
    write(root / "Empty" / "groundtruth_rect.txt", gt_lines(3))
    frames(root / "Garbled" / "img", 2)
    write(root / "Garbled" / "groundtruth_rect.txt", "1,2,3,4\nhello\n")
    frames(root / "ZeroBox" / "img", 2)
    write(root / "ZeroBox" / "groundtruth_rect.txt", "0,0,0,0\n1,2,3,4\n")
    load = load_dataset(root, "otb")
    assert load.names == ["Good"]
    reasons = dict(load.failures)
    assert set(reasons) == {"Bad", "David", "Empty", "Garbled", "ZeroBox"}
    assert "5 frames but 4 ground-truth boxes" in reasons["Bad"]
    assert "201 frames but 471" in reasons["David"]
    assert "no images" in reasons["Empty"]
    assert "line 2" in reasons["Garbled"]
    assert "first ground-truth box" in reasons["ZeroBox"]
    assert all(isinstance(f, LoadFailure) for f in load.failures)
    # a requested sequence that fails is reported as a failure, not as "not found"
    load = load_dataset(root, "otb", ["Bad"])
    assert load.sequences == [] and [f.name for f in load.failures] == ["Bad"]


def test_otb_tags_from_attribute_file(tmp_path: Path) -> None:
    root = tmp_path / "otb"
    frames(root / "Car4" / "img", 2)
    write(root / "Car4" / "groundtruth_rect.txt", gt_lines(2))
    write(root / "Car4" / "attrs.txt", "IV, SV\n")
    assert only(load_dataset(root, "otb"), "Car4").tags == ["IV", "SV"]


# --------------------------------------------------------------------------- #
# UAV123
# --------------------------------------------------------------------------- #


def test_uav123_layout_nan_rows_and_split_sequences(tmp_path: Path) -> None:
    root = tmp_path / "UAV123"
    frames(root / "data_seq" / "UAV123" / "bike1", 3, digits=6)
    write(root / "anno" / "UAV123" / "bike1.txt", "1,2,3,4\nNaN,NaN,NaN,NaN\n5,6,7,8\n")
    # bird1_1 is frames 1..253 of data_seq/UAV123/bird1; bird1_2 (775..1477) is not there
    frames(root / "data_seq" / "UAV123" / "bird1", 300, digits=6)
    write(root / "anno" / "UAV123" / "bird1_1.txt", gt_lines(253))
    write(root / "anno" / "UAV123" / "bird1_2.txt", gt_lines(703))
    write(root / "anno" / "UAV123" / "att" / "bike1.txt", "1,0,0\n")  # attribute files are not sequences
    load = load_dataset(root, "uav")
    assert load.names == ["bike1", "bird1_1"]
    bike = only(load, "bike1")
    assert np.isnan(bike.ground_truth[1]).all() and bike.ground_truth.shape == (3, 4)
    bird = only(load, "bird1_1")
    assert len(bird) == 253 and bird.frames[-1].name == "000253.jpg"
    assert dict(load.failures)["bird1_2"].startswith("no frames numbered 775..1477")


def test_uav_flat_layout(tmp_path: Path) -> None:
    root = tmp_path / "uav"
    frames(root / "data_seq" / "car1_s", 2, digits=6)
    write(root / "anno" / "car1_s.txt", gt_lines(2))
    assert load_dataset(root, "uav123").names == ["car1_s"]


# --------------------------------------------------------------------------- #
# Need for Speed
# --------------------------------------------------------------------------- #


def test_nfs_30fps_layout(tmp_path: Path) -> None:
    root = tmp_path / "nfs"
    frames(root / "airboard_1" / "30" / "airboard_1", 3, digits=5)
    # <id> xmin ymin xmax ymax frame lost occluded generated "label"
    write(
        root / "airboard_1" / "30" / "airboard_1.txt",
        "".join(f'1 {10 + i} 20 {40 + i} 60 {i} 0 0 0 "board"\n' for i in range(3)),
    )
    # 240 fps annotation next to 30 fps frames (8x longer): subsampled [0::8]
    frames(root / "ball" / "30" / "ball", 4, digits=5)
    write(root / "ball" / "30" / "ball.txt", "".join(f"1 {i} 0 {i + 10} 10 {i} 0 0 0 x\n" for i in range(32)))
    # flattened layout
    frames(root / "simple" / "img", 2)
    write(root / "simple" / "groundtruth.txt", gt_lines(2))
    load = load_dataset(root, "nfs")
    assert load.names == ["airboard_1", "ball", "simple"] and load.failures == []
    air = only(load, "airboard_1")
    np.testing.assert_array_equal(air.ground_truth[0], [10, 20, 30, 40])  # w = xmax - xmin, h = ymax - ymin
    ball = only(load, "ball")
    np.testing.assert_array_equal(ball.ground_truth[:, 0], [0, 8, 16, 24])
    assert only(load, "simple").init_box == (10.0, 20.0, 30.0, 40.0)


def test_nfs_off_by_one_is_trimmed(tmp_path: Path) -> None:
    root = tmp_path / "nfs"
    frames(root / "bee" / "30" / "bee", 5, digits=5)
    write(root / "bee" / "30" / "bee.txt", "".join(f"1 {i} 0 {i + 10} 10\n" for i in range(4)))
    seq = only(load_dataset(root, "nfs"), "bee")
    assert len(seq) == 4 and seq.frames[-1].name == "00004.jpg"


# --------------------------------------------------------------------------- #
# LaSOT
# --------------------------------------------------------------------------- #


def test_lasot_flags_and_layouts(tmp_path: Path) -> None:
    root = tmp_path / "LaSOT"
    seq_dir = root / "airplane" / "airplane-1"
    frames(seq_dir / "img", 4, digits=8)
    write(seq_dir / "groundtruth.txt", gt_lines(4))
    write(seq_dir / "full_occlusion.txt", "0,0,1,0")
    write(seq_dir / "out_of_view.txt", "0,0,0,1\n")
    write(seq_dir / "nlp.txt", "white airplane\n")
    flat = root / "bear-2"  # root/<class-idx> directly
    frames(flat / "img", 2, digits=8)
    write(flat / "groundtruth.txt", gt_lines(2))
    bad = root / "cat" / "cat-3"
    frames(bad / "img", 3, digits=8)
    write(bad / "groundtruth.txt", gt_lines(3))
    write(bad / "out_of_view.txt", "0,1")
    load = load_dataset(root, "lasot")
    assert load.names == ["airplane-1", "bear-2"]
    a = only(load, "airplane-1")
    assert a.attributes["full_occlusion"].tolist() == [False, False, True, False]
    assert a.attributes["out_of_view"].tolist() == [False, False, False, True]
    assert a.visible.tolist() == [True, True, False, False]
    assert a.meta["nlp"] == "white airplane"
    assert only(load, "bear-2").visible is None
    assert "2 values for 3 frames" in dict(load.failures)["cat-3"]


def test_lasot_testing_set_list(tmp_path: Path) -> None:
    root = tmp_path / "LaSOT"
    for name in ("airplane-1", "airplane-2", "bear-4"):
        frames(root / name.split("-")[0] / name / "img", 2, digits=8)
        write(root / name.split("-")[0] / name / "groundtruth.txt", gt_lines(2))
    write(root / "testing_set.txt", "bear-4\nairplane-1\ncat-9\n")
    load = load_dataset(root, "lasot")
    assert load.names == ["bear-4", "airplane-1"]  # the listed ones, in list order; airplane-2 is training
    assert [f.name for f in load.failures] == ["cat-9"]


# --------------------------------------------------------------------------- #
# GOT-10k
# --------------------------------------------------------------------------- #


def test_got10k_val_and_test(tmp_path: Path) -> None:
    val = tmp_path / "GOT-10k" / "val"
    s1 = val / "GOT-10k_Val_000001"
    frames(s1, 3, digits=8)
    write(s1 / "groundtruth.txt", gt_lines(3))
    write(s1 / "cover.label", "8\n0\n5\n")
    write(s1 / "absence.label", "0\n1\n0\n")
    write(s1 / "meta_info.ini", "[METAINFO]\nobject_class: ant\nresolution: (1280, 720)\n")
    load = load_dataset(val, "got10k")
    seq = only(load, "GOT-10k_Val_000001")
    assert seq.attributes["cover"].tolist() == [8, 0, 5]
    assert seq.attributes["absence"].tolist() == [False, True, False]
    assert seq.visible.tolist() == [True, False, True]  # cover > 0, as the toolkit scores
    assert seq.meta == {"object_class": "ant", "resolution": "(1280, 720)"}

    test = tmp_path / "GOT-10k" / "test"
    t1 = test / "GOT-10k_Test_000002"
    frames(t1, 5, digits=8)
    write(t1 / "groundtruth.txt", "1,2,3,4\n")
    t0 = test / "GOT-10k_Test_000001"
    frames(t0, 2, digits=8)
    write(t0 / "groundtruth.txt", "5,6,7,8\n")
    write(test / "list.txt", "GOT-10k_Test_000002\nGOT-10k_Test_000001\nGOT-10k_Test_000009\n")
    load = load_dataset(test, "got-10k")
    assert load.names == ["GOT-10k_Test_000002", "GOT-10k_Test_000001"]  # list.txt order
    t = only(load, "GOT-10k_Test_000002")
    assert t.ground_truth.shape == (5, 4) and t.init_box == (1.0, 2.0, 3.0, 4.0)
    assert np.isnan(t.ground_truth[1:]).all()
    assert [f.name for f in load.failures] == ["GOT-10k_Test_000009"]


def test_got10k_root_above_the_splits_explains_the_layout(tmp_path: Path) -> None:
    s = tmp_path / "GOT-10k" / "val" / "GOT-10k_Val_000001"
    frames(s, 2)
    write(s / "groundtruth.txt", gt_lines(2))
    with pytest.raises(InputError, match="split folder"):
        load_dataset(tmp_path / "GOT-10k", "got10k")


# --------------------------------------------------------------------------- #
# TrackingNet
# --------------------------------------------------------------------------- #


def test_trackingnet_chunks(tmp_path: Path) -> None:
    root = tmp_path / "TrackingNet"
    frames(root / "TRAIN_0" / "frames" / "abc_1", 12, start=0, digits=1)  # 0.jpg .. 11.jpg
    write(root / "TRAIN_0" / "anno" / "abc_1.txt", gt_lines(12))
    frames(root / "TEST" / "frames" / "xyz_2", 3, start=0, digits=1)
    write(root / "TEST" / "anno" / "xyz_2.txt", "1,2,3,4\n")
    load = load_dataset(root, "trackingnet")
    assert load.names == ["xyz_2", "abc_1"]  # chunk order TEST < TRAIN_0
    a = only(load, "abc_1")
    assert [p.name for p in a.frames[:3]] == ["0.jpg", "1.jpg", "2.jpg"] and a.frames[-1].name == "11.jpg"
    assert a.init_box[0] == 10.0 and a.ground_truth[11, 0] == 21.0
    t = only(load, "xyz_2")
    assert np.isnan(t.ground_truth[1:]).all()
    # one chunk as the root
    assert load_dataset(root / "TEST", "trackingnet").names == ["xyz_2"]


# --------------------------------------------------------------------------- #
# VOT
# --------------------------------------------------------------------------- #


def test_vot_layout(tmp_path: Path) -> None:
    root = tmp_path / "vot2018"
    frames(root / "ants1" / "color", 3, digits=8)
    write(root / "ants1" / "groundtruth.txt", "10,20,40,20,40,60,10,60\n" * 3)
    write(root / "ants1" / "occlusion.tag", "0\n1\n")  # shorter than the sequence: zero-padded
    frames(root / "bag", 2, digits=8)  # images directly in the sequence folder
    write(root / "bag" / "groundtruth.txt", gt_lines(2))
    load = load_dataset(root, "vot")
    assert load.names == ["ants1", "bag"]
    ants = only(load, "ants1")
    assert ants.init_box == (10.0, 20.0, 31.0, 41.0)
    assert ants.attributes["occlusion"].tolist() == [False, True, False]
    assert only(load, "bag").init_box == (10.0, 20.0, 30.0, 40.0)
    write(root / "list.txt", "bag\n")
    assert load_dataset(root, "vot").names == ["bag"]


# --------------------------------------------------------------------------- #
# Generic folders
# --------------------------------------------------------------------------- #


def test_folder_layout(tmp_path: Path) -> None:
    root = tmp_path / "mine"
    frames(root / "a" / "img", 2)
    write(root / "a" / "groundtruth.txt", gt_lines(2))
    frames(root / "b", 3, ext=".png")
    write(root / "b" / "b.txt", gt_lines(3, sep=" "))
    (root / "notes").mkdir()  # no ground truth: not a sequence
    load = load_dataset(root, "folder")
    assert load.names == ["a", "b"] and load.failures == []
    assert only(load, "b").frames[0].suffix == ".png"
    # a sequence folder as the root
    assert load_dataset(root / "a", "folder").names == ["a"]


# --------------------------------------------------------------------------- #
# Request errors
# --------------------------------------------------------------------------- #


def test_unknown_format_lists_the_valid_ones(tmp_path: Path) -> None:
    with pytest.raises(InputError) as exc:
        load_dataset(tmp_path, "imagenet")
    for fmt in FORMATS:
        assert fmt in str(exc.value)


def test_missing_root_and_empty_root(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found.*img/"):
        load_dataset(tmp_path / "nowhere", "otb")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError) as exc:
        load_dataset(tmp_path / "empty", "lasot")
    assert str(tmp_path / "empty") in str(exc.value) and "groundtruth.txt" in str(exc.value)
    f = write(tmp_path / "file.txt", "x")
    with pytest.raises(InputError, match="not a folder"):
        load_dataset(f, "vot")


def test_unknown_sequence_names_are_named(tmp_path: Path) -> None:
    frames(tmp_path / "a", 2)
    write(tmp_path / "a" / "groundtruth.txt", gt_lines(2))
    with pytest.raises(InputError) as exc:
        load_dataset(tmp_path, "folder", ["a", "zebra", "yak"])
    assert "zebra" in str(exc.value) and "yak" in str(exc.value) and "'a'" not in str(exc.value)
    assert load_dataset(tmp_path, "folder", []).names == ["a"]  # empty list: everything


def test_duplicate_names_are_made_unique(tmp_path: Path) -> None:
    root = tmp_path / "TrackingNet"
    for chunk in ("TRAIN_0", "TRAIN_1"):
        frames(root / chunk / "frames" / "same", 2, start=0, digits=1)
        write(root / chunk / "anno" / "same.txt", gt_lines(2))
    load = load_dataset(root, "trackingnet")
    assert load.names == ["TRAIN_0/frames/same", "TRAIN_1/frames/same"]
    assert len(load_dataset(root, "trackingnet", ["same"])) == 2


# --------------------------------------------------------------------------- #
# The bundled real sequences (../shared), skipped when absent
# --------------------------------------------------------------------------- #


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not available (../shared is absent)")
    return path


@pytest.mark.parametrize("fmt", ["otb", "folder"])
def test_real_otb_crossing(fmt: str) -> None:
    root = _need(SHARED_DATA / "otb_crossing").parent
    load = load_dataset(root, fmt, ["otb_crossing"])
    assert load.failures == []
    seq = only(load, "otb_crossing")
    assert len(seq) == 120 and seq.ground_truth.shape == (120, 4)
    assert seq.frames[0].name == "0001.jpg" and seq.frames[-1].name == "0120.jpg"
    assert seq.init_box == (205.0, 151.0, 17.0, 50.0)  # tab-separated first line
    assert np.all(np.isfinite(seq.ground_truth))
    img = cv2.imread(str(seq.frames[0]))
    assert img is not None
    # the sequence folder itself as the root
    one = load_dataset(SHARED_DATA / "otb_crossing", fmt)
    assert one.names == ["otb_crossing"] and len(one.sequences[0]) == 120


def test_real_vot_bag(tmp_path: Path) -> None:
    """vot_bag ships a video, polygons and axis-aligned boxes; lay it out as a VOT sequence and compare."""
    src = _need(SHARED_DATA / "vot_bag")
    cap = cv2.VideoCapture(str(src / "bag.avi"))
    n_video = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    polygons = np.loadtxt(src / "groundtruth_polygon.txt", delimiter=",")
    rects = read_ground_truth(src / "groundtruth_rect.txt")
    assert n_video == len(polygons) == len(rects) == 196
    seq_dir = tmp_path / "vot" / "bag"
    frames(seq_dir / "color", n_video, digits=8)  # stand-ins: the reader lists images, it does not decode them
    shutil.copy(src / "groundtruth_polygon.txt", seq_dir / "groundtruth.txt")
    seq = only(load_dataset(tmp_path / "vot", "vot"), "bag")
    gt = seq.ground_truth
    assert gt.shape == (196, 4)
    np.testing.assert_allclose(gt, polygon_to_box(polygons), rtol=F64_FEW_ULPS)  # the same function

    # How the two shipped files relate: groundtruth_rect.txt is the polygon's min/max enclosing
    # rectangle, rounded to 2 decimals ...
    xs, ys = polygons[:, 0::2], polygons[:, 1::2]
    enclosing = np.stack([xs.min(1), ys.min(1), xs.max(1) - xs.min(1), ys.max(1) - ys.min(1)], axis=1)
    np.testing.assert_allclose(rects, enclosing, atol=VOT_RECT_SIDE_ABS)
    # ... while the pysot box keeps the same centre (pysot centre x + (w-1)/2 = the rectangle's
    # midpoint, within 0.01 px) and shrinks it to the polygon's area: (w-1)(h-1) = shoelace area.
    np.testing.assert_allclose(gt[:, :2] + (gt[:, 2:] - 1) / 2, rects[:, :2] + rects[:, 2:] / 2,
                               atol=VOT_RECT_CENTRE_ABS)
    xs, ys = polygons[:, 0::2], polygons[:, 1::2]
    area = 0.5 * np.abs(np.sum(xs * np.roll(ys, -1, 1) - ys * np.roll(xs, -1, 1), axis=1))
    np.testing.assert_allclose((gt[:, 2] - 1) * (gt[:, 3] - 1), area, rtol=VOT_BAG_AREA_REL)
    # so the pysot box is smaller than groundtruth_rect.txt when the bag is rotated (down to 0.45 of its
    # area), never larger by more than the +1 px
    ratio = gt[:, 2] * gt[:, 3] / (rects[:, 2] * rects[:, 3])
    assert 0.4 < ratio.min() < 0.5 and ratio.max() < 1.05
    assert seq.init_box == pytest.approx((312.642051, 146.887786, 106.130898, 96.414429), abs=DECIMALS_6_ABS)


def test_symlinked_sequence_keeps_its_link_name(tmp_path):
    import cv2
    import numpy as np

    from ettrack.eval.datasets import load_dataset

    real = tmp_path / "store" / "real_name"
    (real / "img").mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(real / "img" / f"{i + 1:04d}.jpg"), np.zeros((20, 20, 3), np.uint8))
    (real / "groundtruth_rect.txt").write_text("1,1,5,5\n" * 3)
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "Alias").symlink_to(real, target_is_directory=True)
    assert [s.name for s in load_dataset(tmp_path / "ds", "otb").sequences] == ["Alias"]


# -- the registry: one module per benchmark family -------------------------------------------------


def test_registry_one_module_per_family() -> None:
    """Each format is its own module of ettrack.eval.datasets, registered under its name with its layout; the
    names other code imports stay importable from the package."""
    import importlib

    import ettrack.eval.datasets as datasets

    assert FORMATS == ("otb", "uav", "nfs", "lasot", "got10k", "trackingnet", "vot", "folder")
    for name in FORMATS:
        module = importlib.import_module(f"ettrack.eval.datasets.{name}")
        fmt = datasets.REGISTRY[name]
        assert (fmt.name, fmt.layout, fmt.discover) == (module.FORMAT, module.LAYOUT, module.discover)
        assert datasets.LAYOUTS[name] == module.LAYOUT
    for public in ("Sequence", "LoadFailure", "DatasetLoad", "load_dataset", "read_ground_truth", "OTB_FRAME_RANGES",
                   "UAV123_SPLITS", "NFS_LENGTH_FIXES", "FORMATS", "LAYOUTS"):
        assert public in datasets.__all__ and hasattr(datasets, public), public
    assert datasets.read_ground_truth is read_ground_truth  # the one reader, re-exported
    assert len(datasets.UAV123_SPLITS) == 51 and len(datasets.OTB_FRAME_RANGES) == 9


def test_aliases_resolve_through_the_registry(tmp_path: Path) -> None:
    root = tmp_path / "got"
    frames(root / "a", 3, digits=8)
    (root / "a" / "groundtruth.txt").write_text("1,2,3,4\n")
    for alias in ("got-10k", "GOT10K"):
        load = load_dataset(root, alias)
        assert load.fmt == "got10k" and load.names == ["a"]
