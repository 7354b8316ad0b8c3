"""``ettrack-track --onnx OUTDIR INPUT``: track one or several targets through a video, folder, camera or stream.

INPUT may be a stream URL (``rtsp://``, ``http://``, ``https://``, ``udp://``:
whatever OpenCV's FFmpeg backend opens). Cameras and URLs are tracked in real
time by default (``--realtime``: always the newest frame, the others dropped
and counted; ``ettrack.runtime.live``), files and folders frame by frame
(``--every-frame``). Every result carries the lost-target status.

Exit codes: 0 done; 2 bad input (message, no traceback), an unreachable
stream included (within the open timeout); 3 the input ended early (a frame
failed to decode, a stream broke and the reconnect attempts failed, or its
frame size changed; the results so far are written); 130 interrupted by
Ctrl-C (the results so far are written).
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import replace
from pathlib import Path

import click
import cv2
import numpy as np
from click.core import ParameterSource
from tqdm import tqdm

from ettrack.common.errors import EttrackError, InputError
from ettrack.common.util import timing_stats

from .boxes import find_ground_truth, parse_box, read_init_file, validate_box
from .cli_options import (
    backend_options,
    check_output_folders,
    mkdirs_option,
    progress_option,
    redetect_options,
    redetect_params,
    redetect_search_option,
    status_options,
    status_over,
    verify_option,
    version_option,
    weights_note_once,
)
from .live import LiveStream, StreamOptions, StreamStats
from .loop import track_sequence
from .results import BoxWriter, JsonlWriter, VideoWriter, draw_boxes, redetect_record
from .session import load_backend
from .sources import FrameSource, VideoSource, is_stream_url, open_source
from .tracker import MultiTracker, export_status

PROG = "ettrack-track"
EXIT_STOPPED_EARLY = 3
EXIT_INTERRUPTED = 130


def say(text: str) -> None:
    """One ``ettrack-track: ...`` line on stderr (stdout holds only the closing summary line)."""
    click.echo(f"{PROG}: {text}", err=True)


def initial_boxes(input_spec: str, bboxes: tuple[str, ...], init_file: Path | None) -> list[tuple[float, ...]]:
    """Boxes from --bbox (repeatable) or --init-file, else the sequence folder's own ground truth file."""
    if bboxes and init_file:
        raise InputError("give either --bbox or --init-file, not both")
    if bboxes:
        return [parse_box(b) for b in bboxes]
    if init_file:
        return [read_init_file(init_file)]
    found = find_ground_truth(input_spec)
    if found is not None:
        return [read_init_file(found)]
    raise InputError("no initial box: give --bbox x,y,w,h or --init-file FILE")


class Summary:
    """Running totals for the closing line."""

    def __init__(self) -> None:
        self.frames = 0  # frames tracked (the first frame only initialises)
        self.frames_done = 0  # frames whose results were written, the first included
        self.track_seconds = 0.0
        self.scores: list[float] = []
        self.latencies: list[float] = []  # live sources: capture-to-result seconds of the updated frames
        self.stream: StreamStats | None = None  # live sources: the reader's counts, set once it is closed

    def add(self, seconds: float, scores: list[float]) -> None:
        self.frames += 1
        self.track_seconds += seconds
        self.scores.extend(scores)

    @property
    def fps(self) -> float:
        return self.frames / self.track_seconds if self.track_seconds > 0 else 0.0

    def line(self, total_frames: int) -> str:
        mean_score = float(np.mean(self.scores)) if self.scores else float("nan")
        text = f"frames {total_frames}, mean FPS {self.fps:.1f}, mean score {mean_score:.3f}"
        return text if self.stream is None else f"{text}; {self.stream_line(total_frames)}"

    def stream_line(self, tracked: int) -> str:
        """A live source's accounting: read = tracked + dropped + not reached, and the latency spread.

        "Not reached": read, still waiting when the run ended (every-frame
        mode behind the stream, --max-frames, Ctrl-C).
        """
        st = self.stream
        share = st.dropped / st.read if st.read else 0.0
        parts = [f"stream frames read {st.read}, tracked {tracked}, dropped {st.dropped} ({share:.0%})"]
        unreached = st.read - tracked - st.dropped
        if unreached > 0:
            parts.append(f"not reached {unreached}")
        lat = timing_stats(self.latencies)
        parts.append(f"latency median {lat['median_ms']:.0f} ms, p90 {lat['p90_ms']:.0f} ms" if lat["n"]
                     else "latency n/a")
        if st.reconnects:
            parts.append(f"reconnected {st.reconnects} time{'s' * (st.reconnects != 1)}")
        return ", ".join(parts)


