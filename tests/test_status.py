"""The lost-target state machine (ettrack.runtime.status) on hand-made score sequences, and its thresholds
(``StatusParams``): their checks, the one text form (``parse`` / ``format``) and the manifest record
(``from_dict``); the scripts and drivers that take them as ``--status`` run for real."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ettrack.common.params import BOUNDED_QUANTITIES, STATUS_QUANTITIES, RedetectParams, StatusParams
from ettrack.runtime.status import LOST, STATUSES, TRACKING, UNCERTAIN, StatusFilter, TargetStatuses, status_sequence

from .conftest import REPO

P = StatusParams(lost_below=0.3, track_above=0.6, frames=3)
T, U, L = TRACKING, UNCERTAIN, LOST
HI, MID, LO = 0.9, 0.45, 0.1


def run(scores, params=P):
    f = StatusFilter(params)
    return [f.update(s) for s in scores]


def test_statuses_are_ordered_best_to_worst():
    assert STATUSES == ("tracking", "uncertain", "lost")


def test_steady_high_score_stays_tracking():
    assert run([HI] * 10) == [T] * 10


def test_one_bad_frame_does_not_flip():
    # single frames (and runs shorter than `frames`) below either level change nothing
    assert run([HI, LO, HI, LO, LO, HI, MID, MID, HI]) == [T] * 9


def test_lost_after_frames_low_in_a_row():
    assert run([HI, LO, LO, LO, LO]) == [T, T, T, L, L]


def test_low_run_interrupted_starts_again():
    assert run([LO, LO, HI, LO, LO, LO]) == [T, T, T, T, T, L]


def test_uncertain_between_the_levels():
    assert run([HI, MID, MID, MID, MID]) == [T, T, T, U, U]
    # a low frame counts as "below track_above" too, so mixed mid/low runs make it uncertain
    assert run([MID, LO, MID]) == [T, T, U]


def test_uncertain_then_lost_then_back():
    seq = [MID, MID, MID, LO, LO, LO, HI, HI, HI]
    assert run(seq) == [T, T, U, U, U, L, L, L, T]


def test_a_score_between_the_levels_never_ends_a_loss():
    seq = [LO, LO, LO] + [MID] * 6 + [HI] * 3
    assert run(seq) == [T, T, L] + [L] * 6 + [L, L, T]


def test_recovery_needs_a_full_good_run():
    seq = [LO, LO, LO, HI, HI, LO, HI, HI, HI]
    assert run(seq) == [T, T, L, L, L, L, L, L, T]


def test_uncertain_recovers_after_good_run_only():
    seq = [MID, MID, MID, HI, MID, HI, HI, HI]
    assert run(seq) == [T, T, U, U, U, U, U, T]


def test_levels_are_inclusive_as_documented():
    # track_above is "at or above": exactly 0.6 is good; lost_below is strict: exactly 0.3 is not low
    assert run([0.3] * 4) == [T, T, U, U]
    assert run([LO, LO, LO, 0.6, 0.6, 0.6]) == [T, T, L, L, L, T]


def test_non_finite_scores_count_as_low():
    assert run([math.nan, math.inf * -1, math.nan, HI]) == [T, T, L, L]
    assert run([math.inf] * 3) == [T, T, L]  # any non-finite score is a broken step, +inf included


def test_frames_one_is_plain_hysteresis():
    p = StatusParams(lost_below=0.3, track_above=0.6, frames=1)
    assert run([LO, MID, HI, MID, LO, MID, HI], p) == [L, L, T, U, L, L, T]


def test_reset_starts_over():
    f = StatusFilter(P)
    for s in [LO] * 5:
        f.update(s)
    assert f.status == L
    f.reset()
    assert f.status == T
    assert [f.update(s) for s in [LO, LO]] == [T, T]


def test_status_sequence_ignores_the_init_frame():
    scores = [math.nan, LO, LO, LO, HI, HI, HI]
    assert status_sequence(scores, P) == [T, T, T, L, L, L, T]
    assert status_sequence([], P) == []


def test_target_statuses_keep_targets_apart():
    ts = TargetStatuses(P, 2)
    out = [ts.update([HI, LO]) for _ in range(3)]
    assert out[-1] == [T, L]
    assert ts.statuses == [T, L]
    ts.reset(3)
    assert ts.statuses == [T, T, T]
    with pytest.raises(ValueError, match="2 scores for 3 targets"):
        ts.update([HI, HI])


@pytest.mark.parametrize("kwargs", [
    dict(lost_below=0.7, track_above=0.6),
    dict(lost_below=-0.1),
    dict(track_above=1.5),
    dict(frames=0),
    dict(frames=2.5),
])
def test_bad_params_are_refused(kwargs):
    with pytest.raises(ValueError):
        StatusParams(**kwargs)


def test_bool_and_text_are_not_numbers_here():
    # bool is an int subclass (True == 1), and float("0.5") would read a string: both refused as given
    for kwargs in (dict(frames=True), dict(frames=False), dict(frames="3"), dict(frames=None), dict(frames=3.0),
                   dict(lost_below=True), dict(track_above="0.9"), dict(lost_below=None), dict(quantity=1)):
        with pytest.raises(ValueError, match="status "):
            StatusParams(**kwargs)
    assert StatusParams(np.float32(0.25), np.float64(0.5), np.int64(2)).frames == 2  # numpy's numbers are numbers
    with pytest.raises(ValueError, match="redetect budget must be a whole number >= 1, got True"):
        RedetectParams(True)


# ----------------------------------------------------------------------------- the text form and the record form


@pytest.mark.parametrize("text, expected", [
    ("score,0.85,0.95,3", StatusParams()),
    (" margin , -1.5, 2e0 ,12", StatusParams(-1.5, 2.0, 12, "margin")),
    ("score,0,1,1", StatusParams(0.0, 1.0, 1)),
])
def test_parse_reads_the_one_format(text, expected):
    assert StatusParams.parse(text) == expected


def test_format_is_the_one_format():
    assert StatusParams().format() == "score,0.85,0.95,3"
    assert StatusParams(0.179, 0.934, 3, "p_psr").format() == "p_psr,0.179,0.934,3"


def _params() -> st.SearchStrategy[StatusParams]:
    """Every valid StatusParams: any quantity, levels in order (in [0, 1] where the quantity is bounded)."""
    def build(quantity: str, a: float, b: float, frames: int) -> StatusParams:
        return StatusParams(min(a, b), max(a, b), frames, quantity)

    def levels(quantity: str) -> st.SearchStrategy[StatusParams]:
        bounded = quantity in BOUNDED_QUANTITIES
        level = st.floats(0.0, 1.0) if bounded else st.floats(allow_nan=False, allow_infinity=False)
        return st.builds(build, st.just(quantity), level, level, st.integers(1, 10**6))

    return st.sampled_from(STATUS_QUANTITIES).flatmap(levels)


@given(_params())
def test_parse_reads_back_what_format_writes(params):
    text = params.format()
    assert StatusParams.parse(text) == params
    assert StatusParams.from_dict(params.to_dict()) == params


@pytest.mark.parametrize("text, message", [
    ("0.85,0.95,3", "3 fields given, 4 needed"),  # the quantity is never left out
    ("score,0.85,0.95,3,4", "5 fields given, 4 needed"),
    ("", "1 field given, 4 needed"),
    ("score,high,0.95,3", "LOST_BELOW 'high' is not a number"),
    ("score,0.85,,3", "TRACK_ABOVE '' is not a number"),
    ("score,0.85,0.95,2.5", "FRAMES '2.5' is not a whole number"),
    ("score,0.85,0.95,3_0", "FRAMES '3_0' is not a whole number"),
    ("score,0.85,0.95,-1", "FRAMES '-1' is not a whole number"),
    ("score,0.85,0.95,0", "status frames must be a whole number >= 1, got 0"),
    ("apce,0.85,0.95,3", "status quantity 'apce' is not one of: score, logit"),
    ("0.85,0.95,3,score", "FRAMES 'score' is not a whole number"),  # the order is the format's
    ("score,0.95,0.85,3", "need 0 <= lost_below <= track_above <= 1"),
    ("score,nan,0.95,3", "need 0 <= lost_below <= track_above <= 1"),
    ("logit,-inf,1,3", "need finite lost_below <= track_above"),
])
def test_parse_says_what_is_wrong(text, message):
    with pytest.raises(ValueError) as info:
        StatusParams.parse(text)
    said = str(info.value)
    assert message in said and "\n" not in said
    assert said.startswith(f"status {text!r} (QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES, e.g. score,0.85,0.95,3): ")


@pytest.mark.parametrize("record, message", [
    ({"frames": True}, "frames must be a whole number >= 1, got True"),
    ({"frames": 1.5}, "got 1.5"),
    ({"frames": "3"}, "got '3'"),
    ({"frames": None}, "got None"),
    ({"lost_below": True}, "lost_below must be a number, got True"),
    ({"track_above": "0.95"}, "track_above must be a number, got '0.95'"),
    ({"quantity": None}, "status quantity None is not one of"),
    ({"lost_below": 0.5, "extra": 1}, "unknown status parameter 'extra'"),
])
def test_from_dict_takes_the_record_as_written(record, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        StatusParams.from_dict(record)


# ----------------------------------------------------------------------------- --status on the scripts' command lines

USAGE_ERROR = 2


def _script(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=300)


def _measures(path: Path) -> Path:
    """A stored measures.json of measure_absence_score.py: one clip, the target absent on frames 5-10."""
    absent = [5 <= i <= 10 for i in range(14)]
    values = [0.1 if a else 0.9 for a in absent]
    clip = {"absent": absent, "iou": [0.0 if a else 0.8 for a in absent], **dict.fromkeys(STATUS_QUANTITIES, values)}
    path.write_text(json.dumps({"clip": clip}))
    return path


def test_absence_script_replays_the_status_given(tmp_path):
    r = _script("scripts/measure_absence_score.py", "--measures", str(_measures(tmp_path / "m.json")),
                "--status", "score,0.3,0.6,2", "--status", "p_max, 0.2, 0.5, 1")
    assert r.returncode == 0, r.stderr
    assert "\nstatus score 0.3/0.6/2: lost on " in r.stdout and "\nstatus p_max 0.2/0.5/1: lost on " in r.stdout


@pytest.mark.parametrize("script, extra", [
    ("scripts/measure_absence_score.py", ["--measures", "no/such/measures.json"]),
    ("scripts/measure_reentry.py", ["--onnx", "no/such/export", "--out", "no/such/clips"]),
    ("-m", ["tests.raycluster", "drive", "--dataset", "no/such", "--results", "no/such", "--out", "no/such"]),
])
def test_a_bad_status_is_a_usage_error_before_any_work(script, extra):
    """Refused as the command line is read: nothing opened or written first (every path given is missing)."""
    r = _script(script, *extra, "--status", "0.9,0.95,3")
    assert r.returncode == USAGE_ERROR, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "--status" in last and "'0.9,0.95,3' (QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES" in last
    assert last.endswith("3 fields given, 4 needed") and "Traceback" not in r.stderr
    assert not Path(REPO, "no").exists()
