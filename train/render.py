"""Rendering for the synthetic data: textures, photographs, objects (sprites) and compositing.

numpy + OpenCV (no torch), and every function draws from the generator it is
given, so a scene is a pure function of its seed. The training pairs
(:mod:`.pairs`) and the evaluation clips (:mod:`.clips`) are both drawn with
this code; a ground-truth box is the box of the pixels :func:`draw` covered.
Photographs come from scikit-image when it is installed (:func:`load_photos`,
the one place that knows); without it every scene is procedural and the
random stream differs. Images are BGR, as OpenCV reads and writes them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import cv2
import numpy as np

from ettrack.common.errors import MissingExtraError
from ettrack.common.util import optional_import

__all__ = [
    "PHOTO_NAMES",
    "SHAPES",
    "Sprite",
    "Pose",
    "load_photos",
    "photos_available",
    "procedural_texture",
    "appearance",
    "stand_out",
    "make_sprite",
    "recolour",
    "draw",
    "uniquify",
    "photometric_jitter",
    "blur",
    "add_noise",
    "uniform_log",
]

# skimage.data images whose docstrings say public domain / CC0 / no known copyright restrictions.
PHOTO_NAMES = (
    "astronaut", "camera", "chelsea", "coffee", "rocket", "retina", "hubble_deep_field",
    "brick", "grass", "gravel", "coins", "immunohistochemistry", "cell", "text", "clock",
)

_MAX_PHOTO_SIDE = 640


# ----------------------------------------------------------------------------- sources


@functools.lru_cache(maxsize=1)
def load_photos() -> tuple[np.ndarray, ...]:
    """The permissively licensed skimage.data images as BGR uint8 (grey ones replicated), or () without skimage.

    The graceful fallback of the generator: without scikit-image (the
    ``train`` extra) every appearance is procedural, a different random
    stream; :func:`photos_available` says which one a run gets.
    """
    try:
        skd = optional_import("skimage.data", "train", "the generator's photographs")
    except MissingExtraError:
        return ()
    photos = []
    for name in PHOTO_NAMES:
        fn = getattr(skd, name, None)
        if fn is None:
            continue
        try:
            im = np.asarray(fn())
        except Exception:  # a file missing from this skimage build: skip it
            continue
        if im.dtype != np.uint8:
            im = (255 * (im > 0) if im.dtype == bool else np.clip(im, 0, 255)).astype(np.uint8)
        if im.ndim == 2:
            im = np.repeat(im[:, :, None], 3, axis=2)
        im = cv2.cvtColor(np.ascontiguousarray(im[:, :, :3]), cv2.COLOR_RGB2BGR)
        f = _MAX_PHOTO_SIDE / max(im.shape[:2])
        if f < 1:
            im = cv2.resize(im, (round(im.shape[1] * f), round(im.shape[0] * f)), interpolation=cv2.INTER_AREA)
        photos.append(im)
    return tuple(photos)


def photos_available() -> bool:
    """Whether scenes draw from skimage's photographs (else: procedural textures only, another stream)."""
    return len(load_photos()) > 0


def _colour(rng: np.random.Generator, lo: int = 0, hi: int = 256) -> np.ndarray:
    return rng.integers(lo, hi, 3).astype(np.float32)


def _blobs(rng: np.random.Generator, h: int, w: int, scale: float, lo: int = 0, hi: int = 256) -> np.ndarray:
    small = rng.integers(lo, hi, (max(2, int(h / scale)), max(2, int(w / scale)), 3)).astype(np.uint8)
    out = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(out, (0, 0), max(0.5, scale / 3)).astype(np.float32)


