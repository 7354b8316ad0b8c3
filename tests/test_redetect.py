"""Re-detection of a lost target, the status quantity and its thresholds, and the re-entry clips.

The pure functions (tiles, scan order, candidates, peak measures) are checked
on constructed inputs with exact answers; the tracker with ``redetect=`` runs
on the shipped demo weights (``demo_export``), the bundled clip and one short
generated re-entry clip.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from ettrack.common.errors import ModelFileError
from ettrack.common.params import STATUS_QUANTITIES, RedetectParams, StatusParams, TrackerParams
from ettrack.eval import reacquire as rq
from ettrack.runtime import redetect as rd
from ettrack.runtime import track_math as tm
from ettrack.runtime.results import redetect_record
from ettrack.runtime.status import LOST, TRACKING
from ettrack.runtime.tracker import MultiTracker, Tracker

from .conftest import export_copy

# ----------------------------------------------------------------------------- pure functions


@pytest.mark.parametrize("wh,side", [((480, 360), 242.0), ((1920, 1080), 100.0), ((50, 40), 300.0), ((481, 7), 2.0)])
def test_tiles_cover_the_frame(wh, side):
    """Every point of the frame lies within side/4 (each axis) of a tile centre: n = ceil(W / (side/2)) evenly
    spaced centres are W/n <= side/2 apart, so no point is farther than half that from one."""
    c = rd.tile_centers(wh, side)
    nx, ny = max(1, math.ceil(wh[0] / (side / 2))), max(1, math.ceil(wh[1] / (side / 2)))
    assert c.shape == (nx * ny, 2)
    xs, ys = np.linspace(0, wh[0], 97), np.linspace(0, wh[1], 89)
    assert np.abs(xs[:, None] - np.unique(c[:, 0])[None, :]).min(axis=1).max() <= side / 4 + 1e-9 or nx == 1
    assert np.abs(ys[:, None] - np.unique(c[:, 1])[None, :]).min(axis=1).max() <= side / 4 + 1e-9 or ny == 1
    assert ((c >= 0) & (c <= np.array(wh))).all()


@pytest.mark.parametrize("n,budget", [(12, 1), (12, 5), (3, 8), (1, 1)])
def test_scan_order_sweeps_every_tile_in_ceil_n_over_budget_frames(n, budget):
    cursor, seen = 0, []
    for _ in range(math.ceil(n / budget)):
        idx, cursor = rd.scan_order(n, budget, cursor)
        assert len(idx) == min(n, budget) and len(set(idx.tolist())) == len(idx)
        seen += idx.tolist()
    assert set(seen) == set(range(n))


def test_best_candidate_takes_the_highest_finite_value():
    centers = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert rd.best_candidate(np.array([0.1, np.nan, 0.5]), centers) == rd.Candidate(2, 0.5, (5.0, 6.0))
    assert rd.best_candidate(np.array([2.0, 2.0, -np.inf]), centers).index == 0  # ties: the first
    assert rd.best_candidate(np.array([np.nan, np.nan, np.nan]), centers) is None


def test_peak_measures_on_a_constructed_map():
    """A +-1 checkerboard (mean 0, std 1 outside any 5x5 block... up to the block's own cells) with one peak of 7.

    The sidelobe leaves out the 5x5 block around the peak: 256 - 25 = 231 cells of +-1, 116 of one sign and
    115 of the other, so its mean is +-1/231 and its std sqrt(1 - 1/231^2); the PSR follows exactly.
    """
    s = 16
    m = np.where((np.add.outer(np.arange(s), np.arange(s)) % 2) == 0, 1.0, -1.0)
    m[8, 8] = 7.0
    out = rd.peak_measures(m[None])
    side = np.delete(m.ravel(), [r * s + c for r in range(6, 11) for c in range(6, 11)])
    assert out["max_logit"][0] == 7.0 and out["logit"][0] == 7.0
    assert out["score"][0] == tm.sigmoid(np.array(7.0))
    assert out["margin"][0] == pytest.approx(7.0 - m.mean(), abs=1e-12)
    assert out["psr"][0] == pytest.approx((7.0 - side.mean()) / side.std(), abs=1e-12)
    assert set(rd.peak_measures(m[None], m[None] / 10)) == set(STATUS_QUANTITIES)
    # the chosen cell, not the map's maximum, gives score and logit
    chosen = rd.peak_measures(m[None], idx=np.array([0]))
    assert chosen["logit"][0] == 1.0 and chosen["max_logit"][0] == 7.0


def test_penalised_map_picks_the_tracker_cell():
    """Its argmax is track_step's chosen cell, on random maps (the same operations in the same order)."""
    rng = np.random.default_rng(0)
    p = TrackerParams()
    s = p.score_size(256)
    window, grid = tm.hann_window(s), tm.score_grid(s, 256, p.stride)
    for _ in range(20):
        cls_ = rng.normal(0, 3, (2, 1, s, s))
        reg = rng.uniform(5, 80, (2, 4, s, s))
        center, size = rng.uniform(100, 300, (2, 2)), rng.uniform(20, 90, (2, 2))
        scale, _ = tm.search_geometry(size, p, 256)
        step = tm.track_step(cls_, reg, center, size, scale, window, grid, 256, (640, 480), p)
        ps = rd.penalised_map(cls_, reg, size, scale, window, grid, p)
        r, c = np.unravel_index(np.argmax(ps.reshape(2, -1), axis=1), (s, s))
        assert (np.stack([r, c], 1) == step.peak_rc).all()


def test_peak_center_reads_the_box_at_the_largest_logit():
    """A crop centred on (100, 50) at scale 0.5 whose peak cell regresses a box centred 32 crop px right of the
    crop's centre puts the target 64 frame px right of it."""
    p = TrackerParams()
    s = p.score_size(256)
    grid = tm.score_grid(s, 256, p.stride)
    cls_ = np.zeros((1, 1, s, s))
    cls_[0, 0, 8, 10] = 5.0  # cell (8, 10): grid x = (10 - 8) * 16 + 128 = 160, y = 128
    reg = np.full((1, 4, s, s), 10.0)  # a box centred on its cell
    c = rd.peak_center(cls_, reg, np.array([[100.0, 50.0]]), np.array([0.5]), grid, 256)
    assert c.tolist() == [[100.0 + (160 - 128) / 0.5, 50.0]]


def test_prior_order_puts_where_the_target_left_and_the_borders_first():
    """On a 7 x 5 grid, anchor at the middle tile: the middle tile and the border ring come before the tiles
    between them (the frame's inner ring, far from both); a permutation, by non-decreasing priority."""
    wh = (700, 500)
    tiles = rd.tile_centers(wh, 200.0)  # 7 x 5 tiles, 100 px apart, centres 50 .. 650 / 50 .. 450
    anchor = (350.0, 250.0)
    out = rd.prior_order(tiles, anchor, wh)
    assert sorted(map(tuple, out.tolist())) == sorted(map(tuple, tiles.tolist()))
    pri = np.minimum(np.hypot(out[:, 0] - 350, out[:, 1] - 250),
                     np.minimum.reduce([out[:, 0], 700 - out[:, 0], out[:, 1], 500 - out[:, 1]]))
    assert (np.diff(pri) >= 0).all()
    assert out[0].tolist() == [350.0, 250.0]  # distance 0: where it left
    first = {tuple(t) for t in out[:1 + 20].tolist()}  # the anchor, then the 20 border tiles (distance 50)
    ring = {tuple(t) for t in tiles.tolist() if min(t[0], 700 - t[0], t[1], 500 - t[1]) == 50}
    assert len(ring) == 20 and ring <= first


def test_crops_in_time_fits_the_cost():
    """(cost - 1) tracked frames' time of scan crops: 4x with equal crop and frame times is 3 crops."""
    assert rd.crops_in_time(4.0, 0.04, 0.04, 100) == 3
    assert rd.crops_in_time(4.0, 0.04, 0.02, 100) == 6
    assert rd.crops_in_time(4.0, 0.04, 0.02, 5) == 5  # a whole sweep at most
    assert rd.crops_in_time(1.5, 0.04, 0.04, 100) == 1  # at least one: the scan must move on
    assert rd.crops_in_time(4.0, 0.04, 0.0, 100) == 1  # no scan measured yet


def test_redetect_params_fields():
    assert RedetectParams().legacy and not RedetectParams(None).legacy
    assert not RedetectParams(scales=(1.0, 1.6)).legacy and not RedetectParams(patience=1).legacy
    assert RedetectParams(scales=[1, 2]).scales == (1.0, 2.0)  # JSON lists back as tuples
    assert RedetectParams(**RedetectParams(None, scales=(1.0, 1.6), far=1.5).to_dict()) == \
        RedetectParams(None, scales=(1.0, 1.6), far=1.5)
    for kw, said in [({"cost": 1.0}, "cost"), ({"scales": ()}, "scales"), ({"confirm_scales": (0.0,)}, "confirm"),
                     ({"order": "spiral"}, "order"), ({"confirm": 0}, "confirm"), ({"patience": -1}, "patience"),
                     ({"far": 0.0}, "far"), ({"far_confirm": 1.5}, "far_confirm"), ({"budget": 0}, "budget")]:
        with pytest.raises(ValueError, match=said):
            RedetectParams(**kw)


# ----------------------------------------------------------------------------- parameters


def test_status_params_quantity_and_bounds():
    assert StatusParams(-2.0, 1.5, 3, "logit").quantity == "logit"  # logits are unbounded
    with pytest.raises(ValueError, match="lost_below <= track_above"):
        StatusParams(2.0, 1.0, 3, "logit")
    with pytest.raises(ValueError, match="0 <= lost_below <= track_above <= 1"):
        StatusParams(0.5, 1.5, 3, "score")
    with pytest.raises(ValueError, match="not one of"):
        StatusParams(quantity="apce")
    with pytest.raises(ValueError, match="lost_below"):
        StatusParams(float("nan"), 1.0, 3, "psr")
    p = StatusParams(1.0, 2.0, 2, "margin")
    assert StatusParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="unknown status parameter 'foo'"):
        StatusParams.from_dict({"foo": 1})
    with pytest.raises(ValueError, match="budget"):
        RedetectParams(0)


