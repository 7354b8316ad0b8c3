"""The demo-weights recipe: the training stages ``make train-demo`` runs and the checkpoint they ship.

    python -m ettrack.train.recipe --out demo_weights [--threads 2] [--device auto]

Three stages of :func:`ettrack.train.train.train`, each starting from the
previous one's weights: the second with a wider search-scale jitter, so that
the box head learns to measure size; the third with negative pairs (a quarter
of each batch), so that the score falls when the target is not in the crop.
Then the float16 demo checkpoint with
:data:`ettrack.model.DEMO_NOTE` inside, so every tool says these are demo
weights. The stages, why there are two, and the record and timings of the
shipped run: docs/training.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Sequence

from ettrack.common.util import atomic_path, write_atomic
from ettrack.model import DEMO_NOTE, load_model, save_checkpoint

from .pairs import PairConfig, pair_rng, sample_pair
from .train import TrainConfig, pair_outputs, run_cli, train

__all__ = ["demo_stages", "ship", "run_recipe", "main"]

SHIP_CHECK_SEED = 424242  # held-out pairs for the float16 check (not a training or validation seed)


def demo_stages(out_dir: str | Path, threads: int = 2, device: str = "auto", progress: bool = True) -> list[TrainConfig]:
    """The three :class:`TrainConfig` of the recipe, in ``out_dir/stage1`` .. ``out_dir/stage3``."""
    out = Path(out_dir)
    common = dict(batch_size=16, threads=threads, device=device, progress=progress)
    stage1 = TrainConfig(out_dir=str(out / "stage1"), steps=450, seed=0, lr=0.01, warmup_lr=0.001, warmup_steps=50,
                         final_lr=0.0002, checkpoint_every=50, **common)
    stage2 = TrainConfig(out_dir=str(out / "stage2"), steps=2000, seed=1, lr=0.01, warmup_lr=0.002, warmup_steps=20,
                         final_lr=0.0005, scale_jitter=0.35, checkpoint_every=100,
                         init_checkpoint=str(Path(stage1.out_dir) / "weights.pth"), **common)
    # negatives: 4 of each 16 (SiamRPN++ / pysot use 20 %; 4 is one pair of each NEGATIVE_KINDS a batch)
    stage3 = TrainConfig(out_dir=str(out / "stage3"), steps=300, seed=2, lr=0.005, warmup_lr=0.001, warmup_steps=20,
                         final_lr=0.0005, scale_jitter=0.35, negatives=0.25, val_pairs=64, checkpoint_every=100,
                         init_checkpoint=str(Path(stage2.out_dir) / "weights.pth"), **common)
    return [stage1, stage2, stage3]


def ship(trained: str | Path, out_path: str | Path, check_pairs: int = 8) -> dict:
    """Write ``trained`` as the float16 demo checkpoint ``out_path``; return (and store beside it) the rounding cost.

    The cost is measured where it matters, on the model's outputs: cls logits
    and reg distances (search px) of the float32 weights vs the float16-stored
    ones loaded back into the float32 model, on held-out synthetic pairs.
    """
    trained, out_path = Path(trained), Path(out_path)
    model = load_model(trained)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_path) as tmp:  # in place only once it loads back strictly
        save_checkpoint(model, tmp, half=True, note=DEMO_NOTE,
                        recipe="ettrack.train.recipe (make train-demo)", source=trained.name)
        shipped = load_model(tmp)
        pairs = [sample_pair(pair_rng(SHIP_CHECK_SEED, (k,)), PairConfig()) for k in range(check_pairs)]
        (c32, r32), (c16, r16) = pair_outputs(model, pairs), pair_outputs(shipped, pairs)
    figures = {
        "file": out_path.name,
        "bytes": out_path.stat().st_size,
        "storage": "float16 (floating tensors), loaded into the float32 model",
        "check_pairs": check_pairs,
        "cls_max_abs": float((c32 - c16).abs().max()),
        "reg_max_abs_px": float((r32 - r16).abs().max()),
        "reg_max_rel": float(((r32 - r16).abs() / r32.abs().clamp_min(1.0)).max()),
    }
    write_atomic(out_path.with_suffix(".json"), json.dumps(figures, indent=1) + "\n")
    return figures


def run_recipe(out_dir: str | Path, threads: int = 2, device: str = "auto", progress: bool = True,
               ship_to: str | Path | None = None) -> dict:
    """Train every stage (resuming) and ship the result; returns the summary of each stage and the ship figures."""
    out = Path(out_dir)
    summaries = {}
    stages = demo_stages(out, threads, device, progress)
    for cfg in stages:
        summaries[Path(cfg.out_dir).name] = train(cfg)
    target = Path(ship_to) if ship_to else out / "ettrack_demo.pth"
    summaries["shipped"] = ship(Path(stages[-1].out_dir) / "weights.pth", target)  # the last stage's weights
    summaries["stages"] = [dataclasses.asdict(c) for c in stages]
    write_atomic(out / "recipe_summary.json", json.dumps(summaries, indent=1) + "\n")
    return summaries


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ettrack.train.recipe", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder (stage1/ .. stage3/, ettrack_demo.pth)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--ship-to", default=None, help="where to write the float16 checkpoint (default OUT/ettrack_demo.pth)")
    ap.add_argument("--ship-only", metavar="WEIGHTS", default=None,
                    help="only convert these trained weights to the shipped float16 checkpoint")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    args = ap.parse_args(argv)

    def body() -> int:
        if args.ship_only:
            figures = ship(args.ship_only, args.ship_to or Path(args.out) / "ettrack_demo.pth")
        else:
            figures = run_recipe(args.out, args.threads, args.device, args.progress, args.ship_to)["shipped"]
        print(json.dumps(figures, indent=1))
        return 0

    return run_cli(ap.prog, body)


if __name__ == "__main__":
    raise SystemExit(main())
