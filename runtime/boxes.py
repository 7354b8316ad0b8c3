"""Initial bounding boxes: parsing ``--box`` text, reading groundtruth files, validation.

Boxes are ``(x, y, w, h)`` tuples of floats in pixels, ``(x, y)`` being the
top-left corner (OTB / GOT-10k convention). Every problem is raised as
:class:`~ettrack.runtime.errors.BoxError` (an ``InputError``) quoting the
offending text, so the CLI can show it to the user as is.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Sequence

from .errors import BoxError, InputError

__all__ = ["Box", "parse_box", "parse_numbers", "polygon_to_box", "read_init_file", "validate_box"]

Box = tuple[float, float, float, float]

# One separator: a comma with optional spaces around it, or a run of blanks
# (spaces/tabs). ",," therefore yields an empty field, reported as an error.
_SEP = re.compile(r"\s*,\s*|\s+")
# Plain decimal numbers only: no "nan", "inf", "0x..", or Python's "1_000".
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_BRACKETS = {"(": ")", "[": "]"}


def parse_numbers(text: str) -> list[float]:
    """Split ``text`` into finite floats; ``ValueError`` says what is wrong.

    Accepts comma, comma+spaces, tab or space separators and optional
    surrounding ``()`` / ``[]`` (so a pasted Python tuple or list works).
    """
    s = text.strip()
    if s[:1] in _BRACKETS and s.endswith(_BRACKETS[s[0]]):
        s = s[1:-1].strip()
    if not s:
        raise ValueError("no numbers")
    values: list[float] = []
    for tok in _SEP.split(s):
        if not tok:
            raise ValueError("empty value between separators")
        if not _NUMBER.fullmatch(tok):
            raise ValueError(f"{tok!r} is not a number")
        v = float(tok)
        if not math.isfinite(v):
            raise ValueError(f"{tok!r} is out of range")
        values.append(v)
    return values


def parse_box(text: str) -> Box:
    """Parse ``"x,y,w,h"`` (also tab/space or ``", "`` separated) into a box.

    Only the format is checked here; use :func:`validate_box` once the frame
    size is known. Raises :class:`BoxError` quoting ``text``.
    """
    try:
        values = parse_numbers(text)
    except ValueError as exc:
        raise BoxError(f"invalid box {text!r}: {exc}; expected 4 numbers x,y,w,h") from None
    if len(values) != 4:
        raise BoxError(f"invalid box {text!r}: got {len(values)} numbers, expected 4 (x,y,w,h)")
    return (values[0], values[1], values[2], values[3])


def polygon_to_box(coords: Sequence[float]) -> Box:
    """Axis-aligned box enclosing a polygon ``x1,y1,x2,y2,...`` (VOT rotated boxes)."""
    if len(coords) < 6 or len(coords) % 2:
        raise ValueError(f"a polygon needs an even number (>= 6) of coordinates, got {len(coords)}")
    xs, ys = coords[0::2], coords[1::2]
    x0, y0 = min(xs), min(ys)
    return (float(x0), float(y0), float(max(xs) - x0), float(max(ys) - y0))


def read_init_file(path: str | Path) -> Box:
    """Initial box from the first non-empty line of a groundtruth file.

    Handles OTB ``groundtruth_rect.txt`` and GOT-10k ``groundtruth.txt`` (4
    numbers, comma/tab/space separated) and VOT ``groundtruth.txt`` polygons
    (8 numbers, converted to the enclosing axis-aligned box). Lines starting
    with ``#`` are skipped. A missing/unreadable file raises
    :class:`InputError`; an empty or malformed one :class:`BoxError`.
    """
    p = Path(path)
    try:
        with open(p, encoding="utf-8-sig") as fh:
            for lineno, raw in enumerate(fh, start=1):
                line = raw.strip()
                if not line or line.startswith("#"):
                    continue
                return _box_from_line(line, p, lineno)
    except FileNotFoundError:
        raise InputError(f"init file not found: {p}") from None
    except IsADirectoryError:
        raise InputError(f"init file is a folder, not a file: {p}") from None
    except UnicodeDecodeError:
        raise BoxError(f"init file {p} is not a text file") from None
    except OSError as exc:
        raise InputError(f"cannot read init file {p}: {exc.strerror or exc}") from None
    raise BoxError(f"init file {p} is empty (no box found)")


def _box_from_line(line: str, path: Path, lineno: int) -> Box:
    where = f"{path}, line {lineno}"
    try:
        values = parse_numbers(line)
    except ValueError as exc:
        raise BoxError(f"invalid box in {where}: {line!r}: {exc}") from None
    if len(values) == 4:
        return (values[0], values[1], values[2], values[3])
    if len(values) == 8:
        return polygon_to_box(values)
    raise BoxError(
        f"invalid box in {where}: {line!r} has {len(values)} numbers; expected 4 (x,y,w,h) "
        "or 8 (VOT polygon x1,y1,...,x4,y4)"
    )


def validate_box(box: Sequence[float], frame_w: int, frame_h: int) -> Box:
    """Check that ``box`` can start tracking in a ``frame_w x frame_h`` frame.

    Rejects non-finite values, ``w <= 0`` or ``h <= 0`` and boxes that do not
    overlap the frame at all (touching an edge is not overlap). A box that is
    only partly outside is accepted: the tracker crops with padding.
    Returns the box as a tuple of floats.
    """
    if frame_w <= 0 or frame_h <= 0:
        raise ValueError(f"invalid frame size {frame_w}x{frame_h}")
    if len(box) != 4:
        raise BoxError(f"invalid box {tuple(box)}: expected 4 numbers x,y,w,h")
    x, y, w, h = (float(v) for v in box)
    shown = f"{_fmt(x)},{_fmt(y)},{_fmt(w)},{_fmt(h)}"
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        raise BoxError(f"invalid box {shown}: values must be finite numbers")
    if w <= 0 or h <= 0:
        raise BoxError(f"invalid box {shown}: zero or negative size (w={_fmt(w)}, h={_fmt(h)})")
    if x >= frame_w or y >= frame_h or x + w <= 0 or y + h <= 0:
        raise BoxError(f"invalid box {shown}: outside the frame {frame_w}x{frame_h}")
    return (x, y, w, h)


def _fmt(v: float) -> str:
    return f"{v:.10g}"