def test_the_export_records_its_status_thresholds(demo_export, tmp_path):
    """A manifest's "status" becomes the tracker's thresholds; none: the defaults; an invalid one: one message."""
    from ettrack.model import DEMO_STATUS

    assert Tracker.from_export(demo_export).status_params == DEMO_STATUS  # the demo weights' own
    own = export_copy(demo_export, tmp_path / "own")
    raw = json.loads((own / "manifest.json").read_text())
    raw["status"] = {"lost_below": 1.0, "track_above": 2.0, "frames": 2, "quantity": "margin"}
    (own / "manifest.json").write_text(json.dumps(raw))
    assert Tracker.from_export(own).status_params == StatusParams(1.0, 2.0, 2, "margin")
    assert MultiTracker.from_export(own, status=StatusParams()).status_params == StatusParams()  # given wins
    raw["status"] = {"lost_below": 3.0, "track_above": 2.0}
    (own / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ModelFileError, match="invalid status thresholds"):
        Tracker.from_export(own)


@pytest.mark.parametrize("bad, said", [
    ({"frames": True}, "frames must be a whole number >= 1, got True"),  # not 1: bool is no count
    ({"frames": 1.5}, "frames must be a whole number >= 1, got 1.5"),
    ({"lost_below": "0.2"}, "lost_below must be a number, got '0.2'"),
    ({"track_above": False}, "track_above must be a number, got False"),
])
def test_a_status_record_of_the_wrong_type_is_the_loaders_error(demo_export, tmp_path, bad, said):
    """A manifest's "status" is taken as written, never coerced: the loader's one ModelFileError names the value."""
    own = export_copy(demo_export, tmp_path / "own")
    raw = json.loads((own / "manifest.json").read_text())
    raw["status"] = {**raw["status"], **bad}
    (own / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ModelFileError) as info:
        Tracker.from_export(own)
    assert str(info.value) == f"the export's manifest records invalid status thresholds: status {said}"


