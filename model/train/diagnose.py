"""Does the box head measure size? ``python -m ettrack.model.train.diagnose CKPT``.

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

from .synthetic import PairConfig, pair_rng, sample_pair
from .targets import grid_points
from .train import STRIDE, normalise

__all__ = ["size_response", "main"]

DIAGNOSE_SEED = 777  # held-out pairs (not a training, validation or shipping-check seed)


@torch.no_grad()
def size_response(model: torch.nn.Module, pairs: int = 48, scale_jitter: float = 0.4, batch: int = 16) -> dict:
    """Size slope, size bias, peak IoU, median centre error (search px) and success@0.5 over ``pairs`` pairs."""
    model.eval()
    cfg = PairConfig(scale_jitter=scale_jitter, shift=32.0)
    gx, gy = (g.reshape(-1) for g in grid_points(cfg.search_size // STRIDE, cfg.search_size, STRIDE))
    true_log, pred_log, ious, centre = [], [], [], []
    samples = [sample_pair(pair_rng(DIAGNOSE_SEED, (k,)), cfg) for k in range(pairs)]
    for i in range(0, pairs, batch):
        chunk = samples[i:i + batch]
        z = normalise(torch.from_numpy(np.stack([p.template for p in chunk])))
        x = normalise(torch.from_numpy(np.stack([p.search for p in chunk])))
        cls, reg = model(z, x)
        c = cls.reshape(len(chunk), -1).numpy()
        r = reg.reshape(len(chunk), 4, -1).numpy()
        for j, p in enumerate(chunk):
            k = int(c[j].argmax())
            pb = np.array([gx[k] - r[j, 0, k], gy[k] - r[j, 1, k], gx[k] + r[j, 2, k], gy[k] + r[j, 3, k]])
            b = np.asarray(p.search_box, dtype=np.float64)
            pw, ph, bw, bh = pb[2] - pb[0], pb[3] - pb[1], b[2] - b[0], b[3] - b[1]
            true_log.append(0.5 * np.log(bw * bh))
            pred_log.append(0.5 * np.log(max(pw * ph, 1e-6)))
            iw = max(0.0, min(pb[2], b[2]) - max(pb[0], b[0]))
            ih = max(0.0, min(pb[3], b[3]) - max(pb[1], b[1]))
            ious.append(iw * ih / max(pw * ph + bw * bh - iw * ih, 1e-9))
            centre.append(float(np.hypot((pb[0] + pb[2] - b[0] - b[2]) / 2, (pb[1] + pb[3] - b[1] - b[3]) / 2)))
    t, p_ = np.array(true_log), np.array(pred_log)
    return {
        "pairs": pairs,
        "scale_jitter": scale_jitter,
        "size_slope": round(float(np.polyfit(t, p_, 1)[0]), 3),
        "size_bias_log": round(float(np.mean(p_ - t)), 3),
        "peak_iou": round(float(np.mean(ious)), 3),
        "centre_error_median_px": round(float(np.median(centre)), 1),
        "success50": round(float(np.mean(np.array(ious) > 0.5)), 3),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ettrack.model.train.diagnose", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--pairs", type=int, default=48)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(json.dumps(size_response(load_model(args.checkpoint), args.pairs), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
