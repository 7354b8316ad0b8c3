"""End-to-end tests of ``ettrack-eval``: tracking + report, resume, --results-only/--compare, layouts, bad input.

The runs go through :class:`click.testing.CliRunner` (in-process) with the shipped
demo weights (``demo_export``) on clips cut from the bundled one; nothing here
asserts our tracker's accuracy: the tests assert consistency (the report's
figures are what :mod:`metrics` gives on the result files written) and, for
fake result folders, figures derived by hand. ../shared adds its real
Crossing sequence when present and is needed only by the vot_bag and peer tests.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import click
import cv2
import numpy as np
import pytest
from click.testing import CliRunner, Result

from ettrack.eval.cli import EXIT_PARTIAL, main
from ettrack.eval.datasets import load_dataset, read_ground_truth
from ettrack.eval.evaluate import RULE_FILE
from ettrack.eval.metrics import aggregate, evaluate_sequence

from .bounds import F64_FEW_ULPS, F64_SUM_REL, RESULT_4_DECIMALS_ABS
from .conftest import OTB_CROSSING, REPO, SHARED, VOT_BAG, export_copy, need, unchanged

ORBIT = REPO / "runtime" / "data" / "orbit"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REPORT_FILES = ("summary.md", "summary.json", "per_sequence.md", "per_sequence.json")
PLOTS = ("success.png", "precision.png", "norm_precision.png")
OLD_MTIME = 1_000_000_000  # 2001: result files stamped with it before a resume run; untouched files keep it


# -- helpers --------------------------------------------------------------------------------------


def run_eval(*args: object) -> Result:
    """Run ettrack-eval in-process (no progress bar); never an uncaught exception, never a traceback."""
    result = CliRunner().invoke(main, ["--no-progress", *map(str, args)])
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"uncaught {result.exception!r}\n{result.output}"
    )
    assert "Traceback" not in result.output
    return result


def assert_error(result: Result, code: int, *needles: str) -> None:
    assert result.exit_code == code, result.output
    for needle in needles:
        assert needle in result.stderr, f"{needle!r} not in {result.stderr!r}"


def orbit_gt() -> list[str]:
    return [ln for ln in (ORBIT / "groundtruth_rect.txt").read_text().splitlines() if ln.strip()]


def orbit_frames() -> list[Path]:
    return sorted((ORBIT / "img").glob("*.jpg"))


def make_otb_seq(root: Path, name: str, start: int, stop: int) -> Path:
    """root/<name>/img/0001.jpg.. + groundtruth_rect.txt: demo/orbit frames [start, stop) renumbered from 1."""
    img = root / name / "img"
    img.mkdir(parents=True)
    for i, f in enumerate(orbit_frames()[start:stop], start=1):
        shutil.copy(f, img / f"{i:04d}.jpg")
    (root / name / "groundtruth_rect.txt").write_text("\n".join(orbit_gt()[start:stop]) + "\n")
    return root / name


def make_synthetic_otb(root: Path, gt: dict[str, np.ndarray]) -> Path:
    """OTB-layout sequences with tiny blank frames (--results-only never decodes them in pysot mode)."""
    blank = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes()
    for name, boxes in gt.items():
        (root / name / "img").mkdir(parents=True)
        for i in range(len(boxes)):
            (root / name / "img" / f"{i + 1:04d}.jpg").write_bytes(blank)
        write_boxes(root / name / "groundtruth_rect.txt", boxes)
    return root


def write_boxes(path: Path, boxes: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(",".join(f"{v:g}" for v in b) + "\n" for b in boxes))


def result_lines(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if ln.strip()]


def box_line(box) -> str:
    """How evaluate.ResultLayout.write formats a box."""
    return ",".join(f"{float(v):.4f}" for v in box)


def expected_summary(dataset: Path, fmt: str, results: Path, tracker: str, style: str = "pysot", image_size=None) -> dict:
    """aggregate() of evaluate_sequence() on the result files, computed here independently of the CLI."""
    mode = "got10k" if fmt == "got10k" else "pysot"
    scores = []
    for seq in load_dataset(dataset, fmt).sequences:
        if style == "got10k":
            path = results / tracker / seq.name / f"{seq.name}_001.txt"
        else:
            path = results / tracker / f"{seq.name}.txt"
        if not path.is_file():
            continue
        size = None
        if mode == "got10k":
            size = image_size or cv2.imread(str(seq.frames[0])).shape[1::-1]
        scores.append(evaluate_sequence(read_ground_truth(path), seq.ground_truth, mode, visible=seq.visible,
                                        image_size=size, name=seq.name))
    return aggregate(scores)


def mtimes(folder: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime for p in folder.iterdir() if p.is_file()}


def stamp_old(folder: Path) -> None:
    for p in folder.iterdir():
        if p.is_file():
            os.utime(p, (OLD_MTIME, OLD_MTIME))


# -- 1. end to end on OTB, two workers ------------------------------------------------------------


@pytest.fixture(scope="module")
def otb_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """orbitA = demo/orbit frames 1-20, orbitB = frames 21-40, plus Crossing (shared) when present."""
    root = tmp_path_factory.mktemp("otb") / "ds"
    make_otb_seq(root, "orbitA", 0, 20)
    make_otb_seq(root, "orbitB", 20, 40)
    if OTB_CROSSING.is_dir():
        # a real folder named Crossing (a symlink to otb_crossing would be named after its target)
        (root / "Crossing").mkdir()
        (root / "Crossing" / "img").symlink_to(OTB_CROSSING / "img", target_is_directory=True)
        (root / "Crossing" / "groundtruth_rect.txt").symlink_to(OTB_CROSSING / "groundtruth_rect.txt")
    return root


@pytest.fixture(scope="module")
def otb_run(demo_export: Path, otb_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Result, Path]:
    results = tmp_path_factory.mktemp("otb_results") / "RESULTS"
    result = run_eval("--onnx", demo_export, "--dataset", otb_dataset, "--format", "otb", "--results", results,
                      "--workers", 2)
    return result, results


def seq_names(dataset: Path) -> list[str]:
    return [s.name for s in load_dataset(dataset, "otb").sequences]


def test_end_to_end_otb(otb_run: tuple[Result, Path], otb_dataset: Path) -> None:
    result, results = otb_run
    assert result.exit_code == 0, result.output
    names = seq_names(otb_dataset)
    assert set(names) == {"orbitA", "orbitB"} | ({"Crossing"} if OTB_CROSSING.is_dir() else set())
    assert f"tracked {len(names)} sequence(s)" in result.stderr
    assert "skipped" not in result.stderr
    assert "| ettrack |" in result.stdout and "report: " in result.stdout

    for f in REPORT_FILES:
        assert (results / f).is_file() and (results / f).stat().st_size > 0, f
    for f in PLOTS:
        assert (results / f).read_bytes()[:8] == PNG_SIGNATURE, f

    # pysot layout: RESULTS/ettrack/<seq>.txt (one x,y,w,h line per frame, the first = the init box) + _time.txt
    # + _score.txt (the score per frame, nan on the init frame)
    by_name = {s.name: s for s in load_dataset(otb_dataset, "otb").sequences}
    assert sorted(p.name for p in (results / "ettrack").iterdir()) == sorted(
        [RULE_FILE] + [f"{n}{x}" for n in names for x in (".txt", "_time.txt", "_score.txt")])
    for n in names:
        lines = result_lines(results / "ettrack" / f"{n}.txt")
        assert len(lines) == len(by_name[n].frames)
        scores = np.loadtxt(results / "ettrack" / f"{n}_score.txt")
        assert scores.shape == (len(lines),) and np.isnan(scores[0]) and np.all((scores[1:] >= 0) & (scores[1:] <= 1))
        assert all(len(ln.split(",")) == 4 for ln in lines)
        assert lines[0] == box_line(by_name[n].init_box)
        times = np.loadtxt(results / "ettrack" / f"{n}_time.txt", ndmin=1)
        assert len(times) == len(lines) and np.all(times > 0)
    assert result_lines(results / "ettrack" / "orbitA.txt")[0] == "228.0000,102.0000,44.0000,36.0000"

    # the report's figures are metrics.evaluate_sequence + aggregate of the files written
    summary = json.loads((results / "summary.json").read_text())
    assert summary["mode"] == "pysot" and summary["failed"] == []
    assert summary["plots"] == list(PLOTS)
    ours = summary["trackers"]["ettrack"]
    want = expected_summary(otb_dataset, "otb", results, "ettrack")
    assert ours["n_sequences"] == len(names) and ours["missing"] == []
    for key in ("auc", "precision", "norm_precision", "ao"):
        assert ours[key] == pytest.approx(want[key], abs=F64_SUM_REL), key
    assert ours["success_curve"] == pytest.approx(want["success_curve"], abs=F64_SUM_REL)
    n_frames = sum(len(by_name[n].frames) for n in names)
    seconds = sum(np.loadtxt(results / "ettrack" / f"{n}_time.txt").sum() for n in names)
    assert ours["fps"] == pytest.approx(n_frames / seconds, rel=F64_SUM_REL)
    per_seq = json.loads((results / "per_sequence.json").read_text())["ettrack"]
    assert [s["name"] for s in per_seq] == names
    assert f"| {100 * ours['auc']:.1f} |" in (results / "summary.md").read_text()
    for n in names:
        assert f"| {n} |" in (results / "per_sequence.md").read_text()


# -- 2. resume ------------------------------------------------------------------------------------


def test_resume_and_force(demo_export: Path, otb_run: tuple[Result, Path], otb_dataset: Path, tmp_path: Path) -> None:
    first, src = otb_run
    assert first.exit_code == 0, first.output
    results = tmp_path / "RESULTS"
    shutil.copytree(src, results)
    ours = results / "ettrack"
    original = {p.name: p.read_text() for p in ours.glob("*.txt") if not p.name.endswith("_time.txt")}
    names = seq_names(otb_dataset)
    n = len(names)
    args = ("--onnx", demo_export, "--dataset", otb_dataset, "--format", "otb", "--results", results)

    # everything done: nothing tracked, nothing rewritten
    stamp_old(ours)
    r = run_eval(*args)
    assert r.exit_code == 0, r.output
    assert "tracked 0 sequence(s)" in r.stderr and f"({n} already done, skipped" in r.stderr
    assert set(mtimes(ours).values()) == {OLD_MTIME}
    assert json.loads((results / "summary.json").read_text())["trackers"]["ettrack"]["n_sequences"] == n

    # an interrupted run: orbitB's result gone, a partial temporary file left behind -> only orbitB re-tracked
    (ours / "orbitB.txt").unlink()
    (ours / ".orbitB.txt.tmp").write_text("1,2,3,4\n5,6,")
    r = run_eval(*args)
    assert r.exit_code == 0, r.output
    assert "tracked 1 sequence(s)" in r.stderr and f"({n - 1} already done, skipped" in r.stderr
    now = mtimes(ours)
    assert now["orbitB.txt"] != OLD_MTIME and now["orbitB_time.txt"] != OLD_MTIME
    assert {k for k, v in now.items() if v == OLD_MTIME} == {RULE_FILE} | {
        f"{s}{x}" for s in names if s != "orbitB" for x in (".txt", "_time.txt", "_score.txt")}
    assert not list(ours.glob(".*.tmp")), "the stale partial file should have been replaced"
    # deterministic: one worker (here) gives what two workers gave
    assert (ours / "orbitB.txt").read_text() == original["orbitB.txt"]

    # --force re-tracks all
    stamp_old(ours)
    r = run_eval(*args, "--force", "--workers", 2)
    assert r.exit_code == 0, r.output
    assert f"tracked {n} sequence(s)" in r.stderr and "skipped" not in r.stderr
    assert {k for k, v in mtimes(ours).items() if v == OLD_MTIME} == {RULE_FILE}  # the same rule: kept as it was
    assert {k: (ours / k).read_text() for k in original} == original


# -- 2b. the status rule recorded with the results ----------------------------------------------


def only_error_line(result: Result) -> str:
    """The one ``ettrack-eval: error:`` line of a refused run (exit 2): nothing else on stderr."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ettrack-eval: error: "), result.stderr
    return lines[0]


