"""Measurements behind ``ettrack-bench``: latencies, end-to-end tracking, batching, parity, memory.

Every variant is measured in the same run and round robin: in each repeat
every variant makes its call (a template run, a search run, a tracked frame)
before any makes its next one, the starting variant moving on by one each
repeat. A slow spell of a shared machine then lands on all variants alike,
so the ratios of one run hold; measured one variant after another, two
thread counts of the same graph came out in the wrong order. Timings are
stated as :func:`ettrack.common.util.timing_stats` (median, p10, p90, n).
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ettrack.common.cpu import cpu_model, features_summary, has_native_bf16, instruction_sets
from ettrack.common.errors import InputError
from ettrack.common.parity import case_figures, summarise
from ettrack.common.util import timing_stats
from ettrack.export.recording import RecordingBackend
from ettrack.runtime.boxes import find_ground_truth, read_ground_truth, read_init_file, validate_box
from ettrack.runtime.loop import TrackedClip, track_lockstep, track_sequence
from ettrack.runtime.sources import open_source
from ettrack.runtime.tracker import MultiTracker


def round_robin(count: int, repeats: int) -> Iterator[tuple[int, int]]:
    """``(repeat, item)`` pairs: every repeat visits all ``count`` items, starting one further each time.

    The rotation keeps any item from always following the same neighbour
    (a 2-thread session, PyTorch's thread pool), whose after-effects would
    otherwise fall on that item alone.
    """
    for r in range(repeats):
        for j in range(count):
            yield r, (r + j) % count


Hook = Callable[[], None] | None


def _run(hook: Hook) -> None:
    if hook is not None:
        hook()


def time_interleaved(calls: Sequence[Callable[[], object]], repeats: int, warmup: int = 3,
                     before: Sequence[Hook] | None = None) -> list[list[float]]:
    """Seconds of each call, ``repeats`` times, taken round robin; ``before[i]`` runs untimed ahead of call ``i``.

    ``before`` switches shared state a call needs (PyTorch's process-wide
    thread count) outside the timed region; ``None`` entries need nothing.
    """
    before = before or [None] * len(calls)
    for _, i in round_robin(len(calls), warmup):
        _run(before[i])
        calls[i]()
    out: list[list[float]] = [[] for _ in calls]
    for _, i in round_robin(len(calls), repeats):
        _run(before[i])
        t0 = time.perf_counter()
        calls[i]()
        out[i].append(time.perf_counter() - t0)
    return out


@dataclass
class Clip:
    """Frames held in memory (decoding is not part of tracking time), the first box and the ground truth if any."""

    name: str
    frames: list[np.ndarray]
    init_box: tuple[float, float, float, float]
    ground_truth: np.ndarray | None = None


def load_clip(path: str | Path, init_box: Sequence[float] | None = None, max_frames: int | None = None) -> Clip:
    """Decode a video or sequence folder; the box is ``init_box``, else the first row of its ground truth.

    The ground truth (``(T, 4)``, NaN rows where the target is unknown) is
    read by the runtime's one reader, from the folder or, for a video, the
    folder it lies in. Every problem is an :class:`InputError` for the user.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"clip not found: {path}")
    gt_file = find_ground_truth(path if path.is_dir() else path.parent)
    gt = read_ground_truth(gt_file) if gt_file is not None else None
    if init_box is None:
        if gt_file is None:
            raise InputError(f"no ground-truth file with {path} to take the first box from: give --bbox x,y,w,h")
        init_box = read_init_file(gt_file)
    frames = []
    with open_source(str(path)) as src:
        for frame in src:
            if max_frames is not None and frame.index >= max_frames:
                break
            frames.append(frame.image)
    if len(frames) < 2:
        raise InputError(f"clip {path} has {len(frames)} frame(s): tracking needs at least 2")
    h, w = frames[0].shape[:2]
    box = validate_box(init_box, w, h)
    return Clip(path.stem if path.is_file() else path.name, frames, box, gt)


def track_interleaved(trackers: Sequence, frames: Sequence[np.ndarray], boxes: Sequence[Sequence[float]],
                      before: Sequence[Hook] | None = None) -> list[TrackedClip]:
    """Track ``frames`` with every tracker, frame by frame in round robin (the runtime's :func:`track_lockstep`).

    Each tracker keeps its own trajectory (no teacher forcing); frame ``i`` is
    tracked by all of them before any tracks frame ``i + 1``, so the per-frame
    times of all trackers come from the same moments of the run.
    """
    return track_lockstep(trackers, frames, boxes, before=before)


def tracking_figures(run: TrackedClip) -> dict:
    """FPS of the update calls, their per-frame spread and, where the tracker reports it, its pre/network/post split."""
    out: dict = {"frames": len(run.seconds), "fps": run.update_fps, "frame": timing_stats(run.seconds[1:])}
    timings = [t for t in run.timings[1:] if t is not None]
    if timings:
        pre, net, post = (timing_stats([getattr(t, k) for t in timings]) for k in ("pre_s", "network_s", "post_s"))
        out.update({"pre_ms": pre["median_ms"], "network_ms": net["median_ms"], "post_ms": post["median_ms"],
                    "pre": pre, "network": net, "post": post,
                    "pre_post_share": float(sum(t.pre_s + t.post_s for t in timings) / np.sum(run.seconds[1:]))})
    return out


