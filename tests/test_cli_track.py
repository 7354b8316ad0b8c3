"""End-to-end tests of ``ettrack-track``: happy paths, every bad input, Ctrl-C.

Most runs go through :class:`click.testing.CliRunner` (in-process, fast). Where the
real process matters (native libraries writing to fd 2, no traceback, SIGINT) the
installed console script runs in a subprocess. The happy paths that compare with the
authors' tracks use ../shared (reference weights and clip); everything else runs on
the shipped demo weights (``demo_export``), the bundled clip and a video made from it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner, Result

from ettrack.runtime.cli import EXIT_INTERRUPTED, EXIT_STOPPED_EARLY, main

from .bounds import FP32_BOUND, FP32_IOU_MIN, REF_TRACK_IOU_MIN, RESULT_4_DECIMALS_ABS, UNREACHABLE_BOUND
from .conftest import export_copy

SUMMARY = re.compile(r"^frames (\d+), mean FPS \d+\.\d, mean score (\d+\.\d{3}|nan)", re.M)
DEV_BOX = "254,138,52,44"  # first line of seq_dev_orbit/groundtruth_rect.txt
DEV_BOX_LINE = "254.0000,138.0000,52.0000,44.0000"
CLIP_BOX = "228,102,44,36"  # first line of the bundled clip's groundtruth_rect.txt
CLIP_SIZE = "320x240"
NOTE = "ettrack-track: note: "  # the one line the demo weights' manifest adds to stderr (what they are)


# -- helpers --------------------------------------------------------------------------------------


def cli(*args: object) -> Result:
    """Run the CLI in-process (no progress bar)."""
    return CliRunner().invoke(main, ["--no-progress", *map(str, args)])


def assert_clean(result: Result) -> None:
    """The CLI ended through sys.exit with its own message, never an uncaught exception."""
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"uncaught {result.exception!r}\n{result.output}"
    )
    assert "Traceback" not in result.output


def drop_note(stderr: str) -> str:
    """stderr without the weights' note line, which the demo export adds to every run that loads it."""
    return "".join(line for line in stderr.splitlines(keepends=True) if not line.startswith(NOTE))


def assert_error(result: Result, code: int, *needles: str) -> str:
    """Exit ``code``, one 'ettrack-track: error:' message on stderr holding every needle."""
    assert_clean(result)
    assert result.exit_code == code, result.output
    err = drop_note(result.stderr)
    assert err.startswith("ettrack-track: error: "), err
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"
    assert result.stdout == "", "no summary line after an error"
    return err


def assert_ok(result: Result, frames: int) -> re.Match:
    assert_clean(result)
    assert result.exit_code == 0, result.output
    m = SUMMARY.search(result.stdout)
    assert m, result.stdout
    assert int(m.group(1)) == frames
    return m


def read_lines(path: Path, n_values: int = 4) -> list[list[float]]:
    """Box file lines as floats; every line must hold ``n_values`` finite numbers."""
    rows = []
    for line in path.read_text().splitlines():
        values = [float(v) for v in line.split(",")]
        assert len(values) == n_values, line
        assert all(math.isfinite(v) for v in values), line
        rows.append(values)
    return rows


def iou(a, b) -> float:
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    inter = iw * ih
    return inter / (aw * ah + bw * bh - inter)


def assert_matches_ref(rows: list[list[float]], ref_boxes: list[list[float]]) -> None:
    assert len(rows) <= len(ref_boxes)
    for i, (got, want) in enumerate(zip(rows, ref_boxes, strict=False)):
        assert iou(got, want) >= REF_TRACK_IOU_MIN, (i, got, want)


def track_script() -> list[str]:
    """The installed ``ettrack-track`` console script, or ``python -m`` as a fallback."""
    script = Path(sys.executable).with_name("ettrack-track")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "ettrack.runtime.cli"]


