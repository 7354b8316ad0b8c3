"""Live sources (stream URLs, cameras): a reader thread that keeps the tracker on the newest frame.

OpenCV's capture buffers: a tracker slower than the stream that calls
``read()`` in its own loop gets ever older frames, and its box lags seconds
behind the scene. :class:`LiveStream` reads in a thread of its own, as fast
as the stream delivers, and hands out frames in one of two modes:

* real time (``realtime=True``): only the newest frame is kept; a frame that
  is replaced before anyone took it is *dropped* (counted, never tracked);
* every frame (``realtime=False``): frames queue up (``buffer_frames`` at
  most, then the reader waits and the stream's own buffers fill), none is
  dropped, and the latency grows as long as the tracker is slower.

Each frame comes as a :class:`~.sources.Frame`, the shape every frame source
yields: its stream index (frames read from the stream before it, dropped
ones included), its image, and when the reader got it (wall clock for
records, ``perf_counter`` for latencies). Frame 0, the one the initial boxes
refer to, is always handed out first.

Opening is bounded (``open_timeout_s``, and ``read_timeout_s`` for the first
frame: FFmpeg's own default is 30 s each) and a failure is an
:class:`~ettrack.common.errors.InputError` naming the source. A stream that
breaks later is reopened up to ``reconnects`` times, waiting
``reconnect_delay_s``, then ``backoff`` times longer each try (at most
``max_delay_s``); every break gets the full number of tries. When they are
used up, or the frame size changes (the tracker never sees a frame of
another geometry), or the source ends, the iteration ends after the frames
already read and :attr:`LiveStream.stopped_early` says why (``None``: a
normal end, e.g. a video file played to its last frame).
"""

from __future__ import annotations

import collections
import math
import re
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ettrack.common.errors import InputError

from .sources import Frame, is_stream_url, read_capture, to_bgr

# is_stream_url is sources' (what a SOURCE argument names), here too for the callers that import it from here.
__all__ = ["StreamOptions", "StreamStats", "LiveStream", "is_stream_url"]

#: The 0.2 name of what a :class:`LiveStream` yields: since 0.3 every source yields :class:`~.sources.Frame`.
LiveFrame = Frame

@dataclass(frozen=True)
class StreamOptions:
    """How a :class:`LiveStream` reads: mode, time bounds, reconnect policy (times in seconds)."""

    realtime: bool = True
    open_timeout_s: float = 5.0
    read_timeout_s: float = 5.0
    reconnects: int = 3
    reconnect_delay_s: float = 0.5
    backoff: float = 2.0
    max_delay_s: float = 8.0
    buffer_frames: int = 256
    pace_fps: float | None = None  # a video file played as a camera would deliver it (None: as fast as it decodes)

    def __post_init__(self) -> None:
        for name in ("open_timeout_s", "read_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.reconnects < 0 or self.reconnect_delay_s < 0 or self.backoff < 1 or self.max_delay_s < 0:
            raise ValueError("reconnects and delays must be >= 0 and backoff >= 1")
        if self.buffer_frames < 1:
            raise ValueError(f"buffer_frames must be >= 1, got {self.buffer_frames}")
        if self.pace_fps is not None and not self.pace_fps > 0:
            raise ValueError(f"pace_fps must be > 0, got {self.pace_fps}")

    def delays(self) -> list[float]:
        """The waits before each reconnect attempt of one break."""
        return [min(self.max_delay_s, self.reconnect_delay_s * self.backoff ** k) for k in range(self.reconnects)]


@dataclass
class StreamStats:
    """Counts so far: frames ``read`` from the stream, ``handed`` out, ``dropped``, ``left``, reconnects.

    ``dropped``: replaced by a newer frame before anyone took it (real-time
    mode only). ``left``: still waiting when the stream was closed. After
    :meth:`LiveStream.close`, ``read == handed + dropped + left``; frames
    never tracked are ``dropped + left`` (:attr:`never_handed`).
    """

    read: int = 0
    handed: int = 0
    dropped: int = 0
    left: int = 0
    reconnects: int = 0  # successful reopenings
    reconnect_attempts: int = 0

    @property
    def never_handed(self) -> int:
        return self.dropped + self.left


def _open_capture(source: str | int | Path, opts: StreamOptions) -> cv2.VideoCapture:
    if isinstance(source, int):
        return cv2.VideoCapture(source)
    if isinstance(source, Path):
        return cv2.VideoCapture(str(source))
    params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(opts.open_timeout_s * 1000),
              cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(opts.read_timeout_s * 1000)]
    return cv2.VideoCapture(source, cv2.CAP_FFMPEG, params)