def procedural_texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A random texture (h, w, 3) uint8: blobs, multi-octave noise, stripes, checkers, gradient or clutter."""
    h, w = max(2, int(h)), max(2, int(w))
    kind = int(rng.integers(0, 6))
    if kind == 0:  # colour blobs
        img = _blobs(rng, h, w, float(rng.uniform(3, 40)))
    elif kind == 1:  # multi-octave noise around a base colour
        img = np.zeros((h, w, 3), np.float32) + _colour(rng, 40, 220)
        amp = float(rng.uniform(40, 90))
        for scale in (48.0, 16.0, 5.0):
            if scale < min(h, w):
                img += (_blobs(rng, h, w, scale) - 128.0) * (amp / 128.0)
            amp *= 0.55
    elif kind in (2, 3):  # stripes / checkers, rotated
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        a = float(rng.uniform(0, np.pi))
        period = float(rng.uniform(4, 40))
        u = (xx * np.cos(a) + yy * np.sin(a)) / period
        if kind == 2:
            t = 0.5 + 0.5 * np.sin(2 * np.pi * u)
            if rng.random() < 0.5:
                t = (t > 0.5).astype(np.float32)
        else:
            v = (-xx * np.sin(a) + yy * np.cos(a)) / period
            t = ((np.floor(u) + np.floor(v)) % 2).astype(np.float32)
        c0, c1 = _colour(rng), _colour(rng)
        img = c0 + t[:, :, None] * (c1 - c0)
        img += _blobs(rng, h, w, 6) * 0.15 - 19
    elif kind == 4:  # linear gradient with a little noise
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        a = float(rng.uniform(0, 2 * np.pi))
        u = xx * np.cos(a) + yy * np.sin(a)
        u = (u - u.min()) / max(1e-6, float(u.max() - u.min()))
        c0, c1 = _colour(rng), _colour(rng)
        img = c0 + u[:, :, None] * (c1 - c0) + (_blobs(rng, h, w, 8) - 128) * 0.2
    else:  # clutter of random shapes on a blob background
        img = _blobs(rng, h, w, float(rng.uniform(10, 50)), 30, 220)
        n = int(rng.integers(5, 30))
        for _ in range(n):
            col = tuple(float(c) for c in _colour(rng))
            cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
            r = int(rng.integers(2, max(3, min(h, w) // 6)))
            if rng.random() < 0.5:
                cv2.circle(img, (cx, cy), r, col, -1)
            else:
                cv2.rectangle(img, (cx - r, cy - r // 2), (cx + r, cy + r // 2), col, -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _photo_patch(rng: np.random.Generator, photo: np.ndarray, h: int, w: int) -> np.ndarray:
    """A random crop of ``photo`` with the aspect ratio of (h, w), at a random zoom, resized to (h, w)."""
    ph, pw = photo.shape[:2]
    zoom = float(np.exp(rng.uniform(np.log(0.4), np.log(1.6))))
    ch = min(ph, max(4.0, h * zoom))
    cw = ch * w / h
    if cw > pw:
        cw = float(pw)
        ch = cw * h / w
    ch, cw = max(2, int(ch)), max(2, int(cw))
    y0 = int(rng.integers(0, ph - ch + 1))
    x0 = int(rng.integers(0, pw - cw + 1))
    patch = photo[y0 : y0 + ch, x0 : x0 + cw]
    if rng.random() < 0.5:
        patch = patch[:, ::-1]
    interp = cv2.INTER_AREA if ch > h else cv2.INTER_LINEAR
    out = cv2.resize(np.ascontiguousarray(patch), (w, h), interpolation=interp)
    if np.array_equal(out[..., 0], out[..., 1]) and np.array_equal(out[..., 1], out[..., 2]):  # grey: tint it
        out = np.clip(out.astype(np.float32) * rng.uniform(0.55, 1.25, 3).astype(np.float32), 0, 255).astype(np.uint8)
    return out


def appearance(rng: np.random.Generator, h: int, w: int, photo_prob: float, avoid: int = -1) -> tuple[np.ndarray, int]:
    """A photo crop or a texture of (h, w), and which photo it came from (-1: a texture); never photo ``avoid``."""
    photos = load_photos()
    if photos and rng.random() < photo_prob:
        choices = [i for i in range(len(photos)) if i != avoid] or [0]
        k = choices[int(rng.integers(0, len(choices)))]
        return _photo_patch(rng, photos[k], h, w), k
    return procedural_texture(rng, h, w), -1


# ----------------------------------------------------------------------------- objects


@dataclass
class Sprite:
    """An object's appearance at its base size: colours (h, w, 3) uint8 and silhouette (h, w) uint8 0/255."""

    image: np.ndarray
    mask: np.ndarray


SHAPES = {"rect": 0.4, "ellipse": 0.3, "polygon": 0.3}  # silhouettes and their odds


