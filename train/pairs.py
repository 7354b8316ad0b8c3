"""Training pairs: a template crop and a search crop of one synthetic scene, with the target's boxes.

A pair is two frames of one scene rendered with :mod:`.render`; the crops are
taken with the runtime's own crop code (``ettrack.runtime.crop``,
``track_math``), so training sees what inference sees. Only the search-scale
jitter (:func:`search_side`) and the box mapped into crop coordinates
(:func:`box_to_crop`) are the generator's own (docs/spec.md, "Training
crops"). Pair ``j`` of step ``s`` of a run seeded ``seed`` is a pure function
of ``pair_rng(seed, (s, j))``, a stream (``PAIR_STREAM``) that no clip shares.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import cv2
import numpy as np

from ettrack.common.params import TrackerParams
from ettrack.runtime import crop as rt_crop
from ettrack.runtime import track_math as rt_math

from .render import (
    SHAPES,
    Pose,
    add_noise,
    appearance,
    blur,
    draw,
    make_sprite,
    photometric_jitter,
    recolour,
    stand_out,
    uniform_log,
    uniquify,
)

__all__ = ["PAIR_STREAM", "NEGATIVE_KINDS", "PairConfig", "Pair", "pair_rng", "sample_pair", "make_pair", "crop_params",
           "search_side", "box_to_crop"]

# First entry of the seed sequences of training pairs: pairs and evaluation clips never share a stream.
PAIR_STREAM = 0x7EA1

#: The negative pairs' search frames (docs/training.md, "Negative pairs"): the target not in the frame, hidden
#: completely by an occluder, replaced at its place by an object of another kind, or another scene altogether
#: (a cut, DaSiamRPN's pairs from two videos). Their crops are taken where the target would be.
NEGATIVE_KINDS = ("absent", "occluded", "replaced", "scene")


# ----------------------------------------------------------------------------- crops


def crop_params(cfg: PairConfig) -> TrackerParams:
    """The tracker constants that the crops of ``cfg`` use (template side and context)."""
    return TrackerParams(template_size=cfg.template_size, context_amount=cfg.context)


def search_side(w: float, h: float, cfg: PairConfig, jitter: float = 1.0) -> int:
    """The search-crop side for a (w, h) target, with the unrounded side scaled by ``jitter`` before rounding.

    ``jitter`` = 1 gives the side ``track_math.search_geometry`` gives the
    tracker (a test checks it); the trainer draws it around 1, the
    LightTrack / Ocean search-scale augmentation, which the runtime has no
    use for. The unrounded side is the tracker's ``s_z + 2 * pad``
    (docs/spec.md, "Search crop"), rounded with the tracker's rounding.
    """
    p = crop_params(cfg)
    size = np.array([[w, h]], dtype=np.float64)
    s_z = rt_math.context_side(size, p.context_amount)
    scale = p.template_size / s_z
    s_x = s_z + 2 * ((cfg.search_size - p.template_size) / 2) / scale
    return max(1, int(rt_math.round_half_away(s_x * jitter)[0]))


def box_to_crop(box_xyxy: Sequence[float], center: Sequence[float], side: int, out_size: int) -> np.ndarray:
    """A frame box (x1, y1, x2, y2) in the coordinates of the crop ``rt_crop.crop_patch`` takes (float64 (4,)).

    A window of side ``sz`` with top-left ``(xmin, ymin)`` resized to ``m``
    maps a frame point ``X`` (pixel ``i`` spanning ``[i, i+1)``) to
    ``(X - xmin) * m / sz``: the pixel-centre convention of ``cv2.resize``,
    so a box mapped this way lands where its pixels land.
    """
    xmin, ymin, sz = rt_crop.crop_window(center, side)
    f = out_size / sz
    b = np.asarray(box_xyxy, dtype=np.float64)
    return (b - np.array([xmin, ymin, xmin, ymin], dtype=np.float64)) * f


# ----------------------------------------------------------------------------- pairs


@dataclass(frozen=True)
class PairConfig:
    """Knobs of the pair generator (sizes in frame pixels unless noted)."""

    template_size: int = 127
    search_size: int = 256
    context: float = 0.5
    shift: float = 64.0  # max search-crop shift of the target from the crop centre, search px, per axis
    scale_jitter: float = 0.18  # search side times U(1 - s, 1 + s)
    template_shift: float = 4.0  # template px (Ocean: 4)
    template_scale: float = 0.05  # (Ocean: 0.05)
    frame_height: tuple[int, int] = (240, 480)
    frame_aspect: tuple[float, float] = (1.0, 1.6)
    target_size: tuple[float, float] = (16.0, 160.0)  # sqrt(w*h), log-uniform
    target_aspect: float = 3.0  # w/h in [1/a, a], log-uniform
    rotation: float = 12.0  # degrees, std of the object's rotation
    motion: float = 0.3  # std of the object's motion between the frames, in target sizes
    camera_motion: float = 0.15  # std of the camera pan, in target sizes
    size_change: float = 0.1  # std of log scale change
    aspect_change: float = 0.08  # std of log aspect change
    rotation_change: float = 6.0  # degrees
    max_distractors: int = 3
    similar_prob: float = 0.6  # a distractor is a recoloured copy of the target
    occlusion_prob: float = 0.25
    max_occlusion: float = 0.5  # fraction of the target box covered
    photo_prob: float = 0.6  # appearance from a photo (if skimage is there) rather than a texture
    photometric: float = 1.0  # strength of the colour jitter on the crops (0 = none)
    blur_prob: float = 0.2
    max_blur: float = 2.0
    noise: float = 3.0  # std of pixel noise on the crops
    gray_prob: float = 0.05
    solid_colour: tuple[int, int, int] | None = None  # draw the target in one colour (tests)
    shapes: tuple[str, ...] = tuple(SHAPES)  # the target's possible silhouettes
    min_contrast: float = 25.0  # least distance between the target's and the background's mean colours


class Pair(NamedTuple):
    """One training pair and everything known of it: the two crops, the target's box in each, and in its frame."""

    template: np.ndarray  # (127, 127, 3) uint8 BGR
    search: np.ndarray  # (256, 256, 3) uint8 BGR
    search_box: np.ndarray  # (4,) x1, y1, x2, y2 in search-crop px
    template_box: np.ndarray  # (4,) x1, y1, x2, y2 in template-crop px
    frame_boxes: np.ndarray  # (2, 4) the target's boxes in the template and search frames (xyxy)
    negative: str | None = None  # one of NEGATIVE_KINDS: the search crop does not show the target (boxes: where
    # it would be)