def test_resume_under_another_rule_is_refused(demo_export: Path, tmp_path: Path) -> None:
    """The status rule and re-detection are recorded before the first sequence; resuming an interrupted run under
    another rule (--ray's path too, --force too) is one error line, exit 2, before anything is tracked or written;
    under the same rule the run resumes, tracking only what is missing."""
    from ettrack.model import DEMO_STATUS

    root = tmp_path / "ds"
    make_otb_seq(root, "orbitA", 0, 6)
    make_otb_seq(root, "orbitB", 6, 12)
    results = tmp_path / "RESULTS"
    ours = results / "ettrack"
    args = ("--onnx", demo_export, "--dataset", root, "--format", "otb", "--results", results)
    rule = ("--redetect", "--redetect-budget", 2)
    r = run_eval(*args, *rule)
    assert r.exit_code == 0, r.output
    assert json.loads((ours / RULE_FILE).read_text()) == {"status": DEMO_STATUS.to_dict(), "redetect": {"budget": 2}}
    for f in ours.glob("orbitB*"):  # interrupted before orbitB was written
        f.unlink()
    stamp_old(ours)
    before = mtimes(ours)
    for other, theirs in (([], "without --redetect"), (["--redetect"], "--redetect --redetect-budget 1"),
                          ([*rule, "--status-frames", 1], "--status-frames 1 --redetect --redetect-budget 2"),
                          (["--force"], "without --redetect"), (["--ray", "local"], "without --redetect")):
        line = only_error_line(run_eval(*args, *other))
        assert f"{ours} holds results tracked with " in line, line
        recorded, _, this_run = line.partition("; this run tracks with ")
        assert recorded.endswith("--status-frames 3 --redetect --redetect-budget 2"), line
        assert this_run.startswith(f"--status-quantity score --lost-below {DEMO_STATUS.lost_below!r} "), line
        assert f"{theirs}: give the same options to resume" in this_run, line
        assert mtimes(ours) == before, f"{other}: something was written"
    r = run_eval(*args, *rule)
    assert r.exit_code == 0, r.output
    assert "tracked 1 sequence(s)" in r.stderr and "(1 already done, skipped" in r.stderr
    assert all(mtimes(ours)[k] == OLD_MTIME for k in before)  # orbitA's files and the record untouched
    assert len((ours / "orbitB_status.txt").read_text().splitlines()) == 6  # tracked with re-detection


