"""``ettrack-track`` on live input: a real MJPEG stream on 127.0.0.1, real time vs every frame, broken streams, status.

The stream is tests/mjpeg_server.py's (multipart JPEG over HTTP at a fixed
rate, read by OpenCV's FFmpeg backend: no mock), each frame's number drawn
into its pixels. The CLI runs as the installed console script in a
subprocess (FFmpeg writes to fd 2; signals). Which frame a record was made
on is read back from the pixels of the annotated video (``--output-video``),
not from the tracker's own counters. Every run is bounded by a timeout, every
wait by a deadline.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from ettrack.runtime.status import STATUSES

from .mjpeg_server import MjpegServer, SilentServer, draw_index, free_port, read_index

NOTE = "ettrack-track: note: "
SIZE = (320, 240)  # the stream's frames; the index blocks are the top-left 160x40
BOX = "200,140,60,60"  # far from the blocks, so the drawn box and its tag never cover them
STREAM_LINE = re.compile(r"stream frames read (\d+), tracked (\d+), dropped (\d+) \((\d+)%\)"
                         r"(?:, not reached (\d+))?, latency median (\d+) ms, p90 (\d+) ms")


def _ffmpeg_available() -> bool:
    return "FFMPEG:                      YES" in cv2.getBuildInformation()


pytestmark = pytest.mark.skipif(not _ffmpeg_available(), reason="OpenCV built without FFmpeg")


def track_script() -> list[str]:
    script = Path(sys.executable).with_name("ettrack-track")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "ettrack.runtime.cli"]


def run(*args: object, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([*track_script(), "--no-progress", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def errors(stderr: str) -> list[str]:
    """stderr lines other than the demo weights' note."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith(NOTE)]


def records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def video_indexes(path: Path, limit: int = 10_000) -> list[int]:
    """The frame number drawn into each frame of the annotated video, in order."""
    cap = cv2.VideoCapture(str(path))
    out = []
    try:
        while len(out) < limit:
            ok, frame = cap.read()
            if not ok:
                break
            out.append(read_index(frame))
    finally:
        cap.release()
    return out


def stream_line(stdout: str) -> tuple[int, ...]:
    m = STREAM_LINE.search(stdout)
    assert m, stdout
    return tuple(int(g) if g is not None else 0 for g in m.groups())


# ------------------------------------------------------------------------------------ real time vs every frame


def test_realtime_drops_frames_and_tracks_the_newest(demo_export, tmp_path):
    """Producer at 60 FPS, tracker slower: frames are dropped, and each tracked frame is the newest within one.

    "Newest": the frame handed to the tracker after record k must be no older
    than the newest frame the server had written one frame period before
    record k's result (the tracker was free from then on; a frame written
    within the last period may still be on its way). Server times and the
    CLI's capture times are both on this machine's wall clock.
    """
    fps = 60.0
    period = 1.0 / fps
    js, video = tmp_path / "t.jsonl", tmp_path / "t.avi"
    with MjpegServer(fps, size=SIZE) as srv:
        proc = run("--onnx", demo_export, srv.url, "--bbox", BOX, "--json", js, "--output-video", video,
                   "--threads", 1, "--max-frames", 40, timeout=90)
        wall_minus_mono = time.time() - time.monotonic()
        sent = sorted((t + wall_minus_mono, n) for n, t in list(srv.sent_at.items()))
    assert proc.returncode == 0, proc.stderr
    assert errors(proc.stderr) == [], proc.stderr
    recs = records(js)
    assert len(recs) == 40
    got = video_indexes(video)
    assert len(got) == 40
    frames = [r["stream_frame"] for r in recs]
    assert got == frames, "the stream index is the server's frame number: every dropped frame is counted"
    assert frames[0] == 0, "frame 0, which the box refers to, is tracked first"
    assert all(b > a for a, b in zip(frames, frames[1:], strict=False))
    assert np.mean(np.diff(frames[1:])) > 1.2, f"a tracker slower than 60 FPS must skip frames: {frames}"
    sent_t = np.array([t for t, _ in sent])
    sent_n = np.array([n for _, n in sent])
    misses = []
    for prev, n_next in zip(recs[1:], got[2:], strict=False):
        done = prev["captured_at"] + prev["latency_ms"] / 1000.0  # record k's result, wall clock
        written = sent_n[sent_t <= done - period]
        if written.size and written.max() > n_next:
            misses.append((n_next, int(written.max())))
    assert not misses, f"tracked an older frame while newer ones had arrived: {misses}"
    read, tracked, dropped, share, unreached, median, p90 = stream_line(proc.stdout)
    assert tracked == 40 and dropped > 0 and read == tracked + dropped + unreached
    assert 0 < median <= p90 < 2000, "real time: the latency is about one tracking step, not growing"
    assert all(r["latency_ms"] > 0 and len(r["statuses"]) == 1 and r["statuses"][0] in STATUSES for r in recs)


