"""Re-detection and the status quantity in the command-line tools (issue 18): ettrack-track and ettrack-eval.

The runtime's own checks (bit-identical boxes while tracking, the scan, the
hysteresis) are tests/test_redetect.py's; here: the options reach the
tracker, the JSON records and the eval report carry what re-detection did,
and a bad status combination is one line and exit 2. Everything runs on the
shipped demo weights (``demo_export``), the bundled clip and generated
re-entry clips (``python -m ettrack.train.synthetic --reentry``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from ettrack.eval.cli import main as eval_main
from ettrack.runtime.cli import main as track_main

CLIP_BOX = "228,102,44,36"  # first line of the bundled clip's groundtruth_rect.txt
NOTE = "note: "  # the demo weights' one note line (what they are)

# Thresholds above every score the demo weights give on the bundled clip, so the target is lost from frame 1:
# measured, the plain run's JSON records hold scores 0.9726 to 0.9974 on frames 1-59 (fp32, onnxruntime; the
# parity bound is ~1e-5), and 0.9995 is above the largest by 2e-3, far beyond any backend difference.
FORCE_LOST = ["--lost-below", "0.9995", "--track-above", "0.9999", "--status-frames", "1"]


def track(args: list[str]):
    return CliRunner().invoke(track_main, ["--no-progress", *map(str, args)])


def records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def errors(stderr: str) -> list[str]:
    """stderr without the demo weights' note (said once per export and user)."""
    return [ln for ln in stderr.splitlines() if NOTE not in ln]


def test_redetect_boxes_identical_while_tracking(demo_export: Path, bundled_clip: Path, tmp_path: Path) -> None:
    """``--redetect`` changes nothing while the target is tracked: the same boxes, scores and statuses."""
    plain, redet = tmp_path / "plain.jsonl", tmp_path / "redetect.jsonl"
    for path, extra in ((plain, []), (redet, ["--redetect"])):
        r = track(["--onnx", demo_export, bundled_clip, "--json", path, *extra])
        assert r.exit_code == 0, r.output
    a, b = records(plain), records(redet)
    assert len(a) == len(b) == 60
    # Up to the first frame the plain tracker reports lost (none on this clip with the default thresholds),
    # the tracker with re-detection must be the plain one, bit for bit.
    first_lost = next((i for i, r in enumerate(a) if "lost" in r["statuses"]), len(a))
    assert first_lost >= len(a) // 2, "the bundled clip should be tracked, not lost, for this check to mean much"
    for x, y in zip(a[:first_lost], b[:first_lost], strict=True):
        assert (x["boxes"], x["scores"], x["statuses"]) == (y["boxes"], y["scores"], y["statuses"])
    assert "reacquired" not in a[1] and "searched" not in a[1]  # without --redetect the records are 0.3's
    assert all(r["reacquired"] == [False] and r["searched"] == [[]] for r in b[1:first_lost])


def test_redetect_records_when_lost(demo_export: Path, bundled_clip: Path, tmp_path: Path) -> None:
    """With thresholds that make the target lost, the records say where the tracker searched beyond its window."""
    out = tmp_path / "lost.jsonl"
    r = track(["--onnx", demo_export, bundled_clip, "--json", out, "--redetect", "--redetect-budget", "2",
               *FORCE_LOST])
    assert r.exit_code == 0, r.output
    recs = records(out)
    assert [s for rec in recs[1:] for s in rec["statuses"]].count("lost") > 0
    searched_frames = 0
    for prev, rec in zip(recs[1:-1], recs[2:], strict=True):
        assert len(rec["reacquired"]) == len(rec["searched"]) == 1  # one entry per target
        boxes = rec["searched"][0]
        if boxes:
            searched_frames += 1
            assert prev["statuses"][0] == "lost"  # a search beyond the window only for a target lost before
            assert 1 <= len(boxes) <= 2  # the budget: at most 2 scan crops (or the one candidate's crop)
            assert all(len(b) == 4 and b[2] > 0 and b[3] > 0 for b in boxes)
    assert searched_frames > 0


