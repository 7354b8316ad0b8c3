"""The int8 variant: calibration on real crops, QDQ quantization, manifest entry, runtime and CLIs.

On the shipped demo weights and the bundled clip (no ../shared needed): the session's ``demo_int8_export``
(conftest: calibrated on the clip's first ``INT8_CALIBRATION_FRAMES`` frames) is the variant most tests read;
tests that write work on a private ``export_copy``. The choice of the configuration is measured by
``python -m ettrack.bench.int8_study`` (docs/int8.md).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import onnx
import pytest
from click.testing import CliRunner

from ettrack.common.errors import ModelFileError
from ettrack.export.cli import main as export_main
from ettrack.model import DEMO_WEIGHTS
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.cli import main as track_main
from ettrack.runtime.data import BUNDLED_CLIP
from ettrack.runtime.loop import track_clip
from ettrack.runtime.manifest import EXPORT_ID_KEY, GRAPH_ROLE_KEY
from ettrack.runtime.tracker import Tracker

from .conftest import INT8_CALIBRATION_FRAMES, REPO, export_copy

pytest.importorskip("onnxruntime.quantization")

from ettrack.export.graphs import graph_spec, stamp_graph
from ettrack.export.int8 import (
    DEFAULT_CONFIG,
    CalibrationError,
    CalibrationSource,
    add_int8_variant,
    compare_trackers,
    node_groups,
)
from ettrack.export.recording import RecordingBackend
from ettrack.runtime.session import GraphPair

#: int8 against fp32, search graph outputs on the held-out crops, as a fraction of the fp32 output's own largest
#: magnitude (``<output>_fp32_max_abs_value``): the error of uint8 activations scales with the tensor's range.
#: Derivation: a per-tensor uint8 scale rounds each quantized MatMul input by up to range / 510, ~0.2% of its
#: range; ~40 int8 MatMuls sit on the path to the heads and their rounding adds up in quadrature (layer norms
#: keep the scales ~1), sqrt(40) * 0.2% ~ 1.3%, and a worst element over ~1000 outputs per crop sits at ~3 sigma:
#: ~4% of the range. 0.1 leaves 2.5x over that; measured (demo weights, bundled clip, 3 held-out crops, Intel
#: Xeon): cls 0.056 of 6.8 (0.8%), reg 1.5 of 100 px (1.5%). A graph quantized wrong (wrong ranges, a float node
#: quantized) is off by a good part of the whole scale.
INT8_RELATIVE_BOUND = 0.1
#: int8 tracker vs fp32 tracker on the bundled clip, the variant calibrated on its first 10 frames (demo weights).
#: One update from the fp32 tracker's state ("step"): int8's mean reg error (0.22 search px measured, 0.63 frame
#: px per search px for the 44 x 36 box) moves each side by ~0.14 px, 1 - IoU ~ 4 * 0.14 / 40 ~ 0.014 on average:
#: ~0.986; 0.9 leaves 7x on the shortfall. Measured: 0.9965 mean (min 0.992) over the 60 frames, 0.997 over 10.
STEP_MEAN_IOU_MIN = 0.9
#: Free-running, differences compound until the target pulls both trackers back, so there is no per-step
#: derivation: 0.8 says the int8 tracker stays on the fp32 tracker's object (a frame below IoU 0.5 is another
#: box) with room for the drift measured on trained weights: 0.958 here over 60 frames, 0.988 over 10, 0.983 on
#: vot_bag and 0.943 on otb_crossing (docs/int8.md).
FREE_MEAN_IOU_MIN = 0.8
#: Batched int8 MultiTracker (two targets, one per search size) against one int8 tracker per target, 3 updates.
#: Only the template call is batched (fp32 graph; each search call holds one target of its size): on a CPU whose
#: batch-2 convs round as batch-1 ones the boxes are identical (measured 0.0 px on the Intel Xeon). Elsewhere the
#: template features may differ by float32 rounding (FP32_BOUND, 1e-4 network units), reg then by <= 1.6e-3
#: search px, ~1e-3 frame px per update, 3e-3 after 3 updates; 1e-2 px leaves 3x for an activation that the
#: difference moves across a uint8 rounding boundary.
MULTI_VS_SINGLE_PX = 1e-2
#: ettrack-eval's stored boxes against the same tracker run here (same graphs, frames and thread count, so the
#: same floats): they differ only by the results file's 4 decimals, half a unit of the last one.
TEXT_ROUNDING_PX = 0.5e-4


@pytest.fixture(scope="module")
def int8_export(demo_int8_export):
    """The session's int8 export (read-only) and its variant entry."""
    variant = json.loads((demo_int8_export / "manifest.json").read_text())["variants"]["int8"]
    return demo_int8_export, variant


