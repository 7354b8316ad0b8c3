"""Box parsing, groundtruth files and validation."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ettrack.common.errors import BoxError, InputError
from ettrack.common.geometry import polygon_to_box
from ettrack.runtime.boxes import parse_box, read_init_file, validate_box

from . import conftest
from .bounds import F64_CHAIN, HAND_DECIMALS_REL, VOT_RECT_CENTRE_ABS

SHARED = conftest.SHARED / "data"

# --- parse_box ---------------------------------------------------------------


@pytest.mark.parametrize(
    "text",
    [
        "10,20,30,40",
        "10, 20, 30, 40",
        "10 ,20 , 30,40",
        "10\t20\t30\t40",
        "10 20   30 40",
        "  10,20,30,40\n",
        "(10, 20, 30, 40)",
        "[10,20,30,40]",
        "1e1,2E1,+30,40.",
        "10.0,20.00,30,.4e2",
    ],
)
def test_parse_box_formats(text: str) -> None:
    assert parse_box(text) == (10.0, 20.0, 30.0, 40.0)


def test_parse_box_negative_and_fractional() -> None:
    assert parse_box("-5.5,-0.25,3.125,7") == (-5.5, -0.25, 3.125, 7.0)


@pytest.mark.parametrize(
    "text",
    [
        "",
        "   ",
        "1,2,3",
        "1,2,3,4,5",
        "1,,2,3,4",
        "1,2,3,4,",
        "a,b,c,d",
        "1,2,3,x",
        "1,2,nan,4",
        "1,2,inf,4",
        "1,2,3,1e999",
        "1_0,2,3,4",
        "0x10,2,3,4",
        "1;2;3;4",
        "(1,2,3,4",
    ],
)
def test_parse_box_malformed(text: str) -> None:
    with pytest.raises(BoxError) as info:
        parse_box(text)
    assert repr(text) in str(info.value)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
separator = st.sampled_from([",", ", ", " ,", "\t", " ", "  ", " , "])


@given(st.tuples(finite, finite, finite, finite), separator)
def test_parse_box_round_trip_repr(box: tuple[float, float, float, float], sep: str) -> None:
    assert parse_box(sep.join(repr(v) for v in box)) == box


@given(st.tuples(finite, finite, finite, finite), separator)
def test_parse_box_round_trip_fixed(box: tuple[float, float, float, float], sep: str) -> None:
    text = sep.join(f"{v:.4f}" for v in box)
    assert parse_box(text) == tuple(float(f"{v:.4f}") for v in box)


# --- read_init_file ----------------------------------------------------------


@pytest.mark.parametrize(
    "content",
    ["10,20,30,40\n11,21,31,41\n", "10\t20\t30\t40\n", "10 20 30 40", "\n\n  10, 20, 30, 40  \n", "\ufeff10,20,30,40\n",
     "# comment\n10,20,30,40\n"],
)
def test_read_init_file_rect(tmp_path: Path, content: str) -> None:
    p = tmp_path / "groundtruth.txt"
    p.write_text(content, encoding="utf-8")
    assert read_init_file(p) == (10.0, 20.0, 30.0, 40.0)


def test_read_init_file_vot_polygon(tmp_path: Path) -> None:
    p = tmp_path / "groundtruth.txt"
    p.write_text("334.02,128.36,438.19,188.78,396.39,260.83,292.23,200.41\n")
    x, y, w, h = read_init_file(p)
    # pysot's area-preserving box (the one polygon rule): centre = the vertices' mean, area = the polygon's
    assert (x + (w - 1) / 2, y + (h - 1) / 2) == pytest.approx((365.2075, 194.595), rel=F64_CHAIN)
    assert (w - 1) * (h - 1) == pytest.approx(10031.0046, rel=HAND_DECIMALS_REL)  # |p1p2| * |p2p3| by hand
    assert (x, y, w, h) == tuple(polygon_to_box([334.02, 128.36, 438.19, 188.78, 396.39, 260.83, 292.23, 200.41]))


def test_polygon_to_box_axis_aligned() -> None:
    # corners on pixel centres 1..11 x 2..22: 11 x 21 pixels (pysot's + 1)
    assert tuple(polygon_to_box([1, 2, 11, 2, 11, 22, 1, 22])) == (1.0, 2.0, 11.0, 21.0)
    with pytest.raises(ValueError):
        polygon_to_box([1, 2, 3])


def test_read_init_file_missing(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"not found: .*nothere\.txt"):
        read_init_file(tmp_path / "nothere.txt")


def test_read_init_file_folder(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="folder"):
        read_init_file(tmp_path)


@pytest.mark.parametrize("content", ["", "\n  \n\t\n"])
def test_read_init_file_empty(tmp_path: Path, content: str) -> None:
    p = tmp_path / "gt.txt"
    p.write_text(content)
    with pytest.raises(BoxError, match=r"gt\.txt is empty"):
        read_init_file(p)


@pytest.mark.parametrize("line", ["1,2,3", "1,2,3,4,5,6", "a,b,c,d", "1,2,NaN,4", "m1,2,3"])
def test_read_init_file_malformed(tmp_path: Path, line: str) -> None:
    p = tmp_path / "gt.txt"
    p.write_text(f"\n{line}\n1,2,3,4\n")
    with pytest.raises(BoxError) as info:
        read_init_file(p)
    msg = str(info.value)
    assert "gt.txt" in msg and "line 2" in msg and line in msg


def test_read_init_file_binary(tmp_path: Path) -> None:
    p = tmp_path / "gt.txt"
    p.write_bytes(b"\xff\xfe\x00\x81garbage\x00")
    with pytest.raises(InputError, match=r"gt\.txt"):
        read_init_file(p)


@pytest.mark.skipif(not (SHARED / "otb_crossing").is_dir(), reason="shared otb_crossing not present")
def test_shared_otb_groundtruth() -> None:
    assert read_init_file(SHARED / "otb_crossing" / "groundtruth_rect.txt") == (205.0, 151.0, 17.0, 50.0)


@pytest.mark.skipif(not (SHARED / "vot_bag").is_dir(), reason="shared vot_bag not present")
def test_shared_vot_polygon_keeps_the_rect_centre() -> None:
    """groundtruth_rect.txt is the polygon's min/max rectangle; pysot's box keeps its centre."""
    x, y, w, h = read_init_file(SHARED / "vot_bag" / "groundtruth_polygon.txt")
    rx, ry, rw, rh = read_init_file(SHARED / "vot_bag" / "groundtruth_rect.txt")
    assert (x + (w - 1) / 2, y + (h - 1) / 2) == pytest.approx((rx + rw / 2, ry + rh / 2), abs=VOT_RECT_CENTRE_ABS)
    assert w <= rw + 1 and h <= rh + 1


# --- validate_box ------------------------------------------------------------


@pytest.mark.parametrize(
    "box",
    [
        (10, 10, 20, 20),
        (0, 0, 640, 480),
        (-10, -10, 20, 20),  # partly outside top-left
        (630, 470, 50, 50),  # partly outside bottom-right
        (-100, -100, 1000, 1000),  # encloses the frame
        (639.5, 479.5, 0.5, 0.5),
    ],
)
def test_validate_box_ok(box: tuple[float, ...]) -> None:
    assert validate_box(box, 640, 480) == tuple(float(v) for v in box)


@pytest.mark.parametrize("box", [(10, 10, 0, 20), (10, 10, 20, 0), (10, 10, -5, 20), (10, 10, 5, -1)])
def test_validate_box_size(box: tuple[float, ...]) -> None:
    with pytest.raises(BoxError, match="zero or negative size"):
        validate_box(box, 640, 480)


@pytest.mark.parametrize(
    "box",
    [(640, 10, 20, 20), (10, 480, 20, 20), (-20, 10, 20, 20), (10, -20, 20, 20), (1000, 1000, 5, 5), (-50, -50, 10, 10)],
)
def test_validate_box_outside(box: tuple[float, ...]) -> None:
    with pytest.raises(BoxError, match="outside the frame 640x480"):
        validate_box(box, 640, 480)


def test_validate_box_non_finite_and_count() -> None:
    with pytest.raises(BoxError, match="finite"):
        validate_box((float("nan"), 1, 2, 3), 640, 480)
    with pytest.raises(BoxError):
        validate_box((1, 2, 3), 640, 480)
    with pytest.raises(ValueError):
        validate_box((1, 2, 3, 4), 0, 480)
