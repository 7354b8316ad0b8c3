"""Does the box head measure size? ``python -m ettrack.train.diagnose CKPT``.

A tracker feeds its own boxes back: the next search crop is scaled by the
last box, so the target appears at the size the tracker believes it has. If
the head predicts the size targets *usually* have in the crop instead of
measuring it, a small bias compounds frame after frame (the box grows or
shrinks without bound). This check makes that visible on held-out pairs with
a wide search-scale jitter: the slope of log(predicted size) on log(true
size) at the score peak (1 = measures size, 0 = ignores it), the mean log
ratio (the bias), the peak-box IoU and the centre error.
"""

from __future__ import annotations

import argparse
import json
from typing import Sequence

import numpy as np
import torch

from ettrack.model import load_model

from .pairs import PairConfig, pair_rng, sample_pair
from .train import box_iou, pair_outputs, peak_boxes, run_cli

__all__ = ["size_response", "main"]

DIAGNOSE_SEED = 777  # held-out pairs (not a training, validation or shipping-check seed)


@torch.no_grad()
def size_response(model: torch.nn.Module, pairs: int = 48, scale_jitter: float = 0.4, batch: int = 16) -> dict:
    """Size slope, size bias, peak IoU, median centre error (search px) and success@0.5 over ``pairs`` pairs."""
    model.eval()
    cfg = PairConfig(scale_jitter=scale_jitter, shift=32.0)
    samples = [sample_pair(pair_rng(DIAGNOSE_SEED, (k,)), cfg) for k in range(pairs)]
    pred = np.concatenate([peak_boxes(*pair_outputs(model, samples[i:i + batch]), cfg.search_size)
                           for i in range(0, pairs, batch)])
    true = np.stack([p.search_box for p in samples]).astype(np.float64)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    t = 0.5 * np.log(area(true))
    p_ = 0.5 * np.log(np.maximum(area(pred), 1e-6))
    ious = box_iou(pred, true)
    centre = np.hypot((pred[:, 0] + pred[:, 2] - true[:, 0] - true[:, 2]) / 2,
                      (pred[:, 1] + pred[:, 3] - true[:, 1] - true[:, 3]) / 2)
    return {
        "pairs": pairs,
        "scale_jitter": scale_jitter,
        "size_slope": round(float(np.polyfit(t, p_, 1)[0]), 3),
        "size_bias_log": round(float(np.mean(p_ - t)), 3),
        "peak_iou": round(float(np.mean(ious)), 3),
        "centre_error_median_px": round(float(np.median(centre)), 1),
        "success50": round(float(np.mean(ious > 0.5)), 3),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ettrack.train.diagnose", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--pairs", type=int, default=48)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    def body() -> int:
        print(json.dumps(size_response(load_model(args.checkpoint), args.pairs), indent=1))
        return 0

    return run_cli(ap.prog, body)


if __name__ == "__main__":
    raise SystemExit(main())