def frames_of(folder):
    return [cv2.imread(str(p)) for p in sorted((folder / "img").glob("*.jpg"))]


def first_box(folder):
    return list(read_init_file(folder / "groundtruth_rect.txt"))


def track(tracker, frames, box):
    return track_clip(tracker, frames, [box]).first_target


def test_variant_in_manifest(int8_export):
    out, variant = int8_export
    raw = json.loads((out / "manifest.json").read_text())
    entry = raw["variants"]["int8"]
    assert entry["search"]["file"] == "search.int8.onnx"
    # The template graph runs once per target: the variant keeps the fp32 one.
    assert entry["template"] == raw["graphs"]["template"]
    for key in ("inputs", "outputs"):
        assert entry["search"][key] == raw["graphs"]["search"][key]
    cal = entry["calibration"]
    assert cal["sources"][0]["frames"] == INT8_CALIBRATION_FRAMES
    assert cal["search_sizes"] == [256, 288]  # both sizes recorded (the size rule is forced per pass)
    assert cal["method"] == DEFAULT_CONFIG.method
    assert "Softmax" in cal["excluded_op_types"] and "LayerNormalization" in cal["excluded_op_types"]
    assert cal["search_crops"] > 0 and cal["template_crops"] == 1
    parity = entry["parity"]
    assert parity["finite"] and parity["crops"] == "held-out" and parity["count"] >= 2
    for name in ("cls", "reg"):
        assert 0 < parity[f"{name}_max_abs"] <= INT8_RELATIVE_BOUND * parity[f"{name}_fp32_max_abs_value"], parity
    # the same comparison as fp32's, in the network's units (reg / 16), reg kept in px beside it
    assert parity["max_abs"] == max(parity["cls_max_abs"], parity["reg_max_abs"] / 16)
    assert parity["units"] == raw["parity"]["units"]
    tracking = entry["tracking"]  # on the calibration frames: free-running and one step from the same state
    assert tracking["step_mean_iou"] >= STEP_MEAN_IOU_MIN and tracking["mean_iou"] >= FREE_MEAN_IOU_MIN, tracking


