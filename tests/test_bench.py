"""ettrack-bench: its clip loading, the round-robin order, quick runs (JSON/Markdown, parity); speed is not asserted."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ettrack.bench import measure as M
from ettrack.bench.cli import main as bench_main
from ettrack.common.errors import InputError
from ettrack.common.geometry import iou
from ettrack.common.parity import FP32_BOUND
from ettrack.export.recording import RecordingBackend
from ettrack.runtime.boxes import read_ground_truth
from ettrack.runtime.loop import read_image_files, track_clip, track_lockstep
from ettrack.runtime.session import GraphPair
from ettrack.runtime.tracker import Tracker

from .bounds import F64_SUM_REL, FP32_IOU_MIN
from .conftest import SHARED, export_copy

# ONNX fp32 vs PyTorch parity is held to the project's one bound, FP32_BOUND (ettrack.common.parity: 1e-4 in the
# network's units, template features, cls logits, reg / stride; derived there from float32's rounding, measured
# 9e-6 on the Intel Xeon, 1.3e-5 on the AMD EPYC Zen 3). Reg stays in pixels in the report.
# FP32_IOU_MIN (tests/bounds.py): per-frame IoU of the ONNX-fp32 tracker vs the PyTorch-backed one, derived there.


def _few_frames(bundled_clip: Path, dest: Path, count: int, gt_lines: list[str] | None) -> Path:
    """An OTB-layout copy of the bundled clip's first ``count`` frames, with ``gt_lines`` as its ground truth."""
    (dest / "img").mkdir(parents=True)
    for f in sorted((bundled_clip / "img").glob("*.jpg"))[:count]:
        shutil.copy(f, dest / "img" / f.name)
    if gt_lines is not None:
        (dest / "groundtruth_rect.txt").write_text("\n".join(gt_lines) + "\n")
    return dest


def _video(bundled_clip: Path, path: Path, count: int) -> Path:
    """The bundled clip's first ``count`` frames as an MJPG .avi, alone in its folder (no ground truth beside it)."""
    frames = list(read_image_files(sorted((bundled_clip / "img").glob("*.jpg"))[:count]))
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def test_load_clip_keeps_nan_ground_truth_rows(bundled_clip, tmp_path):
    """A ground-truth file with unknown (NaN) boxes is read as the runtime reads it, not rejected."""
    lines = (bundled_clip / "groundtruth_rect.txt").read_text().splitlines()[:5]
    lines[2] = "NaN,NaN,NaN,NaN"
    clip = M.load_clip(_few_frames(bundled_clip, tmp_path / "seq", 5, lines))
    assert clip.ground_truth.shape == (5, 4)
    assert np.isnan(clip.ground_truth[2]).all() and np.isfinite(np.delete(clip.ground_truth, 2, 0)).all()
    np.testing.assert_array_equal(clip.init_box, read_ground_truth(bundled_clip / "groundtruth_rect.txt")[0])
    assert len(clip.frames) == 5


def test_load_clip_errors_are_input_errors(bundled_clip, tmp_path):
    """No ground truth and no box, a box outside the frame, a missing path: the project's InputError."""
    seq = _few_frames(bundled_clip, tmp_path / "nogt", 3, None)
    with pytest.raises(InputError, match="--bbox"):
        M.load_clip(seq)
    with pytest.raises(InputError, match="outside the frame"):
        M.load_clip(seq, (5000.0, 5000.0, 10.0, 10.0))
    with pytest.raises(InputError, match="not found"):
        M.load_clip(tmp_path / "missing")
    clip = M.load_clip(seq, (10.0, 20.0, 30.0, 40.0), max_frames=2)
    assert clip.init_box == (10.0, 20.0, 30.0, 40.0) and clip.ground_truth is None and len(clip.frames) == 2


def test_round_robin_rotates_the_first_item():
    assert list(M.round_robin(3, 3)) == [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (1, 0), (2, 2), (2, 0), (2, 1)]


class _CallLog:
    """A real backend that notes which of several trackers called it, to see the order of the interleaved calls."""

    def __init__(self, inner: GraphPair, name: str, log: list[str]) -> None:
        self.inner, self.name, self.log = inner, name, log
        self.params, self.color = inner.params, inner.color

    def template_features(self, crops):
        self.log.append(self.name)
        return self.inner.template_features(crops)

    def search_maps(self, features, crops):
        self.log.append(self.name)
        return self.inner.search_maps(features, crops)


