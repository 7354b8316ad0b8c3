"""Absence: the generated absence clips, the eval's lost-vs-absent figures, and the status on a clip the target leaves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ettrack.eval.datasets import load_dataset
from ettrack.eval.metrics import LostCounts, lost_vs_absent
from ettrack.runtime.status import status_sequence
from ettrack.train.synthetic import write_absence_clip, write_clip

T, U, L = "tracking", "uncertain", "lost"
LEAVE_SEED = 2002  # a generated "leave" clip the demo tracker follows until the target leaves and after it returns


# ----------------------------------------------------------------------------- metric, hand-computed


def test_lost_vs_absent_hand_computed():
    statuses = [T, L, L, U, T, L, T, U, L, T]
    absent = [0, 1, 0, 1, 1, 1, 0, 0, 1, 0]
    # frames 1..9: lost&absent = 1,5,8 -> 3; lost&present = 2 -> 1; not lost&absent = 3,4 -> 2; rest 3
    p, r, c = lost_vs_absent(statuses, absent)
    assert c == LostCounts(tp=3, fp=1, fn=2, tn=3)
    assert c.n == 9
    assert p == 3 / 4  # tp / (tp + fp): the same IEEE division, exact
    assert r == 3 / 5


def test_lost_vs_absent_counts_frame_zero_when_asked():
    p, r, c = lost_vs_absent([L, T], [True, True], skip_first=False)
    assert (c.tp, c.fn) == (1, 1) and p == 1.0 and r == 0.5
    _, _, c0 = lost_vs_absent([L, T], [True, True])
    assert c0 == LostCounts(fn=1)


def test_lost_vs_absent_accepts_a_lost_mask():
    p, r, c = lost_vs_absent(np.array([False, True, True, False]), np.array([False, True, False, False]))
    assert c == LostCounts(tp=1, fp=1, fn=0, tn=1) and p == 0.5 and r == 1.0


def test_lost_vs_absent_undefined_figures_are_nan():
    p, r, c = lost_vs_absent([T, T, U], [0, 0, 0])
    assert math.isnan(p) and math.isnan(r) and c == LostCounts(tn=2)
    p, r, _ = lost_vs_absent([T, U, T], [0, 1, 1])
    assert math.isnan(p) and r == 0.0


def test_lost_counts_pool_over_sequences():
    _, _, a = lost_vs_absent([T, L, L], [0, 1, 0])
    _, _, b = lost_vs_absent([T, T, L, L], [0, 1, 1, 1])
    pooled = a + b
    assert pooled == LostCounts(tp=3, fp=1, fn=1, tn=0)
    assert pooled.to_dict() == {"tp": 3, "fp": 1, "fn": 1, "tn": 0, "n": 5, "precision": 0.75, "recall": 0.75}


def test_lost_vs_absent_refuses_bad_input():
    with pytest.raises(ValueError, match="3 statuses for 2"):
        lost_vs_absent([T, T, L], [0, 1])
    with pytest.raises(ValueError, match="unknown status 'Lost'"):
        lost_vs_absent([T, "Lost"], [0, 1])


# ----------------------------------------------------------------------------- generated clips


@pytest.mark.parametrize("kind", ["leave", "occlude"])
def test_absence_clip_is_lasot_layout_with_flags(tmp_path, kind):
    gt, absent = write_absence_clip(tmp_path / f"{kind}_00007", 7, kind, frames=90, size=(180, 240))
    assert absent.any() and not absent[0]
    run = np.flatnonzero(absent)
    assert run[-1] - run[0] + 1 == len(run) >= 15  # one stretch of absence ...
    assert run[-1] < 89  # ... and the target is back before the end
    seq = next(iter(load_dataset(tmp_path, "lasot")))
    assert len(seq) == 90
    np.testing.assert_array_equal(~seq.visible, absent)
    np.testing.assert_allclose(seq.ground_truth, np.round(gt))
    flag = "out_of_view" if kind == "leave" else "full_occlusion"
    other = "full_occlusion" if kind == "leave" else "out_of_view"
    np.testing.assert_array_equal(seq.attributes[flag], absent)
    assert not seq.attributes[other].any()
    if kind == "leave":
        assert np.all(gt[absent] == 0)  # LaSOT writes 0,0,0,0 where the target is out of the frame
    else:
        assert np.all(gt[absent][:, 2:] > 0)  # an occluded target keeps its (hidden) box


def test_absence_clips_are_deterministic_and_leave_other_clips_alone(tmp_path):
    a, fa = write_absence_clip(tmp_path / "a", 3, "leave", frames=40, size=(120, 160))
    b, fb = write_absence_clip(tmp_path / "b", 3, "leave", frames=40, size=(120, 160))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fa, fb)
    assert (tmp_path / "a/img/0040.jpg").read_bytes() == (tmp_path / "b/img/0040.jpg").read_bytes()
    # an ordinary clip of the same seed is drawn from its own stream, untouched by the absence generator
    g1 = write_clip(tmp_path / "c1", 3, frames=5, size=(120, 160))
    write_absence_clip(tmp_path / "d", 3, "occlude", frames=40, size=(120, 160))
    g2 = write_clip(tmp_path / "c2", 3, frames=5, size=(120, 160))
    np.testing.assert_array_equal(g1, g2)


def test_unknown_absence_kind_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown absence clip kind"):
        write_absence_clip(tmp_path, 1, "vanish")


# ----------------------------------------------------------------------------- the status on a tracked clip


def test_lost_appears_after_the_target_leaves_and_clears_after_it_returns(demo_export, tmp_path):
    """Tracked with the demo weights: the status goes ``lost`` while the target is out and ``tracking`` after.

    Seed 2004 is a generated clip the tracker follows until the target leaves;
    with the thresholds recorded for the demo weights the status must follow
    the absence, with the delay of ``frames`` updates.
    """
    from ettrack.runtime.loop import read_image_files, track_clip
    from ettrack.runtime.tracker import Tracker

    clip_dir = tmp_path / "leave"
    gt, absent = write_absence_clip(clip_dir, LEAVE_SEED, "leave")
    frames = sorted((clip_dir / "img").glob("*.jpg"))
    tracker = Tracker.from_export(demo_export, threads=1)  # the demo weights' recorded thresholds (DEMO_STATUS)
    clip = track_clip(tracker, read_image_files(frames), [gt[0]])
    statuses = np.array(status_sequence(clip.scores[:, 0], tracker.status_params))
    assert [s[0] for s in clip.statuses] == statuses.tolist(), "the tracker's own statuses are the rule's"
    gone = np.flatnonzero(absent)
    first_lost = int(np.flatnonzero(statuses == L)[0])
    assert gone[0] <= first_lost <= gone[-1], "lost must first appear while the target is out"
    assert not np.any(statuses[: gone[0]] == L), "no loss before the target leaves"
    assert statuses[-1] == T, "tracking again by the end, after the target returned"
    back = int(np.flatnonzero(statuses == L)[-1]) + 1
    assert back > gone[-1] and statuses[back] == T
