"""Long-term scores (:mod:`ettrack.eval.longterm`) against the vot-toolkit's own analysis code, and in the report.

The oracle is vot-toolkit 0.9.0 itself (the ``vot`` extra): its
``vot.analysis.longterm`` analyses (``_ConfidenceScores`` -> ``_Thresholds``
-> ``PrecisionRecallCurves`` -> ``PrecisionRecallCurve`` -> ``FScoreCurve``
-> ``PrecisionRecall``; ``QualityAuxiliary`` -> ``AverageQualityAuxiliary``)
run on the toolkit's own region, trajectory and sequence classes built from
the same arrays (or read by its ``Trajectory.read`` from the files
``--vot-results`` writes). The only glue: an in-memory sequence whose
``channel()`` takes no name (0.9.0's ``InMemorySequence.size`` calls it so)
and an experiment whose ``gather`` hands over the trajectories.

Tolerance: none. Every figure is computed by the same IEEE operations in the
same order (pixel counts are integers, exactly divided; ``np.mean`` /
``np.sum`` on the same float64 arrays; the per-sequence curves added in
sequence order, then divided), so the tests assert ``==`` (NaN equal to NaN).
Without the ``vot`` extra the oracle tests are skipped with the reason; the
report's end-to-end test still runs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ettrack.eval.cli import main as eval_main
from ettrack.eval.datasets import load_dataset
from ettrack.eval.longterm import (
    VOT_EXPERIMENT,
    VOT_RESULTS_DIR,
    VOTS_EXPERIMENT,
    LongtermSequence,
    determine_thresholds,
    frame_counts,
    longterm_trajectory,
    precision_recall,
    quality_auxiliary,
    region_overlaps,
    write_vot_trajectories,
)


def _toolkit():
    try:
        import vot.analysis.longterm
        from vot.dataset import InMemorySequence  # noqa: F401
    except ImportError:
        return None
    import vot

    return vot


VOT = _toolkit()
# the toolkit's numpy divisions by zero (no visible frame; precision and recall both 0) warn; ours are silenced
pytestmark = pytest.mark.filterwarnings("ignore:.* encountered in scalar divide:RuntimeWarning")
needs_vot = pytest.mark.skipif(VOT is None, reason="vot-toolkit not installed (pip install '.[vot]'): no oracle")


# -- the toolkit side ------------------------------------------------------------------------------------------


def _vot_region(row):
    from vot.region import Rectangle, Special

    return Special(0) if not np.isfinite(row).all() else Rectangle(*(float(v) for v in row))


def _vot_sequence(s: LongtermSequence, vots: bool):
    """The toolkit's in-memory sequence of ``s``'s ground truth. VOT-LT (``vots`` False): absent and unknown
    frames ``Special(0)`` (what its reader makes of ``nan`` rows). VOTS: absent frames an empty mask, unknown
    (visible, no box) ``Special(0)``."""
    from vot.dataset import InMemorySequence
    from vot.region import Mask

    class Seq(InMemorySequence):
        def channel(self, channel=None):  # 0.9.0's size/width/height call channel() without a name
            return next(iter(self._channels.values()))

    seq = Seq(s.name, ["color"])
    image = np.zeros((s.size[1], s.size[0]), np.uint8)
    gt = s.lt_groundtruth() if not vots else np.asarray(s.gt, float)
    for i, row in enumerate(gt):
        region = Mask(np.zeros((1, 1), np.uint8)) if vots and s.absent[i] else _vot_region(row)
        seq.append({"color": image}, region)
    return seq


def _vot_trajectory(pred: np.ndarray, confidence: np.ndarray):
    from vot.region import Special
    from vot.tracker.results import Trajectory

    t = Trajectory(len(pred))
    for i, row in enumerate(pred):
        t.set(i, Special(1) if i == 0 else _vot_region(row), {"confidence": float(confidence[i])})
    return t


def _experiment(trajectories: dict):
    from vot.experiment.multirun import UnsupervisedExperiment

    class Exp(UnsupervisedExperiment):
        def __init__(self, trajs):  # no workspace: the analyses only gather trajectories
            self._trajs = trajs

        def gather(self, tracker, sequence, objects=None, pad=False):
            return [self._trajs[sequence.name]]

    return Exp(trajectories)


def _grid(values: list):
    from vot.utilities.data import Grid

    g = Grid(1, len(values))
    for j, v in enumerate(values):
        g[0, j] = v
    return g


def toolkit_scores(seqs: list[LongtermSequence], trajectories: dict | None = None,
                   vots_trajectories: dict | None = None) -> tuple[tuple, tuple]:
    """((precision, recall, F), (NRE, DRE, ADQ)) by the toolkit's analyses, as its processor chains them: the
    VOT-LT ones on each sequence's ``pred``, the VOTS ones on its ``absence_pred`` (or the trajectories given)."""
    from vot.analysis import longterm as lt

    trajs = trajectories or {s.name: _vot_trajectory(s.pred, s.confidence) for s in seqs}
    vots_trajs = vots_trajectories or {s.name: _vot_trajectory(s.absence_pred, s.confidence) for s in seqs}
    exp = _experiment(trajs)
    lt_seqs = [_vot_sequence(s, vots=False) for s in seqs]
    conf = _grid([lt._ConfidenceScores().subcompute(exp, None, q, None) for q in lt_seqs])
    thresholds = lt._Thresholds().compute(exp, [None], lt_seqs, [conf])
    curves = _grid([lt.PrecisionRecallCurves().subcompute(exp, None, q, thresholds) for q in lt_seqs])
    prcurve = lt.PrecisionRecallCurve().compute(exp, [None], lt_seqs, [curves])
    fcurve = lt.FScoreCurve().compute(exp, [None], lt_seqs, [prcurve])
    pr = lt.PrecisionRecall().compute(exp, [None], lt_seqs, [prcurve, fcurve])[0, 0]
    vots_seqs = [_vot_sequence(s, vots=True) for s in seqs]
    quality = _grid([lt.QualityAuxiliary().subcompute(_experiment(vots_trajs), None, q, None) for q in vots_seqs])
    q = lt.AverageQualityAuxiliary().compute(exp, [None], vots_seqs, [quality])[0, 0]
    return tuple(pr), tuple(q)