def test_track_interleaved_is_round_robin_and_tracks_as_alone(demo_export, bundled_clip):
    """Frame by frame in rotating order, and each tracker's boxes are those it tracks on its own."""
    clip = M.load_clip(bundled_clip, max_frames=5)
    graphs, log = GraphPair.load(demo_export, precision="fp32"), []
    runs = M.track_interleaved([Tracker(backend=_CallLog(graphs, n, log)) for n in "ab"], clip.frames,
                               [clip.init_box])
    assert log == ["a", "b", "b", "a", "a", "b", "b", "a", "a", "b"]
    alone = track_clip(Tracker(backend=graphs), clip.frames, [clip.init_box])
    for run in runs:
        np.testing.assert_array_equal(run.boxes, alone.boxes)
        assert len(run.timings) == 5 and run.timings[0] is None and run.timings[1].network_s > 0


def test_lockstep_teacher_forcing_is_one_update_from_the_teacher(demo_export, bundled_clip):
    """track_lockstep (the bench, the int8 checks and the int8 study) gives the figures their definitions give.

    Free-running trackers in lockstep track as they do alone; a forced tracker's box on frame i is one update
    from the teacher's state after frame i - 1, computed here by hand. The candidate is a real, different
    tracker: the same graphs with every target on the 288 search crop instead of the 256 one.
    """
    from ettrack.bench.int8_study import lockstep_tracking
    from ettrack.export.int8 import compare_trackers

    clip = M.load_clip(bundled_clip, max_frames=8)
    frames, box = clip.frames, clip.init_box
    graphs = GraphPair.load(demo_export, precision="fp32")
    other = RecordingBackend(graphs, force_size=graphs.params.small_search_size)
    other.recording = False
    ref_alone = track_clip(Tracker(backend=graphs), frames, [box]).first_target
    free_alone = track_clip(Tracker(backend=other), frames, [box]).first_target
    teacher, forced = Tracker(backend=graphs), Tracker(backend=other)
    teacher.init(frames[0], box)
    forced.init(frames[0], box)
    step_by_hand = [box]
    for f in frames[1:]:
        forced.set_state(teacher.state())
        step_by_hand.append(forced.update(f).box)
        teacher.update(f)
    step_by_hand = np.array(step_by_hand, dtype=np.float64)

    runs = track_lockstep([Tracker(backend=graphs), Tracker(backend=other), Tracker(backend=other)], frames, [box],
                          teacher=0, forced=[2])
    np.testing.assert_array_equal(runs[0].first_target, ref_alone)
    np.testing.assert_array_equal(runs[1].first_target, free_alone)
    np.testing.assert_array_equal(runs[2].first_target, step_by_hand)
    want_free, want_step = iou(free_alone[1:], ref_alone[1:]), iou(step_by_hand[1:], ref_alone[1:])
    assert not np.array_equal(want_free, want_step)  # teacher forcing changes the figures on this pair

    r = compare_trackers(graphs, other, iter(frames), box)  # the int8 checks (frames read once, as from a video)
    np.testing.assert_array_equal(r["free"], want_free)
    np.testing.assert_array_equal(r["step"], want_step)
    study = lockstep_tracking({"fp32": graphs, "other": other}, frames, box)
    # the reference against itself: identical boxes, IoU 1 up to float64's rounding of inter / union (~1e-16)
    assert study["fp32"]["mean_iou"] == pytest.approx(1.0, abs=1e-12)
    assert study["other"]["mean_iou"] == float(want_free.mean())
    assert study["other"]["step_mean_iou"] == float(want_step.mean())
    assert study["other"]["step_min_iou"] == float(want_step.min())
    with pytest.raises(ValueError, match="teacher"):
        track_lockstep([Tracker(backend=graphs), Tracker(backend=other)], frames, [box], forced=[1])