def run_process(*args: object, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*track_script(), "--no-progress", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def copy_export(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def edit_manifest(folder: Path, edit) -> None:
    path = folder / "manifest.json"
    raw = json.loads(path.read_text())
    edit(raw)
    path.write_text(json.dumps(raw, indent=2))


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def clip_video(bundled_clip: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """clip.avi + groundtruth_rect.txt: the bundled clip forth, back and forth again (180 frames) as a video."""
    frames = sorted((bundled_clip / "img").glob("*.jpg"))
    frames = frames + frames[::-1] + frames
    folder = tmp_path_factory.mktemp("clip_video")
    first = cv2.imread(str(frames[0]))
    writer = cv2.VideoWriter(str(folder / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, first.shape[1::-1])
    assert writer.isOpened()
    for f in frames:
        writer.write(cv2.imread(str(f)))
    writer.release()
    shutil.copy(bundled_clip / "groundtruth_rect.txt", folder / "groundtruth_rect.txt")
    return folder


# -- 1. happy paths -------------------------------------------------------------------------------


def test_otb_folder_all_outputs(ref_export, dev_orbit, ref_tracks, tmp_path):
    """The OTB folder's own groundtruth_rect.txt gives the box; boxes, JSON Lines and video are written."""
    out, js, video = tmp_path / "boxes.txt", tmp_path / "frames.jsonl", tmp_path / "out.mp4"
    result = cli("--onnx", ref_export, dev_orbit, "--output", out, "--json", js, "--output-video", video)
    m = assert_ok(result, 50)
    assert 0.0 <= float(m.group(2)) <= 1.0
    assert f"wrote {out}, {js}, {video}" in result.stdout

    lines = out.read_text().splitlines()
    assert len(lines) == 50
    assert lines[0] == DEV_BOX_LINE
    rows = read_lines(out)
    assert_matches_ref(rows, ref_tracks["boxes"])

    records = [json.loads(line) for line in js.read_text().splitlines()]
    assert len(records) == 50
    for i, rec in enumerate(records):
        assert set(rec) == {"frame", "boxes", "scores", "time_ms", "statuses"}  # a folder: no stream fields
        assert rec["frame"] == i
        assert len(rec["statuses"]) == 1 and rec["statuses"][0] in ("tracking", "uncertain", "lost")
        assert len(rec["boxes"]) == 1
        assert rec["boxes"][0] == pytest.approx(rows[i], abs=RESULT_4_DECIMALS_ABS)
        assert isinstance(rec["time_ms"], (int, float)) and rec["time_ms"] >= 0
        if i == 0:
            assert rec["scores"] is None
        else:
            assert len(rec["scores"]) == 1 and 0.0 <= rec["scores"][0] <= 1.0

    cap = cv2.VideoCapture(str(video))
    try:
        assert cap.isOpened()
        n = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            assert frame.shape == (320, 416, 3)
            n += 1
    finally:
        cap.release()
    assert n == 50


def test_init_file_on_plain_folder(ref_export, dev_orbit, ref_tracks, tmp_path):
    out = tmp_path / "boxes.txt"
    result = cli("--onnx", ref_export, dev_orbit / "img", "--init-file", dev_orbit / "groundtruth_rect.txt",
                 "--output", out, "--max-frames", 12)
    assert_ok(result, 12)
    rows = read_lines(out)
    assert len(rows) == 12
    assert out.read_text().splitlines()[0] == DEV_BOX_LINE
    assert_matches_ref(rows, ref_tracks["boxes"])


def test_bbox_on_plain_folder(ref_export, dev_orbit, ref_tracks, tmp_path):
    """--bbox on a plain image folder (no ground truth beside it); also accepts spaces after commas."""
    out = tmp_path / "boxes.txt"
    result = cli("--onnx", ref_export, dev_orbit / "img", "--bbox", "254, 138, 52, 44", "--output", out,
                 "--max-frames", 12, "--threads", 1)
    assert_ok(result, 12)
    rows = read_lines(out)
    assert len(rows) == 12
    assert out.read_text().splitlines()[0] == DEV_BOX_LINE
    assert_matches_ref(rows, ref_tracks["boxes"])


def test_two_targets(ref_export, dev_orbit, ref_tracks, tmp_path):
    """Repeated --bbox: one line per frame holding x1,y1,w1,h1,x2,y2,w2,h2; JSON has two boxes and scores."""
    out, js = tmp_path / "boxes.txt", tmp_path / "frames.jsonl"
    second = "60,200,40,36"
    result = cli("--onnx", ref_export, dev_orbit, "--bbox", DEV_BOX, "--bbox", second, "--output", out,
                 "--json", js, "--max-frames", 10)
    assert_ok(result, 10)
    lines = out.read_text().splitlines()
    assert len(lines) == 10
    assert lines[0] == DEV_BOX_LINE + ",60.0000,200.0000,40.0000,36.0000"
    rows = read_lines(out, n_values=8)
    # The first target is tracked exactly as if it were alone (batched calls do not mix targets).
    assert_matches_ref([r[:4] for r in rows], ref_tracks["boxes"])
    assert all(r[6] > 0 and r[7] > 0 for r in rows)
    records = [json.loads(line) for line in js.read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(10))
    assert all(len(r["boxes"]) == 2 for r in records)
    assert records[0]["scores"] is None
    assert all(len(r["scores"]) == 2 and all(0 <= s <= 1 for s in r["scores"]) for r in records[1:])


def test_video_input_with_max_frames(demo_export, clip_video, tmp_path):
    out = tmp_path / "clip.txt"
    result = cli("--onnx", demo_export, clip_video / "clip.avi", "--max-frames", 15,
                 "--init-file", clip_video / "groundtruth_rect.txt", "--output", out)
    assert_ok(result, 15)
    rows = read_lines(out)
    assert len(rows) == 15
    first_gt = [float(v) for v in (clip_video / "groundtruth_rect.txt").read_text().splitlines()[0].split(",")]
    assert rows[0] == pytest.approx(first_gt, abs=RESULT_4_DECIMALS_ABS)
    assert drop_note(result.stderr) == ""  # no warning: stopping at --max-frames is not "ended early"


def test_summary_without_outputs(demo_export, bundled_clip, tmp_path):
    """No output option: the boxes are not kept, and stderr says so (it used to be silent)."""
    result = cli("--onnx", demo_export, bundled_clip, "--max-frames", 3)
    assert_ok(result, 3)
    assert "wrote" not in result.stdout
    assert "ettrack-track: note: no --output, --json or --output-video: the boxes are not written" in result.stderr
    with_output = cli("--onnx", demo_export, bundled_clip, "--max-frames", 3, "--json", tmp_path / "t.jsonl")
    assert_ok(with_output, 3)
    assert "the boxes are not written" not in with_output.stderr


def _restamped(src: Path, dst: Path) -> Path:
    """A copy of the export ``src`` under a new export id (graphs stamped, manifest updated): another export."""
    from ettrack.common.util import sha256_file
    from ettrack.export.graphs import stamp_graph

    from .conftest import export_copy

    out = export_copy(src, dst)
    raw = json.loads((out / "manifest.json").read_text())
    raw["export_id"] = "f" * 32
    for role in ("template", "search"):
        stamp_graph(out / raw["graphs"][role]["file"], raw["export_id"], role)  # a rename: src's file is untouched
        raw["graphs"][role]["sha256"] = sha256_file(out / raw["graphs"][role]["file"])
    (out / "manifest.json").write_text(json.dumps(raw, indent=2))
    return out


def test_weights_note_once_per_export_and_user(demo_export, bundled_clip, tmp_path, monkeypatch):
    """The demo weights' note: on the first run of an export for this user, then not again (the cache remembers)."""
    from ettrack.model import DEMO_NOTE

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    first = cli("--onnx", demo_export, bundled_clip, "--max-frames", 2, "--output", tmp_path / "a.txt")
    assert_ok(first, 2)
    assert f"{NOTE}{DEMO_NOTE}" in first.stderr
    again = cli("--onnx", demo_export, bundled_clip, "--max-frames", 2, "--output", tmp_path / "b.txt")
    assert_ok(again, 2)
    assert again.stderr == ""
    assert DEMO_NOTE in cli("--onnx", _restamped(demo_export, tmp_path / "other"), bundled_clip, "--max-frames", 2,
                            "--output", tmp_path / "c.txt").stderr  # another export: said again
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache2"))  # another user: said again
    assert DEMO_NOTE in cli("--onnx", demo_export, bundled_clip, "--max-frames", 2, "--output", tmp_path / "f.txt").stderr
    (tmp_path / "blocked").write_text("a file where the cache folder would be")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "blocked"))  # an unwritable cache: said every time
    for name in ("d.txt", "e.txt"):
        result = cli("--onnx", demo_export, bundled_clip, "--max-frames", 2, "--output", tmp_path / name)
        assert_ok(result, 2)
        assert DEMO_NOTE in result.stderr


# -- 2a. bad ONNX folder ---------------------------------------------------------------------------


def test_missing_onnx_folder(bundled_clip, tmp_path):
    missing = tmp_path / "no_such_export"
    assert_error(cli("--onnx", missing, bundled_clip), 2, "ONNX folder not found", str(missing))


def test_folder_without_manifest(bundled_clip, tmp_path):
    assert_error(cli("--onnx", tmp_path, bundled_clip), 2, "no manifest.json in", str(tmp_path))


def test_corrupt_manifest(demo_export, bundled_clip, tmp_path):
    exp = copy_export(demo_export, tmp_path / "exp")
    (exp / "manifest.json").write_text('{"format_version": 1, "graphs": ')
    assert_error(cli("--onnx", exp, bundled_clip), 2, "corrupt manifest", str(exp / "manifest.json"))


def test_manifest_missing_entry(demo_export, bundled_clip, tmp_path):
    exp = copy_export(demo_export, tmp_path / "exp")
    edit_manifest(exp, lambda raw: raw.pop("graphs"))
    assert_error(cli("--onnx", exp, bundled_clip), 2, "missing or has a malformed entry", "graphs")


def test_template_garbage_sha_mismatch(demo_export, bundled_clip, tmp_path):
    exp = copy_export(demo_export, tmp_path / "exp")
    (exp / "template.onnx").write_bytes(os.urandom(4096))
    assert_error(cli("--onnx", exp, bundled_clip), 2, "template graph", "template.onnx", "sha256 differs")


def _garbage_template_matching_sha(demo_export: Path, tmp_path: Path) -> Path:
    exp = copy_export(demo_export, tmp_path / "exp")
    garbage = exp / "template.onnx"
    garbage.write_bytes(b"this is not an onnx model\x00\xff" * 200)
    digest = sha256(garbage)
    edit_manifest(exp, lambda raw: raw["graphs"]["template"].__setitem__("sha256", digest))
    return exp


def test_template_garbage_with_matching_sha(demo_export, bundled_clip, tmp_path):
    exp = _garbage_template_matching_sha(demo_export, tmp_path)
    assert_error(cli("--onnx", exp, bundled_clip), 2, "cannot load template graph", "template.onnx")


def test_missing_search_graph(demo_export, bundled_clip, tmp_path):
    exp = copy_export(demo_export, tmp_path / "exp")
    (exp / "search.onnx").unlink()
    assert_error(cli("--onnx", exp, bundled_clip), 2, "search graph missing", "search.onnx")


def _mixed_export(demo_export: Path, tmp_path: Path) -> Path:
    """search.onnx re-stamped with another export id, its sha256 updated: only the id check can tell."""
    onnx = pytest.importorskip("onnx")
    exp = copy_export(demo_export, tmp_path / "exp")
    search = exp / "search.onnx"
    model = onnx.load(str(search))
    props = {p.key: p for p in model.metadata_props}
    assert "ettrack.export_id" in props
    props["ettrack.export_id"].value = "another-export-0000"
    onnx.save(model, str(search))
    digest = sha256(search)
    edit_manifest(exp, lambda raw: raw["graphs"]["search"].__setitem__("sha256", digest))
    return exp


def test_graphs_from_two_exports(demo_export, bundled_clip, tmp_path):
    exp = _mixed_export(demo_export, tmp_path)
    export_id = json.loads((exp / "manifest.json").read_text())["export_id"]
    assert_error(cli("--onnx", exp, bundled_clip), 2, "search graph", "another-export-0000", export_id,
                 "same ettrack-export run")


def test_manifest_input_names_do_not_match_graph(demo_export, bundled_clip, tmp_path):
    exp = copy_export(demo_export, tmp_path / "exp")
    edit_manifest(exp, lambda raw: raw["graphs"]["template"]["inputs"][0].__setitem__("name", "pixels"))
    assert_error(cli("--onnx", exp, bundled_clip), 2, "template graph", "does not match the manifest", "pixels")


# -- 2b. bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize("with_box", [False, True], ids=["no-bbox", "bbox"])
def test_nonexistent_input(demo_export, tmp_path, with_box):
    """The missing INPUT is named even without --bbox (not "no initial box")."""
    missing = tmp_path / "nothing_here.mp4"
    args = ["--bbox", "1,1,5,5"] if with_box else []
    assert_error(cli("--onnx", demo_export, missing, *args), 2, "no such file or folder", str(missing))


def test_empty_video_file(demo_export, tmp_path):
    empty = tmp_path / "empty.avi"
    empty.write_bytes(b"")
    assert_error(cli("--onnx", demo_export, empty, "--bbox", "1,1,5,5"), 2, "empty or unreadable video",
                 str(empty))


def test_garbage_video_file(demo_export, tmp_path):
    garbage = tmp_path / "garbage.avi"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 8192, dtype=np.uint8).tobytes())
    assert_error(cli("--onnx", demo_export, garbage, "--bbox", "1,1,5,5"), 2, "empty or unreadable video",
                 str(garbage))