def test_results_without_a_rule_are_not_resumed(demo_export: Path, small_otb: Path, tmp_path: Path) -> None:
    """A folder of results with no record (ettrack 0.3's, another tool's): its rule is unknown, so tracking into it
    is refused (even with the options that happen to be the defaults); --results-only still scores it; the record
    written by hand in its documented form lets the run resume."""
    from ettrack.model import DEMO_STATUS

    results = tmp_path / "RESULTS"
    args = ("--onnx", demo_export, "--dataset", small_otb, "--format", "otb", "--results", results)
    assert run_eval(*args).exit_code == 0
    record = results / "ettrack" / RULE_FILE
    record.unlink()  # as ettrack 0.3 left it
    line = only_error_line(run_eval(*args))
    assert f"{results / 'ettrack'} holds results but no {RULE_FILE}" in line and "ettrack 0.3" in line
    assert not record.exists()
    r = run_eval("--results-only", "--dataset", small_otb, "--format", "otb", "--results", results)
    assert r.exit_code == 0, r.output
    record.write_text(json.dumps({"status": DEMO_STATUS.to_dict(), "redetect": None}))
    r = run_eval(*args)
    assert r.exit_code == 0 and "(1 already done, skipped" in r.stderr, r.output
    record.write_text("{not json")
    line = only_error_line(run_eval(*args))
    assert f"cannot read the tracking rule {record}" in line


def test_runners_record_and_check_the_rule(demo_export: Path, small_otb: Path, tmp_path: Path) -> None:
    """The API: run_sequences records the rule of its factory; a factory of another rule is refused by split_done,
    the resume step RayRunner.run shares; an OpenCV peer's folder gets no record (its boxes follow no status rule)."""
    from ettrack.common.errors import InputError
    from ettrack.eval.evaluate import (
        EttrackFactory,
        PeerFactory,
        ResultLayout,
        TrackingRule,
        rule_of,
        run_sequences,
        split_done,
    )
    from ettrack.eval.peers import PeerSpec
    from ettrack.model import DEMO_STATUS

    seqs = load_dataset(small_otb, "otb").sequences
    layout = ResultLayout(tmp_path / "R", "api")
    runs = list(run_sequences(EttrackFactory(str(demo_export)), seqs, layout))
    assert [r.error for r in runs] == [None]
    assert layout.read_rule() == TrackingRule(DEMO_STATUS, None)
    other = EttrackFactory(str(demo_export), redetect_budget=1)
    with pytest.raises(InputError, match="holds results tracked with .* without --redetect; this run tracks with"):
        next(run_sequences(other, seqs, layout))
    with pytest.raises(InputError, match="holds results tracked with"):
        split_done(seqs, layout, force=True, rule=rule_of(other))
    assert rule_of(PeerFactory(PeerSpec("nanotrack", tmp_path))) is None


def test_results_only_scores_with_the_recorded_rule(tmp_path: Path) -> None:
    """A folder recording its rule is scored with it, also when other thresholds are given (a note says so); a
    folder without one takes the options, as before."""
    data = tmp_path / "absence"
    absent = absence_dataset(data)
    results = tmp_path / "R"
    hand_scored(data, absent, results / "ettrack")
    hand_scored(data, absent, results / "norecord")
    (results / "ettrack" / RULE_FILE).write_text(json.dumps(
        {"status": {"lost_below": 0.85, "track_above": 0.95, "frames": 1, "quantity": "score"}, "redetect": None}))
    r = run_eval("--results-only", "--dataset", data, "--format", "lasot", "--results", results)
    assert r.exit_code == 0, r.output
    trackers = json.loads((results / "summary.json").read_text())["trackers"]
    assert trackers["ettrack"]["lost_vs_absent"]["params"]["frames"] == 1
    assert trackers["ettrack"]["lost_vs_absent"]["fp"] == 4  # frames 1: lost on exactly the 4 low visible frames
    assert trackers["norecord"]["lost_vs_absent"]["params"]["frames"] == 3  # the defaults
    assert "note:" not in r.stderr
    r = run_eval("--results-only", "--dataset", data, "--format", "lasot", "--results", results, "--status-frames", 2)
    assert r.exit_code == 0, r.output
    trackers = json.loads((results / "summary.json").read_text())["trackers"]
    assert trackers["ettrack"]["lost_vs_absent"]["params"]["frames"] == 1
    assert trackers["norecord"]["lost_vs_absent"]["params"]["frames"] == 2
    assert (f"ettrack-eval: note: ettrack is scored with the status rule it was tracked with "
            f"({results / 'ettrack' / RULE_FILE}), not the options given") in r.stderr
    assert "norecord is scored" not in r.stderr


# -- 3. --results-only with --compare: figures derived by hand ------------------------------------