def test_parity_is_in_the_network_units(demo_export, bundled_clip):
    """bench parity: zero against itself; a real difference is held in the network's units, reg shown in px."""
    clip = M.load_clip(bundled_clip, max_frames=4)
    graphs = GraphPair.load(demo_export, precision="fp32")
    rec = RecordingBackend(graphs)
    track_clip(Tracker(backend=rec), clip.frames, [clip.init_box])
    same = M.parity(graphs, graphs, rec)
    assert same["max_abs"] == 0.0 and same["cls_max_abs"] == 0.0 and same["search_crops"] == 3

    class Shifted:
        """The same graphs with 0.5 px added to reg: 0.5 / 16 = 0.03125 in the network's units."""

        params, color = graphs.params, graphs.color

        def template_features(self, crops):
            return graphs.template_features(crops)

        def search_maps(self, features, crops):
            c, r = graphs.search_maps(features, crops)
            return c, r + np.float32(0.5)

    shifted = M.parity(Shifted(), graphs, rec)
    # r + 0.5 is rounded to float32: reg values below 128 px have an ulp <= 7.6e-6 (half the ulp at 128), so the
    # shift comes out as 0.5 within that
    half_ulp = float(np.spacing(np.float32(128.0))) / 2
    assert shifted["reg_max_abs"] == pytest.approx(0.5, abs=half_ulp) and shifted["cls_max_abs"] == 0.0
    assert shifted["max_abs"] == pytest.approx(0.5 / 16, abs=half_ulp / 16)


def _check_spread(stats: dict) -> None:
    assert stats["n"] > 0 and stats["p10_ms"] <= stats["median_ms"] <= stats["p90_ms"]


@pytest.mark.slow
def test_quick_bench_with_pytorch_rows(demo_export, bundled_clip, tmp_path):
    pytest.importorskip("torch")
    from ettrack.model import DEMO_WEIGHTS

    out_json, out_md = tmp_path / "b.json", tmp_path / "b.md"
    onnx_dir = export_copy(demo_export, tmp_path / "e")  # a backend's first use may record its check there
    result = CliRunner().invoke(bench_main, [
        "--onnx", str(onnx_dir), "--checkpoint", str(DEMO_WEIGHTS), "--clip", str(bundled_clip),
        "--quick", "--json", str(out_json), "--markdown", str(out_md), "--soak", "20",
    ])
    assert result.exit_code == 0, result.output
    data = json.loads(out_json.read_text())
    assert data["interleaved"] is True
    variants = {(r["variant"], r["threads"]) for r in data["rows"]}
    assert {("pytorch-eager", 1), ("pytorch-eager", 2), ("onnx-fp32", 1), ("onnx-fp32", 2)} <= variants
    for row in data["rows"]:
        assert row["search"]["median_ms"] > 0 and row["track"]["fps"] > 0 and row["track"]["frames"] == 16
        for stats in (row["template"], row["search"], row["track"]["frame"], row["track"]["network"]):
            _check_spread(stats)
        assert set(row["multi_target"]) == {"1", "4"} and set(row["multi_target_frame"]) == {"1", "4"}
        if row["variant"] == "onnx-fp32":
            par = row["parity"]
            assert par["max_abs"] <= FP32_BOUND, par  # network units: reg / 16
            assert par["units"] == "template features, cls logits, reg / 16 (reg_max_abs in search px)"
            assert par["max_abs"] == max(par["template_features_max_abs"], par["cls_max_abs"], par["reg_max_abs"] / 16)
            assert par["template_crops"] == 1 and par["search_crops"] == 12
            assert par["iou_min"] >= FP32_IOU_MIN
            assert row["roofline"]["multiple"] > 0
    assert data["machine"]["versions"]["onnxruntime"]
    assert "onnx-fp32 / pytorch-eager track FPS (best threads each)" in data["ratios"]
    assert data["soak"]["frames"] == 20
    md = out_md.read_text()
    fp32_1 = next(r for r in data["rows"] if r["variant"] == "onnx-fp32" and r["threads"] == 1)
    s = fp32_1["search"]
    assert "| onnx-fp32 | 1 | " in md and f"{s['median_ms']:.1f} ({s['p10_ms']:.1f}-{s['p90_ms']:.1f})" in md


def test_bench_bad_input_is_a_clean_error(bundled_clip, tmp_path):
    result = CliRunner().invoke(bench_main, ["--onnx", str(tmp_path / "none"), "--clip", str(bundled_clip)])
    assert result.exit_code == 2 and "ettrack-bench: error:" in result.output
    result = CliRunner().invoke(bench_main, ["--onnx", str(tmp_path), "--peer", "foo=bar"])
    assert result.exit_code == 2 and "unknown peer 'foo'" in result.output
    result = CliRunner().invoke(bench_main, ["--onnx", str(tmp_path), "--threads", "0"])
    assert result.exit_code == 2 and "--threads takes positive" in result.output


