"""VOT short-term: ``root/<seq>/color/*.jpg`` + ``groundtruth.txt`` of polygons (or rectangles) and per-frame tags.

Polygons become boxes by the project's one rule (the ground-truth reader,
:func:`ettrack.common.geometry.polygon_to_box`); ``*.tag`` / ``*.label`` files
are zero-padded to the sequence length, as the got10k toolkit's VOT reader does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ettrack.runtime.sources import natural_key

from .base import (
    Candidate,
    Sequence,
    SequenceProblem,
    discover_listed,
    image_dir,
    images_in,
    make_sequence,
    read_boxes,
    read_flags,
)


def _load_vot(d: Path) -> Sequence:
    if not d.is_dir():
        raise SequenceProblem(f"sequence folder not found: {d}")
    gt_path = d / "groundtruth.txt"
    frames = images_in(image_dir(d, "color"))
    gt = read_boxes(gt_path)
    attributes = {}
    tag_files = sorted(list(d.glob("*.tag")) + list(d.glob("*.label")), key=lambda f: natural_key(f.name))
    for f in tag_files:
        flags = read_flags(f)
        if len(flags) > len(frames):
            raise SequenceProblem(f"{f.name} has {len(flags)} values for {len(frames)} frames")
        if len(flags) < len(frames):  # got10k toolkit VOT._fetch_meta: "pad zeros if necessary"
            flags = np.concatenate([flags, np.zeros(len(frames) - len(flags), dtype=flags.dtype)])
        attributes[f.stem] = flags
    return make_sequence(d.name, frames, gt, gt_path, path=d, attributes=attributes)



def _discover_vot(root: Path) -> list[Candidate]:
    return discover_listed(root, _load_vot)


#: The format's name, and its layout as error messages state it.
FORMAT = "vot"
LAYOUT = 'root/<seq>/color/*.jpg (or root/<seq>/*.jpg) + root/<seq>/groundtruth.txt'
discover = _discover_vot
