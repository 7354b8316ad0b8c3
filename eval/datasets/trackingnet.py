"""TrackingNet: ``root/TRAIN_<k>|TEST/frames/<seq>/<i>.jpg`` + ``anno/<seq>.txt`` chunks (TEST: the first box only)."""

from __future__ import annotations

from functools import partial
from pathlib import Path

from ettrack.runtime.sources import natural_key

from .base import Candidate, Sequence, images_in, list_dirs, make_sequence, read_boxes


def _discover_trackingnet(root: Path) -> list[Candidate]:
    if (root / "frames").is_dir() and (root / "anno").is_dir():
        chunks = [root]
    else:
        chunks = [c for c in list_dirs(root) if (c / "frames").is_dir() and (c / "anno").is_dir()]
    out = []
    for c in chunks:
        for f in sorted((c / "anno").glob("*.txt"), key=lambda f: natural_key(f.stem)):
            out.append(Candidate(f.stem, (), partial(_load_trackingnet, c / "frames" / f.stem, f), c / "frames" / f.stem))
    return out


def _load_trackingnet(img_dir: Path, anno_file: Path) -> Sequence:
    return make_sequence(
        anno_file.stem, images_in(img_dir), read_boxes(anno_file), anno_file, path=img_dir, first_box_only=True
    )



#: The format's name, and its layout as error messages state it.
FORMAT = "trackingnet"
LAYOUT = 'root/TRAIN_<k>|TEST/frames/<seq>/<i>.jpg + root/TRAIN_<k>|TEST/anno/<seq>.txt (or root/frames + root/anno)'
discover = _discover_trackingnet