def test_results_only_compare_by_hand(tmp_path: Path) -> None:
    # two sequences of 40x40 boxes moving right/down; T = 10 and 6 frames
    gt = {
        "s1": np.array([[10 + 5 * i, 20 + 2 * i, 40, 40] for i in range(10)], dtype=float),
        "s2": np.array([[100 - 3 * i, 50, 40, 40] for i in range(6)], dtype=float),
    }
    dataset = make_synthetic_otb(tmp_path / "synth", gt)
    trackers = tmp_path / "trackers"
    for name, seq in gt.items():
        write_boxes(trackers / "Perfect" / f"{name}.txt", seq)
        (trackers / "Perfect" / f"{name}_time.txt").write_text("0.01\n" * len(seq))  # 100 FPS
        write_boxes(trackers / "Shifted" / f"{name}.txt", seq + [20, 0, 0, 0])  # no time file: FPS n/a
        write_boxes(trackers / "Shifted21" / f"{name}.txt", seq + [21, 0, 0, 0])
    results = tmp_path / "RESULTS"
    r = run_eval("--results-only", "--dataset", dataset, "--format", "otb", "--results", results,
                 *(f"--compare={t}={trackers / t}" for t in ("Perfect", "Shifted", "Shifted21")))
    assert r.exit_code == 0, r.output
    s = json.loads((results / "summary.json").read_text())["trackers"]
    assert list(s) == ["Perfect", "Shifted", "Shifted21"]  # no RESULTS/ettrack: ours is not in the report
    thresholds = 21  # pysot success thresholds np.arange(0, 1.05, 0.05) = 0, 0.05, ..., 1.0

    # Perfect: IoU = 1 on every frame (frame 0 counts in pysot mode); success(t) = #{IoU > t} / T, strict,
    # so every threshold but t = 1.0 succeeds: AUC = 20/21. Centre error 0 -> precision@20 px = 1,
    # normalised error 0 -> norm. precision@0.2 = 1.
    assert s["Perfect"]["auc"] == pytest.approx(20 / 21, abs=F64_SUM_REL)
    assert s["Perfect"]["precision"] == 1.0 and s["Perfect"]["norm_precision"] == 1.0
    assert s["Perfect"]["success_curve"] == [1.0] * 20 + [0.0]
    assert s["Perfect"]["fps"] == pytest.approx(100.0, rel=F64_SUM_REL)

    # Shifted by 20 px in x: intersection 20 x 40 = 800, union 1600 + 1600 - 800 = 2400, IoU = 1/3 on every
    # frame. IoU > t for t = 0, 0.05, ..., 0.30 (7 thresholds; 0.35 > 1/3): AUC = 7/21 = 1/3.
    # Centre distance exactly 20 px: 20 <= 20 passes, so precision@20 = 1, precision@19 = 0.
    # Normalised distance 20/40 = 0.5 > 0.2: norm. precision@0.2 = 0.
    assert s["Shifted"]["auc"] == pytest.approx(7 / thresholds, abs=F64_SUM_REL)
    assert s["Shifted"]["success_curve"] == [1.0] * 7 + [0.0] * 14
    assert s["Shifted"]["precision"] == 1.0
    assert s["Shifted"]["precision_curve"][19] == 0.0 and s["Shifted"]["precision_curve"][20] == 1.0
    assert s["Shifted"]["norm_precision"] == 0.0
    assert s["Shifted"]["ao"] == pytest.approx(1 / 3, abs=F64_SUM_REL)  # pysot mode: mean IoU over all frames
    assert s["Shifted"]["fps"] is None

    # Shifted by 21 px: IoU = 19*40 / (3200 - 760) = 760/2440 = 0.311 > 0.30: still 7 thresholds, AUC = 1/3;
    # but distance 21 > 20: precision@20 = 0 (precision@21 = 1).
    assert s["Shifted21"]["auc"] == pytest.approx(7 / thresholds, abs=F64_SUM_REL)
    assert s["Shifted21"]["ao"] == pytest.approx(760 / 2440, abs=F64_SUM_REL)
    assert s["Shifted21"]["precision"] == 0.0 and s["Shifted21"]["precision_curve"][21] == 1.0

    md = (results / "summary.md").read_text()
    assert "| Perfect | 95.2 | 100.0 | 100.0 | 100.0 | 2 |" in md
    assert "| Shifted | 33.3 | 100.0 | 0.0 | n/a | 2 |" in md
    assert "| Shifted21 | 33.3 | 0.0 | 0.0 | n/a | 2 |" in md
    per_seq = (results / "per_sequence.md").read_text()
    assert "| sequence | Perfect AUC | Shifted AUC | Shifted21 AUC |" in per_seq
    assert "| s1 | 95.2 | 33.3 | 33.3 |" in per_seq and "| s2 | 95.2 | 33.3 | 33.3 |" in per_seq
    for f in PLOTS:
        assert (results / f).read_bytes()[:8] == PNG_SIGNATURE, f


def test_results_only_keeps_every_tracker_in_results(tmp_path: Path) -> None:
    """--results-only rewrites the report with every tracker whose results are in RESULTS/ for these sequences
    (ours under another --name, a peer's), plus --compare; a folder of another dataset's results is left out."""
    gt = {"s1": np.array([[10, 10, 40, 40]] * 5, float), "s2": np.array([[30, 30, 40, 40]] * 5, float)}
    dataset = make_synthetic_otb(tmp_path / "synth", gt)
    results = tmp_path / "RESULTS"
    for tracker in ("ettrack", "fp32", "nanotrack"):
        for name, boxes in gt.items():
            write_boxes(results / tracker / f"{name}.txt", boxes)
    write_boxes(results / "other_dataset" / "Basketball.txt", gt["s1"])
    write_boxes(tmp_path / "published" / "s1.txt", gt["s1"] + [20, 0, 0, 0])
    args = ("--results-only", "--dataset", dataset, "--format", "otb", "--results", results)
    r = run_eval(*args)
    assert r.exit_code == 0, r.output
    assert list(json.loads((results / "summary.json").read_text())["trackers"]) == ["ettrack", "fp32", "nanotrack"]
    r = run_eval(*args, "--name", "fp32", "--compare", f"SiamRPN={tmp_path / 'published'}")
    assert r.exit_code == 0, r.output
    summary = json.loads((results / "summary.json").read_text())
    assert list(summary["trackers"]) == ["fp32", "ettrack", "nanotrack", "SiamRPN"]
    assert summary["trackers"]["SiamRPN"]["missing"] == ["s2"]
    md = (results / "summary.md").read_text()
    for tracker in ("fp32", "ettrack", "nanotrack", "SiamRPN"):
        assert f"| {tracker} | " in md
    assert "other_dataset" not in md


def test_help_version_and_shared_options() -> None:
    """Every option has help text (--no-progress had none); --version names the command and the package."""
    from ettrack.common.util import ettrack_version

    r = CliRunner().invoke(main, ["--help"])
    assert r.exit_code == 0
    options = [p for p in main.params if isinstance(p, click.Option)]
    assert all(p.help for p in options), [p.opts for p in options if not p.help]
    assert "--no-progress" in r.output and "No progress bar" in r.output and "--no-verify" in r.output
    r = CliRunner().invoke(main, ["--version"])
    assert r.exit_code == 0 and r.output.strip() == f"ettrack-eval, ettrack {ettrack_version()}"


