"""Tests of ettrack.runtime.crop against a naive copy of the reference crop."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ettrack.runtime.crop import channel_means, crop_batch, crop_patch, crop_window, pad_colour


def naive_subwindow(im, pos, model_sz, original_sz, avg_chans):
    """The reference's get_subwindow_tracking: pad the whole frame, then slice."""
    sz = original_sz
    im_sz = im.shape
    c = (original_sz + 1) / 2
    context_xmin = round(pos[0] - c)
    context_xmax = context_xmin + sz - 1
    context_ymin = round(pos[1] - c)
    context_ymax = context_ymin + sz - 1
    left_pad = int(max(0.0, -context_xmin))
    top_pad = int(max(0.0, -context_ymin))
    right_pad = int(max(0.0, context_xmax - im_sz[1] + 1))
    bottom_pad = int(max(0.0, context_ymax - im_sz[0] + 1))
    context_xmin = context_xmin + left_pad
    context_xmax = context_xmax + left_pad
    context_ymin = context_ymin + top_pad
    context_ymax = context_ymax + top_pad
    r, c, k = im.shape
    if any([top_pad, bottom_pad, left_pad, right_pad]):
        te_im = np.zeros((r + top_pad + bottom_pad, c + left_pad + right_pad, k), np.uint8)
        te_im[top_pad : top_pad + r, left_pad : left_pad + c, :] = im
        if top_pad:
            te_im[0:top_pad, left_pad : left_pad + c, :] = avg_chans
        if bottom_pad:
            te_im[r + top_pad :, left_pad : left_pad + c, :] = avg_chans
        if left_pad:
            te_im[:, 0:left_pad, :] = avg_chans
        if right_pad:
            te_im[:, c + left_pad :, :] = avg_chans
        patch = te_im[
            int(context_ymin) : int(context_ymax + 1), int(context_xmin) : int(context_xmax + 1), :
        ]
    else:
        patch = im[
            int(context_ymin) : int(context_ymax + 1), int(context_xmin) : int(context_xmax + 1), :
        ]
    if not np.array_equal(model_sz, original_sz):
        patch = cv2.resize(patch, (model_sz, model_sz))
    return patch


@st.composite
def crop_cases(draw):
    h = draw(st.integers(1, 40))
    w = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    frame = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    side = draw(st.integers(1, 3 * max(h, w)))
    reach = 2 * max(h, w) + side
    # centres on the half-pixel lattice hit the rounding ties; others are arbitrary
    cx = draw(st.one_of(st.integers(-2 * reach, 2 * reach).map(lambda v: v / 2),
                        st.floats(-reach, reach, allow_nan=False)))
    cy = draw(st.one_of(st.integers(-2 * reach, 2 * reach).map(lambda v: v / 2),
                        st.floats(-reach, reach, allow_nan=False)))
    out = draw(st.one_of(st.just(side), st.integers(1, 64)))
    pad = np.array(draw(st.lists(st.floats(0, 255.99), min_size=3, max_size=3)))
    return frame, (cx, cy), side, out, pad


@settings(max_examples=400, deadline=None)
@given(crop_cases())
def test_crop_patch_matches_naive_reference(case):
    frame, center, side, out, pad = case
    want = naive_subwindow(frame, np.array(center), out, side, pad)
    got = crop_patch(frame, center, side, out, pad)
    assert got.dtype == np.uint8
    assert got.shape == (out, out, 3)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=60, deadline=None)
@given(crop_cases())
def test_float_side_gives_same_crop(case):
    frame, center, side, out, pad = case
    np.testing.assert_array_equal(
        crop_patch(frame, center, float(side), out, pad), crop_patch(frame, center, side, out, pad)
    )


