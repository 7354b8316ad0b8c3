"""LaSOT: ``root/<class>/<class>-<i>/img/*.jpg`` + ``groundtruth.txt`` + the absence flags.

``full_occlusion.txt`` / ``out_of_view.txt`` (0/1 on one line) become
:attr:`~.base.Sequence.attributes`; ``root/testing_set.txt`` (pysot's
``LaSOTDataset`` reads it) selects the test split, in its order; ``nlp.txt``
goes to ``meta["nlp"]``.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from .base import (
    Candidate,
    Sequence,
    SequenceProblem,
    check_length,
    image_dir,
    images_in,
    list_dirs,
    make_sequence,
    read_boxes,
    read_flags,
    read_list_file,
)


def _discover_lasot(root: Path) -> list[Candidate]:
    split = root / "testing_set.txt"
    if split.is_file():  # as pysot's LaSOTDataset: the 280 test sequences, in that order
        out = []
        for name in read_list_file(split):
            nested = root / name.rsplit("-", 1)[0] / name
            d = nested if nested.is_dir() or not (root / name).is_dir() else root / name
            out.append(Candidate(name, (), partial(_load_lasot, d), d))
        return out
    out = []
    for d in list_dirs(root):
        if (d / "groundtruth.txt").is_file():
            out.append(Candidate(d.name, (), partial(_load_lasot, d), d))
            continue
        for e in list_dirs(d):
            if (e / "groundtruth.txt").is_file():
                out.append(Candidate(e.name, (), partial(_load_lasot, e), e))
    return out


def _load_lasot(d: Path) -> Sequence:
    if not d.is_dir():
        raise SequenceProblem(f"sequence folder not found: {d}")
    gt_path = d / "groundtruth.txt"
    frames = images_in(image_dir(d))
    gt = read_boxes(gt_path)
    attributes = {}
    for key in ("full_occlusion", "out_of_view"):
        f = d / f"{key}.txt"
        if f.is_file():
            flags = read_flags(f)
            check_length(flags, len(frames), f)
            attributes[key] = flags.astype(bool)
    meta = {}
    nlp = d / "nlp.txt"
    if nlp.is_file():
        try:
            meta["nlp"] = nlp.read_text(encoding="utf-8-sig", errors="replace").strip()
        except OSError:
            pass
    return make_sequence(d.name, frames, gt, gt_path, path=d, attributes=attributes, meta=meta)



#: The format's name, and its layout as error messages state it.
FORMAT = "lasot"
LAYOUT = 'root/<class>/<class>-<i>/img/*.jpg + groundtruth.txt (+ full_occlusion.txt, out_of_view.txt), or root/<class>-<i>/...'
discover = _discover_lasot