def test_every_frame_tracks_all_in_order(demo_export, tmp_path):
    js, video = tmp_path / "e.jsonl", tmp_path / "e.avi"
    with MjpegServer(60.0, size=SIZE) as srv:
        proc = run("--onnx", demo_export, srv.url, "--bbox", BOX, "--every-frame", "--json", js,
                   "--output-video", video, "--threads", 1, "--max-frames", 40, timeout=90)
    assert proc.returncode == 0, proc.stderr
    recs = records(js)
    assert [r["stream_frame"] for r in recs] == list(range(40))
    assert video_indexes(video) == list(range(40)), "every frame, in order, pixel-checked"
    read, tracked, dropped, *_ = stream_line(proc.stdout)
    assert tracked == 40 and dropped == 0 and read >= 40
    assert "dropped 0 (0%)" in proc.stdout
    lat = [r["latency_ms"] for r in recs[1:]]
    assert lat[-1] > lat[0], f"behind a 60 FPS stream the wait grows: {lat[0]:.0f} -> {lat[-1]:.0f} ms"


def test_realtime_video_file_is_played_at_its_rate(demo_export, tmp_path):
    """--realtime on a video file: paced at its frame rate, as a camera would deliver it, so frames are dropped."""
    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, SIZE)
    for i in range(120):
        writer.write(draw_index(i, SIZE))
    writer.release()
    js = tmp_path / "v.jsonl"
    proc = run("--onnx", demo_export, video, "--bbox", BOX, "--realtime", "--json", js, "--threads", 1, timeout=90)
    assert proc.returncode == 0, proc.stderr
    frames = [r["stream_frame"] for r in records(js)]
    assert frames[0] == 0 and all(b > a for a, b in zip(frames, frames[1:], strict=False))
    read, tracked, dropped, *_ = stream_line(proc.stdout)
    assert read == 120 and dropped > 0 and tracked == len(frames)


def test_realtime_on_an_image_folder_is_refused(demo_export, bundled_clip):
    proc = run("--onnx", demo_export, bundled_clip, "--realtime", timeout=60)
    assert proc.returncode == 2
    assert errors(proc.stderr) == ["ettrack-track: error: --realtime needs a camera, a stream URL or a video file "
                                   "(an image folder has no frame rate)"]


# ------------------------------------------------------------------------------------ broken and unreachable


def test_server_stopping_gives_reconnects_then_exit_3_with_the_results(demo_export, tmp_path):
    js, out = tmp_path / "s.jsonl", tmp_path / "s.txt"
    t0 = time.monotonic()
    with MjpegServer(30.0, size=SIZE, stop_after=30) as srv:
        proc = run("--onnx", demo_export, srv.url, "--bbox", BOX, "--json", js, "--output", out,
                   "--reconnects", 2, "--reconnect-delay", 0.1, "--read-timeout", 2, timeout=90)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    (line,) = errors(proc.stderr)
    assert line.startswith("ettrack-track: warning: stream http://127.0.0.1:")
    assert "broke after 30 frames and 2 reconnect attempts failed" in line
    assert line.endswith("the results so far are written")
    recs = records(js)
    assert len(out.read_text().splitlines()) == len(recs) >= 2
    assert recs[-1]["stream_frame"] <= 29
    assert f"frames {len(recs)}," in proc.stdout and "stream frames read 30," in proc.stdout
    assert elapsed < 60


def test_size_change_stops_with_exit_3(demo_export, tmp_path):
    js = tmp_path / "r.jsonl"
    with MjpegServer(30.0, size=SIZE, resize_at=15, resized=(352, 240)) as srv:
        proc = run("--onnx", demo_export, srv.url, "--bbox", BOX, "--every-frame", "--json", js, timeout=90)
    assert proc.returncode == 3, proc.stderr
    (line,) = errors(proc.stderr)
    assert "changed its frame size from 320x240 to 352x240 at stream frame 15" in line
    assert [r["stream_frame"] for r in records(js)] == list(range(15)), "every frame before the change, none after"