def test_empty_image_folder(demo_export, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "notes.txt").write_text("not an image")
    assert_error(cli("--onnx", demo_export, folder, "--bbox", "1,1,5,5"), 2, "no images in", str(folder))


def test_corrupt_fifth_image_stops_early(ref_export, dev_orbit, ref_tracks, tmp_path):
    folder = tmp_path / "seq"
    folder.mkdir()
    images = sorted((dev_orbit / "img").glob("*.jpg"))[:10]
    for p in images:
        shutil.copy(p, folder / p.name)
    bad = folder / images[4].name
    bad.write_bytes(b"\x00garbage, not a jpeg\xff" * 50)
    out, js = tmp_path / "boxes.txt", tmp_path / "frames.jsonl"
    result = cli("--onnx", ref_export, folder, "--bbox", DEV_BOX, "--output", out, "--json", js)
    assert_clean(result)
    assert result.exit_code == EXIT_STOPPED_EARLY == 3, result.output
    assert "ettrack-track: warning:" in result.stderr
    assert str(bad) in result.stderr and "results so far are written" in result.stderr
    m = SUMMARY.search(result.stdout)
    assert m and int(m.group(1)) == 4, result.stdout
    rows = read_lines(out)
    assert len(rows) == 4
    assert_matches_ref(rows, ref_tracks["boxes"])
    assert len(js.read_text().splitlines()) == 4