def test_round_half_to_even_of_window_corner():
    # side 4: c = 2.5; cx - c = 0.5 -> 0 (even), 1.5 -> 2, 2.5 -> 2, -0.5 -> 0 (-0)
    assert crop_window((3.0, 3.0), 4)[:2] == (0, 0)
    assert crop_window((4.0, 5.0), 4)[:2] == (2, 2)
    assert crop_window((5.0, 2.0), 4)[:2] == (2, 0)
    # numpy floats round the same way
    assert crop_window((np.float64(4.0), np.float64(5.0)), 4)[:2] == (2, 2)
    # half away from zero would give 1 and 3: make sure the patch shows it
    frame = np.arange(10 * 10 * 3, dtype=np.uint8).reshape(10, 10, 3)
    got = crop_patch(frame, (3.0, 4.0), 4, 4, np.zeros(3))
    np.testing.assert_array_equal(got, frame[2:6, 0:4])


def test_pad_value_truncates_toward_zero():
    np.testing.assert_array_equal(pad_colour([127.9, 0.999, 255.5], 3), [127, 0, 255])
    frame = np.full((2, 2, 3), 7, np.uint8)
    got = crop_patch(frame, (50.0, 50.0), 5, 5, np.array([10.99, 20.5, 30.01]))
    assert (got == np.array([10, 20, 30], np.uint8)).all()


def test_window_entirely_outside_each_side():
    frame = np.random.default_rng(0).integers(0, 256, (12, 9, 3), dtype=np.uint8)
    pad = np.array([1.5, 2.5, 3.5])
    for center in [(-30.0, 5.0), (40.0, 5.0), (4.0, -30.0), (4.0, 40.0), (-1e6, 1e6)]:
        got = crop_patch(frame, center, 6, 6, pad)
        assert (got == np.array([1, 2, 3], np.uint8)).all(), center
        resized = crop_patch(frame, center, 6, 13, pad)
        assert resized.shape == (13, 13, 3)
        assert (resized == np.array([1, 2, 3], np.uint8)).all()


def test_one_pixel_frame():
    frame = np.array([[[200, 100, 50]]], np.uint8)
    pad = np.array([1.0, 2.0, 3.0])
    got = crop_patch(frame, (0.5, 0.5), 3, 3, pad)
    # c = 2, xmin = round(-1.5) = -2: the pixel lands at column/row 2
    want = np.empty((3, 3, 3), np.uint8)
    want[:] = [1, 2, 3]
    want[2, 2] = [200, 100, 50]
    np.testing.assert_array_equal(got, want)
    # side 1: c = 1, so the centre (1, 1) picks pixel (0, 0) and (0, 0) picks padding
    np.testing.assert_array_equal(crop_patch(frame, (1.0, 1.0), 1, 1, pad), frame)
    np.testing.assert_array_equal(crop_patch(frame, (0.0, 0.0), 1, 1, pad), [[[1, 2, 3]]])
    for center in [(0.5, 0.5), (1.0, 1.0), (0.0, 0.0), (1.5, -0.5)]:
        for side, out in [(1, 1), (1, 5), (3, 3), (2, 7)]:
            np.testing.assert_array_equal(
                crop_patch(frame, center, side, out, pad),
                naive_subwindow(frame, np.array(center), out, side, pad),
            )


def test_inside_crop_is_a_copy_and_exact():
    frame = np.random.default_rng(1).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    # c = 4.5: xmin = round(10.5) = 10 (half to even), ymin = round(5.5) = 6
    got = crop_patch(frame, (15.0, 10.0), 8, 8, np.zeros(3))
    np.testing.assert_array_equal(got, frame[6:14, 10:18])
    got[:] = 0
    assert frame[6:14, 10:18].any()


def test_non_contiguous_frame():
    base = np.random.default_rng(2).integers(0, 256, (25, 31, 3), dtype=np.uint8)
    view = base[:, ::-1, ::-1]  # e.g. a BGR->RGB view
    pad = channel_means(view)
    for center, side, out in [((10.0, 12.0), 9, 17), ((1.0, 1.0), 9, 17), ((15.0, 12.0), 40, 40)]:
        np.testing.assert_array_equal(
            crop_patch(view, center, side, out, pad),
            naive_subwindow(np.ascontiguousarray(view), np.array(center), out, side, pad),
        )