def test_no_verify_skips_the_first_use_check(demo_export: Path, small_otb: Path, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """--no-verify reaches load_backend (and the workers): OpenVINO fp32 on an export it never ran loads without the
    check, so nothing is recorded, neither in the export folder nor in the user's cache."""
    pytest.importorskip("openvino")
    export = export_copy(demo_export, tmp_path / "export")  # no backend record of earlier loads in its manifest
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    with unchanged(export):
        r = run_eval("--onnx", export, "--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R",
                     "--backend", "openvino", "--no-verify")
    assert r.exit_code == 0, r.output
    assert not list(cache.rglob("*")), list(cache.rglob("*"))


def test_compare_missing_sequence_and_bad_time_file(tmp_path: Path) -> None:
    """A compare folder lacking one sequence and with an unparsable time file: reported, no traceback."""
    gt = {"s1": np.array([[10, 10, 40, 40]] * 5, float), "s2": np.array([[30, 30, 40, 40]] * 5, float)}
    dataset = make_synthetic_otb(tmp_path / "synth", gt)
    write_boxes(tmp_path / "T" / "s1.txt", gt["s1"])
    (tmp_path / "T" / "s1_time.txt").write_text("0.01\nnot a number\n")
    r = run_eval("--results-only", "--dataset", dataset, "--format", "otb", "--results", tmp_path / "R",
                 "--compare", f"T={tmp_path / 'T'}")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "R" / "summary.json").read_text())["trackers"]["T"]
    assert s["n_sequences"] == 1 and s["missing"] == ["s2"] and s["fps"] is None
    assert s["auc"] == pytest.approx(20 / 21, abs=F64_SUM_REL)
    assert "T: no result for 1 sequence(s): s2" in (tmp_path / "R" / "summary.md").read_text()


# -- 4. GOT-10k layout ----------------------------------------------------------------------------


def make_got10k(root: Path, seqs: dict[str, tuple[int, int]], crop: tuple[int, int] | None = None) -> Path:
    """root/<seq>/00000001.jpg.. + groundtruth.txt from demo/orbit frames [start, stop), optionally cropped to WxH."""
    frames, gt = orbit_frames(), orbit_gt()
    for name, (start, stop) in seqs.items():
        d = root / name
        d.mkdir(parents=True)
        for i, f in enumerate(frames[start:stop], start=1):
            img = cv2.imread(str(f))
            if crop:
                img = img[: crop[1], : crop[0]]
            cv2.imwrite(str(d / f"{i:08d}.jpg"), img)
        (d / "groundtruth.txt").write_text("\n".join(gt[start:stop]) + "\n")
    (root / "list.txt").write_text("\n".join(seqs) + "\n")
    return root


def test_got10k_layout(demo_export: Path, tmp_path: Path) -> None:
    names = {"GOT-10k_Val_000001": (0, 8), "GOT-10k_Val_000002": (30, 38)}
    dataset = make_got10k(tmp_path / "val", names, crop=(319, 239))  # odd sizes: the clip bound must be exact
    results = tmp_path / "RESULTS"
    r = run_eval("--onnx", demo_export, "--dataset", dataset, "--format", "got10k", "--results", results)
    assert r.exit_code == 0, r.output
    for n in names:
        folder = results / "ettrack" / n
        assert sorted(p.name for p in folder.iterdir()) == [f"{n}_001.txt", f"{n}_score.txt", f"{n}_time.txt"]
        lines = result_lines(folder / f"{n}_001.txt")
        assert len(lines) == 8 and lines[0] == box_line(orbit_gt()[names[n][0]].split(","))
        assert len(np.loadtxt(folder / f"{n}_time.txt", ndmin=1)) == 8
    assert not list((results / "ettrack").glob("*.txt"))  # no pysot-style files
    summary = json.loads((results / "summary.json").read_text())
    assert summary["mode"] == "got10k"
    ours = summary["trackers"]["ettrack"]
    want = expected_summary(dataset, "got10k", results, "ettrack", style="got10k", image_size=(319, 239))
    for key in ("ao", "sr50", "sr75"):
        assert 0.0 <= ours[key] <= 1.0
        assert ours[key] == pytest.approx(want[key], abs=F64_SUM_REL), key
    assert ours["n_frames"] == 2 * 7  # frame 0 is not scored
    md = (results / "summary.md").read_text()
    assert "| tracker | AO | SR0.5 | SR0.75 |" in md and "| ettrack |" in md


def test_got10k_results_only_clips_to_exact_image_size(tmp_path: Path) -> None:
    # 101x81 frames; gt (60, 20, 40, 40) spans x 60..100, inside the image. The prediction (70, 20, 40, 40)
    # spans x 70..110 and is clipped to the image (got10k rect_iou, bound = resolution): x 70..101, w = 31.
    # intersection 30 x 40 = 1200, union 1600 + 31*40 - 1200 = 1640: IoU = 1200/1640 = 0.7317 on frames 1..4
    # (frame 0 is not scored). AO = 0.7317, SR0.5 = 1, SR0.75 = 0. (A bound of 102x82 would give 1200/1680.)
    d = tmp_path / "val" / "seq1"
    d.mkdir(parents=True)
    for i in range(5):
        cv2.imwrite(str(d / f"{i + 1:08d}.jpg"), np.full((81, 101, 3), 90, np.uint8))
    gt = np.array([[60, 20, 40, 40]] * 5, float)
    write_boxes(d / "groundtruth.txt", gt)
    write_boxes(tmp_path / "T" / "seq1" / "seq1_001.txt", gt + [10, 0, 0, 0])
    r = run_eval("--results-only", "--dataset", tmp_path / "val", "--format", "got10k", "--results",
                 tmp_path / "R", "--compare", f"T={tmp_path / 'T'}")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "R" / "summary.json").read_text())["trackers"]["T"]
    assert s["n_frames"] == 4
    assert s["ao"] == pytest.approx(1200 / 1640, abs=F64_FEW_ULPS)  # one division, a mean of 4 equal values
    assert s["sr50"] == 1.0 and s["sr75"] == 0.0
    # the per-sequence table holds AO in this mode, and its column says so
    per_seq = (tmp_path / "R" / "per_sequence.md").read_text()
    assert "| sequence | T AO |" in per_seq and "AUC" not in per_seq
    assert f"| seq1 | {100 * 1200 / 1640:.1f} |" in per_seq


# -- 5. bad input ---------------------------------------------------------------------------------