def pair_rng(seed: int, index: int | Sequence[int] = ()) -> np.random.Generator:
    """The generator of training pair ``index`` of the run seeded ``seed`` (a stream disjoint from clips)."""
    idx = [int(index)] if isinstance(index, (int, np.integer)) else [int(i) for i in index]
    return np.random.default_rng([PAIR_STREAM, int(seed), *idx])


def _scene(rng: np.random.Generator, cfg: PairConfig) -> tuple[int, int, float, float]:
    """A pair's frame size and the target's base box (fh, fw, w, h): the target at most 60 % of the frame."""
    fh = int(rng.integers(cfg.frame_height[0], cfg.frame_height[1] + 1))
    fw = int(round(fh * rng.uniform(*cfg.frame_aspect)))
    size = uniform_log(rng, *cfg.target_size)
    aspect = uniform_log(rng, 1 / cfg.target_aspect, cfg.target_aspect)
    w, h = size * math.sqrt(aspect), size / math.sqrt(aspect)
    f = min(1.0, 0.6 * fw / w, 0.6 * fh / h)
    return fh, fw, w * f, h * f


def _place_distractor(rng: np.random.Generator, target: Pose, spread: float) -> tuple[float, float]:
    """A distractor's centre near the target: 0.9 to ``spread`` target sizes beyond its half-extent, any direction."""
    size = math.sqrt(target.w * target.h)
    ang = rng.uniform(0, 2 * np.pi)
    d = rng.uniform(0.9, spread) * size + 0.5 * max(target.w, target.h)
    return target.cx + d * math.cos(ang), target.cy + d * math.sin(ang)