def test_redetect_search_options_resolve() -> None:
    """``--redetect-search multiscale`` keeps its time budget unless ``--redetect-budget`` is given; 0.3's search
    always has a crop budget; without ``--redetect`` none."""
    from ettrack.runtime.cli_options import redetect_params
    from ettrack.runtime.redetect import SEARCHES

    assert redetect_params(False, 1, "multiscale", False) is None
    assert redetect_params(True, 1, "multiscale", False) == SEARCHES["multiscale"] and SEARCHES["multiscale"].budget is None
    assert redetect_params(True, 5, "multiscale", True).budget == 5
    assert redetect_params(True, 1, "0.3", False) == SEARCHES["0.3"] == redetect_params(True, 1)
    assert redetect_params(True, 3, "0.3", True).legacy and not SEARCHES["multiscale"].legacy


def test_multiscale_search_on_the_command_line(demo_export: Path, bundled_clip: Path, tmp_path: Path) -> None:
    """``--redetect --redetect-search multiscale --redetect-budget 2``, made lost: a search only after a lost
    frame, 2 tiles of two sides or 3 crops on a candidate (its confirm scales) each time."""
    out = tmp_path / "ms.jsonl"
    r = track(["--onnx", demo_export, bundled_clip, "--json", out, "--redetect", "--redetect-search", "multiscale",
               "--redetect-budget", "2", *FORCE_LOST, "--max-frames", "20"])
    assert r.exit_code == 0, r.output
    recs = records(out)
    searched = 0
    for prev, rec in zip(recs[1:-1], recs[2:], strict=True):
        boxes = rec["searched"][0]
        if boxes:
            searched += 1
            assert prev["statuses"][0] == "lost"
            assert (len(boxes), len({b[2] for b in boxes})) in ((2, 2), (3, 3))
    assert searched > 0
    bad = track(["--onnx", demo_export, bundled_clip, "--redetect", "--redetect-search", "spiral"])
    assert bad.exit_code == 2 and "spiral" in bad.output


@pytest.mark.parametrize("args, words", [
    (["--lost-below", "2", "--track-above", "3"], "need 0 <= lost_below <= track_above <= 1"),
    (["--lost-below", "0.9", "--track-above", "0.5"], "need 0 <= lost_below <= track_above <= 1"),
    (["--status-quantity", "logit", "--lost-below", "3", "--track-above", "2"], "finite lost_below <= track_above"),
    (["--status-quantity", "max_logit", "--lost-below", "nan", "--track-above", "2"], "finite lost_below <= track_above"),
    (["--status-quantity", "max_logit", "--lost-below", "1"], "needs --lost-below and --track-above in its units"),
])
def test_bad_status_combination(demo_export: Path, bundled_clip: Path, tmp_path: Path, args, words) -> None:
    """A threshold out of the quantity's range is one error line and exit 2, in both tools, before any work."""
    r = track(["--onnx", demo_export, bundled_clip, "--json", tmp_path / "x.jsonl", *args])
    assert r.exit_code == 2
    assert len(errors(r.stderr)) == 1 and words in r.stderr
    assert r.stderr.startswith("ettrack-track: error: ")
    assert not (tmp_path / "x.jsonl").exists()
    e = CliRunner().invoke(eval_main, ["--no-progress", "--onnx", str(demo_export), "--dataset", str(tmp_path),
                                       "--format", "lasot", "--results", str(tmp_path / "res"), *args])
    assert e.exit_code == 2 and len(e.stderr.strip().splitlines()) == 1 and words in e.stderr


def test_logit_quantity_accepts_thresholds_above_one(demo_export: Path, bundled_clip: Path) -> None:
    """An unbounded quantity takes thresholds outside [0, 1] (click no longer bounds them)."""
    r = track(["--onnx", demo_export, bundled_clip, "--status-quantity", "max_logit", "--lost-below", "4",
               "--track-above", "5.5"])
    assert r.exit_code == 0, r.output