def _silhouette(rng: np.random.Generator, h: int, w: int, shapes: Sequence[str] = tuple(SHAPES)) -> np.ndarray:
    mask = np.zeros((h, w), np.uint8)
    odds = np.array([SHAPES[k] for k in shapes], np.float64)
    kind = shapes[int(rng.choice(len(shapes), p=odds / odds.sum()))] if len(shapes) > 1 else shapes[0]
    if kind == "rect":
        mask[:] = 255
    elif kind == "ellipse":
        cv2.ellipse(mask, (((w - 1) / 2, (h - 1) / 2), (float(w), float(h)), 0.0), 255, -1)
    else:  # star-convex polygon stretched to touch the four sides
        n = int(rng.integers(5, 12))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.55, 1.0, n)
        px, py = rad * np.cos(ang), rad * np.sin(ang)
        px = (px - px.min()) / max(1e-6, np.ptp(px)) * (w - 1)
        py = (py - py.min()) / max(1e-6, np.ptp(py)) * (h - 1)
        cv2.fillPoly(mask, [np.round(np.stack([px, py], 1)).astype(np.int32)], 255)
    return mask


def make_sprite(
    rng: np.random.Generator, w: int, h: int, photo_prob: float = 0.6, solid_colour: Sequence[int] | None = None,
    shapes: Sequence[str] = tuple(SHAPES), avoid: int = -1,
) -> Sprite:
    """A new object of base size (w, h): textured (photo or procedural), with structure and a silhouette."""
    w, h = max(2, int(round(w))), max(2, int(round(h)))
    mask = _silhouette(rng, h, w, shapes)
    if solid_colour is not None:
        img = np.empty((h, w, 3), np.uint8)
        img[:] = np.asarray(solid_colour, np.uint8)
        return Sprite(img, mask)
    img, _ = appearance(rng, h, w, photo_prob, avoid)
    if rng.random() < 0.5:  # distinctive parts: a border or a few inner shapes
        img = img.copy()
        if rng.random() < 0.5:
            t = max(1, int(min(w, h) * rng.uniform(0.04, 0.12)))
            cv2.rectangle(img, (0, 0), (w - 1, h - 1), tuple(int(c) for c in rng.integers(0, 256, 3)), t)
        else:
            for _ in range(int(rng.integers(1, 4))):
                r = max(1, int(min(w, h) * rng.uniform(0.08, 0.25)))
                c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
                cv2.circle(img, c, r, tuple(int(v) for v in rng.integers(0, 256, 3)), -1)
    return Sprite(img, mask)


def recolour(sprite: Sprite, rng: np.random.Generator, strength: float = 1.0) -> Sprite:
    """A look-alike of ``sprite``: same pattern and silhouette, other colours and brightness."""
    f = sprite.image.astype(np.float32)
    if rng.random() < 0.5:
        f = f[:, :, rng.permutation(3)]
    f = f * np.exp(rng.normal(0, 0.3 * strength, 3)).astype(np.float32) + float(rng.normal(0, 25 * strength))
    mask = sprite.mask
    if rng.random() < 0.3:
        f, mask = f[:, ::-1], mask[:, ::-1]
    return Sprite(np.clip(f, 0, 255).astype(np.uint8), np.ascontiguousarray(mask))