@pytest.mark.parametrize(
    "box, needles",
    [
        ("1000,1000,5,5", ["invalid box 1000,1000,5,5", f"outside the frame {CLIP_SIZE}"]),
        ("-100,10,50,50", ["outside the frame"]),
        ("10,10,0,5", ["invalid box 10,10,0,5", "zero or negative size", "w=0"]),
        ("10,10,5,-3", ["invalid box 10,10,5,-3", "zero or negative size", "h=-3"]),
        ("1,2,3", ["invalid box '1,2,3'", "got 3 numbers, expected 4"]),
        ("1,2,x,4", ["invalid box '1,2,x,4'", "'x' is not a number"]),
    ],
    ids=["outside", "left-of-frame", "zero-width", "negative-height", "three-numbers", "not-a-number"],
)
def test_bad_bbox(demo_export, bundled_clip, tmp_path, box, needles):
    out = tmp_path / "boxes.txt"
    assert_error(cli("--onnx", demo_export, bundled_clip, "--bbox", box, "--output", out), 2, *needles)
    assert not out.exists()


def test_bad_second_bbox(demo_export, bundled_clip):
    assert_error(cli("--onnx", demo_export, bundled_clip, "--bbox", CLIP_BOX, "--bbox", "5,5,0,0"), 2,
                 "invalid box 5,5,0,0", "zero or negative size")


