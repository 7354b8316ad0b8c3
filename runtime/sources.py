"""Frame sources: video files, image folders, OTB sequence folders and cameras.

:func:`open_source` turns the user's ``SOURCE`` argument into a
:class:`FrameSource`, an iterator of :class:`Frame`: ``index`` (from 0),
``image`` (an ``HxWx3`` ``uint8`` BGR array; grayscale, 4-channel and 16-bit
input is converted) and when it was read. The live reader
(:class:`~.live.LiveStream`) yields the same :class:`Frame`, so code written
for a file runs on a camera or a stream URL unchanged; ``images()`` gives the
bare arrays (what :func:`~.loop.track_sequence` takes).

Problems the user can fix are raised as :class:`~ettrack.common.errors.InputError`
*when the source is opened*: :func:`open_source` already decodes the first
frame, so a missing path, an unreadable or empty video, a folder without
images, an undecodable first image or a camera that cannot be opened never
surface half-way through a run.

A stream that breaks *after* the first frame does not raise inside the
iteration (that would lose the frames and results produced so far). The
iteration simply ends and :attr:`FrameSource.stopped_early` holds a human
readable reason; it stays ``None`` when the source ended normally. Callers
should check it after the loop, e.g. to warn and exit non-zero.
"""

from __future__ import annotations

import math
import os
import re
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ettrack.common.errors import InputError

__all__ = [
    "IMAGE_EXTENSIONS",
    "CaptureSource",
    "Frame",
    "FrameSource",
    "VideoSource",
    "CameraSource",
    "ImageFolderSource",
    "open_source",
    "list_images",
    "is_stream_url",
    "natural_key",
    "read_capture",
    "read_image",
    "to_bgr",
]

#: Image file extensions (lower case) recognised in image folders.
IMAGE_EXTENSIONS: frozenset[str] = frozenset({".jpg", ".jpeg", ".png", ".bmp"})

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")


def is_stream_url(spec: str) -> bool:
    """True for ``scheme://...`` (rtsp, http, https, udp, rtmp, ...): what goes to OpenCV's FFmpeg backend.

    Here, beside :func:`open_source`, because telling a SOURCE argument's kinds
    apart is this module's job; :class:`~.live.LiveStream` reads the URLs.
    """
    return bool(_URL.match(str(spec).strip()))


def natural_key(name: str) -> tuple:
    """Sort key that orders embedded numbers numerically (``2.jpg < 10.jpg``).

    The split always starts with a (possibly empty) text part, so the tuples
    alternate str/int at the same positions and stay comparable; the original
    name is the last element to make the order total.
    """
    parts = re.split(r"(\d+)", name.lower())
    return tuple(int(p) if i % 2 else p for i, p in enumerate(parts)) + (name,)


def list_images(folder: Path) -> list[Path]:
    """Image files directly inside ``folder``, in natural order.

    Hidden files (``.name``, e.g. macOS ``._0001.jpg`` litter) are skipped.
    """
    files = [
        p
        for p in folder.iterdir()
        if p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".") and p.is_file()
    ]
    return sorted(files, key=lambda p: natural_key(p.name))