# ----------------------------------------------------------------------------- the tracker


def _frames(clip):
    return [cv2.imread(str(p)) for p in sorted((clip / "img").glob("*.jpg"))]


def _box(clip, name="groundtruth_rect.txt"):
    return [float(v) for v in (clip / name).read_text().splitlines()[0].split(",")]


def _track(tracker, frames, box):
    tracker.init(frames[0], box)
    return [tracker.update(f) for f in frames[1:]]


def test_redetect_leaves_the_boxes_alone_until_it_reacquires(demo_export, bundled_clip):
    """Bit-identical boxes, scores and statuses to the tracker without redetect on the bundled clip; with
    thresholds that make the target lost, identical up to the first re-acquisition, every lost frame searching
    ``budget`` tiles (or one crop on a candidate), and every re-acquisition after ``frames`` updates at or above
    track_above (the status rule's own hysteresis)."""
    frames, box = _frames(bundled_clip), _box(bundled_clip)
    plain = _track(Tracker.from_export(demo_export), frames, box)
    again = _track(Tracker.from_export(demo_export, redetect=True), frames, box)
    assert [(r.box, r.score, r.status, r.confidence) for r in plain] == \
        [(r.box, r.score, r.status, r.confidence) for r in again]
    assert not any(r.searched or r.reacquired for r in again)

    strict = StatusParams(0.99995, 0.99998, 2, "score")  # above most of this clip's scores: it gets lost
    budget = 3
    base = _track(Tracker.from_export(demo_export, status=strict), frames, box)
    tracker = Tracker.from_export(demo_export, status=strict, redetect=RedetectParams(budget))
    red = _track(tracker, frames, box)
    assert tracker.last_result == red[-1] and tracker.redetect_params == RedetectParams(budget)
    assert any(r.status == LOST for r in base)
    first = next((i for i, r in enumerate(red) if r.reacquired), len(red))
    assert [r.box for r in base[:first]] == [r.box for r in red[:first]]
    statuses = [TRACKING] + [r.status for r in red]
    for i, r in enumerate(red):
        assert bool(r.searched) == (statuses[i] == LOST)  # searches on the frames after a lost one
        if r.searched:
            assert len(r.searched) in (1, budget)
        if r.reacquired:
            assert r.status == TRACKING and statuses[i] == LOST
            assert all(x.confidence >= strict.track_above for x in red[i - strict.frames + 1: i + 1])
    rec = redetect_record(red[0:1])
    assert rec == {"reacquired": [red[0].reacquired], "searched": [[list(b) for b in red[0].searched]]}


