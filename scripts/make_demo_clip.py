"""Write the bundled demo clip: a textured object orbiting over a textured background.

Deterministic (fixed seed), OTB layout: ``OUT/img/0001.jpg ...`` and
``OUT/groundtruth_rect.txt`` (x,y,w,h per frame). Run once; the output is
committed as ``demo/orbit``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from ettrack.common.util import write_atomic


def smooth_texture(rng: np.random.Generator, h: int, w: int, scale: int, lo: int, hi: int) -> np.ndarray:
    """Colour noise blurred to blobs of about ``scale`` pixels."""
    small = rng.integers(lo, hi, (max(2, h // scale), max(2, w // scale), 3), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC), (0, 0), scale / 3)


def make_clip(out: Path, frames: int = 60, size: tuple[int, int] = (240, 320), seed: int = 7) -> None:
    rng = np.random.default_rng(seed)
    h, w = size
    background = smooth_texture(rng, h, w, 24, 30, 170)
    obj = smooth_texture(rng, 64, 64, 8, 0, 256)
    cv2.rectangle(obj, (0, 0), (63, 63), (20, 230, 250), 4)
    (out / "img").mkdir(parents=True, exist_ok=True)
    lines = []
    for i in range(frames):
        t = i / frames * 2 * np.pi
        ow = int(round(44 + 10 * np.sin(t)))
        oh = int(round(36 + 8 * np.sin(t)))
        cx = w / 2 + 90 * np.cos(t)
        cy = h / 2 + 60 * np.sin(2 * t) / 1.5
        x, y = int(round(cx - ow / 2)), int(round(cy - oh / 2))
        frame = background.copy()
        frame[y : y + oh, x : x + ow] = cv2.resize(obj, (ow, oh))
        noise = rng.integers(-6, 7, frame.shape)
        frame = np.clip(frame.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        cv2.imwrite(str(out / "img" / f"{i + 1:04d}.jpg"), frame, [cv2.IMWRITE_JPEG_QUALITY, 85])
        lines.append(f"{x},{y},{ow},{oh}")
    write_atomic(out / "groundtruth_rect.txt", "\n".join(lines) + "\n")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("out", type=Path, nargs="?", default=Path(__file__).resolve().parents[1] / "runtime" / "data" / "orbit")
    args = ap.parse_args()
    make_clip(args.out)
    print(f"wrote {args.out}")