def stand_out(sprite: Sprite, background_mean: np.ndarray, min_distance: float, rng: np.random.Generator) -> None:
    """Shift the sprite's colours (in place) until its mean is at least ``min_distance`` from the background's.

    A target cut from a texture much like the background would be invisible;
    this keeps every target visible, distractors and occluders are left as drawn.
    """
    m = sprite.mask > 0
    if min_distance <= 0 or not m.any():
        return
    f = sprite.image.astype(np.float32)
    mean = f[m].mean(axis=0)
    bg = np.asarray(background_mean, np.float32)
    d = float(np.linalg.norm(mean - bg))
    if d >= min_distance:
        return
    direction = (mean - bg) / d if d > 1e-3 else rng.normal(0, 1, 3).astype(np.float32)
    direction /= max(1e-6, float(np.linalg.norm(direction)))
    # go the way that has room: towards the far end of the colour cube
    if np.any((mean + direction * min_distance < 0) | (mean + direction * min_distance > 255)):
        direction = np.where(bg > 127, -1.0, 1.0).astype(np.float32) / np.sqrt(3)
    f += direction * (min_distance - d + 5)
    sprite.image[:] = np.clip(f, 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- compositing


class Pose(NamedTuple):
    """Where an object is drawn: centre (frame px), size of its base box (w, h) in frame px, rotation (degrees)."""

    cx: float
    cy: float
    w: float
    h: float
    angle: float


def draw(frame: np.ndarray, sprite: Sprite, pose: Pose, alpha_only: bool = False) -> np.ndarray | None:
    """Draw ``sprite`` into ``frame`` (in place) at ``pose``; return its box (x1, y1, x2, y2) in frame px, or None.

    The box is the bounding box of the frame pixels the silhouette covers
    (pixel ``i`` spans ``[i, i+1)``); pixels outside the frame do not count.
    """
    fh, fw = frame.shape[:2]
    sh, sw = sprite.mask.shape
    sx, sy = pose.w / sw, pose.h / sh
    a = math.radians(pose.angle)
    ca, sa = math.cos(a), math.sin(a)
    lin = np.array([[ca * sx, -sa * sy], [sa * sx, ca * sy]])
    # continuous: P = lin (p - c0) + c; pixel indices are continuous coordinates - 0.5
    c0 = np.array([sw / 2, sh / 2])
    t = np.array([pose.cx, pose.cy]) + lin @ (np.array([0.5, 0.5]) - c0) - 0.5
    corners = np.array([[0, 0], [sw, 0], [0, sh], [sw, sh]], np.float64)
    pts = (corners - c0) @ lin.T + np.array([pose.cx, pose.cy])
    x0 = max(0, int(math.floor(pts[:, 0].min())) - 1)
    y0 = max(0, int(math.floor(pts[:, 1].min())) - 1)
    x1 = min(fw, int(math.ceil(pts[:, 0].max())) + 1)
    y1 = min(fh, int(math.ceil(pts[:, 1].max())) + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    m = np.concatenate([lin, (t - np.array([x0, y0]))[:, None]], axis=1)
    dsize = (x1 - x0, y1 - y0)
    mask = cv2.warpAffine(sprite.mask, m, dsize, flags=cv2.INTER_LINEAR, borderValue=0) >= 128
    if not mask.any():
        return None
    if not alpha_only:
        img = cv2.warpAffine(sprite.image, m, dsize, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        roi = frame[y0:y1, x0:x1]
        roi[mask] = img[mask]
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return np.array([x0 + cols[0], y0 + rows[0], x0 + cols[-1] + 1, y0 + rows[-1] + 1], dtype=np.float64)


def uniquify(img: np.ndarray, colour: Sequence[int] | None) -> np.ndarray:
    """Change the pixels of ``img`` that have exactly ``colour`` by one level (in place), so that colour stays the target's."""
    if colour is not None:
        img[np.all(img == np.asarray(colour, np.uint8), axis=2)] ^= 1
    return img


# ----------------------------------------------------------------------------- degradations


def photometric_jitter(img: np.ndarray, rng: np.random.Generator, strength: float) -> np.ndarray:
    """Brightness, contrast, per-channel gain and saturation jitter (strength 0 = none)."""
    if strength <= 0:
        return img
    f = img.astype(np.float32)
    gain = np.exp(rng.normal(0, 0.08 * strength, 3)).astype(np.float32)
    contrast = float(np.exp(rng.normal(0, 0.15 * strength)))
    bright = float(rng.normal(0, 18 * strength))
    mean = f.mean(axis=(0, 1), keepdims=True)
    f = (f - mean) * contrast + mean * gain + bright
    sat = float(np.clip(1 + rng.normal(0, 0.25 * strength), 0, 2))
    grey = f.mean(axis=2, keepdims=True)
    f = grey + (f - grey) * sat
    return np.clip(f, 0, 255).astype(np.uint8)


def blur(img: np.ndarray, rng: np.random.Generator, max_sigma: float) -> np.ndarray:
    """Gaussian blur or a motion blur along a random direction (even odds): out-of-focus and fast-moving crops."""
    if rng.random() < 0.5:
        return cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.4, max_sigma)))
    k = int(rng.integers(3, 2 * int(max_sigma) + 6)) | 1  # motion blur: a line kernel
    kern = np.zeros((k, k), np.float32)
    kern[k // 2, :] = 1.0 / k
    m = cv2.getRotationMatrix2D(((k - 1) / 2, (k - 1) / 2), float(rng.uniform(0, 180)), 1.0)
    kern = cv2.warpAffine(kern, m, (k, k))
    return cv2.filter2D(img, -1, kern / max(1e-6, kern.sum()))


def add_noise(img: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """Gaussian pixel noise of std ``sigma`` (0 = none, no draw): sensor noise, and no two frames alike."""
    if sigma <= 0:
        return img
    n = rng.normal(0, sigma, img.shape).astype(np.float32)
    return np.clip(img.astype(np.float32) + n, 0, 255).astype(np.uint8)


def uniform_log(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A log-uniform draw in [lo, hi]: sizes and aspect ratios, where a factor matters, not a difference."""
    return float(np.exp(rng.uniform(math.log(lo), math.log(hi))))
