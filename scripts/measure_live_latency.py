"""Track a 30 FPS MJPEG stream served on 127.0.0.1: tracked FPS, frames dropped, capture-to-result latency.

The stream is the tests' own server (tests/mjpeg_server.py, 640x480 JPEG
frames at 30 FPS); frames are read with ``ettrack.runtime.live.LiveStream``
and tracked with ``MultiTracker`` through ``track_sequence``, the path
``ettrack-track URL`` takes. For 1 and 2 onnxruntime threads, in real-time
and every-frame mode, for ``--seconds`` of stream each, it prints the tracked
FPS, the share of frames dropped (real time) or still queued at the end
(every frame), the median and p90 latency, and in
every-frame mode how the latency grows (median over the second ending at 2,
5, 10 s ...). docs/live.md has the figures; they depend on the machine and
on what else runs on it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ettrack.runtime.live import LiveStream, StreamOptions
from ettrack.runtime.loop import track_sequence
from ettrack.runtime.tracker import MultiTracker
from tests.mjpeg_server import MjpegServer


def run(tracker: MultiTracker, realtime: bool, seconds: float, fps: float) -> dict:
    with MjpegServer(fps, size=(640, 480)) as srv:
        stream = LiveStream(srv.url, StreamOptions(realtime=realtime, buffer_frames=100_000))
        lat, at, t0 = [], [], 0.0
        try:
            for rec in track_sequence(tracker, stream.images(), [(280, 200, 80, 80)]):
                now = time.perf_counter()
                if rec.index == 0:
                    t0 = now
                    continue
                lat.append(stream.last.latency_s(now) * 1000)
                at.append(now - t0)
                if now - t0 >= seconds:
                    break
        finally:
            stream.close()
    st = stream.stats
    lat_a, at_a = np.array(lat), np.array(at)
    marks = [t for t in (2, 5, 10, 20, 30, 60) if t <= seconds]
    return {
        "tracked_fps": (st.handed - 1) / at_a[-1],
        "frames_read": st.read,
        "dropped_share": st.dropped / st.read,
        "backlog_frames": st.left,
        "latency_median_ms": float(np.median(lat_a)),
        "latency_p90_ms": float(np.percentile(lat_a, 90)),
        "latency_by_time_ms": {f"{t}s": float(np.median(lat_a[(at_a > t - 1) & (at_a <= t)])) for t in marks},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--onnx", type=Path, required=True, help="ettrack-export folder")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    out = {}
    print("| threads | mode | tracked FPS | dropped | backlog at the end | latency median | p90 | latency over time |")
    print("|---|---|---|---|---|---|---|---|")
    for threads in (1, 2):
        tracker = MultiTracker.from_export(args.onnx, threads=threads)
        for realtime in (True, False):
            r = run(tracker, realtime, args.seconds, args.fps)
            mode = "real time" if realtime else "every frame"
            out[f"{threads} {mode}"] = r
            growth = ", ".join(f"{k}: {v / 1000:.1f} s" for k, v in r["latency_by_time_ms"].items())
            print(f"| {threads} | {mode} | {r['tracked_fps']:.1f} | {100 * r['dropped_share']:.0f}% "
                  f"| {r['backlog_frames']} frames | {r['latency_median_ms']:.0f} ms | {r['latency_p90_ms']:.0f} ms "
                  f"| {growth if not realtime else '-'} |", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