@pytest.fixture(scope="module")
def reentry_clips(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 short generated re-entry clips (LaSOT layout, absence labels): 80 frames of 180x240, seeds 1000-1001."""
    out = tmp_path_factory.mktemp("reentry")
    subprocess.run([sys.executable, "-m", "ettrack.train.synthetic", str(out), "--reentry", "--count", "2",
                    "--frames", "80", "--size", "180x240"], check=True, capture_output=True)
    return out


def test_eval_redetect_report(demo_export: Path, reentry_clips: Path, tmp_path: Path) -> None:
    """``ettrack-eval --redetect`` stores the statuses it tracked with and reports the re-acquisition columns."""
    res = tmp_path / "res"
    base = ["--no-progress", "--onnx", str(demo_export), "--dataset", str(reentry_clips), "--format", "lasot",
            "--results", str(res), "--status-quantity", "max_logit", "--lost-below", "4", "--track-above", "5.5"]
    r = CliRunner().invoke(eval_main, [*base, "--name", "redetect", "--redetect"])
    assert r.exit_code == 0, r.output
    p = CliRunner().invoke(eval_main, [*base, "--name", "plain"])
    assert p.exit_code == 0, p.output
    md = (res / "summary.md").read_text()
    assert "## Re-acquisition after absence" in md
    assert "| tracker | re-acquire (median frames, never) | false re-acq / losses | lost on absent |" in md
    trackers = json.loads((res / "summary.json").read_text())["trackers"]
    seqs = sorted(d.name for d in reentry_clips.iterdir())
    for name in ("redetect", "plain"):
        flags = 0
        for seq in seqs:
            # stored by both: a quantity other than the score cannot be rebuilt from the stored scores
            lines = (res / name / f"{seq}_status.txt").read_text().splitlines()
            assert len(lines) == 80 and lines[0] == "tracking,0"
            flags += sum(ln.endswith(",1") for ln in lines)
        reacq = trackers[name]["reacquire"]
        assert reacq["reacquisitions"] == flags  # the report counts what the status files hold
        assert reacq["stretches"] == 2 and reacq["absent_frames"] > 0  # one absence per clip, then back in view
        assert reacq["false_reacquisitions"] <= reacq["reacquisitions"]
        assert f"| {name} | " in md.split("## Re-acquisition after absence")[1]
    assert trackers["plain"]["reacquire"]["reacquisitions"] == 0  # no re-detection, no re-acquisition


def test_eval_redetect_needs_tracking(reentry_clips: Path, tmp_path: Path) -> None:
    """``--redetect`` without our tracker running is an error, not a silently ignored option."""
    r = CliRunner().invoke(eval_main, ["--no-progress", "--results-only", "--dataset", str(reentry_clips),
                                       "--format", "lasot", "--results", str(tmp_path), "--redetect"])
    assert r.exit_code == 2 and "--redetect" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_demo_export_records_its_status(demo_export: Path) -> None:
    """An export of the demo weights records the thresholds measured on them (ettrack.model.DEMO_STATUS)."""
    from ettrack.common.params import StatusParams
    from ettrack.model import DEMO_STATUS

    recorded = json.loads((demo_export / "manifest.json").read_text())["status"]
    assert StatusParams.from_dict(recorded) == DEMO_STATUS != StatusParams()


def test_recorded_status_applies_unless_given(demo_export: Path, bundled_clip: Path, tmp_path: Path,
                                              export_copy) -> None:
    """No status option given: the export's recorded thresholds apply; one given: it replaces its recorded value."""
    exp = export_copy(demo_export, tmp_path / "exp")
    manifest = exp / "manifest.json"
    raw = json.loads(manifest.read_text())
    raw["status"] = {"lost_below": 0.9995, "track_above": 0.9999, "frames": 1, "quantity": "score"}  # FORCE_LOST
    manifest.write_text(json.dumps(raw, indent=2) + "\n")
    recorded, given = tmp_path / "recorded.jsonl", tmp_path / "given.jsonl"
    assert track(["--onnx", exp, bundled_clip, "--json", recorded]).exit_code == 0
    # --status-frames given: the recorded levels with 3 updates in a row instead of 1
    r = track(["--onnx", exp, bundled_clip, "--json", given, "--status-frames", "3"])
    assert r.exit_code == 0, r.output
    assert records(recorded)[1]["statuses"] == ["lost"]  # frame 1: below 0.9995 at once (FORCE_LOST's comment)
    assert [records(given)[i]["statuses"] for i in (1, 2, 3)] == [["tracking"], ["tracking"], ["lost"]]