def spread_boxes(clip: Clip, k: int) -> list[tuple[float, float, float, float]]:
    """``k`` boxes of the first box's size spread around it (inside the frame), the same for every variant."""
    x, y, w, h = clip.init_box
    fh, fw = clip.frames[0].shape[:2]
    rng = np.random.default_rng(k)
    return [(float(np.clip(x + dx, 0, max(0.0, fw - w))), float(np.clip(y + dy, 0, max(0.0, fh - h))), w, h)
            for dx, dy in rng.uniform(-0.5, 0.5, (k, 2)) * np.array([fw, fh]) * 0.5]


def multi_target_throughput(make_trackers: Sequence[Callable[[], MultiTracker]], clip: Clip, k: int, frames: int,
                            before: Sequence[Hook] | None = None) -> list[dict]:
    """Targets per second of each tracker for ``k`` targets tracked together, the trackers interleaved.

    The clip is looped for ``frames`` timed updates after one untimed update
    (the warm-up at this batch size).
    """
    n = len(clip.frames)
    seq = [clip.frames[i % n] for i in range(frames + 2)]
    runs = track_interleaved([make() for make in make_trackers], seq, spread_boxes(clip, k), before)
    out = []
    for run in runs:
        timed = run.seconds[2:]
        out.append({"targets_per_s": k * len(timed) / float(np.sum(timed)), "frame": timing_stats(timed)})
    return out


OUTPUTS = ("template_features", "cls", "reg")


def output_maxima(cases: Sequence[dict]) -> dict[str, float]:
    """The largest ``<output>_max_abs`` of each output over ``cases`` (reg in search px, as the cases give it)."""
    return {f"{n}_max_abs": max((c[f"{n}_max_abs"] for c in cases if f"{n}_max_abs" in c), default=0.0)
            for n in OUTPUTS}


def parity(backend, reference, crops: RecordingBackend, limit: int = 12) -> dict:
    """``backend`` against ``reference`` on up to ``limit`` recorded real template and search crops each.

    The comparison is the project's one (:mod:`ettrack.common.parity`):
    ``max_abs`` is the worst figure in the network's units (template
    features, cls logits, reg / stride), what ``FP32_BOUND`` bounds; beside
    it the worst of each output (``reg_max_abs`` in search-crop pixels, as the
    report shows it). Both sides get the same template features on a search
    crop (the ones the tracker fed), so each figure is that graph's own.
    """
    cases = []
    templates = crops.templates[:limit]
    for i, z in enumerate(t[None] for t in templates):
        cases.append(case_figures({"template_features": reference.template_features(z)},
                                  {"template_features": backend.template_features(z)}, crop="template", index=i))
    step = max(1, len(crops.searches) // limit)
    for i, (feats, x) in enumerate((f[None], c[None]) for f, c in crops.searches[::step][:limit]):
        (rc, rr), (c, r) = reference.search_maps(feats, x), backend.search_maps(feats, x)
        cases.append(case_figures({"cls": rc, "reg": rr}, {"cls": c, "reg": r}, search_size=int(x.shape[1]),
                                  index=i * step))
    summary = summarise(cases, reference.params.stride)
    return {"max_abs": summary["max_abs"], "units": summary["units"], **output_maxima(cases),
            "template_crops": len(templates), "search_crops": len(cases) - len(templates)}


def rss_mb() -> float:
    """Resident memory of this process (Linux /proc; falls back to the peak from getrusage)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def soak(tracker, clip: Clip, frames: int, warmup: int = 50) -> dict[str, float]:
    """``frames`` updates through one tracker on the looped clip, after ``warmup``; resident memory before and after."""
    n = len(clip.frames)
    looped = (clip.frames[0] if i == 0 else clip.frames[1 + (i - 1) % (n - 1)] for i in range(1 + warmup + frames))
    start, seconds = rss_mb(), 0.0
    for rec in track_sequence(tracker, looped, [clip.init_box]):
        if rec.index == warmup:
            start = rss_mb()
        elif rec.index > warmup:
            seconds += rec.seconds
    end = rss_mb()
    return {"frames": frames, "rss_start_mb": start, "rss_end_mb": end, "growth_mb": end - start,
            "fps": frames / seconds}


def machine() -> dict[str, object]:
    """The CPU (model, the instruction sets that decide which rows to expect: AVX-512, VNNI, AMX, AVX512-BF16),
    cores, platform and library versions (openvino's, torch's and onnx's read from their package metadata, not
    imported: a bench without PyTorch rows does not load torch, 2-3 s of CPU, for its version string)."""
    from importlib.metadata import PackageNotFoundError, version

    import onnxruntime as ort

    versions = {"onnxruntime": ort.__version__, "numpy": np.__version__, "opencv": cv2.__version__,
                "python": platform.python_version()}
    for package in ("openvino", "torch", "onnx"):
        try:
            versions[package] = version(package)
        except PackageNotFoundError:
            pass
    return {"cpu": cpu_model(), "cpu_summary": features_summary(),
            "instruction_sets": instruction_sets(),
            "native_bf16": has_native_bf16(), "logical_cores": os.cpu_count(), "platform": platform.platform(),
            "versions": versions}