def test_int8_graph_is_quantized_and_stamped(int8_export):
    out, _ = int8_export
    raw = json.loads((out / "manifest.json").read_text())
    model = onnx.load(out / "search.int8.onnx")
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta[EXPORT_ID_KEY] == raw["export_id"] and meta[GRAPH_ROLE_KEY] == "search"
    ops = {n.op_type for n in model.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear", "Softmax", "LayerNormalization"} <= ops
    assert not list(out.glob(".*"))  # no staging folder or temporary file left behind


def test_int8_tracker_follows_fp32(int8_export, bundled_clip):
    out, _ = int8_export
    frames, box = frames_of(bundled_clip), first_box(bundled_clip)
    iou = compare_trackers(GraphPair.load(out), GraphPair.load(out, precision="int8"), frames, box)
    assert iou["step"].mean() >= STEP_MEAN_IOU_MIN, iou
    assert iou["free"].mean() >= FREE_MEAN_IOU_MIN, iou
    # and through the public API: a tracker opened with precision="int8" runs the int8 graphs
    fp32 = track(Tracker.from_export(out), frames[:4], box)
    int8 = track(Tracker.from_export(out, precision="int8", verify=False), frames[:4], box)
    assert np.isfinite(int8).all() and not np.allclose(int8, fp32)


def test_int8_graph_from_another_export_is_refused(int8_export, tmp_path):
    """An int8 graph stamped by another export is refused even when its checksum is in the manifest."""
    out, _ = int8_export
    copy = export_copy(out, tmp_path / "copy")
    stamp_graph(copy / "search.int8.onnx", "another-export", "search")  # a rename: the shared graph is kept
    raw = json.loads((copy / "manifest.json").read_text())
    raw["variants"]["int8"]["search"] = graph_spec(copy / "search.int8.onnx")
    (copy / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ModelFileError, match="search graph .* belongs to export 'another-export'"):
        Tracker.from_export(copy, precision="int8", verify=False)
    Tracker.from_export(copy)  # the fp32 graphs are still fine


def _cli(main, args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


def test_track_cli_int8(int8_export, bundled_clip, tmp_path):
    out = export_copy(int8_export[0], tmp_path / "e")  # the first use of int8 may record its check in the folder
    boxes = tmp_path / "boxes.txt"
    r = _cli(track_main, ["--onnx", out, bundled_clip, "--precision", "int8", "--max-frames", 8,
                          "--output", boxes, "--no-progress"])
    assert r.exit_code == 0, r.output
    assert len(boxes.read_text().splitlines()) == 8 and "frames 8" in r.output


def test_track_cli_int8_without_variant(demo_export, bundled_clip):
    r = _cli(track_main, ["--onnx", demo_export, bundled_clip, "--precision", "int8", "--no-progress"])
    assert r.exit_code == 2
    assert "no 'int8' graphs" in r.output and "ettrack-export --int8" in r.output
    assert "Traceback" not in r.output


def test_eval_cli_int8(int8_export, bundled_clip, tmp_path):
    """ettrack-eval --precision int8 runs the int8 graphs: its stored boxes are the int8 tracker's."""
    from ettrack.eval.cli import main as eval_main

    out = int8_export[0]
    root = tmp_path / "ds"
    seq = root / "orbit" / "img"
    seq.mkdir(parents=True)
    images = sorted((bundled_clip / "img").glob("*.jpg"))[:8]
    for p in images:
        shutil.copy(p, seq / p.name)
    gt = (bundled_clip / "groundtruth_rect.txt").read_text().splitlines()[:8]
    (root / "orbit" / "groundtruth_rect.txt").write_text("\n".join(gt) + "\n")
    r = _cli(eval_main, ["--onnx", out, "--dataset", root, "--format", "otb", "--results", tmp_path / "R",
                         "--precision", "int8", "--no-progress", "--no-verify"])
    assert r.exit_code == 0, r.output
    stored = np.loadtxt(tmp_path / "R" / "ettrack" / "orbit.txt", delimiter=",")
    frames = [cv2.imread(str(p)) for p in images]
    box = [float(v) for v in gt[0].split(",")]
    int8 = track(Tracker.from_export(out, precision="int8", threads=1, verify=False), frames, box)  # eval's threads
    np.testing.assert_allclose(stored, int8, atol=TEXT_ROUNDING_PX)


def test_eval_cli_int8_without_variant(demo_export, tmp_path):
    from ettrack.eval.cli import main as eval_main

    r = _cli(eval_main, ["--onnx", demo_export, "--dataset", REPO / "runtime" / "data", "--format", "otb",
                         "--results", tmp_path / "R", "--precision", "int8", "--no-progress"])
    assert r.exit_code == 2 and "no 'int8' graphs" in r.output and "Traceback" not in r.output


@pytest.fixture
def reuse_graphs(demo_export, monkeypatch):
    """run_export copies the session's graphs instead of exporting again (45 s); the rest runs for real."""
    import ettrack.export.exporter as exporter

    monkeypatch.setattr(exporter, "export_template", lambda m, path, c: shutil.copy(demo_export / "template.onnx", path))
    monkeypatch.setattr(exporter, "export_search", lambda m, path, c: shutil.copy(demo_export / "search.onnx", path))


@pytest.mark.slow
def test_export_cli_int8_calibrates_on_the_bundled_clip_from_any_folder(tmp_path, reuse_graphs, monkeypatch):
    """``ettrack-export CKPT out --int8``: without --calibration, the clip shipped as package data, from any folder.

    The one int8 build of the CLI in this file (5 frames): its progress lines, the result line and the manifest.
    """
    monkeypatch.chdir(tmp_path)
    r = _cli(export_main, [DEMO_WEIGHTS, "out", "--no-verify", "--int8", "--calibration-frames", 5])
    assert r.exit_code == 0, r.output
    assert "[5/5] writing" in r.output and "[int8 2/4] quantizing the search graph" in r.output
    assert "[int8 1/4] recording calibration crops" in r.output
    assert any(line.startswith("[int8 4/4] writing") and "done in" in line for line in r.output.splitlines())
    assert "int8 variant: cls max abs" in r.output
    (source,) = json.loads((tmp_path / "out" / "manifest.json").read_text())["variants"]["int8"]["calibration"]["sources"]
    assert source["source"] == str(BUNDLED_CLIP) and source["frames"] == 5
    Tracker.from_export(tmp_path / "out", precision="int8", verify=False)


@pytest.mark.parametrize("spec, message", [
    ("missing-folder", "calibration source not found"),
    ("{dev}@1,2,3", "got 3 numbers, expected 4"),
    ("{dev}@10,10,0,5", "zero or negative size"),
    ("{empty}", "no images in"),
    ("{noboxes}", "give the first frame's box as PATH@x,y,w,h"),
])
def test_export_cli_bad_calibration(bundled_clip, tmp_path, spec, message):
    (tmp_path / "empty").mkdir()
    noboxes = tmp_path / "noboxes"
    noboxes.mkdir()
    shutil.copy(sorted((bundled_clip / "img").glob("*.jpg"))[0], noboxes / "0001.jpg")
    spec = spec.format(dev=bundled_clip, empty=tmp_path / "empty", noboxes=noboxes)
    if spec == "missing-folder":
        spec = str(tmp_path / spec)
    out = tmp_path / "out"
    r = _cli(export_main, [DEMO_WEIGHTS, out, "--int8", "--calibration", spec])
    assert r.exit_code == 2, r.output
    assert message in r.output and r.output.startswith("ettrack-export: error: ")
    assert "Traceback" not in r.output
    assert not out.exists()  # checked before the (45 s) fp32 export


def test_export_cli_missing_calibration_path_is_an_error(tmp_path, monkeypatch):
    """An explicit --calibration path is taken relative to the current folder, and a missing one is refused."""
    monkeypatch.chdir(tmp_path)
    r = _cli(export_main, [DEMO_WEIGHTS, "out", "--int8", "--calibration", "demo/orbit"])
    assert r.exit_code == 2 and "calibration source not found: demo/orbit" in r.output
    assert "Traceback" not in r.output and not (tmp_path / "out").exists()


def test_export_cli_calibration_needs_int8(bundled_clip, tmp_path):
    r = _cli(export_main, [DEMO_WEIGHTS, tmp_path / "out", "--calibration", bundled_clip])
    assert r.exit_code == 2 and "only used with --int8" in r.output


def test_calibration_source_specs(tmp_path, bundled_clip):
    s = CalibrationSource.parse(f"{tmp_path}/clip.avi@1,2,30.5,40")
    assert s.path == tmp_path / "clip.avi" and s.box == (1.0, 2.0, 30.5, 40.0)
    assert CalibrationSource.parse(str(bundled_clip)).box is None
    at = tmp_path / "with@sign"
    shutil.copytree(bundled_clip, at)
    assert CalibrationSource.parse(str(at)).path == at  # an existing path keeps its "@"
    with pytest.raises(CalibrationError, match="calibration source not found"):
        CalibrationSource(tmp_path / "clip.avi").open()
    broken = tmp_path / "broken.avi"
    broken.write_bytes(b"not a video")
    with pytest.raises(CalibrationError, match="broken.avi"):
        CalibrationSource.parse(f"{broken}@1,1,5,5").open()


def test_video_calibration_source(tmp_path, bundled_clip):
    """A video + box source, written from bundled_clip's frames."""
    frames = frames_of(bundled_clip)[:6]
    path = tmp_path / "clip.avi"
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    source, box = CalibrationSource.parse(f"{path}@{','.join(map(str, first_box(bundled_clip)))}").open()
    assert sum(1 for _ in source) == 6 and box == tuple(first_box(bundled_clip))


def test_recording_backend_forces_the_search_size(demo_export, bundled_clip):
    from ettrack.runtime.session import GraphPair

    pair = GraphPair.load(demo_export)
    frames, box = frames_of(bundled_clip)[:3], first_box(bundled_clip)
    for size in (256, 288):
        rec = RecordingBackend(pair, force_size=size)
        tracker = Tracker(backend=rec)
        tracker.init(frames[0], box)
        for f in frames[1:]:
            tracker.update(f)
        assert tracker.search_size == size
        assert [c.shape for c in rec.templates] == [(127, 127, 3)]
        assert [(f.shape, c.shape) for f, c in rec.searches] == [((96, 8, 8), (size, size, 3))] * 2
    with pytest.raises(ValueError):
        RecordingBackend(pair, force_size=300)


def test_node_groups_cover_the_float_islands(demo_export):
    groups = node_groups(onnx.load(demo_export / "search.onnx"))
    model = onnx.load(demo_export / "search.onnx")
    ops = {n.name: n.op_type for n in model.graph.node}
    assert sum(ops[n] == "Softmax" for n in groups["attention"]) == 10  # one per exemplar transformer layer
    assert {ops[n] for n in groups["heads"]} >= {"Conv"} and len([n for n in groups["heads"] if ops[n] == "Conv"]) == 2
    # one depthwise conv with E=4 outputs per channel per layer, or E plain depthwise convs per layer
    assert len(groups["exemplar_dw"]) in (10, 40) and {ops[n] for n in groups["exemplar_dw"]} == {"Conv"}
    assert len(groups["feedforward_in"]) == 10 and {ops[n] for n in groups["feedforward_in"]} == {"MatMul"}
    assert len(groups["feedforward"]) == 40 and len(groups["dynamic_pw"]) == 10
    assert len(groups["stem"]) == 1 and {ops[n] for n in groups["pixels"]} >= {"Cast", "Sub", "Mul"}


def test_multitracker_int8_batches_like_single_trackers(int8_export, bundled_clip):
    """K targets in one batched int8 call (one on the 288 path) agree with one int8 tracker per target."""
    from ettrack.runtime.tracker import MultiTracker

    out, _ = int8_export
    frames = frames_of(bundled_clip)[:4]
    boxes = [first_box(bundled_clip), [40.0, 30.0, 10.0, 10.0]]  # the second is small: 288 crop
    multi = MultiTracker.from_export(out, precision="int8", verify=False)
    multi.init(frames[0], boxes)
    assert multi.search_sizes == [256, 288]
    got = [[r.box for r in multi.update(f)] for f in frames[1:]]
    for k, box in enumerate(boxes):
        single = track(Tracker.from_export(out, precision="int8", verify=False), frames, box)[1:]
        np.testing.assert_allclose(np.array([g[k] for g in got]), single, atol=MULTI_VS_SINGLE_PX)


@pytest.mark.slow
def test_failed_new_variant_keeps_the_working_one(int8_export, bundled_clip, tmp_path, monkeypatch):
    """A new int8 variant that fails the runtime's load check leaves the working one and its manifest entry.

    The failure is injected at the stamp (the new graph gets another export's id), the one fault the
    load check exists for that real quantization cannot be made to produce on demand.
    """
    import ettrack.export.int8.quantization as stage

    out, _ = int8_export
    copy = export_copy(out, tmp_path / "copy")
    manifest_before = (copy / "manifest.json").read_text()
    graph_before = (copy / "search.int8.onnx").read_bytes()
    real_stamp = stage.stamp_graph
    monkeypatch.setattr(stage, "stamp_graph", lambda path, export_id, role: real_stamp(path, "another-export", role))
    with pytest.raises(ModelFileError, match="belongs to export 'another-export'"):
        add_int8_variant(copy, [CalibrationSource(bundled_clip, max_frames=4)], check_tracking=False,
                         progress=lambda _m: None)
    assert (copy / "manifest.json").read_text() == manifest_before
    assert (copy / "search.int8.onnx").read_bytes() == graph_before
    assert not list(copy.glob(".*"))  # no staging folder or temporary file left behind
    Tracker.from_export(copy, precision="int8", verify=False)  # the working variant still loads


def test_install_puts_the_old_variant_back_when_the_new_one_does_not_load(int8_export, tmp_path):
    """The last guard: a variant moved in but refused by the loader in place is rolled back, graph and manifest."""
    from ettrack.export.int8 import install_variant

    out, variant = int8_export
    copy = export_copy(out, tmp_path / "copy")
    manifest_before = (copy / "manifest.json").read_text()
    graph_before = (copy / "search.int8.onnx").read_bytes()
    staged = tmp_path / "staged"
    staged.mkdir()
    shutil.copy(copy / "search.onnx", staged / "search.int8.onnx")  # another graph, under an entry not describing it
    wrong = json.loads(json.dumps(variant))
    wrong["search"]["sha256"] = "0" * 64
    with pytest.raises(ModelFileError, match="sha256 differs"):
        install_variant(copy, staged, wrong)
    assert (copy / "manifest.json").read_text() == manifest_before
    assert (copy / "search.int8.onnx").read_bytes() == graph_before
    assert not list(copy.glob(".*"))
    Tracker.from_export(copy, precision="int8", verify=False)


BLOCK_TORCH = """
import sys, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('torch', 'torchvision', 'onnxscript'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
"""


@pytest.mark.slow
def test_int8_needs_no_torch(demo_export, demo_int8_export, bundled_clip, tmp_path):
    """``import ettrack.export.int8`` and adding the variant to an existing export, with torch unimportable.

    The variant is built as the session's ``demo_int8_export`` was (same export, clip and frames), so it is that
    variant: the same int8 graph, byte for byte, and the same figures.
    """
    copy = export_copy(demo_export, tmp_path / "e")
    code = BLOCK_TORCH + f"""
import json
import ettrack.export.int8 as int8
assert 'torch' not in sys.modules
from ettrack.runtime.data import BUNDLED_CLIP
entry = int8.add_int8_variant({str(copy)!r}, [int8.CalibrationSource(BUNDLED_CLIP, max_frames={INT8_CALIBRATION_FRAMES})],
                              progress=lambda _m: None)
assert 'torch' not in sys.modules, 'torch was imported'
print(json.dumps(entry))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    entry = json.loads(proc.stdout.splitlines()[-1])
    shared = json.loads((demo_int8_export / "manifest.json").read_text())["variants"]["int8"]
    assert entry["search"] == shared["search"]  # sha256 included: the same graph
    assert entry["parity"] == shared["parity"] and entry["tracking"] == shared["tracking"]
    Tracker.from_export(copy, precision="int8", verify=False)


#: int8_full against fp32, as INT8_RELATIVE_BOUND but for the full-int8 graph: every conv output, residual Add and
#: Swish (Sigmoid, Mul) output on the path to the heads is a per-tensor uint8 tensor too, ~250 roundings of up to
#: range / 510 (~0.2%) each instead of ~40; in quadrature sqrt(250) * 0.2% ~ 3.2%, and the worst of ~1000 outputs
#: per crop at ~3.5 sigma: ~11% of the range. 0.3 leaves ~2.7x over that; measured (demo weights, bundled clip,
#: Intel Xeon, 60 calibration frames, 23 held-out crops): cls 0.54 of 7.4 (7.3%), reg 12.0 of 109 px (11%). A graph
#: quantized wrong (a range from another tensor, a float node quantized twice) is off by the whole scale.
INT8_FULL_RELATIVE_BOUND = 0.3
#: int8_full's one-step IoU, derived as STEP_MEAN_IOU_MIN: its mean reg error (1.74 search px measured, 8x int8's)
#: moves each side of the 44 x 36 box by ~1.1 frame px, 1 - IoU ~ 4 * 1.1 / 40 ~ 0.11: ~0.89 if every error fell on
#: the chosen peak; 0.75 leaves 2.3x on that shortfall. Measured 0.973 (60 calibration frames, the bundled clip).
#: The free-running figure is held to FREE_MEAN_IOU_MIN (the same object): measured 0.945.
INT8_FULL_STEP_MEAN_IOU_MIN = 0.75


@pytest.fixture(scope="module")
def int8_full_export(demo_int8_export, bundled_clip, tmp_path_factory):
    """The session's int8 export with the full-int8 variant added beside it, as ``ettrack-export --int8-full`` adds it
    (same clip and frames as the session's int8 variant); built once for this module."""
    from ettrack.export.int8 import FULL_CONFIG, INT8_FULL

    out = export_copy(demo_int8_export, tmp_path_factory.mktemp("int8_full") / "export")
    entry = add_int8_variant(out, [CalibrationSource(bundled_clip, max_frames=INT8_CALIBRATION_FRAMES)], FULL_CONFIG,
                             name=INT8_FULL, progress=lambda _m: None)
    return out, entry


def test_int8_full_variant_in_manifest_beside_int8(int8_full_export, demo_int8_export):
    out, entry = int8_full_export
    raw = json.loads((out / "manifest.json").read_text())
    assert raw["variants"]["int8_full"] == entry and entry["precision"] == "int8_full" and entry["format"] == "onnx"
    assert entry["search"]["file"] == "search.int8_full.onnx" and entry["template"] == raw["graphs"]["template"]
    # the int8 variant is left as it was, and both load
    assert raw["variants"]["int8"] == json.loads((demo_int8_export / "manifest.json").read_text())["variants"]["int8"]
    for key in ("inputs", "outputs"):
        assert entry["search"][key] == raw["graphs"]["search"][key]
    q = entry["quantization"]
    assert "Conv" in q["quantized_op_types"] and q["config"]["preprocess"] is True
    assert set(entry["calibration"]["float_node_groups"]) == {"exemplar_dw", "attention", "correlation"}
    parity = entry["parity"]
    assert parity["finite"] and parity["crops"] == "held-out"
    for name in ("cls", "reg"):
        assert 0 < parity[f"{name}_max_abs"] <= INT8_FULL_RELATIVE_BOUND * parity[f"{name}_fp32_max_abs_value"], parity
    tracking = entry["tracking"]
    assert tracking["step_mean_iou"] >= INT8_FULL_STEP_MEAN_IOU_MIN and tracking["mean_iou"] >= FREE_MEAN_IOU_MIN, tracking
    GraphPair.load(out, precision="int8")


def test_int8_full_runs_its_convs_as_qlinear_ops(int8_full_export, tmp_path):
    """onnxruntime's optimized int8_full graph: the quantized pointwise convs fused into QLinearConv (no
    DequantizeLinear -> Conv -> QuantizeLinear left), its MatMuls integer; the int8 graph has no integer conv."""
    import onnxruntime as ort

    from ettrack.runtime.session import SessionConfig

    out, _ = int8_full_export

    def optimized_ops(name: str) -> dict[str, int]:
        options = SessionConfig(threads=1).options()
        options.optimized_model_filepath = str(tmp_path / f"{name}.opt.onnx")
        ort.InferenceSession(str(out / name), options, providers=["CPUExecutionProvider"])
        model = onnx.load(tmp_path / f"{name}.opt.onnx")
        producer = {o: n.op_type for n in model.graph.node for o in n.output}
        consumers: dict[str, list[str]] = {}
        for n in model.graph.node:
            for i in n.input:
                consumers.setdefault(i, []).append(n.op_type)
        unfused = sum(1 for n in model.graph.node if n.op_type == "Conv" and producer.get(n.input[0]) == "DequantizeLinear"
                      and "QuantizeLinear" in consumers.get(n.output[0], []))
        counts: dict[str, int] = {"unfused_qdq_conv": unfused}
        for n in model.graph.node:
            counts[n.op_type] = counts.get(n.op_type, 0) + 1
        return counts

    full, int8 = optimized_ops("search.int8_full.onnx"), optimized_ops("search.int8.onnx")
    pw = len(node_groups(onnx.load(out / "search.onnx"))["pw_expand"])
    assert full.get("QLinearConv", 0) >= pw and full["unfused_qdq_conv"] == 0, full
    assert full.get("MatMulIntegerToFloat", 0) + full.get("QLinearMatMul", 0) >= 30, full
    assert "QLinearConv" not in int8 and int8.get("MatMulIntegerToFloat", 0) >= 30, int8


def test_track_cli_int8_full(int8_full_export, demo_int8_export, bundled_clip, tmp_path):
    """``ettrack-track --precision int8_full`` loads and runs the variant (its first-use check included); an export
    without it says which flag adds it."""
    out = export_copy(int8_full_export[0], tmp_path / "e")
    boxes = tmp_path / "boxes.txt"
    r = _cli(track_main, ["--onnx", out, bundled_clip, "--precision", "int8_full", "--max-frames", 6,
                          "--output", boxes, "--no-progress"])
    assert r.exit_code == 0, r.output
    assert len(boxes.read_text().splitlines()) == 6
    r = _cli(track_main, ["--onnx", demo_int8_export, bundled_clip, "--precision", "int8_full", "--no-progress"])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "no 'int8_full' graphs" in r.output and "ettrack-export --int8-full" in r.output
