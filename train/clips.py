"""Evaluation clips: a target on a smooth path across a panning scene, written as OTB or LaSOT folders.

Two writers share one scene and one frame loop (:func:`_render`): the
tracking clips (:func:`write_clip`, OTB layout, an occluder crossing the
target once) and the absence clips (:func:`write_absence_clip`, LaSOT layout
with its out-of-view and full-occlusion flags), where the target leaves the
frame or an occluder hides it completely for a while. Each clip is a pure
function of its seed, from a stream of its own (``CLIP_STREAM``,
``ABSENCE_STREAM``) that no training pair shares; the ground-truth box is the
box of the pixels the target covered (:func:`.render.draw`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import cv2
import numpy as np

from ettrack.common.util import write_atomic

from .render import Pose, Sprite, add_noise, appearance, draw, make_sprite, recolour, stand_out, uniform_log, uniquify

__all__ = ["CLIP_STREAM", "ABSENCE_STREAM", "ABSENCE_KINDS", "REENTRY_STREAM", "write_clip", "write_clips",
           "write_absence_clip", "write_absence_clips", "write_reentry_clip", "write_reentry_clips"]

#: First entry of the seed sequences of the tracking clips (training pairs never share it).
CLIP_STREAM = 0xC11B
#: First entry of the seed sequence of the absence clips (a stream of their own: the other clips stay as they were).
ABSENCE_STREAM = 0xAB5E
#: Kinds of absence clip: the target leaves the frame and comes back; an occluder hides it completely for a while.
ABSENCE_KINDS: tuple[str, ...] = ("leave", "occlude")
#: First entry of the seed sequence of the re-entry clips (a stream of their own, like the absence clips').
REENTRY_STREAM = 0x4EE7


# ----------------------------------------------------------------------------- the scene and the frame loop


def _smooth_path(rng: np.random.Generator, n: int, terms: int = 3) -> np.ndarray:
    """A smooth random signal in [-1, 1] over n frames: a sum of sinusoids of random frequency and phase."""
    t = np.linspace(0, 1, n)
    y = np.zeros(n)
    for k in range(terms):
        freq = rng.uniform(0.3, 1.5) * (k + 1)
        y += rng.uniform(0.5, 1.0) / (k + 1) * np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi))
    return y / max(1e-9, np.abs(y).max())


class _Start(NamedTuple):
    """The first draws of every clip: frame size, the target's base box, the background and the target."""

    fh: int
    fw: int
    base: float  # the target's base size, frame px
    w0: float
    h0: float
    margin: int  # the background is larger than the frame by this on each side, for the camera to pan
    background: np.ndarray
    target: Sprite


def _start(
    rng: np.random.Generator, size: tuple[int, int], base_hi: float, photo_prob: float,
    solid_colour: Sequence[int] | None,
) -> _Start:
    """The scene both writers begin with: a background and a target that stands out from it."""
    fh, fw = int(size[0]), int(size[1])
    base = float(rng.uniform(0.1, base_hi)) * min(fh, fw)
    aspect = uniform_log(rng, 1 / 2.5, 2.5)
    w0, h0 = base * math.sqrt(aspect), base / math.sqrt(aspect)
    margin = int(0.15 * max(fh, fw))
    background, bg_src = appearance(rng, fh + 2 * margin, fw + 2 * margin, photo_prob)
    target = make_sprite(rng, w0, h0, photo_prob, solid_colour, avoid=bg_src)
    if solid_colour is None:
        stand_out(target, background.reshape(-1, 3).mean(axis=0), 50.0, rng)
    return _Start(fh, fw, base, w0, h0, margin, background, target)


def _shape_path(rng: np.random.Generator, frames: int, st: _Start, scale_amp: float):
    """The target's box size (ws, hs) and rotation over the clip: smooth changes of scale, aspect and angle."""
    scale = np.exp(scale_amp * _smooth_path(rng, frames))
    asp = np.exp(0.15 * _smooth_path(rng, frames))
    angle = 10.0 * _smooth_path(rng, frames)
    return st.w0 * scale * np.sqrt(asp), st.h0 * scale / np.sqrt(asp), angle