def run_tracking(
    tracker: MultiTracker,
    source: FrameSource | LiveStream,
    boxes: list[tuple[float, ...]],
    output: Path | None,
    json_path: Path | None,
    video_path: Path | None,
    max_frames: int | None,
    progress: bool,
    summary: Summary,
    mkdirs: bool = False,
) -> None:
    """Track through ``source``; every output line is written (and flushed) as its frame is done.

    ``mkdirs`` (``--mkdirs``) goes to the writers: one folder rule with :func:`check_output_folders`.
    ``summary`` is updated in place frame by frame, so it stays right when Ctrl-C cuts the run short.
    Every source gives its images the same way (``images()``); a :class:`LiveStream`'s ``last``
    frame gives each record's stream index, capture time and latency.
    """
    with contextlib.ExitStack() as stack:
        boxes_out = stack.enter_context(BoxWriter(output, len(boxes), mkdirs=mkdirs)) if output else None
        json_out = stack.enter_context(JsonlWriter(json_path, mkdirs=mkdirs)) if json_path else None
        video_out = VideoWriter(video_path, source.fps, source.frame_size, mkdirs=mkdirs) if video_path else None
        if video_out is not None:
            stack.callback(video_out.close)
        total = source.length if max_frames is None else min(source.length or max_frames, max_frames)
        bar = stack.enter_context(
            tqdm(total=total, unit="frame", disable=not progress, dynamic_ncols=True, file=sys.stderr)
        )
        live = isinstance(source, LiveStream)
        frames = source.images()
        for rec in track_sequence(tracker, frames, boxes, max_frames=max_frames):
            extra: dict = {"statuses": rec.statuses}
            if tracker.redetect_params is not None and rec.scores is not None:
                extra.update(redetect_record(tracker.last_results))  # this frame's (the generator waits here)
            if live:
                lf = source.last  # the frame this record is of (the generator is not advanced yet)
                latency = rec.done - lf.captured_mono
                extra.update(stream_frame=lf.index, captured_at=round(lf.captured_at, 6),
                             latency_ms=round(latency * 1000.0, 3))
            if rec.scores is not None:
                summary.add(rec.seconds, rec.scores)
                if live:
                    summary.latencies.append(latency)
            if boxes_out:
                boxes_out.write(rec.boxes)
            if json_out:
                json_out.write(rec.index, rec.boxes, rec.scores, rec.seconds * 1000.0, extra=extra)
            if video_out is not None:
                video_out.write(draw_boxes(rec.frame, rec.boxes, rec.scores, statuses=rec.statuses))
            summary.frames_done += 1
            bar.update(1)
            if summary.frames:
                bar.set_postfix(fps=f"{summary.fps:.1f}", refresh=False)


def open_input(spec: str, realtime: bool | None, stream: StreamOptions) -> FrameSource | LiveStream:
    """INPUT as a frame source: a stream URL, or a camera or video in real time, through :class:`LiveStream`.

    ``realtime`` ``None`` picks by the input: real time for cameras and URLs,
    whose frames come whether the tracker is ready or not (tracking each one
    would fall ever further behind), every frame for files and folders, which
    wait for the tracker. A video in real time is played at its frame rate,
    as a camera would deliver it; an image folder has no rate, so it cannot.
    """
    text = str(spec).strip()
    url = is_stream_url(text) and not Path(text).exists()
    camera = text.isdigit() and not Path(text).exists()
    realtime = (url or camera) if realtime is None else realtime
    opts = replace(stream, realtime=realtime)
    if url:
        return LiveStream(text, opts)
    if camera and realtime:
        return LiveStream(int(text), opts)
    source = open_source(text)  # every check of files and folders, and the first frame decoded
    if not realtime:
        return source
    if not isinstance(source, VideoSource):
        source.close()
        raise InputError("--realtime needs a camera, a stream URL or a video file (an image folder has no frame rate)")
    path, fps, name = source.path, source.fps or 30.0, source.name
    source.close()
    return LiveStream(path, replace(opts, pace_fps=fps), name=name)


def _silence_opencv() -> None:
    """Keep OpenCV's own log lines (e.g. "[ WARN] can't open camera") off stderr; our messages say it."""
    utils_logging = getattr(getattr(cv2, "utils", None), "logging", None)
    setter = getattr(utils_logging, "setLogLevel", None) or getattr(cv2, "setLogLevel", None)
    if setter is not None:
        setter(0)  # LOG_LEVEL_SILENT (OpenCV 4.x had cv2.setLogLevel; 5.x only cv2.utils.logging)
    # FFmpeg's own lines ("[tcp @ 0x...] Connection refused") too; OpenCV reads this at its first FFmpeg open.
    # A value the user set (to debug a stream) is kept.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option(PROG)
@click.option("--onnx", "onnx_dir", required=True, type=click.Path(path_type=Path),
              help="Folder written by ettrack-export (manifest.json, template.onnx, search.onnx).")
@click.argument("input_spec", metavar="INPUT")
@click.option("--bbox", "bboxes", multiple=True, metavar="x,y,w,h",
              help="Initial box on the first frame; repeat for several targets.")
@click.option("--init-file", type=click.Path(path_type=Path),
              help="Ground-truth file whose first line is the initial box (OTB/GOT-10k/VOT).")
