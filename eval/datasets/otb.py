"""OTB (OTB-2013/OTB-100): ``root/<Seq>/img/*.jpg`` + ``groundtruth_rect.txt``; two-target folders; the toolkit's frame ranges.

A folder with ``groundtruth_rect.1.txt``, ``.2.txt`` holds two targets, read as
``<Seq>-1`` and ``<Seq>-2`` (pysot's names); an empty numbered file is skipped
(``Human4-2`` alone), as the got10k toolkit does. Quirks: :data:`OTB_FRAME_RANGES`.
"""

from __future__ import annotations

import re
from functools import partial
from pathlib import Path

import numpy as np

from .base import (
    Candidate,
    Sequence,
    image_dir,
    images_in,
    list_dirs,
    make_sequence,
    own_name,
    read_boxes,
    select_frames,
)

# OTB sequences whose img/ folder holds more frames than the annotation covers:
# (first frame, last frame, frames omitted at the start), frame numbers as in the
# file names (0001.jpg = 1), from the OTB toolkit's configSeqs. The got10k toolkit
# (got10k/datasets/otb.py, OTB.__getitem__) applies the first five (it slices
# img_files[300-1:770], [:74], [:460], [:283], [:215]); the BlurCar ranges and
# Tiger1's initOmit of 5 (frames 1-5 dropped, images and boxes alike, so tracking
# starts at frame 6) are the OTB toolkit's as pysot's OTB100.json and pytracking's
# otbdataset.py encode them (the got10k toolkit has no entry for those four).
#: OTB frame ranges, keyed by the lower-case sequence folder name.
OTB_FRAME_RANGES: dict[str, tuple[int, int, int]] = {
    "david": (300, 770, 0),
    "football1": (1, 74, 0),
    "freeman3": (1, 460, 0),
    "freeman4": (1, 283, 0),
    "diving": (1, 215, 0),
    "blurcar1": (247, 988, 0),
    "blurcar3": (3, 359, 0),
    "blurcar4": (18, 397, 0),
    "tiger1": (1, 354, 5),
}

_OTB_MULTI = re.compile(r"groundtruth_rect\.(\d+)\.txt")


def _is_blank(path: Path) -> bool:
    try:
        return not path.read_text(encoding="utf-8-sig", errors="replace").strip()
    except OSError:
        return False  # let the loader report it


def _otb_candidates(d: Path) -> list[Candidate]:
    folder = own_name(d)
    gts: list[tuple[str, Path]] = []
    plain = d / "groundtruth_rect.txt"
    if plain.is_file():
        gts.append((folder, plain))
    numbered = []
    for f in d.iterdir():
        m = _OTB_MULTI.fullmatch(f.name)
        if m and f.is_file() and not _is_blank(f):
            numbered.append((int(m.group(1)), f))
    for k, f in sorted(numbered):
        gts.append((f"{folder}-{k}", f))
    return [Candidate(name, (folder,), partial(_load_otb, d, gt_path, name), d) for name, gt_path in gts]


def _discover_otb(root: Path) -> list[Candidate]:
    out = [c for d in list_dirs(root) for c in _otb_candidates(d)]
    return out or _otb_candidates(root)  # root may be one sequence folder


def _apply_otb_range(frames: list[Path], gt: np.ndarray, rng: tuple[int, int, int]):
    start, end, omit = rng
    first = start + omit
    if omit and len(gt) == end - start + 1:  # the full annotation: drop the omitted frames' boxes
        gt = gt[omit:]
    if len(frames) != end - first + 1:
        frames = select_frames(frames, first, end)
    return frames, gt


def _read_otb_tags(d: Path) -> list[str]:
    for fname in ("attrs.txt", "attributes.txt"):
        f = d / fname
        if f.is_file():
            try:
                text = f.read_text(encoding="utf-8-sig")
            except (OSError, UnicodeDecodeError):
                return []
            return [t for t in re.split(r"[,\s]+", text.strip()) if t]
    return []


def _load_otb(d: Path, gt_path: Path, name: str) -> Sequence:
    frames = images_in(image_dir(d))
    gt = read_boxes(gt_path)
    rng = OTB_FRAME_RANGES.get(own_name(d).lower())
    if rng is not None:
        frames, gt = _apply_otb_range(frames, gt, rng)
    return make_sequence(name, frames, gt, gt_path, path=d, tags=_read_otb_tags(d))



#: The format's name, and its layout as error messages state it.
FORMAT = "otb"
LAYOUT = 'root/<Seq>/img/*.jpg + root/<Seq>/groundtruth_rect.txt (or groundtruth_rect.1.txt, .2.txt)'
discover = _discover_otb
