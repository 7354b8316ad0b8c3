"""Square crops around a target, exactly as the reference tracker takes them.

The reference (``get_subwindow_tracking``) pads the *whole* frame with the
first frame's channel means and then slices the window out. Here only the
part of the window that lies inside the frame is padded (``cv2.copyMakeBorder``),
which gives byte-identical results without touching the rest of the frame
(docs/spec.md, "Crop"). The resize is x86 OpenCV's bilinear one on every CPU
(:mod:`ettrack.runtime.resize`), so the crops, hence the boxes, are the same on
ARM as on x86.

Pure numpy/OpenCV; no state.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from .resize import resize_linear

__all__ = ["channel_means", "crop_window", "pad_colour", "crop_patch", "crop_batch"]


def channel_means(frame: np.ndarray) -> np.ndarray:
    """Per-channel mean of an HxWxC frame, float64 of shape (C,).

    The reference's ``np.mean(im, axis=(0, 1))``: the tracker pads every crop
    of a sequence with the first frame's means. For uint8 frames the channel
    sums are integers below 2**53, hence exact in float64 in any summation
    order, so the exact sum over the pixel count is bit-identical to
    ``np.mean``; OpenCV's sum is used for that because it is much faster.
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[0] == 0 or frame.shape[1] == 0:
        raise ValueError(f"expected a non-empty HxWxC frame, got shape {frame.shape}")
    ch = frame.shape[2]
    if frame.dtype == np.uint8 and 1 <= ch <= 4:
        sums = np.array(cv2.sumElems(frame)[:ch], dtype=np.float64)
        return sums / (frame.shape[0] * frame.shape[1])
    return np.mean(frame, axis=(0, 1), dtype=np.float64)


def _as_side(side: int | float) -> int:
    """Crop side as a positive int; the reference only ever passes integral values."""
    s = float(side)
    if not np.isfinite(s) or s != int(s) or s < 1:
        raise ValueError(f"crop side must be a positive integral number, got {side!r}")
    return int(s)


def crop_window(center: Sequence[float], side: int | float) -> tuple[int, int, int]:
    """Top-left corner (xmin, ymin) and integer side of the crop window.

    c = (side+1)/2 and xmin = round(cx - c) with Python 3 rounding (half to
    even, which is also what ``np.rint`` does); the window spans
    xmin..xmin+side-1 inclusive, the same for y.
    """
    sz = _as_side(side)
    c = (sz + 1) / 2
    cx = float(center[0])
    cy = float(center[1])
    if not (np.isfinite(cx) and np.isfinite(cy)):
        raise ValueError(f"crop centre must be finite, got {(cx, cy)!r}")
    return round(cx - c), round(cy - c), sz


def pad_colour(pad_value: np.ndarray | Sequence[float], channels: int) -> np.ndarray:
    """Padding colour as uint8 (C,), cast the way numpy stores a float into uint8.

    The reference assigns the float means into a uint8 image, which truncates
    toward zero (e.g. 127.9 -> 127).
    """
    pv = np.asarray(pad_value, dtype=np.float64).reshape(-1)
    if pv.shape[0] != channels:
        raise ValueError(f"pad value has {pv.shape[0]} channels, frame has {channels}")
    return pv.astype(np.uint8)


def crop_patch(
    frame: np.ndarray,
    center: Sequence[float],
    side: int | float,
    out_size: int,
    pad_value: np.ndarray | Sequence[float],
) -> np.ndarray:
    """Square window of ``side`` pixels centred on ``center`` (x, y), resized to ``out_size``.

    Returns a new uint8 array (out_size, out_size, C). Pixels outside the frame
    take ``pad_value`` (truncated into uint8); the resize is the reference's
    ``cv2.resize(patch, (out_size, out_size))`` (bilinear, as x86 OpenCV computes
    it, on any CPU: :func:`~ettrack.runtime.resize.resize_linear`) and is skipped
    when ``side == out_size``, as in the reference.
    """
    if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.dtype != np.uint8:
        raise ValueError("frame must be an HxWxC uint8 array")
    h, w, ch = frame.shape
    if h == 0 or w == 0:
        raise ValueError(f"frame is empty: shape {frame.shape}")
    out_size = int(out_size)
    if out_size < 1:
        raise ValueError(f"out_size must be positive, got {out_size}")
    pad = pad_colour(pad_value, ch)
    xmin, ymin, sz = crop_window(center, side)
    xmax, ymax = xmin + sz, ymin + sz  # exclusive

    x0, x1 = max(xmin, 0), min(xmax, w)
    y0, y1 = max(ymin, 0), min(ymax, h)
    if x0 == xmin and y0 == ymin and x1 == xmax and y1 == ymax:
        src = frame[y0:y1, x0:x1]  # fully inside: no padding, no copy needed
    elif x0 >= x1 or y0 >= y1:
        # fully outside: all padding, and resizing a constant image changes nothing
        return np.tile(pad, (out_size, out_size, 1))
    elif ch <= 4:
        # pad only the in-frame part; the pad colour is already integral, so cv2's
        # saturating cast of the border value leaves it unchanged
        src = cv2.copyMakeBorder(
            frame[y0:y1, x0:x1], y0 - ymin, ymax - y1, x0 - xmin, xmax - x1,
            cv2.BORDER_CONSTANT, value=tuple(int(v) for v in pad),
        ).reshape(sz, sz, ch)
    else:
        src = np.empty((sz, sz, ch), dtype=np.uint8)
        src[:] = pad
        src[y0 - ymin : y1 - ymin, x0 - xmin : x1 - xmin] = frame[y0:y1, x0:x1]

    if sz == out_size:
        return np.array(src, copy=True, order="C")
    return resize_linear(src, (out_size, out_size))


def crop_batch(
    frame: np.ndarray,
    centers: np.ndarray,
    sides: np.ndarray,
    out_size: int,
    pad_value: np.ndarray | Sequence[float],
) -> np.ndarray:
    """Crops for K targets of one frame, stacked as uint8 (K, out_size, out_size, C).

    ``centers`` is (K, 2) as (x, y), ``sides`` is (K,). K is small, so this is
    a plain loop over :func:`crop_patch` into one preallocated array.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    sides = np.asarray(sides).reshape(-1)
    if sides.shape[0] != centers.shape[0]:
        raise ValueError(f"{centers.shape[0]} centres but {sides.shape[0]} sides")
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise ValueError("frame must be an HxWxC uint8 array")
    out_size = int(out_size)
    out = np.empty((centers.shape[0], out_size, out_size, frame.shape[2]), dtype=np.uint8)
    for k in range(centers.shape[0]):
        out[k] = crop_patch(frame, centers[k], sides[k], out_size, pad_value)
    return out
