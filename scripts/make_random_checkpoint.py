"""Write a deterministic *untrained* E.T.Track checkpoint in the official file format.

For checking the pipeline (export, verification, manifest, tracking, annotated
video) on weights other than the shipped ones: any seed gives another valid
checkpoint in seconds, with no training. Its boxes are not meaningful tracking.
``make demo`` does not use it; it exports the shipped demo weights
(``model/weights/ettrack_demo.pth``, see docs/training.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from ettrack.common.util import atomic_path
from ettrack.model import ETTrack, save_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("out", type=Path)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    model = ETTrack().eval()
    with torch.no_grad():
        # Positive regression bias: untrained boxes of a plausible size (~2 strides to each side)
        # instead of all-zero distances, which make the reference's size penalty 0/0.
        model.reg_pred_head.bbox_pred.bias.fill_(2.0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        save_checkpoint(model, tmp, epoch=0, note="UNTRAINED random weights (seed %d): pipeline checks only" % args.seed)
    print(f"wrote {args.out} (untrained, random weights, seed {args.seed})")


if __name__ == "__main__":
    main()