def test_channel_means():
    frame = np.zeros((2, 3, 3), np.uint8)
    frame[..., 0] = 255
    frame[0, 0, 1] = 6
    frame[..., 2] = [[1, 2, 3], [4, 5, 6]]
    np.testing.assert_array_equal(channel_means(frame), [255.0, 1.0, 3.5])
    big = np.random.default_rng(3).integers(0, 256, (123, 77, 3), dtype=np.uint8)
    want = big.reshape(-1, 3).astype(np.int64).sum(0) / (123 * 77)
    np.testing.assert_array_equal(channel_means(big), want)
    assert channel_means(big).dtype == np.float64


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 60), st.integers(1, 60), st.sampled_from([1, 3, 4, 5]), st.integers(0, 2**32 - 1))
def test_channel_means_bit_identical_to_np_mean(h, w, ch, seed):
    frame = np.random.default_rng(seed).integers(0, 256, (h, w, ch), dtype=np.uint8)
    np.testing.assert_array_equal(channel_means(frame), np.mean(frame, axis=(0, 1)))
    view = frame[::-1, :, ::-1]
    np.testing.assert_array_equal(channel_means(view), np.mean(frame, axis=(0, 1))[::-1])


@pytest.mark.parametrize("ch", [1, 4, 5])
def test_other_channel_counts(ch):
    rng = np.random.default_rng(ch)
    frame = rng.integers(0, 256, (13, 17, ch), dtype=np.uint8)
    pad = rng.uniform(0, 255, ch)
    for center, side, out in [((8.0, 6.0), 5, 9), ((0.5, 12.5), 11, 11), ((-40.0, 3.0), 4, 6), ((9.0, 7.0), 30, 8)]:
        got = crop_patch(frame, center, side, out, pad)
        assert got.shape == (out, out, ch)
        want = naive_subwindow(frame, np.array(center), out, side, pad)
        np.testing.assert_array_equal(got, want.reshape(out, out, ch))


def test_crop_batch_stacks_single_crops():
    frame = np.random.default_rng(4).integers(0, 256, (40, 50, 3), dtype=np.uint8)
    pad = channel_means(frame)
    centers = np.array([[10.0, 10.0], [49.5, 0.5], [-100.0, 20.0]])
    sides = np.array([12, 31, 5])
    got = crop_batch(frame, centers, sides, 16, pad)
    assert got.shape == (3, 16, 16, 3) and got.dtype == np.uint8
    for k in range(3):
        np.testing.assert_array_equal(got[k], crop_patch(frame, centers[k], sides[k], 16, pad))
    assert crop_batch(frame, np.zeros((0, 2)), np.zeros(0), 16, pad).shape == (0, 16, 16, 3)


@pytest.mark.parametrize("side", [0, -3, 2.5, float("nan")])
def test_bad_side_rejected(side):
    with pytest.raises(ValueError):
        crop_patch(np.zeros((4, 4, 3), np.uint8), (2.0, 2.0), side, 4, np.zeros(3))


def test_bad_inputs_rejected():
    with pytest.raises(ValueError):
        crop_patch(np.zeros((4, 4, 3), np.float32), (2.0, 2.0), 3, 4, np.zeros(3))
    with pytest.raises(ValueError):
        crop_patch(np.zeros((4, 4, 3), np.uint8), (2.0, 2.0), 3, 4, np.zeros(2))
    with pytest.raises(ValueError):
        crop_patch(np.zeros((4, 4, 3), np.uint8), (float("inf"), 2.0), 3, 4, np.zeros(3))
    with pytest.raises(ValueError):
        crop_batch(np.zeros((4, 4, 3), np.uint8), np.zeros((2, 2)), np.ones(3), 4, np.zeros(3))
