"""The synthetic data's one import and command line: ``python -m ettrack.train.synthetic OUT [--absence]``.

The generator is split by job: :mod:`.render` (textures, photographs,
objects, compositing), :mod:`.pairs` (template/search training pairs, cropped
with the runtime's own crop code) and :mod:`.clips` (OTB-layout tracking
clips, LaSOT-layout absence clips). This module re-exports their public
names, so ``from ettrack.train.synthetic import write_clip`` and the like keep
working, and writes evaluation clips from the command line. numpy + OpenCV
(no torch), deterministic given a seed; what is drawn and how:
docs/training.md, "Data".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from .clips import (
    ABSENCE_KINDS,
    ABSENCE_STREAM,
    CLIP_STREAM,
    REENTRY_STREAM,
    write_absence_clip,
    write_absence_clips,
    write_clip,
    write_clips,
    write_reentry_clip,
    write_reentry_clips,
)
from .pairs import (
    NEGATIVE_KINDS,
    PAIR_STREAM,
    Pair,
    PairConfig,
    box_to_crop,
    crop_params,
    make_pair,
    pair_rng,
    sample_pair,
    search_side,
)
from .render import (
    PHOTO_NAMES,
    SHAPES,
    Pose,
    Sprite,
    draw,
    load_photos,
    make_sprite,
    photos_available,
    procedural_texture,
    recolour,
    stand_out,
)

__all__ = [
    "PHOTO_NAMES",
    "PAIR_STREAM",
    "NEGATIVE_KINDS",
    "CLIP_STREAM",
    "SHAPES",
    "Sprite",
    "Pose",
    "PairConfig",
    "Pair",
    "photos_available",
    "load_photos",
    "procedural_texture",
    "make_sprite",
    "recolour",
    "stand_out",
    "draw",
    "pair_rng",
    "sample_pair",
    "make_pair",
    "crop_params",
    "search_side",
    "box_to_crop",
    "write_clip",
    "write_clips",
    "ABSENCE_STREAM",
    "ABSENCE_KINDS",
    "write_absence_clip",
    "write_absence_clips",
    "REENTRY_STREAM",
    "write_reentry_clip",
    "write_reentry_clips",
    "main",
]


def _size(text: str) -> tuple[int, int]:
    """``HEIGHTxWIDTH`` as (height, width), or argparse's one-line usage error (exit 2)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 360x480, got {text!r}") from None
    if h < 16 or w < 16:
        raise argparse.ArgumentTypeError(f"a frame of {h}x{w} is too small (at least 16x16)")
    return h, w


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return n


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m ettrack.train.synthetic",
        description="Write synthetic OTB-layout evaluation clips (OUT/synth_<seed>/img + groundtruth_rect.txt).",
    )
    ap.add_argument("out", type=Path)
    ap.add_argument("--count", type=_positive, default=8)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--frames", type=_positive, default=100)
    ap.add_argument("--size", type=_size, default=(360, 480), help="HEIGHTxWIDTH (default 360x480)")
    ap.add_argument("--absence", action="store_true",
                    help="Write clips where the target is absent instead (OUT/leave_<seed>, OUT/occlude_<seed>, "
                         "COUNT of each; LaSOT layout with out_of_view.txt / full_occlusion.txt: "
                         "ettrack-eval --format lasot).")
    ap.add_argument("--reentry", action="store_true",
                    help="Write clips where the target leaves and comes back across the opposite side instead "
                         "(OUT/reenter_<seed>, LaSOT layout, one look-alike distractor each).")
    args = ap.parse_args(argv)
    if args.absence and args.reentry:
        ap.error("give --absence or --reentry, not both")
    write = write_absence_clips if args.absence else write_reentry_clips if args.reentry else write_clips
    try:
        paths = write(args.out, args.count, args.first_seed, frames=args.frames, size=args.size)
    except OSError as e:  # a folder that cannot be made or written: the user's to fix, in one line
        print(f"{ap.prog}: cannot write the clips to {args.out}: {e.strerror or e}"
              f"{f' ({e.filename})' if e.filename else ''}", file=sys.stderr)
        return 2
    source = ("skimage photos + procedural textures" if photos_available() else
              "procedural textures only: without scikit-image the clips differ from a full install's; "
              "pip install 'ettrack[train]'")
    print(f"wrote {len(paths)} clips to {args.out} ({source})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
