"""Live streams (ettrack.runtime.live) read from a real MJPEG-over-HTTP server on 127.0.0.1 through OpenCV's FFmpeg.

No mock: tests/mjpeg_server.py serves multipart JPEG frames at a fixed rate,
each with its number drawn into its pixels, and the tests read that number
back from what the reader hands out. Every loop is bounded in count and time.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from ettrack.common.errors import InputError
from ettrack.runtime.live import LiveStream, StreamOptions

from .mjpeg_server import MjpegServer, SilentServer, draw_index, free_port, read_index

FPS = 30.0
PERIOD = 1.0 / FPS


def _ffmpeg_available() -> bool:
    return "FFMPEG:                      YES" in cv2.getBuildInformation()


pytestmark = pytest.mark.skipif(not _ffmpeg_available(), reason="OpenCV built without FFmpeg")


def take(stream: LiveStream, n: int, timeout: float, work: float = 0.0, on_frame=None) -> list:
    """At most ``n`` frames within ``timeout`` s, ``work`` s of "tracking" after each; ``on_frame(lf)`` at hand-off."""
    got = []
    deadline = time.monotonic() + timeout
    for lf in stream:
        if on_frame is not None:
            on_frame(lf)
        got.append(lf)
        if len(got) >= n or time.monotonic() > deadline:
            break
        if work:
            time.sleep(work)
    return got


def opts(**kw) -> StreamOptions:
    base = dict(open_timeout_s=3.0, read_timeout_s=3.0, reconnects=2, reconnect_delay_s=0.1, backoff=2.0)
    base.update(kw)
    return StreamOptions(**base)


def test_index_pattern_survives_jpeg():
    for i in (0, 1, 5, 255, 4097, 65535):
        ok, jpg = cv2.imencode(".jpg", draw_index(i), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok and read_index(cv2.imdecode(jpg, cv2.IMREAD_COLOR)) == i


def test_http_mjpeg_opens_through_ffmpeg():
    with MjpegServer(FPS) as srv, LiveStream(srv.url, opts()) as s:
        assert s.frame_size == (160, 120)
        assert s.first_frame().shape == (120, 160, 3) and s.first_frame().dtype == np.uint8
        assert read_index(s.first_frame()) == 0
        frames = take(s, 5, timeout=5)
    assert [lf.index for lf in frames][:1] == [0]
    assert s.stopped_early is None


def test_realtime_drops_frames_and_hands_out_the_newest():
    """A consumer at ~8 FPS on a 30 FPS stream: about 3 of 4 frames are dropped, the one handed out is the newest.

    "Newest" is checked against the server, not the reader's own counters:
    every frame the server wrote at least one frame period before the
    hand-off must be no newer than the frame handed out (a frame written
    within the last period may still be on its way).
    """
    misses = []
    with MjpegServer(FPS) as srv:
        def check(lf):
            now = time.monotonic()
            got = read_index(lf.image)
            sent = [n for n, t in list(srv.sent_at.items()) if t <= now - PERIOD]
            if lf.index > 0 and sent and max(sent) > got:
                misses.append((got, max(sent)))
        with LiveStream(srv.url, opts(realtime=True)) as s:
            frames = take(s, 16, timeout=10, work=0.12, on_frame=check)
    assert len(frames) == 16
    assert not misses, f"older frames handed out while newer ones had arrived: {misses}"
    got = [read_index(lf.image) for lf in frames]
    idx = [lf.index for lf in frames]
    assert idx == got, "stream index == the server's frame number (one client from frame 0): drops are counted"
    assert all(b > a for a, b in zip(idx, idx[1:], strict=False))
    gaps = np.diff(idx[1:])  # frame 0 is handed out first, whatever its age; then the newest each time
    assert np.mean(gaps) > 2.0, f"a consumer 3-4x slower than the stream should skip frames, gaps {gaps}"
    st = s.stats
    assert st.dropped > 16 and st.handed == 16
    assert st.read == st.handed + st.dropped + st.left
    assert max(lf.latency_s(time.perf_counter()) for lf in frames) < 5


def test_every_frame_mode_drops_none_and_latency_grows():
    """Every frame in order (pixel-checked), none dropped, and the wait grows with a consumer slower than the stream."""
    latencies = []
    with MjpegServer(FPS) as srv, LiveStream(srv.url, opts(realtime=False)) as s:
        frames = take(s, 40, timeout=15, work=0.05, on_frame=lambda lf: latencies.append(lf.latency_s()))
    assert len(frames) == 40
    got = [read_index(lf.image) for lf in frames]
    assert got == list(range(40))
    assert [lf.index for lf in frames] == got
    assert s.stats.dropped == 0
    assert s.stats.read == s.stats.handed + s.stats.left
    # 20 FPS consumer, 30 FPS stream: the backlog grows by about 1/60 s a frame
    assert latencies[-1] > latencies[5] + 0.2, f"latency should grow, got {latencies[5]:.3f} -> {latencies[-1]:.3f}"


def test_server_stopping_gives_reconnect_attempts_then_the_end_reason():
    t0 = time.monotonic()
    with MjpegServer(FPS, stop_after=20) as srv, LiveStream(srv.url, opts(realtime=False)) as s:
        frames = take(s, 1000, timeout=15)
    elapsed = time.monotonic() - t0
    assert [read_index(lf.image) for lf in frames] == list(range(20)), "every frame before the break is kept"
    assert s.stats.reconnect_attempts == 2 and s.stats.reconnects == 0
    assert s.stopped_early is not None
    assert "broke after 20 frames and 2 reconnect attempts failed" in s.stopped_early
    assert srv.url.split("/stream")[0] in s.stopped_early
    assert elapsed < 20 / FPS + 0.1 + 0.2 + 5, f"gave up after {elapsed:.1f} s"


def test_reconnect_recovers_and_indexes_run_on():
    """The server drops each connection after 8 frames but keeps listening: the reader reconnects and goes on."""
    with MjpegServer(FPS, drop_after=8) as srv, LiveStream(srv.url, opts(realtime=False, reconnects=3)) as s:
        frames = take(s, 25, timeout=15)
    assert len(frames) == 25
    got = [read_index(lf.image) for lf in frames]
    assert got == list(range(25)), "the server numbers frames across connections; none may be lost or repeated"
    assert [lf.index for lf in frames] == got
    assert s.stats.reconnects >= 2
    assert s.stopped_early is None


def test_frame_size_change_stops_with_a_reason():
    """The camera restarts its stream with another size: the reader reconnects, sees it, and stops."""
    with MjpegServer(FPS, resize_at=10) as srv, LiveStream(srv.url, opts(realtime=False)) as s:
        frames = take(s, 1000, timeout=10)
    assert [read_index(lf.image) for lf in frames] == list(range(10))
    assert all(lf.image.shape == (120, 160, 3) for lf in frames), "never a frame of another geometry"
    assert s.stats.reconnects == 1
    assert "changed its frame size from 160x120 to 200x120 at stream frame 10" in s.stopped_early


def test_nothing_listening_fails_fast():
    url = f"http://127.0.0.1:{free_port()}/stream"
    t0 = time.monotonic()
    with pytest.raises(InputError, match=r"cannot open stream http://127\.0\.0\.1:\d+/stream \(refused"):
        LiveStream(url, opts(open_timeout_s=2.0))
    assert time.monotonic() - t0 < 2.0


def test_silent_server_fails_within_the_open_timeout():
    with SilentServer() as srv:
        t0 = time.monotonic()
        with pytest.raises(InputError, match=r"no answer within the 1 s open timeout"):
            LiveStream(srv.url, opts(open_timeout_s=1.0, read_timeout_s=1.0))
        elapsed = time.monotonic() - t0
    assert 0.8 < elapsed < 3.0, f"open gave up after {elapsed:.2f} s"


def test_close_is_idempotent_and_ends_iteration():
    with MjpegServer(FPS) as srv:
        s = LiveStream(srv.url, opts())
        take(s, 3, timeout=5)
        s.close()
        s.close()
        assert list(s) == []
        st = s.stats
        assert st.read == st.handed + st.dropped + st.left
        assert s.stopped_early is None


def test_password_is_not_shown_in_messages():
    url = f"http://user:secret@127.0.0.1:{free_port()}/stream"
    with pytest.raises(InputError) as e:
        LiveStream(url, opts(open_timeout_s=1.0))
    assert "secret" not in str(e.value) and "user:***@127.0.0.1" in str(e.value)


def test_bad_options_are_refused():
    for kw in (dict(open_timeout_s=0), dict(reconnects=-1), dict(backoff=0.5), dict(buffer_frames=0),
               dict(pace_fps=0)):
        with pytest.raises(ValueError):
            StreamOptions(**kw)
    assert StreamOptions(reconnects=4, reconnect_delay_s=0.5, backoff=2, max_delay_s=3).delays() == [0.5, 1, 2, 3]


def _write_video(path, n: int) -> None:
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (160, 120))
    assert out.isOpened()
    for i in range(n):
        out.write(draw_index(i))
    out.release()


def test_video_file_every_frame_ends_normally(tmp_path):
    video = tmp_path / "clip.avi"
    _write_video(video, 30)
    with LiveStream(video, opts(realtime=False)) as s:
        frames = take(s, 1000, timeout=10)
    assert [read_index(lf.image) for lf in frames] == list(range(30))
    assert s.stopped_early is None and s.stats.reconnect_attempts == 0
    assert s.name == "clip"


def test_video_file_paced_as_a_camera_drops_in_real_time(tmp_path):
    video = tmp_path / "clip.avi"
    _write_video(video, 60)
    t0 = time.monotonic()
    with LiveStream(video, opts(realtime=True, pace_fps=FPS)) as s:
        frames = take(s, 1000, timeout=10, work=0.1)
    elapsed = time.monotonic() - t0
    got = [read_index(lf.image) for lf in frames]
    assert got == [lf.index for lf in frames] and got[0] == 0
    assert all(b > a for a, b in zip(got, got[1:], strict=False))
    assert s.stats.dropped > 20, "a 10 FPS consumer of a 30 FPS file skips about 2 frames in 3"
    assert 60 / FPS - 0.2 < elapsed < 60 / FPS + 2, f"paced at 30 FPS, 60 frames took {elapsed:.2f} s"


def test_stalled_stream_is_bounded_by_the_read_timeout_and_reconnected():
    """Each connection delivers 5 frames, then hangs open: the read timeout ends it and the reader reconnects."""
    t0 = time.monotonic()
    with MjpegServer(FPS, stall_after=5) as srv, \
            LiveStream(srv.url, opts(realtime=False, read_timeout_s=1.0, reconnects=1)) as s:
        frames = take(s, 12, timeout=12)
    elapsed = time.monotonic() - t0
    assert [read_index(lf.image) for lf in frames] == list(range(12))
    assert s.stats.reconnects == 2
    assert 2.0 < elapsed < 2 * (1.0 + 0.1) + 12 / FPS + 3, f"two stalls of ~1 s each took {elapsed:.1f} s"
