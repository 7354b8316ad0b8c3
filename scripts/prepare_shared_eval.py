"""Lay the shared real clips out as ettrack-eval datasets: OUT/otb/Crossing and OUT/vot/bag.

``../shared/data/otb_crossing`` is already an OTB sequence: it is linked.
``../shared/data/vot_bag`` is a video: its frames are written losslessly (PNG)
to ``OUT/vot/bag/color/`` beside the polygon ground truth, the VOT layout.
Nothing is copied into the repository; OUT is a scratch folder.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

import cv2

from ettrack.common.util import write_atomic


def prepare(shared: Path, out: Path) -> list[Path]:
    made = []
    crossing = shared / "data" / "otb_crossing"
    if (crossing / "groundtruth_rect.txt").is_file():
        link = out / "otb" / "Crossing"
        link.parent.mkdir(parents=True, exist_ok=True)
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(crossing.resolve(), link, target_is_directory=True)
        made.append(link.parent)
    bag = shared / "data" / "vot_bag"
    if (bag / "bag.avi").is_file() and (bag / "groundtruth_polygon.txt").is_file():
        seq = out / "vot" / "bag"
        color = seq / "color"
        if color.exists():
            shutil.rmtree(color)
        color.mkdir(parents=True)
        cap = cv2.VideoCapture(str(bag / "bag.avi"))
        n = 0
        try:
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                n += 1
                cv2.imwrite(str(color / f"{n:08d}.png"), frame)
        finally:
            cap.release()
        polygons = (bag / "groundtruth_polygon.txt").read_text().splitlines()
        if n == 0 or len(polygons) < n:
            raise SystemExit(f"{bag}: {n} frames read, {len(polygons)} ground-truth lines")
        write_atomic(seq / "groundtruth.txt", "\n".join(polygons[:n]) + "\n")
        made.append(seq.parent)
    return made


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    args = ap.parse_args()
    made = prepare(args.shared, args.out)
    if not made:
        print(f"nothing prepared: {args.shared}/data has neither otb_crossing nor vot_bag", file=sys.stderr)
        return 1
    for m in made:
        print(m)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