#: The 2026-12-18 search (docs/redetect.md, issue 25): tiles at two scales nearest first to where the target left
#: and the borders, a candidate confirmed at three scales over 3 updates, surviving 2 low ones. Budget 2 here
#: (crops, not time) so that the test is deterministic.
SEARCH = RedetectParams(2, scales=(1.0, 1.6), order="prior", confirm_scales=(0.8, 1.0, 1.25), confirm=3, patience=2)


def test_multiscale_search_leaves_the_boxes_alone_and_confirms_over_updates(demo_export, bundled_clip):
    """Bit-identical to the tracker without redetect while tracked; made lost, each search frame takes
    ``budget`` tiles (two sides, alternating) or one crop per confirm scale on a candidate, an unconfirmed
    candidate stays ``lost`` (the status reads it held below track_above), and a re-acquisition comes only
    after ``confirm`` candidate updates at or above track_above."""
    frames, box = _frames(bundled_clip), _box(bundled_clip)
    plain = _track(Tracker.from_export(demo_export), frames, box)
    again = _track(Tracker.from_export(demo_export, redetect=SEARCH), frames, box)
    assert [(r.box, r.score, r.status, r.confidence) for r in plain] == \
        [(r.box, r.score, r.status, r.confidence) for r in again]

    strict = StatusParams(0.99995, 0.99998, 2, "score")
    base = _track(Tracker.from_export(demo_export, status=strict), frames, box)
    red = _track(Tracker.from_export(demo_export, status=strict, redetect=SEARCH), frames, box)
    first = next((i for i, r in enumerate(red) if r.reacquired), len(red))
    assert [r.box for r in base[:first]] == [r.box for r in red[:first]]
    statuses = [TRACKING] + [r.status for r in red]
    highs = 0
    for i, r in enumerate(red):
        assert bool(r.searched) == (statuses[i] == LOST)
        on_candidate = len(r.searched) == 3 and len({b[2] for b in r.searched}) == 3 and \
            len({(round(b[0] + b[2] / 2, 6), round(b[1] + b[3] / 2, 6)) for b in r.searched}) == 1
        if r.searched and not on_candidate:
            assert len(r.searched) == 2 and len({b[2] for b in r.searched}) == 2  # one tile of each side
            highs = int(r.confidence >= strict.track_above)  # a candidate found here counts its first high
        if on_candidate:
            highs += r.confidence >= strict.track_above
            assert r.status == (TRACKING if r.reacquired else LOST)
        if r.reacquired:
            assert on_candidate and highs >= SEARCH.confirm and statuses[i] == LOST


def test_time_budget_searches_at_least_one_tile(demo_export, bundled_clip):
    """``budget=None``: the crops per lost frame follow the measured times, between 1 and a whole sweep."""
    frames, box = _frames(bundled_clip)[:10], _box(bundled_clip)
    strict = StatusParams(1.0, 1.0, 1, "score")  # lost from the first update, no candidate (a sigmoid < 1)
    red = _track(Tracker.from_export(demo_export, status=strict, redetect=RedetectParams(None, cost=4.0)),
                 frames, box)
    h, w = frames[0].shape[:2]
    assert all(1 <= len(r.searched) <= len(rd.tile_centers((w, h), r.searched[0][2])) for r in red[1:])


