"""Tests of ettrack.runtime.track_math against hand-worked values and scalar re-implementations."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ettrack.common.params import TrackerParams
from ettrack.runtime.track_math import (
    box_to_center_size,
    clamp_state,
    context_side,
    decode_boxes,
    gather_peak,
    hann_window,
    hold_invalid,
    is_small_target,
    report_box,
    round_half_away,
    score_grid,
    search_geometry,
    select_peak,
    sigmoid,
    size_penalty,
    template_side,
    track_step,
    update_state,
)

from .bounds import F64_CHAIN, F64_COMPLEMENT, F64_FEW_ULPS, F64_LIBM, SIGMOID_20_TAIL

P = TrackerParams()
sizes = st.floats(1.0, 2000.0, allow_nan=False)


def python2round(f: float) -> float:
    """The reference's helper, verbatim in behaviour."""
    if round(f + 1) - round(f) != 1:
        return f + abs(f) / f * 0.5
    return round(f)


def reference_update(cls, reg, pos, sz, scale_z, window, instance, im_w, im_h, p):
    """Literal port of the reference tracker's update + clamp for ONE target (numpy, (S,S)).

    The one change: the sigmoid is taken in float64 (the reference uses torch on float32).
    """
    s = cls.shape[-1]
    x, y = np.meshgrid(np.arange(0, s) - np.floor(float(s // 2)), np.arange(0, s) - np.floor(float(s // 2)))
    grid_x = x * p.stride + instance // 2
    grid_y = y * p.stride + instance // 2
    target_sz = sz * scale_z
    cls_score = 1 / (1 + np.exp(-cls.astype(np.float64)))
    pred_x1 = grid_x - reg[0]
    pred_y1 = grid_y - reg[1]
    pred_x2 = grid_x + reg[2]
    pred_y2 = grid_y + reg[3]

    def change(r):
        return np.maximum(r, 1.0 / r)

    def szf(w, h):
        pad = (w + h) * 0.5
        return np.sqrt((w + pad) * (h + pad))

    s_c = change(szf(pred_x2 - pred_x1, pred_y2 - pred_y1) / szf(target_sz[0], target_sz[1]))
    r_c = change((target_sz[0] / target_sz[1]) / ((pred_x2 - pred_x1) / (pred_y2 - pred_y1)))
    penalty = np.exp(-(r_c * s_c - 1) * p.penalty_k)
    pscore = penalty * cls_score
    pscore = pscore * (1 - p.window_influence) + window * p.window_influence
    r_max, c_max = np.unravel_index(pscore.argmax(), pscore.shape)
    px1, py1, px2, py2 = (a[r_max, c_max] for a in (pred_x1, pred_y1, pred_x2, pred_y2))
    pred_xs = (px1 + px2) / 2
    pred_ys = (py1 + py2) / 2
    pred_w = px2 - px1
    pred_h = py2 - py1
    diff_xs = pred_xs - instance // 2
    diff_ys = pred_ys - instance // 2
    diff_xs, diff_ys, pred_w, pred_h = diff_xs / scale_z, diff_ys / scale_z, pred_w / scale_z, pred_h / scale_z
    target_sz = target_sz / scale_z
    lr = penalty[r_max, c_max] * cls_score[r_max, c_max] * p.lr
    res_xs = pos[0] + diff_xs
    res_ys = pos[1] + diff_ys
    res_w = pred_w * lr + (1 - lr) * target_sz[0]
    res_h = pred_h * lr + (1 - lr) * target_sz[1]
    target_pos = np.array([res_xs, res_ys])
    target_sz = target_sz * (1 - lr) + lr * np.array([res_w, res_h])
    target_pos[0] = max(0, min(im_w, target_pos[0]))
    target_pos[1] = max(0, min(im_h, target_pos[1]))
    target_sz[0] = max(10, min(im_w, target_sz[0]))
    target_sz[1] = max(10, min(im_h, target_sz[1]))
    return target_pos, target_sz, cls_score[r_max, c_max], (r_max, c_max)


# ---------------------------------------------------------------- window, grid


def test_hann_window_values():
    w = hann_window(5)
    h = np.array([0.0, 0.5, 1.0, 0.5, 0.0])
    np.testing.assert_allclose(w, h[:, None] * h[None, :], atol=F64_FEW_ULPS)
    assert hann_window(16).shape == (16, 16)
    for s in (16, 18):
        n = np.arange(s)
        han = 0.5 - 0.5 * np.cos(2 * np.pi * n / (s - 1))
        np.testing.assert_allclose(hann_window(s), np.outer(han, han), atol=F64_FEW_ULPS)
    np.testing.assert_array_equal(hann_window(1), [[1.0]])


def test_score_grid_values():
    gx, gy = score_grid(16, 256, 16)
    assert gx.shape == gy.shape == (16, 16)
    np.testing.assert_array_equal(gx[0], np.arange(16) * 16.0)  # (i-8)*16+128
    np.testing.assert_array_equal(gx[:, 3], 48.0)
    np.testing.assert_array_equal(gy[:, 0], np.arange(16) * 16.0)
    np.testing.assert_array_equal(gy[5], 80.0)
    gx, gy = score_grid(18, 288, 16)  # (i-9)*16+144
    assert gx[0, 0] == 0.0 and gx[0, 17] == 272.0 and gy[17, 0] == 272.0 and gx[9, 9] == 144.0
    gx, _ = score_grid(5, 100, 8)  # (i-2)*8+50
    np.testing.assert_array_equal(gx[0], [34.0, 42.0, 50.0, 58.0, 66.0])


# ---------------------------------------------------------------- init geometry


def test_box_to_center_size():
    c, s = box_to_center_size(np.array([10.0, 20.0, 31.0, 40.0]))
    np.testing.assert_array_equal(c, [25.5, 40.0])
    np.testing.assert_array_equal(s, [31.0, 40.0])
    c, s = box_to_center_size([[0, 0, 3, 5], [1, 2, 4, 6]])
    np.testing.assert_array_equal(c, [[1.5, 2.5], [3.0, 5.0]])
    np.testing.assert_array_equal(s, [[3, 5], [4, 6]])
    with pytest.raises(ValueError):
        box_to_center_size([1, 2, 3])


@settings(max_examples=300, deadline=None)
@given(sizes, sizes)
def test_template_side_is_builtin_round(w, h):
    wc = w + 0.5 * (w + h)
    hc = h + 0.5 * (w + h)
    assert context_side(np.array([[w, h]]), 0.5)[0] == math.sqrt(wc * hc)
    got = template_side(np.array([[w, h]]), 0.5)
    assert got.dtype == np.int64 and got.shape == (1,)
    assert got[0] == round(math.sqrt(wc * hc))


def test_template_side_half_to_even():
    # w = h: s_z = 2w exactly; 2.5 -> 2 and 3.5 -> 4 (half to even), 4.5 -> 4
    got = template_side(np.array([[1.25, 1.25], [1.75, 1.75], [2.25, 2.25], [50.0, 50.0]]), 0.5)
    np.testing.assert_array_equal(got, [2, 4, 4, 100])


def test_round_half_away_cases():
    x = np.array([0.5, 1.5, 2.5, 3.5, -0.5, -2.5, 2.4999999, 2.5000001, 7.0, 255.5, 0.49999999999999994])
    # the last one is the reference's quirk: 0.49999999999999994 + 1 rounds to 1.5, so it
    # counts as a half and goes to 1 (Python 3 round would give 0)
    want = [1.0, 2.0, 3.0, 4.0, -1.0, -3.0, 2.0, 3.0, 7.0, 256.0, 1.0]
    np.testing.assert_array_equal(round_half_away(x), want)
    assert [python2round(float(v)) for v in x] == want
    # differs from numpy's half-to-even exactly at even halves
    assert np.round(2.5) == 2.0 and round_half_away(2.5) == 3.0


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_round_half_away_matches_python2round(x):
    if x == 0.0:
        assert round_half_away(x) == 0.0
        return
    assert round_half_away(x) == python2round(x)
    if x >= 1:
        assert round_half_away(x) == math.floor(x + 0.5)


@settings(max_examples=300, deadline=None)
@given(sizes, sizes, st.sampled_from([256, 288]))
def test_search_geometry_matches_scalar(w, h, instance):
    wc = w + 0.5 * (w + h)
    hc = h + 0.5 * (w + h)
    s_z = math.sqrt(wc * hc)
    scale_z = 127 / s_z
    s_x = s_z + 2 * ((instance - 127) / 2 / scale_z)
    scale, side = search_geometry(np.array([[w, h]]), P, instance)
    assert scale[0] == scale_z
    assert side.dtype == np.int64
    assert side[0] == python2round(s_x) == math.floor(s_x + 0.5)


def test_search_geometry_hand_values():
    # w = h = 63.5: s_z = 127, scale = 1, s_x = 127 + (instance - 127) = instance
    scale, side = search_geometry(np.array([[63.5, 63.5], [127.0, 127.0]]), P, 256)
    np.testing.assert_array_equal(scale, [1.0, 0.5])
    np.testing.assert_array_equal(side, [256, 512])
    _, side = search_geometry(np.array([[63.5, 63.5]]), P, 288)
    assert side[0] == 288


def test_search_geometry_rounds_half_away_from_zero():
    # Official constants never land on an exact half, so pick ones that do: w = h = 1.5 gives
    # s_z = 3; exemplar 6 gives scale 2; instance 9 gives s_x = 3 + 2*1.5/2 = 4.5 -> 5 (not 4).
    p = TrackerParams(template_size=6)
    scale, side = search_geometry(np.array([[1.5, 1.5], [2.5, 2.5]]), p, 9)
    np.testing.assert_array_equal(scale, [2.0, 1.2])
    assert side[0] == 5
    # s_z = 5, scale 1.2, s_x = 7.5 -> 8 (odd half: both roundings agree)
    assert side[1] == 8


def test_is_small_target():
    assert is_small_target(10, 10, 500, 100, 0.004) is True  # 100/50000 = 0.002
    assert is_small_target(20, 10, 500, 100, 0.004) is False  # exactly 0.004: not below
    assert is_small_target(20, 10.5, 500, 100, 0.004) is False
    assert is_small_target(19.9, 10, 500, 100, 0.004) is True
    assert is_small_target(100, 100, 640, 480, P.small_target_ratio) is False


# ---------------------------------------------------------------- network outputs


def test_sigmoid_values_and_stability():
    x = np.array([-1000.0, -30.0, -1.0, 0.0, 1.0, 30.0, 1000.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            y = sigmoid(x)
    assert y[3] == 0.5 and y[0] == 0.0 and y[-1] == 1.0
    np.testing.assert_allclose(y[1:-1], [1 / (1 + math.exp(-v)) for v in x[1:-1]], rtol=F64_FEW_ULPS)
    np.testing.assert_allclose(sigmoid(-x) + y, 1.0, rtol=0, atol=F64_COMPLEMENT)
    # the small tail keeps its relative accuracy instead of being rounded to 0
    assert sigmoid(-30.0) == pytest.approx(math.exp(-30) / (1 + math.exp(-30)), rel=F64_FEW_ULPS)
    assert sigmoid(-700.0) == pytest.approx(math.exp(-700), rel=F64_LIBM)
    assert sigmoid(np.float32(2.0)).dtype == np.float64


def test_decode_boxes():
    gx, gy = score_grid(2, 32, 16)  # g = (i - 1)*16 + 16 = [0, 16]
    reg = np.zeros((1, 4, 2, 2))
    reg[0, :, 1, 0] = [1.0, 2.0, 3.0, 4.0]  # row 1 (gy = 16), column 0 (gx = 0)
    x1, y1, x2, y2 = decode_boxes(reg, gx, gy)
    assert (x1[0, 1, 0], y1[0, 1, 0], x2[0, 1, 0], y2[0, 1, 0]) == (-1.0, 14.0, 3.0, 20.0)
    assert (x1[0, 0, 1], y1[0, 0, 1], x2[0, 0, 1], y2[0, 0, 1]) == (16.0, 0.0, 16.0, 0.0)
    assert x1.shape == (1, 2, 2)
    with pytest.raises(ValueError):
        decode_boxes(np.zeros((4, 2, 2)), gx, gy)


def _scalar_penalty(x1, y1, x2, y2, tw, th, k):
    def szf(w, h):
        p = (w + h) / 2
        return math.sqrt((w + p) * (h + p))

    w, h = x2 - x1, y2 - y1
    s = szf(w, h) / szf(tw, th)
    r = (tw / th) / (w / h)
    return math.exp(-(max(r, 1 / r) * max(s, 1 / s) - 1) * k)


def test_size_penalty_hand_values():
    one = np.zeros((1, 1, 1))
    # same size and aspect as the target: no penalty at all
    assert size_penalty(one, one, one + 40, one + 20, np.array([[40.0, 20.0]]), 0.007)[0, 0, 0] == 1.0
    # target 10x10, box 20x10: s_c = sqrt(35*25)/20, r_c = 2
    got = size_penalty(one, one, one + 20, one + 10, np.array([[10.0, 10.0]]), 0.007)[0, 0, 0]
    assert got == pytest.approx(math.exp(-(2 * math.sqrt(875) / 20 - 1) * 0.007), rel=F64_CHAIN)
    # a box half the size is penalised like one twice the size
    half = size_penalty(one, one, one + 5, one + 5, np.array([[10.0, 10.0]]), 0.1)
    double = size_penalty(one, one, one + 20, one + 20, np.array([[10.0, 10.0]]), 0.1)
    assert half[0, 0, 0] == pytest.approx(double[0, 0, 0], rel=F64_FEW_ULPS) and half[0, 0, 0] < 1


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 3))
def test_size_penalty_matches_scalar_loop(seed, k):
    rng = np.random.default_rng(seed)
    gx, gy = score_grid(4, 64, 16)
    reg = rng.uniform(0.5, 60.0, (k, 4, 4, 4))
    ts = rng.uniform(2.0, 120.0, (k, 2))
    x1, y1, x2, y2 = decode_boxes(reg, gx, gy)
    got = size_penalty(x1, y1, x2, y2, ts, 0.007)
    assert got.shape == (k, 4, 4)
    for b in range(k):
        for i in range(4):
            for j in range(4):
                want = _scalar_penalty(
                    x1[b, i, j], y1[b, i, j], x2[b, i, j], y2[b, i, j], ts[b, 0], ts[b, 1], 0.007
                )
                assert got[b, i, j] == pytest.approx(want, rel=F64_LIBM)
    # batch rows equal single-target calls, bit for bit
    for b in range(k):
        single = size_penalty(x1[b : b + 1], y1[b : b + 1], x2[b : b + 1], y2[b : b + 1], ts[b], 0.007)
        np.testing.assert_array_equal(single[0], got[b])


# ---------------------------------------------------------------- peak


def test_select_peak_first_maximum_on_ties():
    score = np.zeros((2, 3, 3))
    score[0, 1, 2] = score[0, 2, 0] = 0.9  # tie: row-major first is (1, 2)
    score[1, 0, 1] = score[1, 0, 0] = 0.5  # tie in one row: (0, 0)
    ones = np.ones_like(score)
    idx, r, c = select_peak(score, ones, np.zeros((3, 3)), 0.0)
    np.testing.assert_array_equal(idx, [5, 0])
    np.testing.assert_array_equal(r, [1, 0])
    np.testing.assert_array_equal(c, [2, 0])
    assert idx.dtype == r.dtype == c.dtype == np.int64
    # all equal -> index 0
    idx, _, _ = select_peak(np.full((1, 3, 3), 0.3), np.ones((1, 3, 3)), np.zeros((3, 3)), 0.0)
    assert idx[0] == 0


def test_select_peak_weights():
    score = np.zeros((1, 5, 5))
    score[0, 0, 0] = 1.0
    pen = np.ones((1, 5, 5))
    win = hann_window(5)  # peak 1 at (2, 2)
    # pscore(0,0) = 1*(1-wi), pscore(2,2) = wi: the window wins once wi > 0.5
    assert select_peak(score, pen, win, 0.4)[0][0] == 0
    assert select_peak(score, pen, win, 0.6)[0][0] == 12
    # the penalty multiplies the score: a low penalty hands the peak to the window
    pen[0, 0, 0] = 0.1
    assert select_peak(score, pen, win, 0.2)[0][0] == 12
    # official setting, hand-worked: 0.775*s vs 0.225*window
    score = np.full((1, 5, 5), 0.5)
    score[0, 1, 1] = 0.6  # 0.465 + 0.225*0.25 = 0.52125 vs centre 0.3875 + 0.225 = 0.6125
    assert select_peak(score, np.ones((1, 5, 5)), win, 0.225)[0][0] == 12
    score[0, 1, 1] = 0.8  # 0.62 + 0.05625 = 0.67625 > 0.6125
    assert select_peak(score, np.ones((1, 5, 5)), win, 0.225)[0][0] == 6


def test_gather_peak():
    a = np.arange(2 * 3 * 3, dtype=np.float64).reshape(2, 3, 3)
    np.testing.assert_array_equal(gather_peak(a, np.array([4, 8])), [4.0, 17.0])


# ---------------------------------------------------------------- state update


def test_update_state_hand_values():
    # scale 2, instance 256: box centre (138, 118) -> shift ((138-128)/2, (118-128)/2) = (5, -5)
    # predicted size (40, 20)/2 = (20, 10)
    box = np.array([[118.0, 108.0, 158.0, 128.0]])
    center, size = update_state(
        np.array([[100.0, 50.0]]), np.array([[30.0, 10.0]]), box,
        np.array([0.8]), np.array([1.0]), np.array([2.0]), 256, 0.625,
    )
    np.testing.assert_array_equal(center, [[105.0, 45.0]])
    # rate = 0.8*1*0.625 = 0.5: res = 20*0.5 + 0.5*30 = 25; size = 30*0.5 + 0.5*25 = 27.5
    # (a single smoothing would give 25)
    np.testing.assert_array_equal(size, [[27.5, 10.0]])


def test_update_state_zero_rate_keeps_size():
    size = np.array([[33.3, 17.7], [5.0, 900.0]])
    _, got = update_state(
        np.zeros((2, 2)), size, np.array([[0, 0, 10, 10], [0, 0, 1, 1]], float),
        np.zeros(2), np.ones(2), np.array([0.37, 1.9]), 256, 0.616,
    )
    np.testing.assert_array_equal(got, (size * np.array([[0.37], [1.9]])) / np.array([[0.37], [1.9]]))
    np.testing.assert_allclose(got, size, rtol=F64_FEW_ULPS)


def test_clamp_state():
    c, s = clamp_state(
        np.array([[-5.0, 700.0], [30.0, 40.0], [1e9, -1e9]]),
        np.array([[3.0, 2000.0], [20.0, 30.0], [700.0, 9.99]]),
        (640, 480), 10.0,
    )
    np.testing.assert_array_equal(c, [[0.0, 480.0], [30.0, 40.0], [640.0, 0.0]])
    np.testing.assert_array_equal(s, [[10.0, 480.0], [20.0, 30.0], [640.0, 10.0]])


def test_clamp_state_does_not_modify_inputs():
    c0 = np.array([[-5.0, 5.0]])
    s0 = np.array([[1.0, 1.0]])
    clamp_state(c0, s0, (10, 10), 2.0)
    np.testing.assert_array_equal(c0, [[-5.0, 5.0]])
    np.testing.assert_array_equal(s0, [[1.0, 1.0]])


def test_report_box():
    got = report_box(np.array([[50.0, 40.0], [3.0, 100.0]]), np.array([[20.0, 10.0], [10.0, 300.0]]))
    np.testing.assert_array_equal(got, [[40.0, 35.0, 20.0, 10.0], [0.0, 0.0, 10.0, 300.0]])


# ---------------------------------------------------------------- whole step


@st.composite
def step_cases(draw):
    k = draw(st.integers(1, 4))
    instance = draw(st.sampled_from([256, 288]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    s = P.score_size(instance)
    cls = rng.normal(rng.uniform(-8.0, 4.0), 3.0, (k, 1, s, s)).astype(np.float32)
    reg = rng.uniform(0.0, 120.0, (k, 4, s, s)).astype(np.float32)
    im_w, im_h = int(rng.integers(20, 1500)), int(rng.integers(20, 1500))
    center = rng.uniform(-10, 1.1 * max(im_w, im_h), (k, 2))
    size = rng.uniform(1.0, 1.2 * max(im_w, im_h), (k, 2))
    return cls, reg, center, size, instance, (im_w, im_h)


@settings(max_examples=100, deadline=None)
@given(step_cases())
def test_track_step_matches_reference_port(case):
    cls, reg, center, size, instance, (im_w, im_h) = case
    k = cls.shape[0]
    s = cls.shape[-1]
    window = hann_window(s)
    grid = score_grid(s, instance, P.stride)
    scale, _ = search_geometry(size, P, instance)
    got = track_step(cls, reg, center, size, scale, window, grid, instance, (im_w, im_h), P)
    assert got.center.shape == (k, 2) and got.size.shape == (k, 2)
    assert got.score.shape == (k,) and got.peak_rc.shape == (k, 2)
    for b in range(k):
        pos, sz, conf, (r, c) = reference_update(
            cls[b, 0], reg[b], center[b], size[b], scale[b], window, instance, im_w, im_h, P
        )
        np.testing.assert_array_equal(got.center[b], pos)
        np.testing.assert_array_equal(got.size[b], sz)
        assert got.score[b] == conf
        assert tuple(got.peak_rc[b]) == (r, c)
        # the batch is the stack of single-target steps, bit for bit; (K,S,S) logits work too
        one = track_step(
            cls[b, 0][None], reg[b : b + 1], center[b], size[b], scale[b : b + 1],
            window, grid, instance, (im_w, im_h), P,
        )
        np.testing.assert_array_equal(one.center[0], got.center[b])
        np.testing.assert_array_equal(one.size[0], got.size[b])
        assert one.score[0] == got.score[b]


def test_track_step_hand_case():
    # one target, scale 1 (size 63.5 square): a confident, well-sized box 16 px right of centre
    s, instance = 16, 256
    cls = np.full((1, 1, s, s), -20.0)
    cls[0, 0, 8, 9] = 20.0  # gx = 144, gy = 128
    reg = np.full((1, 4, s, s), 31.75)
    center = np.array([[300.0, 200.0]])
    size = np.array([[63.5, 63.5]])
    scale, side = search_geometry(size, P, instance)
    assert scale[0] == 1.0 and side[0] == 256
    got = track_step(cls, reg, center, size, scale, hann_window(s), score_grid(s, instance, 16),
                     instance, (640, 480), P)
    assert tuple(got.peak_rc[0]) == (8, 9)
    np.testing.assert_allclose(got.center, [[316.0, 200.0]], rtol=F64_FEW_ULPS)
    np.testing.assert_allclose(got.size, [[63.5, 63.5]], rtol=F64_FEW_ULPS)
    assert got.score[0] == pytest.approx(1.0, abs=SIGMOID_20_TAIL)
    # clamped against a small frame
    got = track_step(cls, reg, center, size, scale, hann_window(s), score_grid(s, instance, 16),
                     instance, (50, 40), P)
    np.testing.assert_array_equal(got.center, [[50.0, 40.0]])
    np.testing.assert_array_equal(got.size, [[50.0, 40.0]])


def test_hold_invalid_keeps_previous_state_for_degenerate_predictions():
    """All-zero regression (an untrained head) gives 0/0 in the penalty; the target holds its last box."""
    params = TrackerParams()
    s = params.score_size(256)
    cls = np.zeros((2, 1, s, s))
    reg = np.stack([np.zeros((4, s, s)), np.full((4, s, s), 20.0)])
    center = np.array([[100.0, 80.0], [50.0, 60.0]])
    size = np.array([[40.0, 30.0], [20.0, 25.0]])
    scale, _ = search_geometry(size, params, 256)
    step = track_step(cls, reg, center, size, scale, hann_window(s), score_grid(s, 256, 16), 256, (320, 240), params)
    assert not np.isfinite(step.size[0]).all()
    c, sz, score, valid = hold_invalid(center, size, step)
    assert valid.tolist() == [False, True]
    assert np.array_equal(c[0], center[0]) and np.array_equal(sz[0], size[0]) and score[0] == 0.0
    assert np.array_equal(c[1], step.center[1]) and score[1] == step.score[1]
