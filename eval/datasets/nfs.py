"""Need for Speed (30 fps): ``root/<seq>/30/<seq>/*.jpg`` + ``<seq>.txt`` of ``<id> xmin ymin xmax ymax ...`` lines.

Read as the got10k toolkit's ``NfS`` reads them; its length quirks are the table
:data:`NFS_LENGTH_FIXES`. A flattened ``root/<seq>/img`` + ``groundtruth.txt``
(``x,y,w,h``) works too.
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import numpy as np

from ettrack.runtime.sources import natural_key

from .base import Candidate, Sequence, SequenceProblem, image_dir, images_in, list_dirs, make_sequence, read_boxes

#: The got10k toolkit's fixes of NfS lengths: an annotation about ``annotation_step`` times longer than the
#: frame list is the 240 fps one (subsampled ``[0::annotation_step]``); a difference of up to ``trim`` frames
#: is cut from the longer of the two.
NFS_LENGTH_FIXES: dict[str, int] = {"annotation_step": 8, "trim": 1}


def _read_nfs_annotation(path: Path) -> np.ndarray:
    """``<id> xmin ymin xmax ymax ...`` lines -> ``(N, 4)`` x, y, w, h (got10k toolkit's NfS)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise SequenceProblem(f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    rows = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        toks = raw.split()
        if not toks:
            continue
        try:
            rows.append([float(t) for t in toks[1:5]])
        except ValueError:
            rows.append([])
        if len(rows[-1]) != 4 or not all(math.isfinite(v) for v in rows[-1]):
            raise SequenceProblem(
                f"invalid annotation in {path}, line {lineno}: {raw.strip()[:80]!r} "
                "(expected '<id> xmin ymin xmax ymax ...')"
            )
    if not rows:
        raise SequenceProblem(f"annotation file {path} is empty")
    a = np.array(rows, dtype=np.float64)
    a[:, 2:] -= a[:, :2]  # [left, top, right, bottom] -> [left, top, width, height]
    return a


def _discover_nfs(root: Path) -> list[Candidate]:
    out = []
    for d in list_dirs(root):
        fps30 = d / "30"
        if fps30.is_dir():
            for f in sorted(fps30.glob("*.txt"), key=lambda f: natural_key(f.stem)):
                out.append(Candidate(f.stem, (d.name,), partial(_load_nfs, fps30 / f.stem, f), d))
        elif (d / "groundtruth.txt").is_file():
            out.append(Candidate(d.name, (), partial(_load_nfs_flat, d), d))
    return out


def _load_nfs(img_dir: Path, anno_file: Path) -> Sequence:
    frames = images_in(img_dir)
    gt = _read_nfs_annotation(anno_file)
    # got10k toolkit, NfS.__getitem__: "handle inconsistent lengths"
    if len(frames) != len(gt):
        step = NFS_LENGTH_FIXES["annotation_step"]
        if abs(len(gt) / len(frames) - step) < 1:  # the 240 fps annotation next to 30 fps frames
            gt = gt[0::step]
        diff = abs(len(frames) - len(gt))
        if 0 < diff <= NFS_LENGTH_FIXES["trim"]:
            n = min(len(frames), len(gt))
            frames, gt = frames[:n], gt[:n]
    return make_sequence(anno_file.stem, frames, gt, anno_file, path=img_dir)


def _load_nfs_flat(d: Path) -> Sequence:
    gt_path = d / "groundtruth.txt"
    return make_sequence(d.name, images_in(image_dir(d)), read_boxes(gt_path), gt_path, path=d)



#: The format's name, and its layout as error messages state it.
FORMAT = "nfs"
LAYOUT = 'root/<seq>/30/<seq>/*.jpg + root/<seq>/30/<seq>.txt (or root/<seq>/img/*.jpg + root/<seq>/groundtruth.txt)'
discover = _discover_nfs