def test_bbox_and_init_file(demo_export, bundled_clip):
    result = cli("--onnx", demo_export, bundled_clip, "--bbox", CLIP_BOX, "--init-file", bundled_clip / "groundtruth_rect.txt")
    assert_error(result, 2, "either --bbox or --init-file, not both")


def test_no_box_for_plain_folder(demo_export, bundled_clip):
    assert_error(cli("--onnx", demo_export, bundled_clip / "img"), 2, "no initial box", "--bbox", "--init-file")


def test_missing_init_file(demo_export, bundled_clip, tmp_path):
    missing = tmp_path / "gt.txt"
    assert_error(cli("--onnx", demo_export, bundled_clip / "img", "--init-file", missing), 2, "ground-truth file not found",
                 str(missing))


def test_camera_cannot_be_opened(demo_export):
    assert_error(cli("--onnx", demo_export, "97", "--bbox", "1,1,5,5"), 2, "cannot open camera 97")


def test_output_parent_is_a_file(demo_export, bundled_clip, tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file")
    out = blocker / "boxes.txt"
    assert_error(cli("--onnx", demo_export, bundled_clip, "--output", out), 2, f"cannot write --output {out}",
                 f"{blocker} is a file, not a folder")


def test_bad_video_extension(demo_export, bundled_clip, tmp_path):
    out = tmp_path / "out.gif"
    assert_error(cli("--onnx", demo_export, bundled_clip, "--output-video", out), 2, "unsupported extension", ".gif")


@pytest.mark.parametrize("args", [["--threads", "0"], ["--max-frames", "0"]], ids=["threads", "max-frames"])
def test_bad_option_values(demo_export, bundled_clip, args):
    """click's own usage errors: exit 2, the option named, no traceback."""
    result = cli("--onnx", demo_export, bundled_clip, *args)
    assert_clean(result)
    assert result.exit_code == 2
    assert args[0] in result.stderr and "Invalid value" in result.stderr


# -- 2c. the real process: no traceback, no native-library noise --------------------------------


@pytest.mark.parametrize(
    "case", ["unloadable-graph", "garbage-video", "camera", "output-parent-file", "bad-box"],
)
def test_real_process_errors(demo_export, bundled_clip, tmp_path, case):
    """Native code (onnxruntime, OpenCV/FFmpeg) writes straight to fd 2: only our one error line may show."""
    if case == "unloadable-graph":
        args, needle = ["--onnx", _garbage_template_matching_sha(demo_export, tmp_path), bundled_clip], \
            "cannot load template graph"
    elif case == "garbage-video":
        garbage = tmp_path / "garbage.mp4"
        garbage.write_bytes(np.random.default_rng(1).integers(0, 256, 8192, dtype=np.uint8).tobytes())
        args, needle = ["--onnx", demo_export, garbage, "--bbox", "1,1,5,5"], "empty or unreadable video"
    elif case == "camera":
        args, needle = ["--onnx", demo_export, "97", "--bbox", "1,1,5,5"], "cannot open camera 97"
    elif case == "output-parent-file":
        (tmp_path / "f").write_text("x")
        args, needle = ["--onnx", demo_export, bundled_clip, "--output", tmp_path / "f" / "o.txt"], "is a file, not a folder"
    else:
        args, needle = ["--onnx", demo_export, bundled_clip, "--bbox", "0,0,0,0"], "zero or negative size"
    proc = run_process(*args)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    err_lines = drop_note(proc.stderr).strip().splitlines()
    assert len(err_lines) == 1 and err_lines[0].startswith("ettrack-track: error: "), proc.stderr
    assert needle in err_lines[0]
    assert proc.stdout == ""


def test_real_process_ok(demo_export, bundled_clip, tmp_path):
    out = tmp_path / "boxes.txt"
    proc = run_process("--onnx", demo_export, bundled_clip, "--output", out, "--max-frames", 5)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert drop_note(proc.stderr) == ""
    assert SUMMARY.search(proc.stdout) and proc.stdout.startswith("frames 5,")
    assert len(read_lines(out)) == 5


# -- 3. Ctrl-C -----------------------------------------------------------------------------------


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_keeps_results(demo_export, clip_video, tmp_path):
    out = tmp_path / "clip.txt"
    cmd = [*track_script(), "--no-progress", "--onnx", str(demo_export), str(clip_video / "clip.avi"),
           "--init-file", str(clip_video / "groundtruth_rect.txt"), "--output", str(out)]
    # A parent that ignores SIGINT (background job, some CI runners) would pass SIG_IGN on; undo that.
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        before = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists():
                before = len(out.read_text().splitlines())
                if before >= 5:
                    break
            time.sleep(0.01)
        assert proc.poll() is None, f"ended before Ctrl-C: {proc.returncode}"
        assert before >= 5, "no 5 output lines within 60 s"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == EXIT_INTERRUPTED == 130, stderr
    assert "Traceback" not in stderr + stdout
    assert "interrupted" in stderr and "results so far are written" in stderr
    rows = read_lines(out)  # every line complete: 4 finite numbers
    assert before <= len(rows) < 180  # stopped before the video's end
    assert out.read_text().endswith("\n")
    first_gt = [float(v) for v in (clip_video / "groundtruth_rect.txt").read_text().splitlines()[0].split(",")]
    assert rows[0] == pytest.approx(first_gt, abs=RESULT_4_DECIMALS_ABS)
    m = SUMMARY.search(stdout)
    assert m, stdout
    # The summary counts the frames actually done (the write of the last line may precede the count by a hair).
    assert len(rows) - 1 <= int(m.group(1)) <= len(rows)


# -- 4. --backend / --precision (issue 13; helpers and the other tools' options in test_backends.py) ----------


def _ov():
    from .test_backends import HAS_OPENVINO, OPENVINO_EXTRA

    if not HAS_OPENVINO:
        pytest.skip(f"openvino not installed ({OPENVINO_EXTRA})")


def cache_records(cache: Path) -> dict[str, dict]:
    """The first-use check records under ``$XDG_CACHE_HOME`` = ``cache``, by file name."""
    folder = cache / "ettrack" / "backend-checks"
    return {p.name: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))} if folder.is_dir() else {}


