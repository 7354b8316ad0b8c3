"""Crop maths the trainer shares with the tracker, as a small self-contained numpy module.

Training must see what inference sees, so the template and search crops are
taken exactly as the tracker takes them (REFERENCE.md, "Crop" and
"track(frame)"). The runtime has its own implementation (``ettrack.runtime.crop``);
the training code does not import the runtime's internals, so the few lines it
needs are written again here, and a test checks that both give byte-identical
crops.

Coordinates: continuous frame pixels, pixel ``i`` spanning ``[i, i+1)``; a box
``(x, y, w, h)`` has its centre at ``(x + w/2, y + h/2)`` (no half-pixel
offset, as the tracker initialises). A crop window of integer side ``sz`` with
top-left ``(xmin, ymin)`` resized to ``m`` maps a frame point ``X`` to the crop
point ``(X - xmin) * m / sz`` -- the pixel-centre convention of
``cv2.resize``, so a box mapped this way lands where its pixels land.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

__all__ = [
    "context_side",
    "template_crop_side",
    "search_crop_side",
    "round_half_away",
    "crop_window",
    "crop_patch",
    "box_to_crop",
    "xywh_to_xyxy",
    "xyxy_to_xywh",
]


def context_side(w: float, h: float, context: float = 0.5) -> float:
    """sqrt(wc*hc), wc = w + context*(w+h), hc = h + context*(w+h): the template's side before rounding."""
    p = context * (w + h)
    return float(np.sqrt((w + p) * (h + p)))


def round_half_away(x: float) -> int:
    """Python 2 rounding (halves away from zero), as the tracker rounds the search side."""
    r = np.round(x)
    if np.round(x + 1) - r != 1:  # x is a half
        return int(x + np.sign(x) * 0.5)
    return int(r)


def template_crop_side(w: float, h: float, context: float = 0.5) -> int:
    """Template side at init: round(s_z), Python 3 rounding (half to even)."""
    return int(round(context_side(w, h, context)))


def search_crop_side(
    w: float, h: float, context: float = 0.5, exemplar: int = 127, instance: int = 256, jitter: float = 1.0
) -> int:
    """Search side as the tracker computes it, ``s_z + 2*((instance-exemplar)/2)/scale``, times ``jitter``.

    ``jitter`` = 1 gives the tracker's side exactly; the trainer draws it around
    1 (the LightTrack/Ocean search-scale augmentation).
    """
    s_z = context_side(w, h, context)
    scale = exemplar / s_z
    s_x = s_z + 2 * ((instance - exemplar) / 2) / scale
    return max(1, round_half_away(s_x * jitter))


def crop_window(center: Sequence[float], side: int) -> tuple[int, int, int]:
    """(xmin, ymin, side): c = (side+1)/2, xmin = round(cx - c) (half to even); same for y."""
    sz = int(side)
    if sz != side or sz < 1:
        raise ValueError(f"crop side must be a positive integer, got {side!r}")
    c = (sz + 1) / 2
    return round(float(center[0]) - c), round(float(center[1]) - c), sz


def crop_patch(
    frame: np.ndarray, center: Sequence[float], side: int, out_size: int, pad_value: Sequence[float]
) -> np.ndarray:
    """The tracker's crop: ``side`` x ``side`` window at ``center``, outside padded, resized to ``out_size``.

    The padding colour is ``pad_value`` stored into uint8 (truncated toward
    zero, as the reference assigns its float means); the resize is
    ``cv2.resize`` (bilinear), skipped when ``side == out_size``.
    """
    if frame.ndim != 3 or frame.dtype != np.uint8:
        raise ValueError("frame must be an HxWxC uint8 array")
    h, w, ch = frame.shape
    pad = np.asarray(pad_value, dtype=np.float64).reshape(-1).astype(np.uint8)
    xmin, ymin, sz = crop_window(center, side)
    xmax, ymax = xmin + sz, ymin + sz
    x0, x1, y0, y1 = max(xmin, 0), min(xmax, w), max(ymin, 0), min(ymax, h)
    src = np.empty((sz, sz, ch), dtype=np.uint8)
    src[:] = pad
    if x0 < x1 and y0 < y1:
        src[y0 - ymin : y1 - ymin, x0 - xmin : x1 - xmin] = frame[y0:y1, x0:x1]
    if sz == out_size:
        return src
    out = cv2.resize(src, (int(out_size), int(out_size)))
    return out if out.ndim == 3 else out[:, :, None]


def box_to_crop(box_xyxy: Sequence[float], center: Sequence[float], side: int, out_size: int) -> np.ndarray:
    """A frame box (x1, y1, x2, y2) in the coordinates of the crop (float64 (4,))."""
    xmin, ymin, sz = crop_window(center, side)
    f = out_size / sz
    b = np.asarray(box_xyxy, dtype=np.float64)
    return (b - np.array([xmin, ymin, xmin, ymin], dtype=np.float64)) * f


def xywh_to_xyxy(box: Sequence[float]) -> np.ndarray:
    x, y, w, h = (float(v) for v in box)
    return np.array([x, y, x + w, y + h], dtype=np.float64)


def xyxy_to_xywh(box: Sequence[float]) -> np.ndarray:
    x1, y1, x2, y2 = (float(v) for v in box)
    return np.array([x1, y1, x2 - x1, y2 - y1], dtype=np.float64)