def to_bgr(frame: np.ndarray) -> np.ndarray:
    """Return ``frame`` as a contiguous ``HxWx3`` ``uint8`` BGR array.

    Accepts gray (``HxW`` or ``HxWx1``), BGR and BGRA input; 16-bit input is
    scaled down to 8 bits. The tracker only ever sees one layout this way.
    Anything else raises :class:`InputError`; emptiness is checked first, so
    OpenCV never sees an empty frame.
    """
    if isinstance(frame, Frame):
        raise InputError("a frame must be a numpy array, got a Frame: pass frame.image")
    if not isinstance(frame, np.ndarray):
        raise InputError(f"a frame must be a numpy array, got {type(frame).__name__}")
    if frame.size == 0:
        raise InputError(f"empty frame of shape {frame.shape}")
    if not (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] in (1, 3, 4))):
        raise InputError(f"a frame must be HxW, HxWx1, HxWx3 or HxWx4, got shape {frame.shape}")
    if frame.dtype == np.uint16:
        frame = (frame >> 8).astype(np.uint8)
    elif frame.dtype != np.uint8:
        raise InputError(f"frames must be uint8 (or uint16) images, got dtype {frame.dtype}")
    frame = np.ascontiguousarray(frame)
    if frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[:, :, 0]
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    return frame


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame as every source yields it: index, BGR pixels, and when it was read.

    One shape for files, folders, cameras and live streams, so a loop written
    for one runs on all. ``index`` counts from 0; for a live stream it is the
    stream's frame number (frames dropped in real-time mode counted), so gaps
    show what was skipped. ``image`` is ``HxWx3`` ``uint8`` BGR, contiguous.
    ``captured_at`` is ``time.time()`` when the frame was read (for records),
    ``captured_mono`` ``time.perf_counter()`` at that moment (for latencies).
    """

    index: int
    image: np.ndarray
    captured_at: float
    captured_mono: float

    @classmethod
    def now(cls, index: int, image: np.ndarray) -> "Frame":
        """``image`` as frame ``index``, stamped with the current time."""
        return cls(index, image, time.time(), time.perf_counter())

    def latency_s(self, now: float | None = None) -> float:
        """Seconds from reading to ``now`` (a ``perf_counter`` value; default: now)."""
        return (time.perf_counter() if now is None else now) - self.captured_mono

    # -- 0.2 compatibility: sources yielded (index, frame) pairs, LiveFrame had .frame and .captured -------
    def __iter__(self) -> Iterator[object]:
        warnings.warn("unpacking a frame as (index, image) is deprecated since ettrack 0.3: sources yield Frame "
                      "objects, use frame.index and frame.image", DeprecationWarning, stacklevel=2)
        return iter((self.index, self.image))

    @property
    def frame(self) -> np.ndarray:
        warnings.warn("Frame.frame is deprecated since ettrack 0.3: use Frame.image", DeprecationWarning,
                      stacklevel=2)
        return self.image

    @property
    def captured(self) -> float:
        warnings.warn("Frame.captured is deprecated since ettrack 0.3: use Frame.captured_at", DeprecationWarning,
                      stacklevel=2)
        return self.captured_at


def read_capture(cap: cv2.VideoCapture) -> np.ndarray | None:
    """The next frame of an OpenCV capture, or ``None`` when there is none: the one ``cap.read`` check.

    ``read`` can report success with no pixels (some backends at a stream's
    end), so both the flag and the array are checked; every capture in the
    runtime (videos, cameras, live streams) reads through here.
    """
    ok, frame = cap.read()
    return frame if ok and frame is not None and frame.size else None


def read_image(path: str | os.PathLike) -> np.ndarray | None:
    """``path`` decoded as BGR (``cv2.imread``, gray and RGBA converted), or ``None`` when it cannot be."""
    frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return frame if frame is not None and frame.size else None


class FrameSource:
    """Iterator of :class:`Frame`; base class of every source kind.

    Attributes:
        name: short name for the source (file stem, sequence folder name or
            ``camera<N>``), handy for naming result files.
        path: the path the frames come from (``None`` for a camera).
        fps: frames per second reported by a video or camera, ``None`` when
            unknown (always ``None`` for image folders).
        length: number of frames if known up front, else ``None``. For videos
            it is the container's frame count, which can be an estimate.
        width, height: size of the first frame; later frames normally match.
        frames_read: frames yielded so far.
        stopped_early: ``None`` while running or after a normal end; a reason
            string when the stream broke before its announced end.

    The first frame is decoded when the source is opened (see
    :meth:`first_frame`) and is still yielded as index 0 by the iteration.
    A source is single-pass. It is a context manager; :meth:`close` is
    idempotent and ends the iteration.
    """

    kind: str = "source"

    def __init__(self, name: str, path: Path | None, fps: float | None, length: int | None) -> None:
        self.name = name
        self.path = path
        self.fps = fps
        self.length = length
        self.frames_read = 0
        self.stopped_early: str | None = None
        self._closed = False
        self._exhausted = False
        first = self._read()
        if first is None:
            self.close()
            raise InputError(self._first_frame_error())
        self._first = to_bgr(first)  # kept for first_frame()
        self._pending: np.ndarray | None = self._first  # yielded as index 0
        self.height, self.width = self._first.shape[:2]

    # -- to implement in subclasses ---------------------------------------
    def _read(self) -> np.ndarray | None:
        """Next raw frame, or ``None`` at the end (or on a broken stream)."""
        raise NotImplementedError

    def _first_frame_error(self) -> str:
        raise NotImplementedError

    def _end_reason(self) -> str | None:
        """Called once when ``_read`` returns ``None``: why it ended early, if it did."""
        return None

    def _release(self) -> None:
        """Free OS resources."""

    # -- public API -------------------------------------------------------
    def first_frame(self) -> np.ndarray:
        """The first frame (index 0), e.g. to validate the initial box.

        Available at any time without consuming the iteration.
        """
        return self._first

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(width, height)`` of the first frame, the order cv2 uses."""
        return (self.width, self.height)

    def __iter__(self) -> Iterator[Frame]:
        return self

    def __next__(self) -> Frame:
        if self._closed or self._exhausted:
            raise StopIteration
        if self._pending is not None:
            frame, self._pending = self._pending, None
        else:
            raw = self._read()
            if raw is None:
                self._exhausted = True
                self.stopped_early = self._end_reason()
                self._release()
                raise StopIteration
            frame = to_bgr(raw)
        index = self.frames_read
        self.frames_read += 1
        return Frame.now(index, frame)

    def images(self) -> Iterator[np.ndarray]:
        """The frames' images alone, in order: what :func:`~.loop.track_sequence` takes."""
        for frame in self:
            yield frame.image

    def close(self) -> None:
        """Release the file/camera; further iteration yields nothing."""
        if not self._closed:
            self._closed = True
            self._release()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, path={str(self.path) if self.path else None!r}, "
            f"size={self.width}x{self.height}, fps={self.fps}, length={self.length})"
        )