def test_backend_openvino_tracks_as_onnxruntime_checked_once_in_the_user_cache(demo_export, bundled_clip, tmp_path,
                                                                                monkeypatch):
    """fp32 on OpenVINO: checked on first use, recorded in the user's cache (the export is not written), boxes as
    onnxruntime's (IoU >= 0.99: the two fp32 backends differ by ~1e-5 in the network's units, far from a box)."""
    from .conftest import unchanged

    _ov()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    ref, got = tmp_path / "ref.txt", tmp_path / "ov.txt"
    with unchanged(demo_export):
        assert_ok(cli("--onnx", demo_export, bundled_clip, "--output", ref, "--threads", 1), 60)
        result = cli("--onnx", demo_export, bundled_clip, "--output", got, "--threads", 1, "--backend", "openvino")
        assert_ok(result, 60)
        assert "ettrack-track: checking openvino/fp32 against onnxruntime fp32" in result.stderr
        (record,) = cache_records(tmp_path / "cache").values()
        assert record["passed"] is True
        for i, (a, b) in enumerate(zip(read_lines(got), read_lines(ref), strict=True)):
            assert iou(a, b) >= FP32_IOU_MIN, (i, a, b)
        again = cli("--onnx", demo_export, bundled_clip, "--max-frames", 3, "--backend", "openvino")
        assert_ok(again, 3)
        assert "checking" not in again.stderr  # recorded: not checked again


