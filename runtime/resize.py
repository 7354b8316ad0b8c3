"""Bilinear resize of uint8 images, bit-identical to x86 OpenCV's ``cv2.resize`` (INTER_LINEAR) on every CPU.

The reference tracker crops with ``cv2.resize`` on x86, and ettrack's exactness
is measured against it. OpenCV's other builds round differently: its aarch64
wheels give other pixels on ~16 % of a crop (one level), which moves the boxes
by 0.5 px within a few frames. So on x86-64 ettrack calls ``cv2.resize`` (the
reference itself, fastest there), and everywhere else it computes the same
integer arithmetic in numpy (docs/spec.md, "Crop"; docs/arm.md):

* per axis, ``f = float32((d + 0.5) * (1 / (dst / src)) - 0.5)``, ``s = floor(f)``,
  weights ``rint(float32(1 - (f - s)) * 2048)`` and ``rint((f - s) * 2048)``;
  columns clamp to the image (``s < 0`` or ``s >= w - 1`` take weight 2048 on the
  edge column), rows take the raw weights on clipped row indices;
* each row: ``H = S[s] * a0 + S[s + 1] * a1`` (exact, int32);
* each output: ``((b0 * (H0 >> 4)) >> 16) + ((b1 * (H1 >> 4)) >> 16) + 2) >> 2``,
  OpenCV's fixed-point vertical pass for 8-bit images;
* exactly 2x smaller on both axes OpenCV takes its area path instead: the
  mean of each 2x2 block, rounded half up (1, 3 and 4 channels) or half to even
  (its scalar path, every other channel count).

tests/test_resize.py holds the port to ``cv2.resize`` on thousands of shapes and
on real crops; ``make test-aarch64`` checks the crops on aarch64 against x86.
"""

from __future__ import annotations

import functools
import platform

import cv2
import numpy as np

__all__ = ["OPENCV_IS_REFERENCE", "resize_linear", "resize_linear_port"]

#: Whether this machine's ``cv2.resize`` is the reference itself (x86-64 builds of OpenCV), so the port is not needed.
OPENCV_IS_REFERENCE = platform.machine().lower() in ("x86_64", "amd64")

_COEF_SCALE = np.float32(2048)  # OpenCV's INTER_RESIZE_COEF_SCALE: 11 fractional bits per weight


@functools.lru_cache(maxsize=64)
def _axis(n_src: int, n_dst: int, clamp: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source index and the two fixed-point weights of each output index along one axis (OpenCV's tables)."""
    scale = 1.0 / (n_dst / n_src)  # cv::resize passes inv_scale = dst / src and inverts it: not src / dst
    f = ((np.arange(n_dst) + 0.5) * scale - 0.5).astype(np.float32)
    s = np.floor(f).astype(np.intp)
    f = f - s.astype(np.float32)
    if clamp:
        low = s < 0
        f[low], s[low] = 0, 0
        high = s >= n_src - 1
        f[high], s[high] = 0, n_src - 1
    w0 = np.rint((np.float32(1) - f) * _COEF_SCALE).astype(np.int32)
    w1 = np.rint(f * _COEF_SCALE).astype(np.int32)
    return s, w0, w1


@functools.lru_cache(maxsize=64)
def _plan(h: int, w: int, c: int, dh: int, dw: int) -> tuple[np.ndarray, ...]:
    """Gather indices and weights for one (source, destination) shape; crops of a sequence repeat their sizes."""
    sx, a0, a1 = _axis(w, dw, True)
    sy, b0, b1 = _axis(h, dh, False)
    k = np.arange(c)
    cols0 = (sx[:, None] * c + k).reshape(-1)
    cols1 = (np.minimum(sx + 1, w - 1)[:, None] * c + k).reshape(-1)
    rows0, rows1 = np.clip(sy, 0, h - 1), np.clip(sy + 1, 0, h - 1)
    rows, at = np.unique(np.concatenate([rows0, rows1]), return_inverse=True)  # each source row passes once
    return rows, cols0, cols1, np.repeat(a0, c), np.repeat(a1, c), at[:dh], at[dh:], b0[:, None], b1[:, None]


def resize_linear_port(src: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``cv2.resize(src, size)`` of x86 OpenCV, computed in numpy: the same pixels on any CPU.

    ``src`` is HxWxC uint8, ``size`` is (width, height) as for OpenCV; returns (height, width, C) uint8.
    """
    if not isinstance(src, np.ndarray) or src.ndim != 3 or src.dtype != np.uint8:
        raise ValueError("resize: expected an HxWxC uint8 array")
    h, w, c = src.shape
    dw, dh = int(size[0]), int(size[1])
    if min(h, w, c, dw, dh) < 1:
        raise ValueError(f"resize: empty source {src.shape} or size {size}")
    if w == 2 * dw and h == 2 * dh:
        s = src.astype(np.uint16)
        total = s[0::2, 0::2] + s[1::2, 0::2] + s[0::2, 1::2] + s[1::2, 1::2]
        if c in (1, 3, 4):
            return ((total + 2) >> 2).astype(np.uint8)
        return np.rint(total * np.float32(0.25)).astype(np.uint8)
    rows, cols0, cols1, a0, a1, at0, at1, b0, b1 = _plan(h, w, c, dh, dw)
    s = src.reshape(h, w * c)[rows]
    horizontal = (s[:, cols0] * a0 + s[:, cols1] * a1) >> 4
    out = ((b0 * horizontal[at0]) >> 16) + ((b1 * horizontal[at1]) >> 16)
    out += 2
    out >>= 2
    return out.astype(np.uint8).reshape(dh, dw, c)


def resize_linear(src: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear resize as the reference tracker's x86 ``cv2.resize``: OpenCV itself on x86-64, the port elsewhere.

    Returns (height, width, C) uint8; a single channel keeps its axis (``cv2.resize`` drops it).
    """
    if not OPENCV_IS_REFERENCE:
        return resize_linear_port(src, size)
    out = cv2.resize(src, (int(size[0]), int(size[1])), interpolation=cv2.INTER_LINEAR)
    return out[:, :, None] if out.ndim == 2 else out