def _capture_fps(cap: cv2.VideoCapture) -> float | None:
    fps = cap.get(cv2.CAP_PROP_FPS)
    return float(fps) if math.isfinite(fps) and fps > 0 else None


class CaptureSource(FrameSource):
    """A source read from an OpenCV capture (a video file or a camera): :func:`read_capture`, then release."""

    _cap: cv2.VideoCapture

    def _read(self) -> np.ndarray | None:
        return read_capture(self._cap)

    def _release(self) -> None:
        self._cap.release()


class VideoSource(CaptureSource):
    """Frames of a video file read with ``cv2.VideoCapture``.

    ``length`` is ``CAP_PROP_FRAME_COUNT`` when the container reports one.
    OpenCV cannot tell a truncated/corrupt file from a normal end (``read``
    just fails), so when fewer frames than ``length`` came out,
    ``stopped_early`` is set. The count of some containers is an estimate, so
    treat it as "possibly truncated", not as proof.
    """

    kind = "video"

    def __init__(self, path: Path) -> None:
        self._cap = cv2.VideoCapture(str(path))
        if not self._cap.isOpened():
            self._cap.release()
            raise InputError(f"empty or unreadable video: {path} (OpenCV could not open it)")
        count = self._cap.get(cv2.CAP_PROP_FRAME_COUNT)
        length = int(count) if math.isfinite(count) and count >= 1 else None
        self._video_path = path
        super().__init__(path.stem, path, _capture_fps(self._cap), length)

    def _first_frame_error(self) -> str:
        return f"empty or unreadable video: {self._video_path} (no frame could be decoded)"

    def _end_reason(self) -> str | None:
        if self.length is not None and self.frames_read < self.length:
            return (
                f"video {self._video_path} ended after {self.frames_read} of the "
                f"{self.length} frames its header announces (truncated or corrupt file?)"
            )
        return None