@click.option("--output", type=click.Path(path_type=Path),
              help="Boxes, one line per frame: x,y,w,h (several targets: x1,y1,w1,h1,x2,... on one line).")
@click.option("--json", "json_path", type=click.Path(path_type=Path),
              help="JSON Lines, one record per frame: frame, boxes, scores, time_ms, statuses; live sources add "
                   "stream_frame, captured_at, latency_ms; --redetect adds reacquired, searched.")
@click.option("--output-video", type=click.Path(path_type=Path), help="Annotated video (.mp4 or .avi).")
@mkdirs_option
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="Inference threads (default: the backend's choice).")
@backend_options
@verify_option
@click.option("--max-frames", type=click.IntRange(min=1), default=None, help="Stop after this many frames.")
@progress_option
@click.option("--realtime/--every-frame", "realtime", default=None,
              help="Track the newest frame, dropping the others (default for cameras and stream URLs), or every "
                   "frame in order (default for files and folders; on a live stream the latency then grows).")
@click.option("--open-timeout", type=click.FloatRange(min=0, min_open=True), default=5.0, show_default=True,
              metavar="SECONDS", help="Give up opening a stream URL after this long (exit 2).")
@click.option("--read-timeout", type=click.FloatRange(min=0, min_open=True), default=5.0, show_default=True,
              metavar="SECONDS", help="A stream that delivers no frame for this long is broken (reconnect).")
@click.option("--reconnects", type=click.IntRange(min=0), default=3, show_default=True,
              help="Reconnect attempts when a live stream breaks; then exit 3 with the results so far.")
@click.option("--reconnect-delay", type=click.FloatRange(min=0), default=0.5, show_default=True, metavar="SECONDS",
              help="Wait before the first reconnect attempt, doubled for each further one (at most 8 s).")
@status_options
@redetect_options
@redetect_search_option
def main(onnx_dir: Path, input_spec: str, bboxes: tuple[str, ...], init_file: Path | None,
         output: Path | None, json_path: Path | None, output_video: Path | None, mkdirs: bool,
         realtime: bool | None, open_timeout: float, read_timeout: float, reconnects: int, reconnect_delay: float,
         lost_below: float, track_above: float, status_frames: int, status_quantity: str,
         redetect: bool, redetect_budget: int, redetect_search: str, threads: int | None, backend: str, precision: str, no_verify: bool, max_frames: int | None,
         no_progress: bool) -> None:
    """Track the object(s) in INPUT: a video file, an image folder (or an OTB sequence folder), a camera index or a
    stream URL (rtsp://, http://, https://, udp://).

    Without --output, --json or --output-video only the closing summary line is printed (stderr says so).
    """
    _silence_opencv()
    summary = Summary()
    source: FrameSource | LiveStream | None = None
    code = 0
    try:
        stream = StreamOptions(open_timeout_s=open_timeout, read_timeout_s=read_timeout, reconnects=reconnects,
                               reconnect_delay_s=reconnect_delay)
        source = open_input(input_spec, realtime, stream)  # first, so a bad INPUT is reported as such
        boxes = initial_boxes(input_spec, bboxes, init_file)
        boxes = [validate_box(b, *source.frame_size) for b in boxes]
        outputs = {"--output": output, "--json": json_path, "--output-video": output_video}
        check_output_folders(outputs, mkdirs)  # before the export is loaded and anything tracked
        graphs = load_backend(onnx_dir, backend, precision, threads=threads, verify=not no_verify, notify=say)
        # the export's recorded thresholds (docs/redetect.md), with the status options given in their place
        status = status_over(export_status(graphs), lost_below, track_above, status_frames, status_quantity)
        given = click.get_current_context().get_parameter_source("redetect_budget") != ParameterSource.DEFAULT
        tracker = MultiTracker(graphs, status=status,
                               redetect=redetect_params(redetect, redetect_budget, redetect_search, given))
        weights_note_once(getattr(graphs, "manifest", None), say)
        if not any(outputs.values()):
            say("note: no --output, --json or --output-video: the boxes are not written, only the summary line")
        run_tracking(tracker, source, boxes, output, json_path, output_video, max_frames, not no_progress, summary,
                     mkdirs)
    except EttrackError as e:
        say(f"error: {e}")
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        say("interrupted; the results so far are written")
        code = EXIT_INTERRUPTED
    finally:
        if source is not None:
            source.close()
            if isinstance(source, LiveStream):
                summary.stream = source.stats
    if source is not None and source.stopped_early:
        say(f"warning: {source.stopped_early}; the results so far are written")
        code = code or EXIT_STOPPED_EARLY
    written = [str(p) for p in (output, json_path, output_video) if p]
    click.echo(summary.line(summary.frames_done) + (f"; wrote {', '.join(written)}" if written else ""))
    sys.exit(code)


if __name__ == "__main__":
    main()
