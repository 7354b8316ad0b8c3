"""Incremental result writers: box text files, JSON Lines records, annotated video.

Results must survive a crash or Ctrl-C half-way through a long sequence, so
every writer writes each frame as soon as it is produced and flushes it to the
OS (no ``fsync``: that protects against power loss only, at a high cost).

Box file format (:class:`BoxWriter`), compatible with OTB / GOT-10k tools:

* one line per frame, the first line being the initial box(es);
* each line holds the boxes of all targets, in the order the targets were
  given, 4 comma-separated values ``x,y,w,h`` each (top-left corner, pixels,
  4 decimals): ``x1,y1,w1,h1,x2,y2,w2,h2,...``. One target gives the usual
  ``x,y,w,h`` lines.

JSON Lines format (:class:`JsonlWriter`), one object per line and frame::

    {"frame": 0, "boxes": [[x, y, w, h], ...], "scores": [s, ...], "time_ms": t,
     "statuses": ["tracking" | "uncertain" | "lost", ...]}

``ettrack-track`` adds, for live sources (stream URLs, cameras, a video
played in real time): ``"stream_frame"`` (the frame's index in the stream,
dropped frames counted), ``"captured_at"`` (when it was read, seconds since
the epoch) and ``"latency_ms"`` (from capture to the result). A crash leaves
a valid prefix of complete lines. Non-finite numbers are written as ``null``
(plain JSON has no NaN). With re-detection on (``--redetect``) every record
also has :func:`redetect_record`'s keys: ``"reacquired"`` (per target, True
on the frame the tracker jumped to a re-detected target) and ``"searched"``
(per target, the crops ``[x, y, w, h]`` searched beyond the local window on
that frame; ``[]`` while tracking).

Folders: one rule for the API and the command-line tools
(:func:`prepare_output_folder`). An output goes into a folder that exists;
a missing one is created only when the caller asks (``mkdirs=True``, which
``--mkdirs`` passes through), else it is an
:class:`~ettrack.common.errors.InputError` naming the path, so a mistyped
path never becomes a new folder tree. The tools check their outputs' folders
before any work (``check_output_folders``) with the same function. Failure
to create or open an output is an :class:`~ettrack.common.errors.InputError`
naming the path.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import IO, Any, Mapping, Sequence

import cv2
import numpy as np

from ettrack.common.errors import InputError

from .sources import to_bgr

__all__ = [
    "BoxWriter",
    "JsonlWriter",
    "VideoWriter",
    "draw_boxes",
    "format_box_line",
    "prepare_output_folder",
    "redetect_record",
    "COLORS",
    "LOST_COLOR",
    "VIDEO_FOURCC",
]

#: Distinct BGR colours, target ``i`` gets ``COLORS[i % len(COLORS)]``.
COLORS: tuple[tuple[int, int, int], ...] = (
    (0, 255, 0),  # green
    (0, 0, 255),  # red
    (255, 128, 0),  # blue
    (0, 215, 255),  # yellow/gold
    (255, 0, 255),  # magenta
    (255, 255, 0),  # cyan
    (0, 128, 255),  # orange
    (128, 0, 128),  # purple
    (128, 255, 128),  # light green
    (203, 192, 255),  # pink
)

#: A lost target's box (BGR grey, dashed): the same for every target, so "lost" reads at a glance.
LOST_COLOR: tuple[int, int, int] = (128, 128, 128)

#: Codec by output extension; the extension decides the container.
VIDEO_FOURCC: dict[str, str] = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG"}


def prepare_output_folder(path: str | Path, mkdirs: bool = False, what: str | None = None,
                          hint: str = "pass mkdirs=True") -> None:
    """The folder ``path`` is written into exists, or is created when ``mkdirs``; else an :class:`InputError`.

    The one rule for every output (module docstring): the writers apply it
    when they open, the tools before any work (``check_output_folders``).
    ``what`` names the output in the message (default ``output PATH``, a tool
    gives ``--json PATH``), ``hint`` how to ask for the folder.
    """
    path = Path(path)
    what = what or f"output {path}"
    parent = path.parent
    existing = next((p for p in (parent, *parent.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise InputError(f"cannot write {what}: {existing} is a file, not a folder")
    if parent.is_dir():
        return
    if not mkdirs:
        raise InputError(f"cannot write {what}: folder {parent} does not exist (create it, or {hint})")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create folder {parent} for {what}: {exc.strerror or exc}") from None


def _open_text(path: str | Path, mkdirs: bool) -> tuple[Path, IO[str]]:
    p = Path(path)
    prepare_output_folder(p, mkdirs)
    try:
        fh = open(p, "w", encoding="utf-8", newline="\n")
    except OSError as exc:
        raise InputError(f"cannot write output file {p}: {exc.strerror or exc}") from None
    return p, fh


def _fmt(v: float) -> str:
    s = f"{float(v):.4f}"
    return "0.0000" if s == "-0.0000" else s


def format_box_line(boxes: Sequence[Sequence[float]]) -> str:
    """``x1,y1,w1,h1,x2,...`` for one frame (no newline), 4 decimals."""
    parts: list[str] = []
    for box in boxes:
        if len(box) != 4:
            raise ValueError(f"a box needs 4 values x,y,w,h, got {len(box)}")
        parts.extend(_fmt(v) for v in box)
    return ",".join(parts)


class _TextWriter:
    """Shared line-writing/flushing/closing of the text writers (``mkdirs``: :func:`prepare_output_folder`)."""

    def __init__(self, path: str | Path, mkdirs: bool = False) -> None:
        self.path, self._fh = _open_text(path, mkdirs)
        self.lines_written = 0
        self.closed = False

    def _write_line(self, line: str) -> None:
        if self.closed:
            raise ValueError(f"{type(self).__name__} for {self.path} is closed")
        try:
            self._fh.write(line + "\n")
            self._fh.flush()
        except OSError as exc:
            raise InputError(f"cannot write output file {self.path}: {exc.strerror or exc}") from None
        self.lines_written += 1

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        if not self.closed:
            self.closed = True
            self._fh.close()

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BoxWriter(_TextWriter):
    """Box text file, one line per frame (format in the module docstring).

    ``write`` must get exactly ``n_targets`` boxes each time so every line has
    ``4 * n_targets`` values; anything else is a programming error
    (``ValueError``). ``mkdirs``: create a missing folder (module docstring).
    """

    def __init__(self, path: str | Path, n_targets: int = 1, mkdirs: bool = False) -> None:
        if n_targets < 1:
            raise ValueError("n_targets must be >= 1")
        self.n_targets = n_targets
        super().__init__(path, mkdirs)

    def write(self, boxes: Sequence[Sequence[float]]) -> None:
        """Append one frame: the boxes of all targets, in target order."""
        if len(boxes) != self.n_targets:
            raise ValueError(f"expected {self.n_targets} boxes, got {len(boxes)}")
        self._write_line(format_box_line(boxes))


def _num(v: Any, digits: int) -> float | None:
    f = float(v)
    return round(f, digits) if math.isfinite(f) else None


def redetect_record(results: Sequence[Any]) -> dict[str, Any]:
    """The JSON record's re-detection keys for one frame's ``TrackResult`` s (module docstring), rounded like boxes."""
    return {
        "reacquired": [bool(getattr(r, "reacquired", False)) for r in results],
        "searched": [[[_num(v, 4) for v in b] for b in getattr(r, "searched", ())] for r in results],
    }


class JsonlWriter(_TextWriter):
    """Per-frame JSON Lines records for ``--json FILE`` (format in module docstring; ``mkdirs`` as there)."""

    def write(
        self,
        frame: int,
        boxes: Sequence[Sequence[float]],
        scores: Sequence[float] | None = None,
        time_ms: float | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        """Append one frame's record.

        ``scores`` and ``time_ms`` may be ``None`` (e.g. the initial frame)
        and are then written as ``null``. ``extra`` keys are added to the
        record (must be JSON-serialisable; they cannot override the standard keys).
        """
        record: dict[str, Any] = {
            "frame": int(frame),
            "boxes": [[_num(v, 4) for v in box] for box in boxes],
            "scores": None if scores is None else [_num(s, 6) for s in scores],
            "time_ms": None if time_ms is None else _num(time_ms, 3),
        }
        if extra:
            clash = set(extra) & set(record)
            if clash:
                raise ValueError(f"extra keys clash with standard keys: {sorted(clash)}")
            record.update(extra)
        self._write_line(json.dumps(record, allow_nan=False, separators=(",", ":")))


class VideoWriter:
    """Annotated output video, written frame by frame with ``cv2.VideoWriter``.

    The codec follows the extension (``.mp4``/``.m4v``/``.mov``: mp4v,
    ``.avi``: MJPG). Note that an ``.mp4`` is only playable once closed (its
    index is written last); an MJPG ``.avi`` stays mostly readable after a
    crash. ``fps`` ``None`` or non-positive (image folders, some cameras)
    falls back to ``default_fps``. Frames of another size than ``frame_size``
    (``(width, height)``) are resized, because cv2 would silently drop them;
    gray/BGRA frames are converted to BGR. ``mkdirs``: create a missing folder
    (module docstring).
    """

    def __init__(
        self,
        path: str | Path,
        fps: float | None,
        frame_size: tuple[int, int],
        default_fps: float = 30.0,
        mkdirs: bool = False,
    ) -> None:
        self.path = Path(path)
        ext = self.path.suffix.lower()
        if ext not in VIDEO_FOURCC:
            known = ", ".join(sorted(VIDEO_FOURCC))
            raise InputError(f"cannot write video {self.path}: unsupported extension {ext or '(none)'!r} (use {known})")
        w, h = int(frame_size[0]), int(frame_size[1])
        if w <= 0 or h <= 0:
            raise ValueError(f"invalid frame size {frame_size}")
        self.frame_size = (w, h)
        self.fps = float(fps) if fps is not None and math.isfinite(fps) and fps > 0 else float(default_fps)
        self.fourcc = VIDEO_FOURCC[ext]
        prepare_output_folder(self.path, mkdirs)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*self.fourcc), self.fps, self.frame_size)
        if not self._writer.isOpened():
            self._writer.release()
            raise InputError(
                f"cannot write video {self.path}: OpenCV could not open it with codec {self.fourcc} "
                "(folder not writable or codec unavailable?)"
            )
        self.frames_written = 0
        self.closed = False

    def write(self, frame: np.ndarray) -> None:
        """Append one BGR frame (resized/converted if needed)."""
        if self.closed:
            raise ValueError(f"VideoWriter for {self.path} is closed")
        frame = to_bgr(frame)
        if (frame.shape[1], frame.shape[0]) != self.frame_size:
            frame = cv2.resize(frame, self.frame_size, interpolation=cv2.INTER_AREA)
        self._writer.write(frame)
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (writes the mp4 index); safe to call twice."""
        if not self.closed:
            self.closed = True
            self._writer.release()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def draw_boxes(
    frame: np.ndarray,
    boxes: Sequence[Sequence[float]],
    scores: Sequence[float | None] | None = None,
    labels: Sequence[str] | None = None,
    statuses: Sequence[str] | None = None,
) -> np.ndarray:
    """Copy of ``frame`` with target ``i``'s box drawn in ``COLORS[i]``.

    Each box gets a text tag above it (inside the frame): its label (default
    ``#i`` when there are several targets) and its score with 2 decimals when
    ``scores`` is given. With ``statuses``, a ``lost`` target's box is drawn
    grey and dashed, tagged ``lost`` (the box is where the tracker looks, not
    where the target is), an ``uncertain`` one thin, tagged ``?``. Boxes with
    non-finite values are skipped. The input frame is never modified.
    """
    out = np.array(to_bgr(frame), copy=True)
    fh, fw = out.shape[:2]
    thickness = max(1, round(min(fw, fh) / 240))
    font_scale = max(0.4, min(fw, fh) / 720)
    for i, box in enumerate(boxes):
        vals = [float(v) for v in box]
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            continue
        x, y, w, h = vals
        color = COLORS[i % len(COLORS)]
        status = statuses[i] if statuses is not None and i < len(statuses) else None
        p0 = (int(round(x)), int(round(y)))
        p1 = (int(round(x + w)), int(round(y + h)))
        if status == "lost":
            color = LOST_COLOR
            _dashed_rectangle(out, p0, p1, color, thickness)
        else:
            line = 1 if status == "uncertain" else thickness
            cv2.rectangle(out, p0, p1, color, line, cv2.LINE_8)  # crisp, exact colour
        tag_parts: list[str] = []
        if labels is not None and i < len(labels):
            tag_parts.append(str(labels[i]))
        elif len(boxes) > 1:
            tag_parts.append(f"#{i + 1}")
        if scores is not None and i < len(scores) and scores[i] is not None and math.isfinite(float(scores[i])):
            tag_parts.append(f"{float(scores[i]):.2f}")
        if status == "lost":
            tag_parts.append("lost")
        elif status == "uncertain":
            tag_parts.append("?")
        if tag_parts:
            text = " ".join(tag_parts)
            (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font_scale, thickness)
            tx = min(max(p0[0], 0), max(fw - tw, 0))
            ty = p0[1] - 4 if p0[1] - 4 - th >= 0 else min(p0[1] + th + 4, fh - base)
            ty = max(min(ty, fh - base), th)
            cv2.putText(out, text, (tx, ty), cv2.FONT_HERSHEY_SIMPLEX, font_scale, color, thickness, cv2.LINE_AA)
    return out


def _dashed_rectangle(img: np.ndarray, p0: tuple[int, int], p1: tuple[int, int], color: tuple[int, int, int],
                      thickness: int, dash: int = 6) -> None:
    """A rectangle of ``dash``-px segments with ``dash``-px gaps (OpenCV draws no dashed lines)."""
    (x0, y0), (x1, y1) = p0, p1
    h, w = img.shape[:2]
    for a, b, fixed, horizontal in ((x0, x1, y0, True), (x0, x1, y1, True), (y0, y1, x0, False), (y0, y1, x1, False)):
        side = w if horizontal else h
        # Only the part inside the image is walked: a box far outside costs nothing.
        lo, hi = max(min(a, b), -2 * dash), min(max(a, b), side + 2 * dash)
        for start in range(lo, hi + 1, 2 * dash):
            end = min(start + dash - 1, hi)
            q0, q1 = ((start, fixed), (end, fixed)) if horizontal else ((fixed, start), (fixed, end))
            cv2.line(img, q0, q1, color, thickness, cv2.LINE_8)