def _camera(rng: np.random.Generator, frames: int, margin: int) -> tuple[np.ndarray, np.ndarray]:
    """The top-left corner of the frame in the background over the clip: a slow pan within the margin."""
    return margin + margin * _smooth_path(rng, frames, 2), margin + margin * _smooth_path(rng, frames, 2)


def _distractors(
    rng: np.random.Generator, st: _Start, count: int, frames: int, angle: np.ndarray,
    solid_colour: Sequence[int] | None, photo_prob: float,
) -> list[tuple[Sprite, list[Pose]]]:
    """``count`` objects on paths of their own: recoloured look-alikes of the target, other objects with a solid one."""
    out = []
    for _ in range(count):
        d = recolour(st.target, rng) if solid_colour is None else make_sprite(rng, st.w0, st.h0, photo_prob)
        dx = st.fw / 2 + (st.fw / 2 - st.base) * _smooth_path(rng, frames)
        dy = st.fh / 2 + (st.fh / 2 - st.base) * _smooth_path(rng, frames)
        ds = float(np.exp(rng.normal(0, 0.15)))
        out.append((d, [Pose(float(dx[i]), float(dy[i]), st.w0 * ds, st.h0 * ds, float(angle[i])) for i in range(frames)]))
    return out


@dataclass(frozen=True)
class _Clip:
    """Everything a clip's frames are drawn from; only the pixel noise is drawn in the loop."""

    st: _Start
    cam_x: np.ndarray
    cam_y: np.ndarray
    target: tuple[np.ndarray, ...]  # the target's path: cx, cy, w, h, angle per frame
    others: list[tuple[Sprite, list[Pose]]]  # drawn behind the target
    occluder: tuple[Sprite, list[Pose]] | None  # drawn over it
    solid_colour: Sequence[int] | None
    noise: float


def _render(clip: _Clip, rng: np.random.Generator, out: Path, ext: str) -> list[tuple[np.ndarray | None, bool]]:
    """Draw and write every frame (``out/img/0001<ext>`` ...); per frame the target's box (None: out of the frame)
    and whether any of its pixels shows (False: out of the frame or fully occluded)."""
    st = clip.st
    (out / "img").mkdir(parents=True, exist_ok=True)
    silhouette = Sprite(np.full_like(st.target.mask, 255), st.target.mask)
    params = [cv2.IMWRITE_JPEG_QUALITY, 90] if ext.lower() in (".jpg", ".jpeg") else []
    found = []
    for i, (cx, cy, w, h, angle) in enumerate(zip(*clip.target, strict=True)):
        pose = Pose(float(cx), float(cy), float(w), float(h), float(angle))
        x0, y0 = int(round(clip.cam_x[i])), int(round(clip.cam_y[i]))
        frame = st.background[y0 : y0 + st.fh, x0 : x0 + st.fw].copy()
        for sprite, poses in clip.others:
            draw(frame, sprite, poses[i])
        uniquify(frame, clip.solid_colour)
        box = draw(frame, st.target, pose)
        seen = np.zeros((st.fh, st.fw), np.uint8)  # the target's visible pixels
        draw(seen, silhouette, pose)
        if clip.occluder is not None:
            sprite, poses = clip.occluder
            draw(frame, sprite, poses[i])
            draw(seen, Sprite(np.zeros_like(sprite.mask), sprite.mask), poses[i])
        if clip.noise > 0 and clip.solid_colour is None:
            frame = add_noise(frame, rng, clip.noise)
        name = out / "img" / f"{i + 1:04d}{ext}"
        if not cv2.imwrite(str(name), frame, params):
            raise OSError(f"cannot write {name}")
        found.append((box, bool(seen.any())))
    return found


def _write_boxes(path: Path, gt: np.ndarray) -> None:
    """Ground truth as x,y,w,h integer lines, written atomically: a clip whose box file exists is complete."""
    write_atomic(path, "\n".join(",".join(str(int(round(v))) for v in b) for b in gt) + "\n")