def same(a, b) -> bool:
    """Equal, NaN equal to NaN, None to None."""
    if a is None or b is None:
        return a is b
    return (math.isnan(a) and math.isnan(b)) or a == b


def ours(seqs: list[LongtermSequence]) -> tuple[tuple, tuple]:
    p = precision_recall(seqs)
    q = quality_auxiliary(seqs)
    return ((p["precision"], p["recall"], p["f_score"]),
            (q["non_reported_error"], q["drift_rate_error"], q["absence_quality"]))


def assert_same(seqs, trajectories=None, vots_trajectories=None) -> None:
    want = toolkit_scores(seqs, trajectories, vots_trajectories)
    got = ours(seqs)
    for w, g in zip(want, got, strict=True):
        assert all(same(float(x) if x is not None else None, y) for x, y in zip(w, g, strict=True)), (want, got)


# -- random sequences with absent stretches ------------------------------------------------------------------


def random_sequence(rng: np.random.Generator, name: str) -> LongtermSequence:
    """A clip with absent stretches (some longer than 10 frames), unknown frames, boxes on and off the target,
    half-pixel coordinates (rounding ties, and values just above a tie that float32, as the toolkit stores
    regions, turns into one), 1-pixel and empty boxes, boxes across the frame's border, no prediction on some
    frames, tied confidences; half of them with a VOTS trajectory of their own (more empty predictions)."""
    w, h = int(rng.integers(6, 50)), int(rng.integers(6, 50))
    n = int(rng.integers(2, 45))
    gt = np.stack([rng.integers(-8, w + 4, n) + rng.choice([0, 0.25, 0.5], n),
                   rng.integers(-8, h + 4, n) + rng.choice([0, 0.5, 0.75], n),
                   rng.integers(0, 20, n) + rng.choice([0, 0.5], n),
                   rng.integers(0, 20, n) + rng.choice([0, 0.5], n)], axis=1).astype(float)
    absent = np.zeros(n, bool)
    for _ in range(int(rng.integers(0, 3))):
        a = int(rng.integers(0, n))
        absent[a:a + int(rng.integers(1, 25))] = True
    gt[rng.random(n) < 0.1] = np.nan  # visible, no box (unknown): or absent, where the flag wins
    pred = gt + rng.integers(-3, 4, (n, 4)) + rng.choice([0, 0.5, 0.5 + 1e-9], (n, 4))
    pred[np.isnan(pred)] = 5.0
    wild = rng.random(n) < 0.2
    pred[wild] = rng.integers(-5, max(w, h), (int(wild.sum()), 4))
    pred[rng.random(n) < 0.2] = np.nan  # no prediction
    pred[0] = np.nan  # the initialisation frame
    conf = rng.choice(np.concatenate([[0.0, 1.0, 0.5], rng.random(4)]), n)
    conf[0] = 0.0
    vots = None  # one trajectory for both, or (as ettrack writes them) VOTS's with more frames reported absent
    if rng.random() < 0.5:
        vots = pred.copy()
        vots[rng.random(n) < 0.3] = np.nan
    return LongtermSequence(name, pred, conf, gt, absent, (w, h), vots)