def test_multitracker_searches_for_each_lost_target(demo_export, bundled_clip):
    """Two targets, made lost by strict thresholds: each lost one searches its own tiles in the shared batch."""
    frames, box = _frames(bundled_clip)[:12], _box(bundled_clip)
    other = [box[0] + 5, box[1] + 5, box[2], box[3]]
    strict = StatusParams(0.99995, 0.99998, 1, "score")
    mt = MultiTracker.from_export(demo_export, status=strict, redetect=RedetectParams(2))
    mt.init(frames[0], [box, other])
    prev = [TRACKING, TRACKING]
    for f in frames[1:]:
        out = mt.update(f)
        for r, st in zip(out, prev, strict=True):
            assert bool(r.searched) == (st == LOST)
        prev = [r.status for r in out]


def test_reentry_clips_are_deterministic_and_labelled(tmp_path):
    from ettrack.train.synthetic import write_reentry_clip

    gt, absent = write_reentry_clip(tmp_path / "a", 6000, frames=90, size=(180, 240))
    gt2, absent2 = write_reentry_clip(tmp_path / "b", 6000, frames=90, size=(180, 240))
    assert (gt == gt2).all() and (absent == absent2).all()
    assert [p.read_bytes() for p in sorted((tmp_path / "a" / "img").iterdir())] == \
        [p.read_bytes() for p in sorted((tmp_path / "b" / "img").iterdir())]
    gone = np.flatnonzero(absent)
    assert 15 <= len(gone) and (np.diff(gone) == 1).all()  # one stretch out of the frame
    assert (gt[gone] == 0).all() and (gt[~absent][:, 2:] > 0).all()
    before, after = gt[gone[0] - 1], gt[gone[-1] + 1]
    # it comes back across the opposite side: the frame's other end
    cb, ca = before[:2] + before[2:] / 2, after[:2] + after[2:] / 2
    assert np.abs(cb - ca).max() > 0.5 * min(180, 240)
    flags = (tmp_path / "a" / "out_of_view.txt").read_text().strip().split(",")
    assert [f == "1" for f in flags] == absent.tolist()


# ----------------------------------------------------------------------------- re-acquisition figures


def test_reacquire_figures_on_a_constructed_clip():
    """10 frames of a 100x100 frame: absent 3-4, crossing the border on 5, fully back on 6; on target from 8."""
    gt = np.array([[10, 10, 20, 20]] * 3 + [[0, 0, 0, 0]] * 2 + [[0, 40, 8, 20]] + [[30, 40, 20, 20]] * 4, float)
    absent = np.array([0, 0, 0, 1, 1, 0, 0, 0, 0, 0], bool)
    ious = np.array([1, 1, 0.9, np.nan, np.nan, 0, 0.1, 0.2, 0.8, 0.9])
    statuses = ["tracking", "tracking", "uncertain", "lost", "lost", "lost", "lost", "tracking", "lost", "tracking"]
    reacq = np.array([0, 0, 0, 0, 0, 0, 0, 1, 0, 1], bool)
    boxes = gt.copy()
    boxes[7] = [60, 70, 20, 20]  # centre (70, 80): outside the target's box (30..50, 40..60), a distractor
    boxes[9] = [25, 35, 20, 20]  # centre (35, 45): inside
    assert rq.absence_stretches(absent) == [(3, 4)]
    assert rq.fully_back(gt, 4, (100, 100)) == 6
    assert rq.frames_to_reacquire(ious, gt, absent, (100, 100)) == [2.0]  # frame 8 is IoU 0.8, 2 after frame 6
    assert rq.frames_to_reacquire(np.zeros(10), gt, absent, (100, 100)) == [math.inf]
    assert rq.false_reacquisitions(reacq, boxes, gt, absent) == 1  # frame 7 is a distractor, 9 is right
    assert rq.false_reacquisitions(np.eye(10, dtype=bool)[3], boxes, gt, absent) == 1  # absent: false
    assert rq.loss_onsets(statuses) == 2
    c = rq.reacquire_counts(boxes, ious, gt, absent, statuses, reacq, (100, 100))
    assert (c.reacquisitions, c.false_reacquisitions, c.losses, c.absent_frames, c.lost_on_absent) == (2, 1, 2, 2, 2)
    total = c + rq.reacquire_counts(boxes, ious, gt, absent, statuses, None, (100, 100))
    assert total.reacquire_frames == [2.0, 2.0] and total.false_share == 0.25 and total.lost_share == 1.0
    assert rq.absence_stretches(np.ones(3, bool)) == [(0, 2)] and rq.absence_stretches(np.zeros(3, bool)) == []