@pytest.fixture
def small_otb(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    make_otb_seq(root, "orbitA", 0, 5)
    return root


def test_unknown_format(small_otb: Path, tmp_path: Path) -> None:
    r = run_eval("--results-only", "--dataset", small_otb, "--format", "mot17", "--results", tmp_path / "R")
    assert_error(r, 2, "Invalid value for '--format'", "mot17")


def test_dataset_without_sequences(tmp_path: Path) -> None:
    empty = tmp_path / "empty_ds"
    (empty / "not_a_sequence").mkdir(parents=True)
    r = run_eval("--onnx", tmp_path / "onnx", "--dataset", empty, "--format", "otb", "--results", tmp_path / "R")
    assert_error(r, 2, "ettrack-eval: error: ", "no otb sequences found", str(empty))
    assert not (tmp_path / "R").exists()


def test_missing_onnx(small_otb: Path, tmp_path: Path) -> None:
    r = run_eval("--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R")
    assert_error(r, 2, "ettrack-eval: error: ", "--onnx", "--results-only")


def test_bad_onnx_folder(small_otb: Path, tmp_path: Path) -> None:
    bad = tmp_path / "not_an_export"
    bad.mkdir()
    (bad / "template.onnx").write_bytes(b"junk")
    r = run_eval("--onnx", bad, "--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R")
    assert_error(r, 2, "ettrack-eval: error: ", "manifest.json", str(bad))
    r = run_eval("--onnx", tmp_path / "nowhere", "--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R")
    assert_error(r, 2, "ONNX folder not found", "nowhere")
    assert not (tmp_path / "R" / "ettrack").exists()


@pytest.mark.parametrize("value, needle", [
    ("Perfect", "--compare takes NAME=DIR"),
    ("=somewhere", "--compare takes NAME=DIR"),
    ("Perfect=", "--compare takes NAME=DIR"),
    ("Perfect=/no/such/folder", "is not a folder of results"),
])
def test_malformed_compare(small_otb: Path, tmp_path: Path, value: str, needle: str) -> None:
    r = run_eval("--results-only", "--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R",
                 "--compare", value)
    assert_error(r, 2, "ettrack-eval: error: ", needle)


def test_results_folder_follows_the_mkdirs_rule(demo_export: Path, small_otb: Path, tmp_path: Path) -> None:
    """--results is an output path as the other tools' are: a missing parent is refused before any work (the export
    is not even opened) unless --mkdirs; the results folder itself is created; a file there is refused."""
    results = tmp_path / "new" / "deeper" / "R"
    args = ("--dataset", small_otb, "--format", "otb", "--results", results)
    line = only_error_line(run_eval("--onnx", tmp_path / "no_export", *args))
    assert f"cannot write --results {results}: folder {results.parent} does not exist" in line and "--mkdirs" in line
    assert not (tmp_path / "new").exists()
    r = run_eval("--onnx", demo_export, *args, "--mkdirs")
    assert r.exit_code == 0, r.output
    assert len(result_lines(results / "ettrack" / "orbitA.txt")) == 5 and (results / "summary.md").is_file()
    (tmp_path / "file").write_text("x")
    line = only_error_line(run_eval("--onnx", demo_export, "--dataset", small_otb, "--format", "otb",
                                    "--results", tmp_path / "file"))
    assert f"cannot write --results {tmp_path / 'file'}: it is a file, not a folder" in line


def test_results_only_with_nothing_to_evaluate(small_otb: Path, tmp_path: Path) -> None:
    r = run_eval("--results-only", "--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R")
    assert_error(r, 2, "nothing to evaluate")


def test_bad_sequences_fail_alone(demo_export: Path, tmp_path: Path) -> None:
    root = tmp_path / "ds"
    make_otb_seq(root, "good", 0, 10)
    bad_count = make_otb_seq(root, "badcount", 10, 20)
    (bad_count / "groundtruth_rect.txt").write_text("\n".join(orbit_gt()[10:19]) + "\n")  # 9 boxes, 10 frames
    garbage = make_otb_seq(root, "garbage", 20, 30)
    (garbage / "img" / "0005.jpg").write_bytes(b"\xff\xd8 this is not a JPEG " * 10)
    results = tmp_path / "RESULTS"
    r = run_eval("--onnx", demo_export, "--dataset", root, "--format", "otb", "--results", results, "--workers", 2)
    assert r.exit_code == EXIT_PARTIAL, r.output
    assert "ettrack-eval: 2 sequence(s) failed" in r.stderr
    # badcount fails to load (never handed to the tracker); good and garbage are, and garbage fails
    assert "ettrack: tracked 1 sequence(s), failed 1 in " in r.stderr
    assert "sequence badcount: 10 frames but 9 ground-truth boxes" in r.stderr
    assert "sequence garbage: cannot read image" in r.stderr and "0005.jpg" in r.stderr

    md = (results / "summary.md").read_text()
    failed = md.split("## Failed sequences", 1)[1]
    assert "* badcount: 10 frames but 9 ground-truth boxes" in failed
    assert "* ettrack/garbage: cannot read image" in failed  # a tracking failure names the tracker
    summary = json.loads((results / "summary.json").read_text())
    assert sorted(f[0] for f in summary["failed"]) == ["badcount", "ettrack/garbage"]

    # the good sequence is tracked, written and scored; the broken ones leave nothing behind
    assert sorted(p.name for p in (results / "ettrack").iterdir()) == ["good.txt", "good_score.txt", "good_time.txt",
                                                                      RULE_FILE]
    assert len(result_lines(results / "ettrack" / "good.txt")) == 10
    ours = summary["trackers"]["ettrack"]
    assert ours["n_sequences"] == 1 and ours["missing"] == []  # garbage is listed once, under failed
    assert ours["auc"] == pytest.approx(expected_summary(root, "otb", results, "ettrack")["auc"], abs=F64_SUM_REL)
    assert [s["name"] for s in json.loads((results / "per_sequence.json").read_text())["ettrack"]] == ["good"]


# -- 6. VOT format from the shared vot_bag --------------------------------------------------------


def test_vot_bag(demo_export: Path, tmp_path: Path) -> None:
    src = need(VOT_BAG)
    n = 15
    color = tmp_path / "vot" / "bag" / "color"
    color.mkdir(parents=True)
    cap = cv2.VideoCapture(str(src / "bag.avi"))
    try:
        for i in range(1, n + 1):
            ok, frame = cap.read()
            assert ok, f"bag.avi: frame {i} unreadable"
            cv2.imwrite(str(color / f"{i:08d}.jpg"), frame)
    finally:
        cap.release()
    polygons = (src / "groundtruth_polygon.txt").read_text().splitlines()[:n]
    (tmp_path / "vot" / "bag" / "groundtruth.txt").write_text("\n".join(polygons) + "\n")
    results = tmp_path / "RESULTS"
    r = run_eval("--onnx", demo_export, "--dataset", tmp_path / "vot", "--format", "vot", "--results", results,
                 "--sequences", "bag")
    assert r.exit_code == 0, r.output
    lines = result_lines(results / "ettrack" / "bag.txt")
    assert len(lines) == n
    seq = load_dataset(tmp_path / "vot", "vot").sequences[0]
    assert lines[0] == box_line(seq.init_box)  # the polygon's axis-aligned box (pysot convention)
    assert len(np.loadtxt(results / "ettrack" / "bag_time.txt", ndmin=1)) == n
    s = json.loads((results / "summary.json").read_text())
    assert s["dataset"] == "vot" and s["mode"] == "pysot"
    assert s["trackers"]["ettrack"]["auc"] == pytest.approx(
        expected_summary(tmp_path / "vot", "vot", results, "ettrack")["auc"], abs=F64_SUM_REL)


def test_damaged_result_is_retracked_not_fatal(tmp_path):
    """A result file with the right line count but unparsable content counts as not done."""
    from ettrack.eval.evaluate import ResultLayout

    layout = ResultLayout(tmp_path, "t")
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "s.txt").write_text("1,2,3,4\nnot,a,box,here\n")
    assert not layout.is_done("s", 2)
    (tmp_path / "t" / "s.txt").write_text("1,2,3,4\n5,6,7,8\n")
    assert layout.is_done("s", 2) and not layout.is_done("s", 3)


