"""One-pass evaluation metrics: hand-worked values, toolkit conventions, and toolkit oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ettrack.eval.metrics import (
    GOT10K_THRESHOLDS,
    NORM_PRECISION_THRESHOLDS,
    PRECISION_THRESHOLDS,
    SUCCESS_THRESHOLDS,
    aggregate,
    auc,
    center_error,
    default_mode,
    evaluate_sequence,
    got10k_metrics,
    iou,
    norm_precision_curve,
    normalized_center_error,
    precision_curve,
    success_curve,
)

from .bounds import F64_CHAIN, F64_FEW_ULPS, F64_SUM_REL, IOU_SELF_ABS

BOX = [0.0, 0.0, 10.0, 10.0]


def boxes(*rows) -> np.ndarray:
    return np.array(rows, dtype=np.float64)


# --------------------------------------------------------------------------- #
# Oracles: the reference toolkits' functions, re-typed from
# pysot toolkit/utils/statistics.py + toolkit/evaluation/ope_benchmark.py and
# got10k/utils/metrics.py (rect_iou) for cross-checking on random data.
# --------------------------------------------------------------------------- #


def _pysot_overlap_ratio(rect1, rect2):
    left = np.maximum(rect1[:, 0], rect2[:, 0])
    right = np.minimum(rect1[:, 0] + rect1[:, 2], rect2[:, 0] + rect2[:, 2])
    top = np.maximum(rect1[:, 1], rect2[:, 1])
    bottom = np.minimum(rect1[:, 1] + rect1[:, 3], rect2[:, 1] + rect2[:, 3])
    intersect = np.maximum(0, right - left) * np.maximum(0, bottom - top)
    union = rect1[:, 2] * rect1[:, 3] + rect2[:, 2] * rect2[:, 3] - intersect
    with np.errstate(invalid="ignore", divide="ignore"):
        iou_ = intersect / union
    return np.maximum(np.minimum(1, iou_), 0)


def _pysot_success_overlap(gt_bb, result_bb, n_frame):
    thresholds_overlap = np.arange(0, 1.05, 0.05)
    success = np.zeros(len(thresholds_overlap))
    iou_ = np.ones(len(gt_bb)) * (-1)
    mask = np.sum(gt_bb[:, 2:] > 0, axis=1) == 2
    iou_[mask] = _pysot_overlap_ratio(gt_bb[mask], result_bb[mask])
    for i in range(len(thresholds_overlap)):
        success[i] = np.sum(iou_ > thresholds_overlap[i]) / float(n_frame)
    return success


def _pysot_success_error(gt_center, result_center, thresholds, n_frame):
    success = np.zeros(len(thresholds))
    dist = np.ones(len(gt_center)) * (-1)
    mask = np.sum(gt_center > 0, axis=1) == 2
    dist[mask] = np.sqrt(np.sum(np.power(gt_center[mask] - result_center[mask], 2), axis=1))
    for i in range(len(thresholds)):
        success[i] = np.sum(dist <= thresholds[i]) / float(n_frame)
    return success


def _pysot_center(b):
    return np.array([(b[:, 0] + (b[:, 2] - 1) / 2), (b[:, 1] + (b[:, 3] - 1) / 2)]).T


def _pysot_eval(gt, pred, absent=None):
    n_frame = len(gt)
    if absent is not None:
        gt, pred = gt[absent == 1], pred[absent == 1]
    succ = _pysot_success_overlap(gt, pred, n_frame)
    prec = _pysot_success_error(_pysot_center(gt), _pysot_center(pred), np.arange(0, 51, 1), n_frame)
    wh = gt[:, 2:4]
    nprec = _pysot_success_error(
        _pysot_center(gt) / (wh + 1e-16), _pysot_center(pred) / (wh + 1e-16), np.arange(0, 51, 1) / 100, n_frame
    )
    return succ, prec, nprec


def _got10k_rect_iou(rects1, rects2, bound=None):
    rects1, rects2 = rects1.copy(), rects2.copy()
    if bound is not None:
        for r in (rects1, rects2):
            r[:, 0] = np.clip(r[:, 0], 0, bound[0])
            r[:, 1] = np.clip(r[:, 1], 0, bound[1])
            r[:, 2] = np.clip(r[:, 2], 0, bound[0] - r[:, 0])
            r[:, 3] = np.clip(r[:, 3], 0, bound[1] - r[:, 1])
    x1 = np.maximum(rects1[..., 0], rects2[..., 0])
    y1 = np.maximum(rects1[..., 1], rects2[..., 1])
    x2 = np.minimum(rects1[..., 0] + rects1[..., 2], rects2[..., 0] + rects2[..., 2])
    y2 = np.minimum(rects1[..., 1] + rects1[..., 3], rects2[..., 1] + rects2[..., 3])
    areas_inter = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    areas_union = np.prod(rects1[..., 2:], axis=-1) + np.prod(rects2[..., 2:], axis=-1) - areas_inter
    return np.clip(areas_inter / (areas_union + np.finfo(float).eps), 0.0, 1.0)


def _random_case(rng: np.random.Generator, n: int):
    gt = np.column_stack([rng.uniform(-20, 200, n), rng.uniform(-20, 200, n), rng.uniform(1, 80, n), rng.uniform(1, 80, n)])
    pred = gt + rng.normal(0, 12, (n, 4))
    pred[:, 2:] = np.abs(pred[:, 2:]) + 0.5
    # invalid ground truth: NaN rows, 0,0,0,0 rows, zero width
    gt[rng.random(n) < 0.1] = np.nan
    gt[rng.random(n) < 0.05] = 0.0
    zw = rng.random(n) < 0.05
    gt[zw, 2] = 0.0
    gt[0] = [50, 60, 30, 40]
    return gt, pred


# --------------------------------------------------------------------------- #
# Thresholds
# --------------------------------------------------------------------------- #


def test_threshold_arrays_are_the_toolkits() -> None:
    assert len(SUCCESS_THRESHOLDS) == 21 and SUCCESS_THRESHOLDS[0] == 0 and SUCCESS_THRESHOLDS[-1] == 1
    # pysot's np.arange(0, 1.05, 0.05) happens to equal linspace(0, 1, 21) exactly
    assert np.array_equal(SUCCESS_THRESHOLDS, np.linspace(0, 1, 21))
    assert np.array_equal(PRECISION_THRESHOLDS, np.arange(51)) and PRECISION_THRESHOLDS[20] == 20
    assert np.array_equal(NORM_PRECISION_THRESHOLDS, np.arange(0, 51) / 100) and NORM_PRECISION_THRESHOLDS[20] == 0.2
    assert len(GOT10K_THRESHOLDS) == 101


# --------------------------------------------------------------------------- #
# IoU and centre errors, by hand
# --------------------------------------------------------------------------- #


def test_iou_hand_values() -> None:
    gt = boxes(BOX, BOX, BOX, BOX, BOX)
    pred = boxes(
        [0, 0, 10, 10],  # identical: 1
        [5, 0, 10, 10],  # overlap 5x10 = 50, union 100 + 100 - 50 = 150: 1/3
        [3, 4, 10, 10],  # overlap 7x6 = 42, union 200 - 42 = 158
        [20, 20, 5, 5],  # disjoint: 0
        [0, 0, 10, 5],  # inside, half the area: 50 / 100 = 0.5
    )
    np.testing.assert_allclose(iou(pred, gt), [1.0, 1 / 3, 42 / 158, 0.0, 0.5], rtol=0, atol=F64_FEW_ULPS)
    np.testing.assert_allclose(iou(gt, pred), iou(pred, gt), rtol=0, atol=0)


def test_iou_nan_and_degenerate_rows_give_zero() -> None:
    out = iou(boxes([np.nan, 0, 10, 10], [0, 0, 0, 0]), boxes(BOX, [0, 0, 0, 0]))
    assert out.tolist() == [0.0, 0.0]


def test_iou_single_box_and_shape_errors() -> None:
    assert iou(BOX, BOX).tolist() == [1.0]
    with pytest.raises(ValueError):
        iou(boxes(BOX), boxes(BOX, BOX))
    with pytest.raises(ValueError):
        iou(np.zeros((3, 5)), np.zeros((3, 5)))


def test_iou_bound_clips_like_got10k() -> None:
    # image 20x20, gt [10,10,10,10]; pred [15,15,10,10] clipped to [15,15,5,5]:
    # overlap 5x5 = 25, union 100 + 25 - 25 = 100 -> 0.25 (unclipped: 25 / 175 = 1/7)
    gt, pred = boxes([10, 10, 10, 10]), boxes([15, 15, 10, 10])
    assert iou(pred, gt)[0] == pytest.approx(1 / 7, abs=F64_FEW_ULPS)
    assert iou(pred, gt, bound=(20, 20))[0] == pytest.approx(0.25, abs=F64_FEW_ULPS)


def test_center_errors_by_hand() -> None:
    gt = boxes(BOX, BOX, [0, 0, 100, 50])
    pred = boxes([3, 4, 10, 10], [np.nan, 0, 10, 10], [10, 5, 100, 50])
    # 3-4-5 triangle; NaN -> inf; 10,5 shift
    np.testing.assert_allclose(center_error(pred, gt), [5.0, np.inf, math.hypot(10, 5)], rtol=F64_FEW_ULPS)
    # per axis divided by the gt size: (0.3, 0.4) -> 0.5; (10/100, 5/50) = (0.1, 0.1) -> 0.1414
    # a difference of two rounded quotients (0.595 - 0.495) loses <= 6x their relative precision, then a norm: ~10 eps
    np.testing.assert_allclose(normalized_center_error(pred, gt), [0.5, np.inf, math.sqrt(0.02)], rtol=F64_CHAIN)
    # centre convention x + (w-1)/2 cancels in a difference: a width change moves the centre by dw/2
    assert center_error(boxes([0, 0, 12, 10]), boxes(BOX))[0] == pytest.approx(1.0, abs=F64_FEW_ULPS)


# --------------------------------------------------------------------------- #
# Curves: strict '>' for success, '<=' for precision
# --------------------------------------------------------------------------- #


def test_success_curve_is_strict() -> None:
    c = success_curve([0.5])
    assert c[10] == 0.0  # threshold 0.5: IoU 0.5 is not > 0.5
    assert c[9] == 1.0  # threshold 0.45
    assert success_curve([1.0])[-1] == 0.0  # IoU 1 fails the last threshold, 1.0
    assert success_curve([0.0])[0] == 0.0  # IoU 0 fails threshold 0
    assert success_curve([np.nan]).sum() == 0.0


def test_precision_curve_is_inclusive() -> None:
    c = precision_curve([20.0])
    assert c[20] == 1.0 and c[19] == 0.0  # error 20 passes 20 px
    assert precision_curve([np.inf]).sum() == 0.0
    assert precision_curve([np.nan]).sum() == 0.0
    # a denominator larger than the data: pysot divides by the whole sequence length
    assert precision_curve([0.0], n_frames=4)[0] == 0.25


def test_norm_precision_curve_thresholds() -> None:
    c = norm_precision_curve([0.2, 0.21])
    assert len(c) == 51 and c[20] == 0.5 and c[21] == 1.0 and c[19] == 0.0


def test_auc_is_mean_of_points() -> None:
    assert auc([1, 0, 0.5]) == pytest.approx(0.5, abs=F64_SUM_REL)
    assert math.isnan(success_curve([], n_frames=0)[0])


# --------------------------------------------------------------------------- #
# evaluate_sequence, pysot mode
# --------------------------------------------------------------------------- #


def test_perfect_tracker_scores_20_of_21() -> None:
    gt = boxes(BOX, [3, 4, 20, 30], [100, 50, 7, 9])
    s = evaluate_sequence(gt.copy(), gt)
    # IoU = 1 > t for the 20 thresholds 0 .. 0.95, not for 1.0: AUC = 20/21 = 0.95238...
    assert s.success_curve.tolist() == [1.0] * 20 + [0.0]
    assert s.auc == pytest.approx(20 / 21, abs=F64_FEW_ULPS)
    assert s.precision == 1.0 and s.norm_precision == 1.0
    assert s.ao == 1.0 and s.sr50 == 1.0 and s.sr75 == 1.0


def test_shifted_boxes_by_hand() -> None:
    gt = boxes(BOX, BOX, BOX)
    s = evaluate_sequence(gt + [5, 0, 0, 0], gt)
    # IoU 1/3 > t for t = 0, .05, .1, .15, .2, .25, .3: 7 of 21 points -> AUC = 7/21 = 1/3
    assert s.success_curve.tolist() == [1.0] * 7 + [0.0] * 14
    assert s.auc == pytest.approx(1 / 3, abs=F64_SUM_REL)
    # centre error 5 px: fails t = 0..4, passes 5..50; precision at 20 px = 1
    assert s.precision_curve.tolist() == [0.0] * 5 + [1.0] * 46
    assert s.precision == 1.0
    # normalised error 5/10 = 0.5 > 0.2
    assert s.norm_precision == 0.0
    np.testing.assert_allclose(s.ious, [1 / 3] * 3, rtol=F64_FEW_ULPS)
    np.testing.assert_allclose(s.center_errors, [5.0] * 3, rtol=F64_FEW_ULPS)


def test_precision_and_norm_precision_by_hand() -> None:
    gt = boxes([0, 0, 100, 50], [0, 0, 100, 50], [0, 0, 100, 50], [0, 0, 100, 50])
    pred = boxes([10, 5, 100, 50], [30, 0, 100, 50], [0, 0, 100, 50], [0, 15, 100, 50])
    s = evaluate_sequence(pred, gt)
    # centre errors 11.18, 30, 0, 15 -> 3 of 4 within 20 px
    assert s.precision == 0.75
    # normalised: 0.1414, 0.3, 0, 15/50 = 0.3 -> 2 of 4 within 0.2
    assert s.norm_precision == 0.5
    # IoUs: (90*45)/(5000*2-4050) = 0.6807, (70*50)/(10000-3500) = 0.5385, 1, (100*35)/(10000-3500) = 0.5385
    np.testing.assert_allclose(s.ious, [4050 / 5950, 3500 / 6500, 1.0, 3500 / 6500], rtol=F64_FEW_ULPS)


def test_pysot_invalid_ground_truth_frames() -> None:
    gt = boxes(BOX, [20, 20, 10, 10], [np.nan] * 4, [0, 0, 0, 0])
    pred = boxes(BOX, [20, 20, 10, 10], [50, 50, 10, 10], [50, 50, 10, 10])
    s = evaluate_sequence(pred, gt, "pysot")
    # success: frames 0, 1 have IoU 1; frames 2 (NaN gt) and 3 (w = h = 0) get IoU -1, failing every
    # threshold; the denominator stays 4: success = 2/4 for t < 1, 0 at t = 1 -> AUC = 20 * 0.5 / 21
    assert s.success_curve.tolist() == [0.5] * 20 + [0.0]
    assert s.auc == pytest.approx(10 / 21, abs=F64_SUM_REL)
    # precision: pysot masks frames whose gt centre is not > 0 (NaN row; 0,0,0,0 -> centre -0.5) with
    # distance -1, which passes every threshold: all 4 frames count as precise
    assert s.precision_curve.tolist() == [1.0] * 51
    assert s.norm_precision == 1.0
    assert np.isnan(s.ious[2]) and np.isnan(s.ious[3]) and np.isnan(s.center_errors[2])
    # AO over the pysot denominator: unscored frames as 0
    assert s.ao == 0.5 and s.n_evaluated == 4


def test_nan_predictions_fail() -> None:
    gt = boxes(BOX, BOX, BOX, BOX)
    pred = boxes(BOX, [np.nan] * 4, BOX, [0, 0, np.nan, 10])
    for mode in ("pysot", "got10k"):
        s = evaluate_sequence(pred, gt, mode)
        assert s.ious[1] == 0.0 and s.ious[3] == 0.0
        assert s.center_errors[1] == np.inf
    s = evaluate_sequence(pred, gt, "pysot")
    assert s.success_curve[10] == 0.5 and s.precision == 0.5 and s.norm_precision == 0.5
    g = evaluate_sequence(pred, gt, "got10k")
    # frames 1..3 scored: IoU 0, 1, 0 -> AO 1/3 (the toolkit itself would give NaN)
    assert g.ao == pytest.approx(1 / 3, abs=F64_SUM_REL) and g.n_evaluated == 3


def test_pysot_lasot_absent_frames_count_as_failures() -> None:
    gt = boxes(BOX, BOX, BOX, BOX)
    visible = np.array([True, True, False, True])
    s = evaluate_sequence(gt.copy(), gt, "pysot", visible=visible)
    # the hidden frame leaves the numerator, not the denominator (n_frame = 4): 3/4 everywhere
    assert s.success_curve[10] == 0.75 and s.precision == 0.75 and s.norm_precision == 0.75
    assert np.isnan(s.ious[2])
    # even a perfect box on the hidden frame does not help
    assert evaluate_sequence(gt, gt, visible=visible).auc == pytest.approx(0.75 * 20 / 21, abs=F64_SUM_REL)


def test_pysot_matches_toolkit_oracle_on_random_data() -> None:
    rng = np.random.default_rng(7)
    for trial in range(20):
        n = int(rng.integers(2, 120))
        gt, pred = _random_case(rng, n)
        pred[rng.random(n) < 0.05] = np.nan
        absent = None
        if trial % 2:
            absent = (rng.random(n) > 0.2).astype(np.int8)
        succ, prec, nprec = _pysot_eval(gt, pred, absent)
        s = evaluate_sequence(pred, gt, "pysot", visible=None if absent is None else absent == 1)
        np.testing.assert_array_equal(s.success_curve, succ)
        np.testing.assert_array_equal(s.precision_curve, prec)
        np.testing.assert_array_equal(s.norm_precision_curve, nprec)
        assert s.auc == pytest.approx(float(np.mean(succ)), abs=F64_FEW_ULPS)
        assert s.precision == prec[20] and s.norm_precision == nprec[20]


# --------------------------------------------------------------------------- #
# evaluate_sequence, got10k mode
# --------------------------------------------------------------------------- #


def test_got10k_excludes_first_frame_and_hidden_frames() -> None:
    gt = boxes(BOX, BOX, BOX, BOX, BOX)
    pred = boxes([50, 50, 1, 1], BOX, [5, 0, 10, 10], [50, 50, 1, 1], BOX)
    # frame 0 is wrong but excluded; frame 3 is wrong but hidden (cover 0)
    s = evaluate_sequence(pred, gt, "got10k", visible=[True, True, True, False, True])
    # scored frames 1, 2, 4: IoU 1, 1/3, 1 (inter / (union + eps): 1 - 1e-18 rounds to 1)
    np.testing.assert_allclose(s.eval_ious, [1.0, 1 / 3, 1.0], rtol=F64_FEW_ULPS)
    assert s.n_evaluated == 3
    assert s.ao == pytest.approx(7 / 9, abs=F64_SUM_REL)
    assert s.sr50 == pytest.approx(2 / 3, abs=F64_SUM_REL) and s.sr75 == pytest.approx(2 / 3, abs=F64_SUM_REL)
    assert np.isnan(s.ious[0]) and np.isnan(s.ious[3])


def test_got10k_image_bound() -> None:
    gt = boxes([10, 10, 10, 10], [10, 10, 10, 10])
    pred = boxes([10, 10, 10, 10], [15, 15, 10, 10])
    assert evaluate_sequence(pred, gt, "got10k", image_size=(20, 20)).ao == pytest.approx(0.25, abs=F64_FEW_ULPS)
    assert evaluate_sequence(pred, gt, "got10k").ao == pytest.approx(1 / 7, abs=F64_FEW_ULPS)
    # pysot never clips
    assert evaluate_sequence(pred, gt, "pysot", image_size=(20, 20)).ious[1] == pytest.approx(1 / 7, abs=F64_FEW_ULPS)


def test_got10k_iou_matches_rect_iou_oracle() -> None:
    rng = np.random.default_rng(3)
    gt, pred = _random_case(rng, 200)
    ok = np.all(np.isfinite(gt), axis=1)
    gt, pred = gt[ok], pred[ok]
    for bound in (None, (160, 120)):
        mine = iou(pred, gt, eps=np.finfo(float).eps, bound=bound)
        np.testing.assert_array_equal(mine, _got10k_rect_iou(pred, gt, bound))


def test_first_box_only_sequence_is_unscored() -> None:
    gt = np.full((5, 4), np.nan)
    gt[0] = BOX
    pred = np.tile(BOX, (5, 1))
    for mode in ("pysot", "got10k"):
        s = evaluate_sequence(pred, gt, mode, name="test-seq")
        assert not s.evaluable and math.isnan(s.auc) and math.isnan(s.ao)
    ok = evaluate_sequence(pred, np.tile(BOX, (5, 1)), "got10k", name="ok")
    summary = aggregate([ok, evaluate_sequence(pred, gt, "got10k", name="test-seq")])
    assert summary["unscored"] == ["test-seq"] and summary["n_sequences"] == 1 and summary["ao"] == 1.0


# --------------------------------------------------------------------------- #
# GOT-10k dataset figures and aggregation
# --------------------------------------------------------------------------- #


def test_got10k_metrics_concatenates_frames() -> None:
    a = np.array([0.9, 0.6])
    b = np.array([0.4, 0.8, 0.76, 0.1])
    m = got10k_metrics({"a": a, "b": b})
    # all 6 frames: sum 3.56 -> AO 0.59333; > 0.5: 0.9, 0.6, 0.8, 0.76 -> 4/6; > 0.75: 0.9, 0.8, 0.76 -> 3/6
    assert m["ao"] == pytest.approx(3.56 / 6, abs=F64_SUM_REL)
    assert m["sr50"] == pytest.approx(4 / 6, abs=F64_SUM_REL) and m["sr75"] == pytest.approx(0.5, abs=F64_SUM_REL)
    # per-sequence mean (not the toolkit's AO): (0.75 + 0.515) / 2
    assert m["ao_seq_mean"] == pytest.approx(0.6325, abs=F64_SUM_REL)
    assert m["n_frames"] == 6 and len(m["success_curve"]) == 101
    assert m["success_curve"][0] == 1.0 and m["success_curve"][50] == pytest.approx(4 / 6, abs=F64_SUM_REL)
    # strict: exactly 0.5 is no success
    assert got10k_metrics([np.array([0.5, 0.75])])["sr50"] == 0.5
    assert got10k_metrics([np.array([0.5, 0.75])])["sr75"] == 0.0
    assert math.isnan(got10k_metrics([])["ao"])


def test_aggregate_pysot_means_over_sequences() -> None:
    gt = np.tile(BOX, (3, 1))
    perfect = evaluate_sequence(gt.copy(), gt, name="p")  # AUC 20/21, precision 1
    shifted = evaluate_sequence(gt + [5, 0, 0, 0], gt, name="s")  # AUC 1/3, precision 1, norm 0
    far = evaluate_sequence(gt + [30, 0, 0, 0], gt, name="f")  # AUC 0, precision 0
    summary = aggregate([perfect, shifted, far])
    assert summary["mode"] == "pysot" and summary["n_sequences"] == 3 and summary["n_frames"] == 9
    assert summary["auc"] == pytest.approx((20 / 21 + 1 / 3 + 0) / 3, abs=F64_SUM_REL)
    assert summary["auc"] == pytest.approx(np.mean(summary["success_curve"]), abs=F64_SUM_REL)
    assert summary["precision"] == pytest.approx(2 / 3, abs=F64_SUM_REL)
    assert summary["norm_precision"] == pytest.approx(1 / 3, abs=F64_SUM_REL)
    # frame-weighted AO over the pysot denominators: (3 * 1 + 3 * 1/3 + 0) / 9
    assert summary["ao"] == pytest.approx(4 / 9, abs=F64_SUM_REL)
    import json

    json.dumps(summary)  # JSON-friendly


def test_aggregate_errors() -> None:
    gt = np.tile(BOX, (3, 1))
    with pytest.raises(ValueError):
        aggregate([])
    with pytest.raises(ValueError, match="modes"):
        aggregate([evaluate_sequence(gt, gt, "pysot"), evaluate_sequence(gt, gt, "got10k")])


def test_evaluate_sequence_argument_errors() -> None:
    gt = np.tile(BOX, (3, 1))
    with pytest.raises(ValueError, match="mode"):
        evaluate_sequence(gt, gt, "vot")
    with pytest.raises(ValueError, match="2 predicted boxes for 3"):
        evaluate_sequence(gt[:2], gt)
    with pytest.raises(ValueError, match="visible"):
        evaluate_sequence(gt, gt, visible=[True])


def test_default_mode() -> None:
    assert default_mode("got10k") == "got10k" and default_mode("GOT-10k") == "got10k"
    for fmt in ("otb", "uav", "nfs", "lasot", "trackingnet", "vot", "folder"):
        assert default_mode(fmt) == "pysot"


# --------------------------------------------------------------------------- #
# Properties
# --------------------------------------------------------------------------- #

coord = st.floats(-500, 500, allow_nan=False, allow_infinity=False)
size = st.floats(0.01, 300, allow_nan=False, allow_infinity=False)
box_st = st.tuples(coord, coord, size, size)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(box_st, box_st), min_size=1, max_size=8))
def test_iou_symmetric_and_bounded(pairs) -> None:
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    ab, ba = iou(a, b), iou(b, a)
    np.testing.assert_array_equal(ab, ba)
    assert np.all((ab >= 0) & (ab <= 1))
    ident = iou(a, a)
    np.testing.assert_allclose(ident, 1.0, rtol=0, atol=IOU_SELF_ABS)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=30),
    st.lists(st.floats(0, 1, allow_nan=False), min_size=30, max_size=30),
)
def test_success_curve_monotone_in_ious(ious, gains) -> None:
    base = np.array(ious)
    better = np.minimum(base + np.array(gains[: len(base)]), 1.0)
    c0, c1 = success_curve(base), success_curve(better)
    assert np.all(c1 >= c0)
    assert np.all(np.diff(c0) <= 0)  # a success curve never rises with the threshold
    assert auc(c1) >= auc(c0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40))
def test_auc_monotone_when_predictions_improve(seed, n) -> None:
    rng = np.random.default_rng(seed)
    gt = np.column_stack([rng.uniform(0, 100, n), rng.uniform(0, 100, n), rng.uniform(5, 50, n), rng.uniform(5, 50, n)])
    pred = gt + rng.normal(0, 15, (n, 4))
    improved = pred.copy()
    fix = rng.random(n) < 0.5
    improved[fix] = gt[fix]  # those frames become perfect
    for mode in ("pysot", "got10k"):
        s0 = evaluate_sequence(pred, gt, mode)
        s1 = evaluate_sequence(improved, gt, mode)
        assert s1.auc >= s0.auc
        assert s1.precision >= s0.precision
        assert s1.ao >= s0.ao - 1e-12


def test_auroc_hand_computed():
    """Mann-Whitney by hand: the share of (high, low) pairs ordered right, ties half, non-finite lowest."""
    from ettrack.common.stats import auroc

    assert auroc([3.0, 4.0], [1.0, 2.0]) == 1.0 and auroc([1.0, 2.0], [3.0, 4.0]) == 0.0
    # pairs (2>1), (2=2: half), (0<1), (0<2): 1.5 of 4
    assert auroc([2.0, 0.0], [1.0, 2.0]) == 1.5 / 4
    # NaN ranks below every finite value and ties with -inf
    assert auroc([float("nan")], [0.0]) == 0.0 and auroc([float("nan")], [float("-inf")]) == 0.5
    assert math.isnan(auroc([], [1.0]))