def _write_many(out_root: str | Path, names: Sequence[tuple[str, int]], write: Callable[[Path, int], object]) -> list[Path]:
    """``write(out_root/<prefix>_<seed>, seed)`` for each (prefix, seed); the folders written."""
    paths = []
    for prefix, seed in names:
        p = Path(out_root) / f"{prefix}_{seed:05d}"
        write(p, seed)
        paths.append(p)
    return paths


# ----------------------------------------------------------------------------- tracking clips


def write_clip(
    out_dir: str | Path,
    seed: int,
    frames: int = 100,
    size: tuple[int, int] = (360, 480),
    *,
    distractors: int | None = None,
    occlusion: bool = True,
    solid_colour: Sequence[int] | None = None,
    noise: float = 2.0,
    ext: str = ".jpg",
    photo_prob: float = 0.6,
) -> np.ndarray:
    """Write an OTB-layout clip: ``out_dir/img/0001.jpg ...`` and ``out_dir/groundtruth_rect.txt`` (x,y,w,h).

    A target moves along a smooth path across a panning background, changing
    scale, aspect ratio and rotation; ``distractors`` look-alikes (default 1
    or 2) move around it; with ``occlusion`` an occluder crosses it once.
    ``size`` is (height, width). ``solid_colour`` draws the target in one
    colour (and the distractors in others), for checks; ``ext`` ".png" writes
    lossless frames. Returns the ground truth, float (frames, 4) as x, y, w, h.
    """
    rng = np.random.default_rng([CLIP_STREAM, int(seed)])
    st = _start(rng, size, 0.22, photo_prob, solid_colour)
    fh, fw, base = st.fh, st.fw, st.base
    if distractors is None:
        distractors = int(rng.integers(1, 3))
    ws, hs, angle = _shape_path(rng, frames, st, 0.3)
    rx = max(1.0, fw / 2 - 0.75 * np.hypot(ws, hs).max())
    ry = max(1.0, fh / 2 - 0.75 * np.hypot(ws, hs).max())
    cx = fw / 2 + rx * _smooth_path(rng, frames)
    cy = fh / 2 + ry * _smooth_path(rng, frames)
    cam_x, cam_y = _camera(rng, frames, st.margin)
    others = _distractors(rng, st, distractors, frames, angle, solid_colour, photo_prob)
    occluder = None
    if occlusion:
        t_occ = int(rng.integers(frames // 4, max(frames // 4 + 1, 3 * frames // 4)))
        ow = base * rng.uniform(0.4, 0.8)
        oh = base * rng.uniform(1.5, 2.5)
        if rng.random() < 0.5:
            ow, oh = oh, ow
        occ_sprite = make_sprite(rng, ow, oh, photo_prob)
        uniquify(occ_sprite.image, solid_colour)
        occ_sprite.mask[:] = 255
        vel = rng.normal(0, 0.01 * base, 2)
        # the occluder is static in the scene (moves with the background) apart from a slow drift
        occluder = (occ_sprite, [
            Pose(float(cx[t_occ] + 1.2 * (i - t_occ) * vel[0] + (cam_x[t_occ] - cam_x[i])),
                 float(cy[t_occ] + 1.2 * (i - t_occ) * vel[1] + (cam_y[t_occ] - cam_y[i])), ow, oh, 0.0)
            for i in range(frames)])
    out = Path(out_dir)
    found = _render(_Clip(st, cam_x, cam_y, (cx, cy, ws, hs, angle), others, occluder, solid_colour, noise), rng, out,
                    ext)
    gt = np.zeros((frames, 4))
    for i, (box, _) in enumerate(found):
        if box is None:  # the path keeps the target inside; stay safe
            box = gt[i - 1] if i else np.array([0, 0, 1, 1.0])
        gt[i] = [box[0], box[1], box[2] - box[0], box[3] - box[1]]
    _write_boxes(out / "groundtruth_rect.txt", gt)
    return gt


def write_clips(out_root: str | Path, count: int, first_seed: int = 1000, **kwargs) -> list[Path]:
    """``count`` clips ``out_root/synth_<seed>`` with seeds first_seed, first_seed+1, ... (OTB layout)."""
    return _write_many(out_root, [("synth", first_seed + k) for k in range(count)],
                       lambda p, seed: write_clip(p, seed, **kwargs))


# ----------------------------------------------------------------------------- clips with absence


def _ramp(n: int, start: int, rise: int, hold: int) -> np.ndarray:
    """0 before ``start``, a smooth rise to 1 over ``rise`` frames, 1 for ``hold`` frames, a smooth fall back to 0."""
    r = np.zeros(n)
    up = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, rise + 1) / rise)
    for k, v in enumerate(up):
        if start + k < n:
            r[start + k] = v
    r[start + rise : min(n, start + rise + hold)] = 1.0
    for k, v in enumerate(up[::-1]):
        i = start + rise + hold + k
        if i < n:
            r[i] = v
    return r