# -- OpenCV peers (--peer) ------------------------------------------------------------------------

PEERS = SHARED / "peers"


def test_peers_tracked_and_reported_beside_ours(demo_export: Path, tmp_path: Path) -> None:
    """--peer tracks with OpenCV's trackers into RESULTS/<kind>/, scores them, and their boxes are OpenCV's own."""
    need(PEERS / "nanotrack_backbone_sim.onnx")
    from ettrack.eval.peers import PeerSpec, PeerTracker

    root = tmp_path / "ds"
    make_otb_seq(root, "orbitA", 0, 12)
    make_otb_seq(root, "orbitB", 30, 42)
    results = tmp_path / "RESULTS"
    r = run_eval("--onnx", demo_export, "--dataset", root, "--format", "otb", "--results", results,
                 "--peer", f"nanotrack={PEERS}", "--peer", f"vittrack={PEERS / 'object_tracking_vittrack_2023sep.onnx'}")
    assert r.exit_code == 0, r.output
    summary = json.loads((results / "summary.json").read_text())
    assert sorted(summary["trackers"]) == ["ettrack", "nanotrack", "vittrack"]
    for kind in ("nanotrack", "vittrack"):
        assert summary["trackers"][kind]["auc"] == pytest.approx(
            expected_summary(root, "otb", results, kind)["auc"], abs=F64_SUM_REL)
        assert f"| {kind} |" in (results / "summary.md").read_text()
    # the stored boxes are what OpenCV's tracker gives on these frames, run here directly
    seq = load_dataset(root, "otb").sequences[0]
    peer = PeerTracker(PeerSpec("nanotrack", PEERS))
    frames = [cv2.imread(str(f)) for f in seq.frames]
    peer.init(frames[0], seq.init_box)
    direct = [tuple(seq.init_box)] + [peer.update(f).box for f in frames[1:]]
    stored = np.loadtxt(results / "nanotrack" / "orbitA.txt", delimiter=",")
    np.testing.assert_allclose(stored, np.array(direct), atol=RESULT_4_DECIMALS_ABS)
    # NanoTrack is a trained tracker: on the bundled orbit clip it follows the object
    assert summary["trackers"]["nanotrack"]["auc"] > 0.5


def test_peer_only_run_and_resume(tmp_path: Path) -> None:
    need(PEERS / "nanotrack_backbone_sim.onnx")
    root = tmp_path / "ds"
    make_otb_seq(root, "orbitA", 0, 8)
    results = tmp_path / "RESULTS"
    r = run_eval("--dataset", root, "--format", "otb", "--results", results, "--peer", f"nanotrack={PEERS}")
    assert r.exit_code == 0, r.output
    assert sorted(json.loads((results / "summary.json").read_text())["trackers"]) == ["nanotrack"]
    os.utime(results / "nanotrack" / "orbitA.txt", (OLD_MTIME, OLD_MTIME))
    r = run_eval("--dataset", root, "--format", "otb", "--results", results, "--peer", f"nanotrack={PEERS}")
    assert r.exit_code == 0 and "already done" in r.stderr
    assert (results / "nanotrack" / "orbitA.txt").stat().st_mtime == OLD_MTIME


@pytest.mark.parametrize("value, needle", [
    ("siamfc=/tmp", "unknown peer 'siamfc'"),
    ("nanotrack", "KIND=PATH"),
    ("nanotrack=/no/such/folder", "model file not found"),
    ("vittrack=/no/such.onnx", "model file not found"),
])
def test_bad_peer_is_a_clean_error(small_otb: Path, tmp_path: Path, value: str, needle: str) -> None:
    r = run_eval("--dataset", small_otb, "--format", "otb", "--results", tmp_path / "R", "--peer", value)
    assert_error(r, 2, "ettrack-eval: error: ", needle)


# -- the lost-target signal against absence labels (LaSOT layout, generated clips) --------------


def absence_dataset(root: Path, frames: int = 40) -> dict[str, np.ndarray]:
    """Two generated absence clips (LaSOT layout, flags files) and a third without flags; name -> absent mask.

    The masks are read back from the flags files with plain Python, not with the dataset loader under test.
    """
    from ettrack.train.synthetic import write_absence_clip

    absent = {}
    for kind in ("leave", "occlude"):
        name = f"{kind}_02000"
        write_absence_clip(root / name, 2000, kind, frames=frames, size=(120, 160))
        flags = [[int(v) for v in (root / name / f).read_text().strip().split(",")]
                 for f in ("out_of_view.txt", "full_occlusion.txt")]
        absent[name] = np.array([a or b for a, b in zip(*flags, strict=True)], dtype=bool)
    write_absence_clip(root / "plain_02001", 2001, "leave", frames=frames, size=(120, 160))
    for f in ("out_of_view.txt", "full_occlusion.txt"):
        (root / "plain_02001" / f).unlink()
    return absent


def write_scores(path: Path, scores: np.ndarray) -> None:
    path.write_text("".join(f"{v:.6f}\n" for v in scores))


