"""UAV123: ``root/data_seq/UAV123/<seq>/*.jpg`` + ``root/anno/UAV123/<seq>.txt``; the split sequences as frame ranges.

NaN rows (the target out of view) are kept. Quirks: :data:`UAV123_SPLITS`.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from ettrack.runtime.sources import natural_key

from .base import Candidate, Sequence, SequenceProblem, images_in, make_sequence, read_boxes, select_frames

# UAV123 sequences that are frame ranges of a longer image folder (folder = the
# name without its "_<k>" suffix): (first frame, last frame) from the UAV123
# toolkit's configSeqs (the got10k toolkit's uav123.json and pytracking's
# uavdataset.py hold the same table). Every other UAV123 sequence uses all the
# images of data_seq/UAV123/<name>.
#: UAV123 split sequences: name -> (first frame, last frame).
UAV123_SPLITS: dict[str, tuple[int, int]] = {
    "bird1_1": (1, 253), "bird1_2": (775, 1477), "bird1_3": (1573, 2437),
    "car1_1": (1, 751), "car1_2": (751, 1627), "car1_3": (1627, 2629),
    "car16_1": (1, 415), "car16_2": (415, 1993),
    "car6_1": (1, 487), "car6_2": (487, 1807), "car6_3": (1807, 2953), "car6_4": (2953, 3925),
    "car6_5": (3925, 4861),
    "car8_1": (1, 1357), "car8_2": (1357, 2575),
    "group1_1": (1, 1333), "group1_2": (1333, 2515), "group1_3": (2515, 3925), "group1_4": (3925, 4873),
    "group2_1": (1, 907), "group2_2": (907, 1771), "group2_3": (1771, 2683),
    "group3_1": (1, 1567), "group3_2": (1567, 2827), "group3_3": (2827, 4369), "group3_4": (4369, 5527),
    "person12_1": (1, 601), "person12_2": (601, 1621),
    "person14_1": (1, 847), "person14_2": (847, 1813), "person14_3": (1813, 2923),
    "person17_1": (1, 1501), "person17_2": (1501, 2347),
    "person19_1": (1, 1243), "person19_2": (1243, 2791), "person19_3": (2791, 4357),
    "person2_1": (1, 1189), "person2_2": (1189, 2623),
    "person4_1": (1, 1501), "person4_2": (1501, 2743),
    "person5_1": (1, 877), "person5_2": (877, 2101),
    "person7_1": (1, 1249), "person7_2": (1249, 2065),
    "person8_1": (1, 1075), "person8_2": (1075, 1525),
    "truck4_1": (1, 577), "truck4_2": (577, 1261),
    "uav1_1": (1, 1555), "uav1_2": (1555, 2377), "uav1_3": (2473, 3469),
}



def _discover_uav(root: Path) -> list[Candidate]:
    if (root / "data_seq" / "UAV123").is_dir() and (root / "anno" / "UAV123").is_dir():
        data, anno = root / "data_seq" / "UAV123", root / "anno" / "UAV123"
    elif (root / "data_seq").is_dir() and (root / "anno").is_dir():
        data, anno = root / "data_seq", root / "anno"
    else:
        return []
    files = sorted((f for f in anno.glob("*.txt") if f.is_file()), key=lambda f: natural_key(f.stem))
    return [Candidate(f.stem, (), partial(_load_uav, data, f), f) for f in files]


def _load_uav(data: Path, anno_file: Path) -> Sequence:
    name = anno_file.stem
    gt = read_boxes(anno_file)
    own = data / name
    if own.is_dir() or name not in UAV123_SPLITS:
        folder = own
        frames = images_in(folder)
    else:
        first, last = UAV123_SPLITS[name]
        folder = data / name.rsplit("_", 1)[0]
        frames = select_frames(images_in(folder), first, last)
        if not frames:
            raise SequenceProblem(f"no frames numbered {first}..{last} in {folder}")
    return make_sequence(name, frames, gt, anno_file, path=folder)



#: The format's name, and its layout as error messages state it.
FORMAT = "uav"
LAYOUT = 'root/data_seq/UAV123/<seq>/*.jpg + root/anno/UAV123/<seq>.txt (or root/data_seq/<seq> + root/anno/<seq>.txt)'
discover = _discover_uav