def _occlude(
    frame: np.ndarray, box: np.ndarray, rng: np.random.Generator, fraction: float, photo_prob: float,
    avoid: Sequence[int] | None = None,
) -> None:
    """Cover about ``fraction`` of ``box`` from one side with a textured rectangle or ellipse (in place)."""
    x1, y1, x2, y2 = box
    bw, bh = x2 - x1, y2 - y1
    side = int(rng.integers(0, 4))
    if side < 2:  # from the left or the right
        ow, oh = bw * fraction, bh * rng.uniform(1.0, 1.6)
        ox = x1 - 0.3 * ow if side == 0 else x2 - 0.7 * ow
        ow *= 1.3
        oy = (y1 + y2) / 2 - oh / 2 + rng.uniform(-0.2, 0.2) * bh
    else:  # from the top or the bottom
        ow, oh = bw * rng.uniform(1.0, 1.6), bh * fraction
        oy = y1 - 0.3 * oh if side == 2 else y2 - 0.7 * oh
        oh *= 1.3
        ox = (x1 + x2) / 2 - ow / 2 + rng.uniform(-0.2, 0.2) * bw
    sprite = make_sprite(rng, max(2, ow), max(2, oh), photo_prob)
    uniquify(sprite.image, avoid)
    if rng.random() < 0.6:
        sprite.mask[:] = 255
    draw(frame, sprite, Pose(ox + ow / 2, oy + oh / 2, ow, oh, float(rng.normal(0, 8))))


def _cover(frame: np.ndarray, box: np.ndarray, rng: np.random.Generator, photo_prob: float,
           avoid: Sequence[int] | None = None) -> None:
    """Hide ``box`` completely (in place): an opaque upright rectangle 1.15 to 1.5 times its size, centred on it
    to within 5 % of its side, so every pixel of the box is under it."""
    x1, y1, x2, y2 = box
    bw, bh = x2 - x1, y2 - y1
    ow, oh = bw * rng.uniform(1.15, 1.5) + 2, bh * rng.uniform(1.15, 1.5) + 2
    cx = (x1 + x2) / 2 + rng.uniform(-0.05, 0.05) * bw
    cy = (y1 + y2) / 2 + rng.uniform(-0.05, 0.05) * bh
    sprite = make_sprite(rng, ow, oh, photo_prob)
    uniquify(sprite.image, avoid)
    sprite.mask[:] = 255
    draw(frame, sprite, Pose(cx, cy, ow, oh, 0.0))


def _negative_search_frame(
    frames: list[np.ndarray], target, pose1: Pose, rng: np.random.Generator, cfg: PairConfig, kind: str, bg_src: int,
) -> np.ndarray | None:
    """Make ``frames[1]`` a search frame of negative ``kind`` (in place); return where the target's box would be."""
    fh, fw = frames[1].shape[:2]
    if kind == "scene":
        other, _ = appearance(rng, fh, fw, cfg.photo_prob, avoid=bg_src)
        for _ in range(int(rng.integers(0, cfg.max_distractors + 1))):
            dsize = math.sqrt(pose1.w * pose1.h) * float(np.exp(rng.normal(0, 0.35)))
            da = uniform_log(rng, 1 / cfg.target_aspect, cfg.target_aspect)
            dw, dh = dsize * math.sqrt(da), dsize / math.sqrt(da)
            dx, dy = _place_distractor(rng, pose1, 2.2) if rng.random() < 0.7 else (pose1.cx, pose1.cy)
            draw(other, make_sprite(rng, dw, dh, cfg.photo_prob), Pose(dx, dy, dw, dh, float(rng.normal(0, 12))))
        frames[1] = uniquify(other, cfg.solid_colour)
        return draw(other, target, pose1, alpha_only=True)
    if kind == "absent":
        return draw(frames[1], target, pose1, alpha_only=True)
    if kind == "occluded":
        box = draw(frames[1], target, pose1)
        if box is not None:
            _cover(frames[1], box, rng, cfg.photo_prob, cfg.solid_colour)
        return box
    if kind == "replaced":  # another kind of object where the target was: its own texture and silhouette
        other = make_sprite(rng, pose1.w, pose1.h, cfg.photo_prob, avoid=bg_src)
        uniquify(other.image, cfg.solid_colour)
        return draw(frames[1], other, pose1._replace(angle=float(rng.normal(0, cfg.rotation))))
    raise ValueError(f"unknown negative kind {kind!r} (one of {', '.join(NEGATIVE_KINDS)})")