def hand_scored(data: Path, absent: dict[str, np.ndarray], tracker: Path) -> None:
    """A results folder of the absence clips: the ground truth as boxes; scores 0.1 on 10 frames from leave's
    first absent frame and on occlude's frames 1..4 (visible), 0.99 elsewhere; plain_02001 without scores."""
    tracker.mkdir(parents=True)
    for name in ("leave_02000", "occlude_02000", "plain_02001"):
        shutil.copy(data / name / "groundtruth.txt", tracker / f"{name}.txt")
    g0 = int(np.flatnonzero(absent["leave_02000"])[0])
    s_leave = np.full(40, 0.99)
    s_leave[0] = np.nan
    s_leave[g0:g0 + 10] = 0.1
    write_scores(tracker / "leave_02000_score.txt", s_leave)
    s_occ = np.full(40, 0.99)
    s_occ[0] = np.nan
    s_occ[1:5] = 0.1
    write_scores(tracker / "occlude_02000_score.txt", s_occ)
    # plain_02001: no absence labels (its score file would not matter); occlude has labels and scores.


def test_lost_vs_absent_in_the_report_by_hand(tmp_path: Path) -> None:
    """Hand-made scores on generated clips: the report's precision/recall of ``lost`` are the hand-counted ones.

    Defaults lost_below 0.85, track_above 0.95, frames 3: a run of low scores on
    frames a..b gives ``lost`` on a+2..b+2 (it takes 3 low scores to lose, 3
    good ones to recover). leave: 10 low scores from the first absent frame,
    all inside the absence (10 hits). occlude: 4 low scores on frames 1..4,
    before the target is hidden (4 false alarms, no hit).
    """
    data = tmp_path / "absence"
    absent = absence_dataset(data)
    leave, occlude = absent["leave_02000"], absent["occlude_02000"]
    g0, g1 = int(np.flatnonzero(leave)[0]), int(np.flatnonzero(leave)[-1])
    assert np.all(leave[g0:g1 + 1]) and g1 - g0 + 1 >= 12, "the design needs one absent run of 12+ frames"
    assert not occlude[:8].any(), "the design needs the occluded target visible on frames 0..7"
    results = tmp_path / "R"
    tracker = results / "ettrack"
    hand_scored(data, absent, tracker)

    r = run_eval("--results-only", "--dataset", data, "--format", "lasot", "--results", results)
    assert r.exit_code == 0, r.output
    n_absent = int(leave[1:].sum() + occlude[1:].sum())  # frame 0 left out
    want = {"tp": 10, "fp": 4, "fn": n_absent - 10, "tn": 2 * 39 - n_absent - 4, "n": 78,
            "precision": 10 / 14, "recall": 10 / n_absent, "sequences": 2, "without_labels": 1, "without_scores": 0,
            "params": {"lost_below": 0.85, "track_above": 0.95, "frames": 3}}
    summary = json.loads((results / "summary.json").read_text())
    got = summary["trackers"]["ettrack"]["lost_vs_absent"]
    params = got.pop("params")
    assert {k: params[k] for k in want["params"]} == want.pop("params")
    from ettrack.common.params import StatusParams

    assert params == StatusParams().to_dict()  # the defaults, whatever else they hold
    assert got == pytest.approx(want, abs=F64_FEW_ULPS)  # counts, and ratios of two counts
    per_seq = {s["name"]: s for s in json.loads((results / "per_sequence.json").read_text())["ettrack"]}
    assert per_seq["leave_02000"]["lost_vs_absent"]["tp"] == 10 and per_seq["leave_02000"]["lost_vs_absent"]["fp"] == 0
    assert per_seq["occlude_02000"]["lost_vs_absent"]["fp"] == 4
    assert per_seq["occlude_02000"]["lost_vs_absent"]["precision"] == 0.0, "4 frames lost, none absent"
    assert "lost_vs_absent" not in per_seq["plain_02001"]
    md = (results / "summary.md").read_text()
    assert "## Lost-target signal vs absence" in md
    assert f"| ettrack | {10 / 14:.2f} | {10 / n_absent:.2f} | 10 | 4 | {n_absent - 10} | {n_absent} | 78 | 2 |" in md
    assert "left out 1 sequence(s) without absence labels and 0 without a score file" in md

    # A score file missing: that sequence is left out and said so; thresholds are options.
    (tracker / "occlude_02000_score.txt").unlink()
    r = run_eval("--results-only", "--dataset", data, "--format", "lasot", "--results", results,
                 "--status-frames", 1)
    assert r.exit_code == 0, r.output
    got = json.loads((results / "summary.json").read_text())["trackers"]["ettrack"]["lost_vs_absent"]
    # frames 1: lost exactly on the 10 low frames g0..g0+9, all absent
    assert (got["tp"], got["fp"], got["fn"], got["sequences"], got["without_scores"]) == (
        10, 0, int(leave[1:].sum()) - 10, 1, 1)
    assert got["params"]["frames"] == 1
    r = run_eval("--results-only", "--dataset", data, "--format", "lasot", "--results", results,
                 "--lost-below", 0.9, "--track-above", 0.5)
    assert_error(r, 2, "lost_below <= track_above")


def test_lost_vs_absent_tracked_end_to_end(demo_export: Path, tmp_path: Path) -> None:
    """Tracked with the demo weights: score files beside the boxes, and the report's counts are theirs (by the
    thresholds the export records, which the tracker ran with)."""
    from ettrack.model import DEMO_STATUS
    from ettrack.runtime.status import status_sequence

    data = tmp_path / "absence"
    absent = absence_dataset(data, frames=30)
    results = tmp_path / "R"
    r = run_eval("--onnx", demo_export, "--dataset", data, "--format", "lasot", "--results", results)
    assert r.exit_code == 0, r.output
    tp = fp = fn = 0
    for name, gone in absent.items():
        scores = np.loadtxt(results / "ettrack" / f"{name}_score.txt")
        assert scores.shape == (30,) and np.isnan(scores[0]) and np.all((scores[1:] >= 0) & (scores[1:] <= 1))
        lost = np.array(status_sequence(scores, DEMO_STATUS)) == "lost"
        tp += int(np.sum(lost[1:] & gone[1:]))
        fp += int(np.sum(lost[1:] & ~gone[1:]))
        fn += int(np.sum(~lost[1:] & gone[1:]))
    assert (results / "ettrack" / "plain_02001_score.txt").is_file()
    got = json.loads((results / "summary.json").read_text())["trackers"]["ettrack"]["lost_vs_absent"]
    assert (got["tp"], got["fp"], got["fn"], got["sequences"], got["without_labels"]) == (tp, fp, fn, 2, 1)
    assert "## Lost-target signal vs absence" in (results / "summary.md").read_text()