def _labels(found: Sequence[tuple[np.ndarray | None, bool]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rendered clip's per-frame labels: boxes (x, y, w, h; zeros where out of view), out of view, occluded."""
    gt = np.zeros((len(found), 4))
    out_of_view = np.zeros(len(found), bool)
    occluded = np.zeros(len(found), bool)
    for i, (box, visible) in enumerate(found):
        if box is None:
            out_of_view[i] = True
        else:
            gt[i] = [box[0], box[1], box[2] - box[0], box[3] - box[1]]
            occluded[i] = not visible
    return gt, out_of_view, occluded


def _absence_path(rng: np.random.Generator, frames: int, st: _Start):
    """The target's path in a clip where it goes away: shape, centre, camera, and how long it takes to go and stays.

    Shared by the absence and re-entry clips; the draws come in one order, so
    each clip's seed gives the same frames as before. ``reach``: the target's
    pixels all lie within this distance of its centre.
    """
    ws, hs, angle = _shape_path(rng, frames, st, 0.25)
    reach = 0.5 * np.hypot(ws, hs)
    rx = max(1.0, 0.6 * (st.fw / 2 - 1.5 * reach.max()))
    ry = max(1.0, 0.6 * (st.fh / 2 - 1.5 * reach.max()))
    cx = st.fw / 2 + rx * _smooth_path(rng, frames)
    cy = st.fh / 2 + ry * _smooth_path(rng, frames)
    cam_x, cam_y = _camera(rng, frames, st.margin)
    rise = int(rng.integers(8, 15))
    hold = int(rng.integers(15, 36))
    return ws, hs, angle, reach, cx, cy, cam_x, cam_y, rise, hold


def write_absence_clip(
    out_dir: str | Path,
    seed: int,
    kind: str = "leave",
    frames: int = 120,
    size: tuple[int, int] = (360, 480),
    *,
    distractors: int | None = None,
    noise: float = 2.0,
    ext: str = ".jpg",
    photo_prob: float = 0.6,
) -> tuple[np.ndarray, np.ndarray]:
    """Write a clip in which the target is absent for a while, in LaSOT's layout, and return (gt, absent).

    ``kind`` "leave": the target walks out of the frame across one side,
    stays out 15 to 35 frames and walks back in. "occlude": an opaque
    occluder larger than the target slides over it, hides it completely 15 to
    35 frames (moving with it) and slides off. The rest is :func:`write_clip`'s
    scene (panning photo or texture, a moving, turning, resizing target, 0 or
    1 look-alike distractor by default), from a stream of its own
    (``ABSENCE_STREAM``).

    Files: ``out_dir/img/0001.jpg ...``, ``groundtruth.txt`` (x,y,w,h; the
    box of the target's in-frame pixels; ``0,0,0,0`` when none are in the
    frame, as LaSOT writes absent frames; the hidden target's box when
    occluded), and LaSOT's flags, one comma-separated line of 0/1 each:
    ``out_of_view.txt`` (no target pixel inside the frame) and
    ``full_occlusion.txt`` (inside the frame, but not one pixel shows).
    ``ettrack-eval --format lasot`` reads them (``Sequence.visible``).
    Returns the ground truth (frames, 4) and the absent mask (frames,) bool.
    """
    if kind not in ABSENCE_KINDS:
        raise ValueError(f"unknown absence clip kind {kind!r}; expected one of: {', '.join(ABSENCE_KINDS)}")
    rng = np.random.default_rng([ABSENCE_STREAM, ABSENCE_KINDS.index(kind), int(seed)])
    st = _start(rng, size, 0.2, photo_prob, None)
    fh, fw = st.fh, st.fw
    if distractors is None:
        distractors = int(rng.integers(0, 2))
    ws, hs, angle, reach, cx, cy, cam_x, cam_y, rise, hold = _absence_path(rng, frames, st)
    start = int(rng.integers(frames // 5, max(frames // 5 + 1, frames - 2 * rise - hold - frames // 6)))
    ramp = _ramp(frames, start, rise, hold)
    gap = 6.0  # px beyond the frame edge / around the target when absent
    occluder = None
    if kind == "leave":
        side = int(rng.integers(0, 4))  # 0 left, 1 right, 2 top, 3 bottom
        if side == 0:
            cx = cx - ramp * (cx + reach + gap)
        elif side == 1:
            cx = cx + ramp * (fw - cx + reach + gap)
        elif side == 2:
            cy = cy - ramp * (cy + reach + gap)
        else:
            cy = cy + ramp * (fh - cy + reach + gap)
    else:
        side_len = 2.0 * float(reach.max()) + 2 * gap  # covers the target's whole disc when centred on it
        ow, oh = side_len * rng.uniform(1.0, 1.3), side_len * rng.uniform(1.0, 1.3)
        occ_sprite = make_sprite(rng, ow, oh, photo_prob, shapes=("rect",))
        occ_sprite.mask[:] = 255
        a_in, a_out = rng.uniform(0, 2 * np.pi, 2)
        far = 0.5 * math.hypot(ow, oh) + float(reach.max()) + gap  # no overlap at this distance
        mid = start + rise + hold // 2
        a = np.where(np.arange(frames) < mid, a_in, a_out)
        ox, oy = cx + (1 - ramp) * far * np.cos(a), cy + (1 - ramp) * far * np.sin(a)
        occluder = (occ_sprite, [Pose(float(ox[i]), float(oy[i]), ow, oh, 0.0) for i in range(frames)])
    others = _distractors(rng, st, distractors, frames, angle, None, photo_prob)

    out = Path(out_dir)
    found = _render(_Clip(st, cam_x, cam_y, (cx, cy, ws, hs, angle), others, occluder, None, noise), rng, out, ext)
    gt, out_of_view, occluded = _labels(found)
    if out_of_view[0] or occluded[0]:  # the path keeps frame 0 clear of both; stay safe
        raise RuntimeError(f"absence clip {kind} seed {seed}: the target is hidden on the first frame")
    _write_boxes(out / "groundtruth.txt", gt)
    write_atomic(out / "out_of_view.txt", ",".join(str(int(v)) for v in out_of_view) + "\n")
    write_atomic(out / "full_occlusion.txt", ",".join(str(int(v)) for v in occluded) + "\n")
    return gt, out_of_view | occluded


def write_absence_clips(
    out_root: str | Path, count: int, first_seed: int = 2000, kinds: Sequence[str] = ABSENCE_KINDS, **kwargs
) -> list[Path]:
    """``count`` clips of each kind, ``out_root/<kind>_<seed>`` (LaSOT layout, :func:`write_absence_clip`)."""
    paths = []
    for kind in kinds:
        paths += _write_many(out_root, [(kind, first_seed + k) for k in range(count)],
                             lambda p, seed, kind=kind: write_absence_clip(p, seed, kind, **kwargs))
    return paths


# ----------------------------------------------------------------------------- clips with re-entry elsewhere


def _exit(c: np.ndarray, r: np.ndarray, far_side: bool, extent: float, reach: np.ndarray, gap: float) -> np.ndarray:
    """Coordinate ``c`` pushed out of [0, extent] by the ramp ``r``: across 0, or across ``extent`` (far_side)."""
    return c + r * (extent - c + reach + gap) if far_side else c - r * (c + reach + gap)


def write_reentry_clip(
    out_dir: str | Path,
    seed: int,
    frames: int = 120,
    size: tuple[int, int] = (360, 480),
    *,
    distractors: int = 1,
    noise: float = 2.0,
    ext: str = ".jpg",
    photo_prob: float = 0.6,
) -> tuple[np.ndarray, np.ndarray]:
    """Write a clip in which the target leaves the frame and comes back elsewhere (LaSOT layout); (gt, absent).

    The target walks out across one side, stays out 15 to 35 frames and
    walks back in across the opposite side, on its path mirrored across the
    frame's middle: it reappears about a frame's width (or height) from
    where it left, beyond any local search window. ``distractors``
    look-alikes (recoloured copies of the target, default 1) stay in the
    frame throughout, so a re-detection can be fooled. The rest is
    :func:`write_absence_clip`'s scene and files (``groundtruth.txt`` with
    ``0,0,0,0`` where the target is out, ``out_of_view.txt``,
    ``full_occlusion.txt`` all 0), from a stream of its own
    (``REENTRY_STREAM``).
    """
    rng = np.random.default_rng([REENTRY_STREAM, int(seed)])
    st = _start(rng, size, 0.2, photo_prob, None)
    fh, fw = st.fh, st.fw
    ws, hs, angle, reach, cx, cy, cam_x, cam_y, rise, hold = _absence_path(rng, frames, st)
    start = int(rng.integers(frames // 5, max(frames // 5 + 1, frames - 2 * rise - hold - frames // 4)))
    ramp = _ramp(frames, start, rise, hold)
    side = int(rng.integers(0, 4))  # leaves across 0 left, 1 right, 2 top, 3 bottom; comes back across the opposite
    back = np.arange(frames) >= start + rise + hold // 2
    gap = 6.0
    # the path away from the centre towards the side it leaves by, mirrored after it is out
    if side < 2:
        toward = (cx - fw / 2) * (1 if side == 1 else -1)
        cx = np.where(toward < 0, fw - cx, cx)  # start on the half of the side it leaves by
        cx = np.where(back, fw - cx, cx)
        cx = np.where(back, _exit(cx, ramp, side == 0, fw, reach, gap), _exit(cx, ramp, side == 1, fw, reach, gap))
    else:
        toward = (cy - fh / 2) * (1 if side == 3 else -1)
        cy = np.where(toward < 0, fh - cy, cy)
        cy = np.where(back, fh - cy, cy)
        cy = np.where(back, _exit(cy, ramp, side == 2, fh, reach, gap), _exit(cy, ramp, side == 3, fh, reach, gap))
    others = _distractors(rng, st, distractors, frames, angle, None, photo_prob)

    out = Path(out_dir)
    found = _render(_Clip(st, cam_x, cam_y, (cx, cy, ws, hs, angle), others, None, None, noise), rng, out, ext)
    gt, out_of_view, _ = _labels(found)
    if out_of_view[0]:
        raise RuntimeError(f"re-entry clip seed {seed}: the target is out of the frame on the first frame")
    _write_boxes(out / "groundtruth.txt", gt)
    write_atomic(out / "out_of_view.txt", ",".join(str(int(v)) for v in out_of_view) + "\n")
    write_atomic(out / "full_occlusion.txt", ",".join("0" for _ in out_of_view) + "\n")
    return gt, out_of_view


def write_reentry_clips(out_root: str | Path, count: int, first_seed: int = 6000, **kwargs) -> list[Path]:
    """``count`` clips ``out_root/reenter_<seed>`` (LaSOT layout, :func:`write_reentry_clip`)."""
    return _write_many(out_root, [("reenter", first_seed + k) for k in range(count)],
                       lambda p, seed: write_reentry_clip(p, seed, **kwargs))
