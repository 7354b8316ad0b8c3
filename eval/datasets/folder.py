"""Any folder of sequences: images (directly or in ``img/``) and one ground-truth file each; ``root`` may be one."""

from __future__ import annotations

from functools import partial
from pathlib import Path

from ettrack.runtime.boxes import GROUND_TRUTH_NAMES

from .base import Candidate, Sequence, image_dir, images_in, list_dirs, make_sequence, own_name, read_boxes


def _folder_gt(d: Path) -> Path | None:
    for fname in (*GROUND_TRUTH_NAMES, f"{d.name}.txt"):
        if (d / fname).is_file():
            return d / fname
    return None


def _discover_folder(root: Path) -> list[Candidate]:
    out = [Candidate(d.name, (), partial(_load_folder, d), d) for d in list_dirs(root) if _folder_gt(d) is not None]
    if not out and _folder_gt(root) is not None:
        out = [Candidate(own_name(root), (), partial(_load_folder, root), root)]
    return out


def _load_folder(d: Path) -> Sequence:
    gt_path = _folder_gt(d)
    assert gt_path is not None
    return make_sequence(own_name(d), images_in(image_dir(d)), read_boxes(gt_path), gt_path, path=d)



#: The format's name, and its layout as error messages state it.
FORMAT = "folder"
LAYOUT = 'root/<seq>/ holding images (directly or in img/) and groundtruth_rect.txt, groundtruth.txt or <seq>.txt'
discover = _discover_folder