@needs_vot
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 4))
def test_random_sequences_equal_the_toolkit(seed: int, count: int) -> None:
    rng = np.random.default_rng(seed)
    seqs = [random_sequence(rng, f"s{i}") for i in range(count)]
    assert_same(seqs)


@needs_vot
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_region_overlaps_equal_the_toolkit(seed: int) -> None:
    """Frame by frame, ``calculate_overlaps`` bounded by the frame: small frames and boxes make its degenerate
    cases (both empty: 1; one-pixel-wide joint bounds; bounds off the frame: 0) common."""
    from vot.region import calculate_overlaps

    s = random_sequence(np.random.default_rng(seed), "s")
    gt = s.lt_groundtruth()
    want = calculate_overlaps([_vot_region(r) for r in s.pred], [_vot_region(r) for r in gt], s.size)
    assert region_overlaps(s.pred, gt, s.size).tolist() == want


@needs_vot
def test_thresholds_equal_the_toolkit() -> None:
    from vot.analysis.longterm import determine_thresholds as vot_thresholds

    rng = np.random.default_rng(3)
    for n in (0, 5, 98, 99, 1000):
        scores = [float(v) for v in rng.choice(rng.random(max(n // 3, 1)), n)] + [math.nan]
        assert determine_thresholds(scores) == vot_thresholds(scores, 100)


# -- hand-worked cases: the toolkit's conventions, stated -----------------------------------------------------


def test_hand_worked_conventions() -> None:
    """One 5-frame clip in a 100x100 frame: frame 0 initialisation (no prediction, confidence 0), frame 1 on
    target (IoU 1), frame 2 half on (IoU 1/3), frames 3-4 absent, frame 3 reported absent (empty), frame 4 a box.

    Thresholds (5 scores <= 98: all of them, +-inf): inf, .9, .8, .7, .6, 0, -inf. At .8 frames 1, 3 count:
    precision (1 + 1) / 2 (the empty prediction on the absent frame overlaps 1), recall 2 / 3 visible frames
    (the absent frame's credit is in the sum): F = 0.8, the best."""
    gt = np.array([[10, 10, 20, 20], [10, 10, 20, 20], [10, 10, 20, 20], [0, 0, 0, 0], [0, 0, 0, 0]], float)
    pred = np.array([[np.nan] * 4, [10, 10, 20, 20], [20, 10, 20, 20], [np.nan] * 4, [50, 50, 10, 10]])
    seq = LongtermSequence("hand", pred, np.array([0.0, 0.9, 0.6, 0.8, 0.7]), gt,
                           np.array([0, 0, 0, 1, 1], bool), (100, 100))
    assert region_overlaps(pred, seq.lt_groundtruth(), (100, 100)).tolist() == [0.0, 1.0, 1 / 3, 1.0, 0.0]
    p = precision_recall([seq])
    assert p["thresholds"] == [math.inf, 0.9, 0.8, 0.7, 0.6, 0.0, -math.inf]
    assert (p["precision"], p["recall"], p["threshold"]) == (1.0, 2 / 3, 0.8)
    assert p["f_score"] == pytest.approx(0.8, rel=1e-15)  # 2 * (2/3) * 1 / (5/3), two roundings
    # frame_counts: T 2 (frames 1, 2), F 0, M 1 (frame 0), H 1 (frame 4), N 1 (frame 3); 2 absent: no ADQ
    assert frame_counts(seq) == (2, 0, 1, 1, 1)
    q = quality_auxiliary([seq])
    assert (q["non_reported_error"], q["drift_rate_error"], q["absence_quality"]) == (1 / 3, 0.0, None)
    assert quality_auxiliary([seq], absence_threshold=1)["absence_quality"] == 0.5


def test_longterm_trajectory_two_conventions() -> None:
    """VOT-LT: a box every frame but the initialisation, lost ones too; VOTS: empty where lost; one confidence."""
    boxes = np.array([[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [1, 1, 1, 1]], float)
    t = longterm_trajectory(boxes, np.array([np.nan, 0.7, 1.3, -0.1]), ["tracking", "lost", "uncertain", "lost"])
    assert np.isnan(t.vot_lt[0]).all() and t.vot_lt[1:].tolist() == boxes[1:].tolist()
    assert np.isnan(t.vots[[0, 1, 3]]).all() and t.vots[2].tolist() == boxes[2].tolist()
    assert t.lost.tolist() == [False, True, False, True]
    assert t.confidence.tolist() == [0.0, 0.7, 1.0, 0.0]  # as ettrack-vot sends them: clipped to [0, 1]
    seq = t.sequence("s", boxes, np.zeros(4, bool), (20, 20))
    assert seq.pred is t.vot_lt and seq.absence_pred is t.vots
    with pytest.raises(ValueError, match="3 statuses"):
        longterm_trajectory(boxes, np.zeros(4), ["tracking"] * 3)


def test_lost_boxes_keep_vot_lt_recall_at_most_one() -> None:
    """The convention's point, by hand: a target absent on 3 of 5 frames, reported lost there. As VOT-LT reads
    it (boxes, low confidence) the best F is at 0.9: frame 1 alone, precision 1, recall 1 of the 2 visible frames
    (frame 0, the initialisation, is an empty prediction: overlap 0); had the lost frames been empty predictions,
    the toolkit's rule (two empty regions overlap 1) would count them in the sum: recall (1 + 3) / 2 at 0.1."""
    gt = np.array([[10, 10, 20, 20], [10, 10, 20, 20], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], float)
    boxes = np.array([[10, 10, 20, 20], [10, 10, 20, 20], [40, 40, 20, 20], [40, 40, 20, 20], [40, 40, 20, 20]])
    t = longterm_trajectory(boxes, np.array([np.nan, 0.9, 0.1, 0.1, 0.1]), ["tracking"] * 2 + ["lost"] * 3)
    absent = np.array([0, 0, 1, 1, 1], bool)
    p = precision_recall([t.sequence("s", gt, absent, (100, 100))])
    assert (p["precision"], p["recall"], p["threshold"]) == (1.0, 0.5, 0.9) and p["f_score"] == 2 / 3
    assert max(p["recall_curve"]) <= 1
    emptied = precision_recall([LongtermSequence("s", t.vots, t.confidence, gt, absent, (100, 100))])
    assert (emptied["recall"], emptied["threshold"]) == (2.0, 0.1)  # the toolkit's issue 122, which VOT-LT avoids


@needs_vot
def test_written_files_read_back_by_the_toolkit(tmp_path: Path) -> None:
    """``write_vot_trajectories``'s files (VOT-LT's under ``longterm/``, VOTS's under ``baseline/``), read by the
    toolkit's ``Trajectory.read``, score as the arrays do."""
    from vot.region import Special
    from vot.tracker.results import Results, Trajectory
    from vot.workspace.storage import LocalStorage

    seqs = [random_sequence(np.random.default_rng(11 + i), f"seq{i}") for i in range(4)]
    assert any(s.vots_pred is not None for s in seqs) and any(s.vots_pred is None for s in seqs)
    trajs, vots_trajs = {}, {}
    for s in seqs:
        write_vot_trajectories(tmp_path, "ettrack", s)
        for exp, into in ((VOT_EXPERIMENT, trajs), (VOTS_EXPERIMENT, vots_trajs)):
            t = Trajectory.read(Results(LocalStorage(str(tmp_path / "ettrack" / exp / s.name))), f"{s.name}_001")
            assert isinstance(t.region(0), Special) and t.region(0).code == 1
            assert "confidence" not in t.properties(0)  # empty line: none reported, read as 0
            into[s.name] = t
    assert_same(seqs, trajs, vots_trajs)


# -- the report, through the CLI, on tracked clips with absent frames ---------------------------------------


@pytest.fixture(scope="module")
def absence_clips(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One generated re-entry clip (LaSOT layout, out_of_view flags): 60 frames of 120x160, the target out on
    frames 20-50 (31 absent: VOTS scores absence detection), back for the last 9 (a stretch to re-acquire)."""
    from ettrack.train.synthetic import write_reentry_clip

    root = tmp_path_factory.mktemp("lt_reentry")
    _, absent = write_reentry_clip(root / "reentry_01002", 1002, frames=60, size=(120, 160))
    assert absent.sum() > 10 and not absent[-1], "the design needs > 10 absent frames, then the target back"
    return root


def test_report_long_term_scores_end_to_end(demo_export: Path, absence_clips: Path, tmp_path: Path) -> None:
    """Tracked with the demo weights: summary.json's long-term scores are :mod:`longterm`'s on the written
    results, the vot_results files hold them, and (with the toolkit) its analyses on those files agree."""
    res = tmp_path / "res"
    r = CliRunner().invoke(eval_main, ["--no-progress", "--onnx", str(demo_export), "--dataset", str(absence_clips),
                                       "--format", "lasot", "--results", str(res), "--vot-results"])
    assert r.exit_code == 0, r.output
    assert "Traceback" not in r.output
    lt = json.loads((res / "summary.json").read_text())["trackers"]["ettrack"]["longterm"]
    md = (res / "summary.md").read_text()
    assert "## Long-term scores" in md and "| ettrack | " in md.split("## Long-term scores")[1]
    # 31 of 60 frames absent, lost on most: VOT-LT's trajectory keeps boxes there, so the toolkit's issue 122 (an
    # empty prediction on an absent frame credited in recall's sum) cannot lift recall past 1
    assert 0 <= lt["vot_lt"]["recall"] <= 1 and "Recall above 1" not in md
    assert lt["vots"]["absence_quality"] > 0  # VOTS's trajectory: empty where lost, so absent frames are noticed

    # the same figures from the result files: boxes, scores, statuses replayed by the recorded rule
    from ettrack.eval.evaluate import ResultLayout
    from ettrack.runtime.status import status_sequence

    layout = ResultLayout(res, "ettrack")
    rule = layout.read_rule()
    seqs = []
    for q in load_dataset(absence_clips, "lasot").sequences:
        boxes, _ = layout.read(q.name)
        scores = layout.read_scores(q.name)
        t = longterm_trajectory(boxes, scores, status_sequence(scores, rule.status))
        seqs.append(t.sequence(q.name, q.ground_truth, ~q.visible, (160, 120)))
    p, qa = precision_recall(seqs), quality_auxiliary(seqs)
    assert (lt["vot_lt"]["precision"], lt["vot_lt"]["recall"], lt["vot_lt"]["f_score"]) == (
        p["precision"], p["recall"], p["f_score"])
    assert lt["vots"] == qa and qa["adq_sequences"] == 1  # absent for more than 10 frames
    reacquire = json.loads((res / "summary.json").read_text())["trackers"]["ettrack"]["reacquire"]
    assert lt["frames_to_reacquire"]["stretches"] == reacquire["stretches"] == 1  # .reacquire's, the same figures
    assert lt["frames_to_reacquire"]["frames"] == reacquire["frames"]

    # the toolkit's layout: RESULTS/vot_results/<tracker>/{longterm,baseline}/<seq>/<seq>_001.txt, a line per frame:
    # VOT-LT's a box on every frame but the first, VOTS's "0" (no prediction) on the lost ones
    root = res / VOT_RESULTS_DIR / "ettrack"
    for s in seqs:
        lines = (root / VOT_EXPERIMENT / s.name / f"{s.name}_001.txt").read_text().splitlines()
        assert len(lines) == 60 and lines[0] == "1" and "0" not in lines[1:]
        vots = (root / VOTS_EXPERIMENT / s.name / f"{s.name}_001.txt").read_text().splitlines()
        assert len(vots) == 60 and vots[0] == "1"
        assert [ln == "0" for ln in vots[1:]] == np.isnan(s.vots_pred[1:, 0]).tolist() and "0" in vots
    if VOT is not None:
        from vot.tracker.results import Results, Trajectory
        from vot.workspace.storage import LocalStorage

        def read(exp):
            return {s.name: Trajectory.read(Results(LocalStorage(str(root / exp / s.name))), f"{s.name}_001")
                    for s in seqs}

        assert_same(seqs, read(VOT_EXPERIMENT), read(VOTS_EXPERIMENT))


def test_vot_results_name_clash_is_refused(absence_clips: Path, tmp_path: Path) -> None:
    r = CliRunner().invoke(eval_main, ["--no-progress", "--results-only", "--dataset", str(absence_clips),
                                       "--format", "lasot", "--results", str(tmp_path), "--vot-results",
                                       "--name", VOT_RESULTS_DIR])
    assert r.exit_code == 2, r.output
    assert "--vot-results writes" in r.stderr and "Traceback" not in r.output