def test_bench_clip_without_ground_truth_needs_a_box(demo_export, bundled_clip, tmp_path):
    video = _video(bundled_clip, tmp_path / "clip.avi", 4)
    result = CliRunner().invoke(bench_main, ["--onnx", str(demo_export), "--clip", str(video), "--quick"])
    assert result.exit_code == 2, result.output
    assert "ettrack-bench: error:" in result.output and "--bbox x,y,w,h" in result.output
    result = CliRunner().invoke(bench_main, ["--onnx", str(demo_export), "--clip", str(video), "--bbox", "1,2,3"])
    assert result.exit_code == 2 and "expected 4" in result.output


@pytest.mark.slow
def test_bench_video_with_bbox(demo_export, bundled_clip, tmp_path):
    """``--clip video.avi --bbox x,y,w,h``: a video with no ground truth beside it, the box given."""
    video = _video(bundled_clip, tmp_path / "clip.avi", 6)
    box = read_ground_truth(bundled_clip / "groundtruth_rect.txt")[0]
    result = CliRunner().invoke(bench_main, [
        "--onnx", str(demo_export), "--clip", str(video), "--bbox", ",".join(f"{v:g}" for v in box), "--quick",
        "--threads", "1", "--backend", "onnxruntime", "--json", str(tmp_path / "v.json"),
    ])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "v.json").read_text())
    assert data["clip"]["name"] == "clip" and data["clip"]["frames"] == 6
    assert data["clip"]["init_box"] == [float(v) for v in box]  # "228,102,44,36" is exact in text and float
    assert [r["variant"] for r in data["rows"]] == ["onnx-fp32"]