class LiveStream:
    """A camera (int), stream URL (str) or video file (Path) read by a thread; iterate for :class:`Frame`.

    Opens and decodes the first frame in the constructor (bounded; raises
    :class:`InputError`), then reads on in the background until the stream
    ends or :meth:`close`. Attributes as a :class:`~.sources.FrameSource`'s:
    ``name``, ``fps``, ``length`` (None), ``width``, ``height``,
    ``frame_size``, ``stopped_early``; plus ``stats`` (:class:`StreamStats`)
    and ``last`` (the frame handed out last). Iteration yields
    :class:`~.sources.Frame`, as every source does; :meth:`images` gives the
    bare arrays for :func:`~.loop.track_sequence`, and ``last`` then says
    which stream frame each record is of.
    """

    kind = "stream"

    def __init__(self, source: str | int | Path, options: StreamOptions | None = None, name: str | None = None) -> None:
        self.source = source
        self.options = opts = options or StreamOptions()
        self.name = name or (f"camera{source}" if isinstance(source, int) else
                             Path(source).stem if isinstance(source, Path) else _url_name(str(source)))
        self.path = source if isinstance(source, Path) else None
        self.length: int | None = None
        self.stats = StreamStats()
        self.stopped_early: str | None = None
        self.last: Frame | None = None
        self._what = _describe(source)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._ended = False
        self._end_reason: str | None = None
        self._closed = False
        self._first: Frame | None = None  # frame 0, handed out before anything else
        self._slot: Frame | None = None  # real time: the newest frame not yet handed out
        self._queue: collections.deque[Frame] = collections.deque()  # every frame: in order

        t0 = time.monotonic()
        cap = _open_capture(source, opts)
        if not cap.isOpened():
            cap.release()
            raise InputError(f"cannot open {self._what} ({_open_hint(source, time.monotonic() - t0, opts)})")
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if math.isfinite(fps) and 0 < fps < 1000 else None
        raw = read_capture(cap)
        if raw is None:
            cap.release()
            raise InputError(f"{self._what} opened but delivered no frame within {opts.read_timeout_s:g} s")
        first = Frame.now(0, to_bgr(raw))
        self.height, self.width = first.image.shape[:2]
        self._first = first
        self.stats.read = 1
        self._first_frame = first.image
        self._thread = threading.Thread(target=self._run, args=(cap,), name=f"ettrack-live-{self.name}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ reader thread

    def _run(self, cap: cv2.VideoCapture | None) -> None:
        opts = self.options
        reason: str | None = None
        t_start = time.perf_counter()
        try:
            while not self._stop.is_set():
                if opts.pace_fps is not None:  # a file played at its frame rate, as a camera delivers it
                    wait = t_start + self.stats.read / opts.pace_fps - time.perf_counter()
                    if wait > 0 and self._stop.wait(wait):
                        break
                raw = read_capture(cap)
                if raw is None:
                    cap.release()
                    cap = None
                    if isinstance(self.source, Path):  # a file's end is its normal end
                        break
                    cap, raw, reason = self._reconnect()
                    if cap is None:
                        break
                frame = to_bgr(raw)
                if frame.shape[:2] != (self.height, self.width):
                    reason = (f"{self._what} changed its frame size from {self.width}x{self.height} to "
                              f"{frame.shape[1]}x{frame.shape[0]} at stream frame {self.stats.read}; "
                              f"stopped (tracking needs one geometry)")
                    break
                self._deliver(frame)
        except Exception as exc:  # the thread must end the iteration, whatever went wrong
            reason = f"reading {self._what} failed after {self.stats.read} frames: {type(exc).__name__}: {exc}"
        finally:
            if cap is not None:
                cap.release()
            with self._cond:
                self._ended = True
                self._end_reason = None if self._stop.is_set() else reason
                self._cond.notify_all()

    def _reconnect(self) -> tuple[cv2.VideoCapture | None, np.ndarray | None, str | None]:
        """Reopen after a break: ``(cap, first frame, None)``, or ``(None, None, reason)`` once the tries are used up."""
        opts = self.options
        read = self.stats.read
        last = ""
        for k, delay in enumerate(opts.delays(), start=1):
            if self._stop.wait(delay):
                return None, None, None
            with self._cond:
                self.stats.reconnect_attempts += 1
            t0 = time.monotonic()
            cap = _open_capture(self.source, opts)
            if cap.isOpened():
                raw = read_capture(cap)
                if raw is not None:
                    with self._cond:
                        self.stats.reconnects += 1
                    return cap, raw, None
                last = f"attempt {k}: opened but no frame within {opts.read_timeout_s:g} s"
            else:
                last = f"attempt {k}: {_open_hint(self.source, time.monotonic() - t0, opts)}"
            cap.release()
        n = opts.reconnects
        if n == 0:
            return None, None, f"{self._what} broke after {read} frames (reconnecting is off)"
        return None, None, (f"{self._what} broke after {read} frames and {n} reconnect attempt{'s' * (n != 1)} "
                            f"failed (last: {last})")

    def _deliver(self, frame: np.ndarray) -> None:
        with self._cond:
            if self._stop.is_set():  # closed meanwhile: the frame is not counted, the stream is done
                return
            lf = Frame.now(self.stats.read, frame)
            if self.options.realtime:
                if self._slot is not None:
                    self.stats.dropped += 1
                self._slot = lf
            else:
                while len(self._queue) >= self.options.buffer_frames:
                    self._cond.wait(0.1)  # full: wait for the consumer (the stream's own buffers fill meanwhile)
                    if self._stop.is_set():
                        return
                self._queue.append(lf)
            self.stats.read += 1
            self._cond.notify_all()

    # ------------------------------------------------------------------ consumer side

    def first_frame(self) -> np.ndarray:
        """Frame 0 (what the initial boxes refer to), available without consuming the iteration."""
        return self._first_frame

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(width, height)``, the order cv2 uses; every frame handed out has it."""
        return (self.width, self.height)

    def __iter__(self) -> Iterator[Frame]:
        return self

    def __next__(self) -> Frame:
        with self._cond:
            while True:
                if self._closed:
                    raise StopIteration
                if self._first is not None:
                    lf, self._first = self._first, None
                    break
                if self._slot is not None:
                    lf, self._slot = self._slot, None
                    break
                if self._queue:
                    lf = self._queue.popleft()
                    self._cond.notify_all()  # room for the reader
                    break
                if self._ended:
                    self.stopped_early = self._end_reason
                    raise StopIteration
                self._cond.wait(0.1)  # short waits: Ctrl-C gets through
            self.stats.handed += 1
            self.last = lf
            return lf

    def images(self) -> Iterator[np.ndarray]:
        """The images alone, for :func:`~.loop.track_sequence`; :attr:`last` is the current one's :class:`Frame`."""
        for lf in self:
            yield lf.image

    def frames(self) -> Iterator[np.ndarray]:
        """0.2's name of :meth:`images` (deprecated)."""
        warnings.warn("LiveStream.frames() is deprecated since ettrack 0.3: use LiveStream.images() (every source "
                      "has it)", DeprecationWarning, stacklevel=2)
        return self.images()

    def close(self) -> None:
        """Stop the reader (bounded by the read timeout); frames still waiting count as ``left``. Idempotent."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            self._cond.notify_all()
        self._thread.join(timeout=self.options.read_timeout_s + 1.0)
        with self._cond:
            waiting = (self._first is not None) + (self._slot is not None) + len(self._queue)
            self.stats.left += waiting
            self._first = self._slot = None
            self._queue.clear()
            if self.stopped_early is None and self._ended:
                self.stopped_early = self._end_reason

    def __enter__(self) -> "LiveStream":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"LiveStream({self._what}, size={self.width}x{self.height}, fps={self.fps}, "
                f"mode={'realtime' if self.options.realtime else 'every-frame'})")


def _url_name(url: str) -> str:
    """A file-name-friendly short name for a URL: host and last path part."""
    rest = url.split("://", 1)[-1].split("@")[-1]
    parts = [p for p in re.split(r"[/?#]", rest) if p]
    name = "_".join(parts[:1] + parts[-1:] if len(parts) > 1 else parts) or "stream"
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)[:64]


def _describe(source: str | int | Path) -> str:
    if isinstance(source, int):
        return f"camera {source}"
    if isinstance(source, Path):
        return f"video {source}"
    return f"stream {_redact(str(source))}"


def _redact(url: str) -> str:
    """The URL without a password (``rtsp://user:secret@host`` -> ``rtsp://user:***@host``) for messages."""
    return re.sub(r"^([A-Za-z][A-Za-z0-9+.\-]*://[^/:@]*):[^/@]*@", r"\1:***@", url)


def _open_hint(source: str | int | Path, seconds: float, opts: StreamOptions) -> str:
    if isinstance(source, int):
        return "no such device, or it is busy"
    if isinstance(source, Path):
        return "OpenCV could not open it"
    if seconds >= opts.open_timeout_s * 0.9:
        return f"no answer within the {opts.open_timeout_s:g} s open timeout"
    return "refused or not a stream OpenCV's FFmpeg backend can read"
