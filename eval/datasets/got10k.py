"""GOT-10k: ``root/<seq>/*.jpg`` + ``groundtruth.txt``, ``root`` a split folder; the test split's one box.

``list.txt`` gives the order; the test split's one-line ground truth becomes
``(T, 4)`` with rows ``1..`` NaN; ``cover`` / ``absence`` / ``cut_by_image``
labels become attributes, ``meta_info.ini`` :attr:`~.base.Sequence.meta`.
"""

from __future__ import annotations

from pathlib import Path

from .base import (
    Candidate,
    Sequence,
    SequenceProblem,
    check_length,
    discover_listed,
    images_in,
    make_sequence,
    read_boxes,
    read_flags,
)


def _read_meta_ini(path: Path) -> dict[str, str]:
    meta = {}
    try:
        lines = path.read_text(encoding="utf-8-sig", errors="replace").splitlines()
    except OSError:
        return meta
    for line in lines:
        if ":" in line and not line.lstrip().startswith(("[", "#", ";")):
            key, _, value = line.partition(":")
            meta[key.strip()] = value.strip()
    return meta


def _load_got10k(d: Path) -> Sequence:
    if not d.is_dir():
        raise SequenceProblem(f"sequence folder not found: {d}")
    gt_path = d / "groundtruth.txt"
    frames = images_in(d)
    gt = read_boxes(gt_path)
    attributes = {}
    for key in ("cover", "absence", "cut_by_image"):
        f = d / f"{key}.label"
        if f.is_file():
            labels = read_flags(f)
            check_length(labels, len(frames), f)
            attributes[key] = labels
    meta = _read_meta_ini(d / "meta_info.ini") if (d / "meta_info.ini").is_file() else {}
    return make_sequence(d.name, frames, gt, gt_path, path=d, first_box_only=True, attributes=attributes, meta=meta)



def _discover_got10k(root: Path) -> list[Candidate]:
    return discover_listed(root, _load_got10k)


#: The format's name, and its layout as error messages state it.
FORMAT = "got10k"
LAYOUT = 'root/<seq>/*.jpg + root/<seq>/groundtruth.txt, root being a split folder such as GOT-10k/val'
discover = _discover_got10k