class CameraSource(CaptureSource):
    """Live frames of camera ``index`` (``cv2.VideoCapture(index)``).

    A camera has no end: ``length`` is ``None`` and any failed read (unplugged
    device, driver error) ends the iteration with ``stopped_early`` set.
    """

    kind = "camera"

    def __init__(self, index: int) -> None:
        self.index = index
        self._cap = cv2.VideoCapture(index)
        if not self._cap.isOpened():
            self._cap.release()
            raise InputError(f"cannot open camera {index} (no such device, or it is busy)")
        super().__init__(f"camera{index}", None, _capture_fps(self._cap), None)

    def _first_frame_error(self) -> str:
        return f"camera {self.index} opened but delivered no frame"

    def _end_reason(self) -> str | None:
        return f"camera {self.index} stopped delivering frames after {self.frames_read} frames"


class ImageFolderSource(FrameSource):
    """Images of one folder (jpg/jpeg/png/bmp, any case), in natural order.

    ``length`` is the number of image files. Images are decoded lazily with
    ``cv2.imread(IMREAD_COLOR)``, which also turns gray/RGBA into BGR. An
    undecodable *first* image raises :class:`InputError` at open time; an
    undecodable (or vanished) image later in the sequence ends the iteration
    and ``stopped_early`` names that file. The frame count is then
    ``frames_read``, short of ``length``.
    """

    kind = "images"

    def __init__(self, folder: Path, name: str | None = None) -> None:
        self.folder = folder
        try:
            self.files = list_images(folder)
        except OSError as exc:
            raise InputError(f"cannot list folder {folder}: {exc.strerror or exc}") from None
        if not self.files:
            exts = ", ".join(sorted(e.lstrip(".") for e in IMAGE_EXTENSIONS))
            raise InputError(f"no images in {folder} (looked for {exts} files)")
        self._next = 0
        self._bad: Path | None = None
        super().__init__(name or folder.name, folder, None, len(self.files))

    def _read(self) -> np.ndarray | None:
        if self._next >= len(self.files):
            return None
        path = self.files[self._next]
        frame = read_image(path)
        if frame is None:
            self._bad = path
            return None
        self._next += 1
        return frame

    def _first_frame_error(self) -> str:
        return f"cannot decode image {self._bad} (corrupt or not an image)"

    def _end_reason(self) -> str | None:
        if self._bad is not None:
            return (
                f"cannot decode image {self._bad} (frame {self.frames_read} of {self.length}); "
                f"stopped after {self.frames_read} frames"
            )
        return None


def open_source(spec: str | Path) -> FrameSource:
    """Open ``spec`` as a frame source and decode its first frame.

    ``spec`` is, in this order of precedence:

    * an existing folder holding an ``img/`` sub-folder (OTB layout): the
      images of ``spec/img``, named after ``spec``;
    * an existing folder: its images (GOT-10k layout or a plain folder);
    * an existing file: a video;
    * a string of digits that is not an existing path: a camera index.

    A stream URL (``rtsp://``, ``http://`` ...) is not a frame source of this
    module: :class:`~.live.LiveStream` reads it (``ettrack-track`` does so).

    Raises :class:`InputError` for anything unusable (see module docstring).
    """
    text = str(spec).strip()
    if not text:
        raise InputError("no source given (expected a video file, an image folder or a camera index)")
    path = Path(text).expanduser()
    if is_stream_url(text) and not path.exists():
        scheme = text.split("://", 1)[0]
        raise InputError(f"{scheme}://... is a stream URL: ettrack.runtime.live.LiveStream reads it, not a file "
                         "source (ettrack-track takes it as INPUT)")
    if path.is_dir():
        img = path / "img"
        if img.is_dir():
            return ImageFolderSource(img, name=Path(os.path.abspath(path)).name)
        return ImageFolderSource(path, name=Path(os.path.abspath(path)).name)
    if path.exists():
        if not path.is_file():
            raise InputError(f"not a video file or folder: {path}")
        try:
            if path.stat().st_size == 0:
                raise InputError(f"empty or unreadable video: {path} (the file is empty)")
            with open(path, "rb"):
                pass
        except PermissionError:
            raise InputError(f"cannot read {path}: permission denied") from None
        return VideoSource(path)
    if text.isdigit():
        return CameraSource(int(text))
    raise InputError(f"no such file or folder: {path}")