@pytest.mark.slow
def test_bench_runs_without_torch_on_the_bundled_clip(demo_export, tmp_path):
    """Slim install: torch, onnx and openvino unimportable; the ONNX rows still run, the PyTorch and OpenVINO rows
    say what they need.

    No --clip, run from a folder outside the checkout: the bundled clip of the installed package is the default.
    """
    from ettrack.model import DEMO_WEIGHTS
    from ettrack.runtime.data import BUNDLED_CLIP

    code = f"""
import sys, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('torch', 'onnx', 'onnxscript', 'onnx_ir', 'openvino'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
sys.argv = ['ettrack-bench', '--onnx', {str(demo_export)!r}, '--checkpoint', {str(DEMO_WEIGHTS)!r},
            '--quick', '--threads', '1', '--json', {str(tmp_path / 'slim.json')!r}]
from ettrack.bench.cli import main
main()
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "slim.json").read_text())
    assert {r["variant"] for r in data["rows"]} == {"onnx-fp32"}
    assert data["clip"]["path"] == str(BUNDLED_CLIP) and data["clip"]["frames"] == 16
    assert any("need the export extra" in n for n in data["notes"])
    assert any(n.startswith("OpenVINO rows left out") and "pip install 'ettrack[openvino]'" in n for n in data["notes"])
    assert any("roofline skipped" in n for n in data["notes"])


@pytest.mark.slow
def test_bench_peers_when_available(demo_export, bundled_clip, tmp_path):
    peers = SHARED / "peers"
    if not (peers / "nanotrack_backbone_sim.onnx").exists():
        pytest.skip("peer models not available")
    result = CliRunner().invoke(bench_main, [
        "--onnx", str(export_copy(demo_export, tmp_path / "e")), "--clip", str(bundled_clip), "--quick",
        "--threads", "1", "--peer", f"nanotrack={peers}", "--peer", f"vittrack={peers / 'object_tracking_vittrack_2023sep.onnx'}",
        "--json", str(tmp_path / "p.json"),
    ])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "p.json").read_text())
    for name in ("nanotrack", "vittrack"):
        assert data["peers"][name]["fps"] > 0
        _check_spread(data["peers"][name])


def test_op_profile_kinds_and_trace_reading():
    """The kinds the profile sums (pure functions): a depthwise conv label is its own kind, the trace's warm-up runs
    are left out by its model_run events, kernel times are read per op type."""
    from ettrack.bench.op_profile import kind_of, last_runs, ort_trace_ops

    assert kind_of("QLinearConv") == "int8 conv" and kind_of("QLinearConv (depthwise)") == "int8 depthwise conv"
    assert kind_of("Conv (depthwise)") == "fp32 depthwise conv" and kind_of("MatMulIntegerToFloat") == "int8 MatMul"
    assert kind_of("QuantizeLinear") == "Q/DQ" and kind_of("QuickGelu") == "element-wise"
    assert kind_of("QLinearAdd") == "int8 element-wise" and kind_of("SomethingNew") == "other"
    trace = [{"cat": "Session", "name": "model_run", "ts": 0}, {"cat": "Node", "name": "a_kernel_time", "ts": 1,
                                                                  "dur": 50, "args": {"op_name": "Conv"}},
             {"cat": "Session", "name": "model_run", "ts": 10}, {"cat": "Node", "name": "a_kernel_time", "ts": 11,
                                                                   "dur": 7, "args": {"op_name": "Conv"}},
             {"cat": "Node", "name": "b_kernel_time", "ts": 12, "dur": 3, "args": {"op_name": "Conv"}},
             {"cat": "Node", "name": "b_fence_before", "ts": 12, "dur": 99, "args": {"op_name": "Conv"}}]
    kept = last_runs(trace, 1)
    assert ort_trace_ops(kept) == ({"Conv": 10.0}, {"Conv": 2})
    assert ort_trace_ops(kept, frozenset({"b"})) == ({"Conv": 7.0, "Conv (depthwise)": 3.0},
                                                     {"Conv": 1, "Conv (depthwise)": 1})
    with pytest.raises(ValueError, match="holds 2 runs, not 3"):
        last_runs(trace, 3)


def test_op_profile_of_every_onnxruntime_variant(demo_int8_export, tmp_path):
    """``python -m ettrack.bench.op_profile``: the search and template graphs of fp32 and int8 profiled (1 thread,
    2 runs), JSON and markdown written; every kernel of a run is in the sums (the node count is the optimized
    graph's, read off the trace), and the int8 graph's MatMuls are int8 kernels."""
    from ettrack.bench.op_profile import main

    assert main([str(demo_int8_export), "--out", str(tmp_path / "p"), "--threads", "1", "--runs", "2",
                 "--no-openvino"]) == 0
    data = json.loads((tmp_path / "p" / "op_profile.json").read_text())
    rows = {(p["variant"], p["graph"]): p for p in data["profiles"]}
    assert set(rows) == {(v, g) for v in ("fp32", "int8") for g in ("template", "search")}
    for p in rows.values():
        assert p["threads"] == 1 and p["runs"] == 2 and p["total_kernel_ms"] > 0 and p["wall"]["n"] == 2
        # the same float64 terms summed in another order (F64_SUM_REL)
        assert sum(p["kinds_ms"].values()) == pytest.approx(p["total_kernel_ms"], rel=F64_SUM_REL)
    assert rows[("int8", "search")]["kinds_ms"].get("int8 MatMul", 0) > 0
    assert "int8 MatMul" not in rows[("fp32", "search")]["kinds_ms"]
    assert rows[("fp32", "search")]["kinds_ms"].get("fp32 depthwise conv", 0) > 0
    md = (tmp_path / "p" / "op_profile.md").read_text()
    assert "### search graph (N=1, S=256), 1 thread" in md and "| onnx-int8 |" in md
    assert main([str(tmp_path / "missing"), "--out", str(tmp_path / "q"), "--no-openvino"]) == 2


def test_track_only_summary_is_every_variant_against_onnx_fp32(demo_int8_export, tmp_path):
    """``--track-only``: the interleaved tracking alone; the summary gives each variant's FPS per thread count as a
    ratio to onnx-fp32 and its tracker's IoU against onnx-fp32's (int8 included, OpenVINO left out here)."""
    out = tmp_path / "b.json"
    r = CliRunner().invoke(bench_main, ["--onnx", str(demo_int8_export), "--track-only", "--clip-frames", "5",
                                        "--threads", "1", "--backend", "onnxruntime", "--no-verify",
                                        "--json", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert all("search" not in row for row in data["rows"]) and data["clip"]["frames"] == 5
    s = data["summary"]["variants"]
    assert set(s) == {"onnx-fp32", "onnx-int8"} and s["onnx-fp32"]["ratio"]["1"] == 1.0
    assert s["onnx-fp32"]["iou_mean"] is None and 0 < s["onnx-int8"]["iou_min"] <= s["onnx-int8"]["iou_mean"] <= 1
    fps = {row["variant"]: row["track"]["fps"] for row in data["rows"]}
    assert s["onnx-int8"]["ratio"]["1"] == fps["onnx-int8"] / fps["onnx-fp32"]
    assert "| onnx-int8 |" in r.output and "x fp32" in r.output