def test_nothing_listening_exits_2_at_once(demo_export):
    url = f"http://127.0.0.1:{free_port()}/stream"
    t0 = time.monotonic()
    proc = run("--onnx", demo_export, url, "--bbox", BOX, "--open-timeout", 2, timeout=60)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2
    (line,) = errors(proc.stderr)  # no FFmpeg line ("[tcp @ ...] Connection refused"), no traceback
    assert line.startswith(f"ettrack-track: error: cannot open stream {url}")
    assert proc.stdout == ""
    assert elapsed < 15, f"took {elapsed:.1f} s"


def test_silent_server_exits_2_within_the_open_timeout(demo_export):
    with SilentServer() as srv:
        t0 = time.monotonic()
        proc = run("--onnx", demo_export, srv.url, "--bbox", BOX, "--open-timeout", 1, "--read-timeout", 1,
                   timeout=60)
        elapsed = time.monotonic() - t0
    assert proc.returncode == 2
    (line,) = errors(proc.stderr)
    assert line.startswith(f"ettrack-track: error: cannot open stream {srv.url}") or "no frame within" in line
    assert elapsed < 1 + 1 + 10, f"took {elapsed:.1f} s"


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_on_a_stream_keeps_results(demo_export, tmp_path):
    js = tmp_path / "c.jsonl"
    with MjpegServer(30.0, size=SIZE) as srv:
        cmd = [*track_script(), "--no-progress", "--onnx", str(demo_export), srv.url, "--bbox", BOX, "--json", str(js)]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and proc.poll() is None:
                if js.exists() and len(js.read_text().splitlines()) >= 5:
                    break
                time.sleep(0.02)
            assert proc.poll() is None, f"ended before Ctrl-C: {proc.returncode}"
            proc.send_signal(signal.SIGINT)
            t0 = time.monotonic()
            stdout, stderr = proc.communicate(timeout=30)
            stopped = time.monotonic() - t0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "interrupted" in stderr
    recs = records(js)
    assert len(recs) >= 5 and all("latency_ms" in r for r in recs)
    assert stopped < 10
    assert "stream frames read" in stdout


# ------------------------------------------------------------------------------------ the status in the JSON


def test_json_status_goes_lost_while_the_target_is_out(demo_export, tmp_path):
    """A generated clip where the target leaves and returns (LaSOT layout): ``lost`` after it leaves, cleared after."""
    from ettrack.train.synthetic import write_absence_clip

    from .test_absence import LEAVE_SEED

    clip = tmp_path / "leave"
    _gt, absent = write_absence_clip(clip, LEAVE_SEED, "leave")
    js = tmp_path / "a.jsonl"
    proc = run("--onnx", demo_export, clip, "--json", js, "--threads", 1, timeout=180)  # groundtruth.txt: the box
    assert proc.returncode == 0, proc.stderr
    statuses = np.array([r["statuses"][0] for r in records(js)])
    assert len(statuses) == len(absent)
    gone = np.flatnonzero(absent)
    lost = np.flatnonzero(statuses == "lost")
    assert lost.size, "lost must appear"
    assert gone[0] <= lost[0] <= gone[-1], "lost first appears while the target is out"
    back = int(lost[-1]) + 1
    assert back > gone[-1] and statuses[back] == "tracking", "cleared after the target returned"
    assert statuses[-1] == "tracking"
    assert "stream frames" not in proc.stdout, "a folder is not a live source"


def test_status_thresholds_are_options(demo_export, bundled_clip, tmp_path):
    js = tmp_path / "o.jsonl"
    proc = run("--onnx", demo_export, bundled_clip, "--bbox", "228,102,44,36", "--json", js, "--max-frames", 8,
               "--lost-below", 0.9999, "--track-above", 0.99999, "--status-frames", 1, timeout=60)
    assert proc.returncode == 0, proc.stderr
    statuses = [r["statuses"][0] for r in records(js)]
    assert statuses[0] == "tracking" and set(statuses[1:]) == {"lost"}, statuses
    bad = run("--onnx", demo_export, bundled_clip, "--bbox", "228,102,44,36", "--lost-below", 0.9,
              "--track-above", 0.5, timeout=60)
    assert bad.returncode == 2
    (line,) = errors(bad.stderr)
    assert line.startswith("ettrack-track: error: status thresholds"), line
    assert "need 0 <= lost_below <= track_above <= 1, got lost_below=0.9, track_above=0.5" in line, line