def test_backend_no_verify_skips_the_first_use_check(demo_export, bundled_clip, tmp_path, monkeypatch):
    _ov()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    result = cli("--onnx", demo_export, bundled_clip, "--max-frames", 3, "--backend", "openvino", "--no-verify")
    assert_ok(result, 3)
    assert "checking" not in result.stderr and cache_records(tmp_path / "cache") == {}


def test_backend_openvino_bf16_tracks(demo_export, bundled_clip, tmp_path, monkeypatch):
    from ettrack.common import cpu

    _ov()
    if not cpu.has_native_bf16():
        pytest.skip(f"no native bf16 on this CPU ({cpu.features_summary()})")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    out = tmp_path / "bf16.txt"
    assert_ok(cli("--onnx", demo_export, bundled_clip, "--output", out, "--backend", "openvino", "--precision", "bf16"),
              60)
    assert len(read_lines(out)) == 60
    (entry,) = cache_records(tmp_path / "cache").values()
    # bf16 is reported, not held: its 8-bit mantissa puts it far above the fp32 bound (FP32_BOUND, 1e-4)
    assert entry["passed"] is None and entry["max_abs"] > FP32_BOUND and entry["cpu"] == cpu.cpu_model()


def test_backend_onnxruntime_has_no_bf16(demo_export, bundled_clip):
    assert_error(cli("--onnx", demo_export, bundled_clip, "--precision", "bf16"), 2,
                 "the onnxruntime backend has no bf16 precision", "--backend openvino", "pip install 'ettrack[openvino]'")


def test_backend_openvino_without_the_extra(demo_export, bundled_clip, monkeypatch):
    from .test_backends import block_openvino

    block_openvino(monkeypatch)
    err = assert_error(cli("--onnx", demo_export, bundled_clip, "--backend", "openvino"), 2,
                       "pip install 'ettrack[openvino]'")
    assert err.count("\n") == 1