def sample_pair(rng: np.random.Generator, cfg: PairConfig = PairConfig(), negative: str | None = None) -> Pair:
    """One training pair with everything that is known about it (see :class:`Pair`).

    ``negative`` (one of :data:`NEGATIVE_KINDS`) makes the search frame one
    that does not show the target; the crop is still taken where the target
    would be, with the same jitter, so the negatives look like the positives
    in every way but the target. A positive pair draws the same random
    numbers whether or not negatives exist, so earlier stages are unchanged.
    """
    fh, fw, w, h = _scene(rng, cfg)
    size = math.sqrt(w * h)
    margin = int(math.ceil(3 * cfg.camera_motion * size)) + 2
    background, bg_src = appearance(rng, fh + 2 * margin, fw + 2 * margin, cfg.photo_prob)
    target = make_sprite(rng, w, h, cfg.photo_prob, cfg.solid_colour, cfg.shapes, avoid=bg_src)
    if cfg.solid_colour is None:
        stand_out(target, background.reshape(-1, 3).mean(axis=0), cfg.min_contrast, rng)

    # poses in the template frame and the search frame (frame coordinates of each frame)
    r = 0.5 * math.hypot(w, h)
    cx0 = float(rng.uniform(min(r, fw / 2), max(fw - r, fw / 2)))
    cy0 = float(rng.uniform(min(r, fh / 2), max(fh - r, fh / 2)))
    pose0 = Pose(cx0, cy0, w, h, float(rng.normal(0, cfg.rotation)))
    s = float(np.exp(rng.normal(0, cfg.size_change)))
    a = float(np.exp(rng.normal(0, cfg.aspect_change)))
    w1 = min(w * s * math.sqrt(a), 0.8 * fw)
    h1 = min(h * s / math.sqrt(a), 0.8 * fh)
    cx1 = float(np.clip(cx0 + rng.normal(0, cfg.motion * size), 0.3 * w1, fw - 0.3 * w1))
    cy1 = float(np.clip(cy0 + rng.normal(0, cfg.motion * size), 0.3 * h1, fh - 0.3 * h1))
    pose1 = Pose(cx1, cy1, w1, h1, pose0.angle + float(rng.normal(0, cfg.rotation_change)))
    cam0 = rng.integers(0, 2 * margin + 1, 2)
    cam1 = np.clip(np.round(cam0 + rng.normal(0, cfg.camera_motion * size, 2)), 0, 2 * margin).astype(int)

    frames = [
        background[c[1] : c[1] + fh, c[0] : c[0] + fw].copy() for c in (cam0, cam1)
    ]
    # distractors: scene objects near the target, drawn behind it, moving a little between the frames
    for _ in range(int(rng.integers(0, cfg.max_distractors + 1))):
        if rng.random() < cfg.similar_prob and cfg.solid_colour is None:
            d = recolour(target, rng)
            dw, dh = w * float(np.exp(rng.normal(0, 0.15))), h * float(np.exp(rng.normal(0, 0.15)))
        else:
            dsize = size * float(np.exp(rng.normal(0, 0.35)))
            da = uniform_log(rng, 1 / cfg.target_aspect, cfg.target_aspect)
            dw, dh = dsize * math.sqrt(da), dsize / math.sqrt(da)
            d = make_sprite(rng, dw, dh, cfg.photo_prob)
        dx, dy = _place_distractor(rng, pose1, 2.2)
        dpose1 = Pose(dx, dy, dw, dh, float(rng.normal(0, cfg.rotation)))
        step = rng.normal(0, cfg.motion * size, 2)
        dpose0 = dpose1._replace(cx=dx - step[0] + (cx0 - cx1), cy=dy - step[1] + (cy0 - cy1))
        draw(frames[0], d, dpose0)
        draw(frames[1], d, dpose1)

    for fr in frames:  # with a solid-colour target, no other pixel has its colour
        uniquify(fr, cfg.solid_colour)
    box0 = draw(frames[0], target, pose0)
    if negative is None:
        box1 = draw(frames[1], target, pose1)
    else:
        box1 = _negative_search_frame(frames, target, pose1, rng, cfg, negative, bg_src)
    if box0 is None or box1 is None:  # cannot happen with the clipping above; stay safe
        return sample_pair(rng, cfg, negative)
    if negative != "occluded" and rng.random() < cfg.occlusion_prob:
        _occlude(frames[1], box1, rng, float(rng.uniform(0.1, cfg.max_occlusion)), cfg.photo_prob, cfg.solid_colour)

    pad = rt_crop.channel_means(frames[0])  # the tracker pads with the first frame's means

    # template: centred on the target (small Ocean-style jitter), context 0.5
    tw, th = box0[2] - box0[0], box0[3] - box0[1]
    t_side = int(rt_math.template_side(np.array([[tw, th]]), cfg.context)[0])
    t_side = max(1, round(t_side * rng.uniform(1 - cfg.template_scale, 1 + cfg.template_scale)))
    t_shift = rng.uniform(-cfg.template_shift, cfg.template_shift, 2) * t_side / cfg.template_size
    t_center = ((box0[0] + box0[2]) / 2 - t_shift[0], (box0[1] + box0[3]) / 2 - t_shift[1])
    template = rt_crop.crop_patch(frames[0], t_center, t_side, cfg.template_size, pad)
    template_box = box_to_crop(box0, t_center, t_side, cfg.template_size)

    # search: around the search frame's target, shifted and scaled as LightTrack / Ocean
    sw_, sh_ = box1[2] - box1[0], box1[3] - box1[1]
    jitter = float(rng.uniform(1 - cfg.scale_jitter, 1 + cfg.scale_jitter))
    s_side = search_side(sw_, sh_, cfg, jitter)
    f = cfg.search_size / s_side
    lim = np.maximum(0.0, cfg.search_size / 2 - np.array([sw_, sh_]) * f / 2 - 1)
    shift = np.clip(rng.uniform(-cfg.shift, cfg.shift, 2), -lim, lim)
    s_center = ((box1[0] + box1[2]) / 2 - shift[0] / f, (box1[1] + box1[3]) / 2 - shift[1] / f)
    search = rt_crop.crop_patch(frames[1], s_center, s_side, cfg.search_size, pad)
    search_box = box_to_crop(box1, s_center, s_side, cfg.search_size)

    # appearance changes on the crops
    gray = rng.random() < cfg.gray_prob
    crops = []
    for crop in (template, search):
        crop = photometric_jitter(crop, rng, cfg.photometric)
        if rng.random() < cfg.blur_prob:
            crop = blur(crop, rng, cfg.max_blur)
        crop = add_noise(crop, rng, cfg.noise)
        if gray:
            crop = cv2.cvtColor(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        crops.append(np.ascontiguousarray(crop))
    return Pair(crops[0], crops[1], search_box, template_box, np.stack([box0, box1]), negative)


def make_pair(rng: np.random.Generator, cfg: PairConfig = PairConfig()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(template uint8 127x127x3, search uint8 256x256x3, target box in the search crop as x1, y1, x2, y2)."""
    p = sample_pair(rng, cfg)
    return p.template, p.search, p.search_box