def test_backend_bf16_refused_without_native_bf16(demo_export, bundled_clip, tmp_path, monkeypatch):
    from .cpus import EPYC_ZEN3, pretend_cpu

    _ov()
    with pretend_cpu(EPYC_ZEN3, tmp_path, monkeypatch):
        result = cli("--onnx", demo_export, bundled_clip, "--backend", "openvino", "--precision", "bf16")
    assert_error(result, 2, "needs a CPU with native bf16 (AMX-BF16 or AVX512-BF16)", EPYC_ZEN3.model, "use fp32")


def test_backend_openvino_cannot_load_the_export(demo_export, bundled_clip, tmp_path):
    """A graph OpenVINO cannot read (truncated, its checksum updated to match): exit 2, its message on one line."""
    _ov()
    exp = copy_export(demo_export, tmp_path / "exp")
    search = exp / "search.onnx"
    search.write_bytes(search.read_bytes()[:100000])
    digest = sha256(search)
    edit_manifest(exp, lambda raw: raw["graphs"]["search"].__setitem__("sha256", digest))
    err = assert_error(cli("--onnx", exp, bundled_clip, "--backend", "openvino"), 2,
                       "OpenVINO cannot load search graph", str(search))
    assert err.count("\n") == 1 and "src/" not in err


def test_backend_fp32_outside_the_bound_is_an_error(demo_export, bundled_clip, tmp_path):
    from .test_backends import set_tolerance

    _ov()
    exp = export_copy(demo_export, tmp_path / "exp")
    set_tolerance(exp, UNREACHABLE_BOUND)
    result = cli("--onnx", exp, bundled_clip, "--backend", "openvino")
    assert_clean(result)
    assert result.exit_code == 2 and result.stdout == "", result.output
    *check, last = result.stderr.strip().splitlines()  # the check's own lines come first, then the one error
    assert check[0].startswith("ettrack-track: checking openvino/fp32") and "FAILED" in check[-1]
    assert last.startswith("ettrack-track: error: openvino/fp32 differs from onnxruntime fp32"), last
    assert f"> {UNREACHABLE_BOUND:g}" in last and "--backend onnxruntime" in last


def test_backend_first_use_from_a_read_only_export_records_in_the_cache(demo_export, bundled_clip, tmp_path):
    """A read-only export folder (real process, read-only mount or mode): checked, recorded in the cache, no warning."""

    _ov()
    exp = export_copy(demo_export, tmp_path / "exp")
    before = (exp / "manifest.json").read_text()
    if os.geteuid() == 0:  # root writes through any mode: a read-only bind mount in a mount namespace of its own
        prefix = ["unshare", "-m", "sh", "-c",
                  'mount --bind "$0" "$0" && mount -o remount,ro,bind "$0" "$0" && exec "$@"', str(exp)]
        if not shutil.which("unshare") or subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:
            pytest.skip("cannot make a read-only folder as root here (unshare -m)")
    else:
        prefix = []
        exp.chmod(0o555)
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    try:
        proc = subprocess.run([*prefix, *track_script(), "--no-progress", "--onnx", str(exp), str(bundled_clip),
                               "--max-frames", "3", "--backend", "openvino"], capture_output=True, text=True,
                              timeout=300, env=env)
    finally:
        exp.chmod(0o755)
    assert proc.returncode == 0, proc.stderr
    assert "ettrack-track: checking openvino/fp32" in proc.stderr and "warning" not in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout.startswith("frames 3,")
    assert (exp / "manifest.json").read_text() == before and not list(exp.glob(".*"))
    (record,) = cache_records(tmp_path / "cache").values()
    assert record["passed"] is True


def test_backend_unwritable_cache_warns_and_tracks(demo_export, bundled_clip, tmp_path, monkeypatch):
    _ov()
    (tmp_path / "blocked").write_text("a file where the cache folder would be")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "blocked"))
    result = cli("--onnx", demo_export, bundled_clip, "--max-frames", 3, "--backend", "openvino")
    assert_ok(result, 3)
    assert "ettrack-track: warning: the openvino/fp32 figures could not be recorded" in result.stderr, result.stderr
