"""Train E.T.Track on synthetic pairs: ``train(TrainConfig)`` and ``python -m ettrack.train.train``.

LightTrack / Ocean's recipe (which E.T.Track's training follows) scaled to a
CPU budget: pairs from :mod:`.pairs` generated on the fly and seeded by
(seed, step, index in the batch), so a run is reproducible and a resumed run
(rerun the same command) sees exactly the batches it would have seen; SGD with
warm-up and log or cosine decay; losses from :mod:`.targets`. The optimiser,
the output folder, validation and measured step times: docs/training.md.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from ettrack.common.errors import EttrackError, InputError, MissingExtraError
from ettrack.common.stats import auroc
from ettrack.common.util import atomic_path, optional_import, write_atomic
from ettrack.model import ETTrack, read_state_dict, save_checkpoint
from ettrack.model.checkpoint import strip_module_prefix
from ettrack.model.preprocess import normalise

from .pairs import NEGATIVE_KINDS, PairConfig, pair_rng, sample_pair
from .render import photos_available
from .targets import grid_points, hard_negative_bce, make_targets, reg_iou_loss, weighted_bce

__all__ = ["TrainConfig", "PairBatches", "train", "lr_at", "latest_checkpoint", "box_iou", "peak_boxes", "pair_outputs",
           "run_cli", "main"]

STRIDE = 16
VAL_SEED_OFFSET = 1_000_003  # validation pairs come from seed + this (never a training seed in practice)
CKPT_RE = re.compile(r"^step_(\d{7})\.pth$")


@dataclass
class TrainConfig:
    out_dir: str = "demo_weights"
    steps: int = 1000  # one plain run; the recipe's stages set their own (docs/training.md)
    batch_size: int = 16
    lr: float = 0.01  # peak learning rate, after the warm-up
    warmup_lr: float = 0.001
    warmup_steps: int = 50
    final_lr: float = 0.0002
    schedule: str = "log"  # "log" (Ocean / LightTrack) or "cosine"
    momentum: float = 0.9
    weight_decay: float = 1e-4
    cls_weight: float = 1.0
    reg_weight: float = 1.0
    grad_clip: float = 10.0  # max gradient norm; 0 = off
    cls_radius: float = 16.0  # positives: block distance to the target centre, search px
    scale_jitter: float = 0.18  # search side times U(1 - s, 1 + s) (Ocean / LightTrack: 0.18)
    shift: float = 64.0  # max shift of the target from the search-crop centre, search px (Ocean: 64)
    negatives: float = 0.0  # fraction of each batch that are negative pairs (docs/training.md, "Negative pairs")
    neg_weight: float = 1.0  # weight of the negative pairs' peak term (targets.hard_negative_bce); 0 = off
    neg_topk: int = 9  # how many of a negative map's largest logits that term pushes down
    seed: int = 0
    checkpoint_every: int = 100
    keep_checkpoints: int = 2
    log_every: int = 10
    val_pairs: int = 32
    device: str = "auto"  # "auto": cuda if available, else cpu
    threads: int = 0  # torch CPU threads; 0 = torch's default
    workers: int = 0  # DataLoader worker processes generating the pairs
    init_checkpoint: str | None = None  # start from these weights instead of random ones
    photos: bool = True  # use skimage.data photographs when scikit-image is installed
    resume: bool = True
    stop_after: int = 0  # end this session after this many steps (checkpointed; rerun to go on); 0 = run to the end
    progress: bool = True

    def pair_config(self) -> PairConfig:
        return PairConfig(photo_prob=0.6 if self.photos else 0.0, scale_jitter=self.scale_jitter, shift=self.shift)

    def negative_pairs(self) -> int:
        """How many pairs of each batch are negative: the fraction of the batch, rounded."""
        if not 0.0 <= self.negatives < 1.0:
            raise InputError(f"--negatives must be a fraction in [0, 1), not {self.negatives}")
        return int(round(self.negatives * self.batch_size))


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Learning rate of (0-based) ``step``: linear warm-up, then log-linear or cosine decay to ``final_lr``."""
    if step < cfg.warmup_steps:
        return cfg.warmup_lr + (cfg.lr - cfg.warmup_lr) * step / max(1, cfg.warmup_steps)
    span = max(1, cfg.steps - cfg.warmup_steps - 1)
    t = min(1.0, (step - cfg.warmup_steps) / span)
    if cfg.schedule == "cosine":
        return cfg.final_lr + (cfg.lr - cfg.final_lr) * 0.5 * (1 + math.cos(math.pi * t))
    if cfg.schedule == "log":
        return float(math.exp(math.log(cfg.lr) + t * (math.log(cfg.final_lr) - math.log(cfg.lr))))
    raise ValueError(f"unknown schedule {cfg.schedule!r} (log or cosine)")


class PairBatches(Dataset):
    """Batch ``step`` of the run: ``batch_size`` pairs, pair j drawn from ``pair_rng(seed, (step, j))``.

    The last ``negatives`` pairs of each batch are negative pairs, their kinds
    taken in turn from :data:`.pairs.NEGATIVE_KINDS` (pair j of step s is kind
    ``(s + j) % 4``), so each kind is as frequent as the others. Items are
    dicts of numpy arrays: ``z`` (B,127,127,3) and ``x`` (B,256,256,3) uint8
    BGR, ``box`` (B,4) xyxy in search px, ``positive`` (B,) bool, and the
    targets ``cls``, ``reg``, ``reg_weight`` (:func:`.targets.make_targets`).
    """

    def __init__(
        self, seed: int, batch_size: int, length: int, pair_cfg: PairConfig, radius: float = 16.0, cache: bool = False,
        negatives: int = 0,
    ):
        self.seed, self.batch_size, self.length = int(seed), int(batch_size), int(length)
        self.negatives = min(int(negatives), self.batch_size)
        self.pair_cfg, self.radius = pair_cfg, float(radius)
        self.score_size = round(pair_cfg.search_size / STRIDE)
        self._cache: dict[int, dict[str, np.ndarray]] | None = {} if cache else None

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, step: int) -> dict[str, np.ndarray]:
        if self._cache is not None and int(step) in self._cache:
            return self._cache[int(step)]
        first_negative = self.batch_size - self.negatives
        pairs = [
            sample_pair(pair_rng(self.seed, (int(step), j)), self.pair_cfg,
                        NEGATIVE_KINDS[(int(step) + j) % len(NEGATIVE_KINDS)] if j >= first_negative else None)
            for j in range(self.batch_size)
        ]
        boxes = np.stack([p.search_box for p in pairs]).astype(np.float32)
        positive = np.array([p.negative is None for p in pairs])
        item = {
            "z": np.stack([p.template for p in pairs]),
            "x": np.stack([p.search for p in pairs]),
            "box": boxes,
            "positive": positive,
        }
        item.update(make_targets(boxes, self.score_size, self.pair_cfg.search_size, STRIDE, self.radius, positive))
        if self._cache is not None:
            self._cache[int(step)] = item
        return item


def losses(model: ETTrack, batch: dict[str, torch.Tensor], cfg: TrainConfig, device: torch.device):
    """(total, cls, reg, cls_logits, reg_pred) for one batch."""
    z = normalise(batch["z"].to(device))
    x = normalise(batch["x"].to(device))
    cls, reg = model(z, x)
    l_cls = weighted_bce(cls, batch["cls"].to(device))
    if "positive" in batch and cfg.neg_weight > 0:
        negative = ~batch["positive"].to(device)
        if bool(negative.any()):
            l_cls = l_cls + cfg.neg_weight * hard_negative_bce(cls[negative], cfg.neg_topk)
    l_reg = reg_iou_loss(reg, batch["reg"].to(device), batch["reg_weight"].to(device))
    return cfg.cls_weight * l_cls + cfg.reg_weight * l_reg, l_cls, l_reg, cls, reg


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise IoU of two (N, 4) x1, y1, x2, y2 arrays."""
    iw = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    area = lambda r: np.clip(r[:, 2] - r[:, 0], 0, None) * np.clip(r[:, 3] - r[:, 1], 0, None)  # noqa: E731
    return inter / np.maximum(area(a) + area(b) - inter, 1e-9)


def peak_boxes(cls: torch.Tensor, reg: torch.Tensor, search_size: int) -> np.ndarray:
    """(B, 4) x1, y1, x2, y2 search-crop boxes at each score map's peak: the tracker's choice without
    its window and penalties."""
    b, _, s, _ = cls.shape
    gx, gy = (g.reshape(-1) for g in grid_points(s, search_size, STRIDE))
    c = cls.reshape(b, -1).detach().cpu().numpy()
    r = reg.reshape(b, 4, -1).detach().cpu().numpy()
    idx, n = c.argmax(1), np.arange(b)
    px, py = gx[idx], gy[idx]
    return np.stack([px - r[n, 0, idx], py - r[n, 1, idx], px + r[n, 2, idx], py + r[n, 3, idx]], 1)


@torch.no_grad()
def pair_outputs(model: ETTrack, pairs, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """(cls, reg) of ``model`` on a list of :class:`.pairs.Pair`, batched as one call."""
    z = normalise(torch.from_numpy(np.stack([p.template for p in pairs])).to(device))
    x = normalise(torch.from_numpy(np.stack([p.search for p in pairs])).to(device))
    return model(z, x)


@torch.no_grad()
def validate(model: ETTrack, val: PairBatches, cfg: TrainConfig, device: torch.device) -> dict[str, float]:
    """Mean losses and peak-box IoU on the fixed validation pairs (model in eval mode, restored after).

    With negative pairs among them, the peak-box IoU is over the positive
    pairs only, and ``val_neg_auroc`` says how well the largest cls logit of a
    crop tells a positive pair from a negative one.
    """
    was_training = model.training
    model.eval()
    tot = {"loss": 0.0, "cls": 0.0, "reg": 0.0}
    ious, peaks, pos = [], [], []
    for k in range(len(val)):
        b = {key: torch.from_numpy(v) for key, v in val[k].items()}
        loss, l_cls, l_reg, cls, reg = losses(model, b, cfg, device)
        for key, v in zip(tot, (loss, l_cls, l_reg), strict=True):
            tot[key] += float(v) / len(val)
        keep = b["positive"].numpy()
        ious.append(box_iou(peak_boxes(cls, reg, val.pair_cfg.search_size), b["box"].numpy().astype(np.float64))[keep])
        peaks.append(cls.reshape(cls.shape[0], -1).amax(1).cpu().numpy())
        pos.append(keep)
    model.train(was_training)
    iou, peak, positive = np.concatenate(ious), np.concatenate(peaks), np.concatenate(pos)
    out = {**{f"val_{k}": round(v, 5) for k, v in tot.items()},
           "val_peak_iou": round(float(iou.mean()), 4), "val_success50": round(float((iou > 0.5).mean()), 4)}
    if not positive.all():
        out["val_neg_auroc"] = round(auroc(peak[positive], peak[~positive]), 4)
        out["val_neg_max_logit"] = round(float(np.median(peak[~positive])), 3)
        out["val_pos_max_logit"] = round(float(np.median(peak[positive])), 3)
    return out


# ----------------------------------------------------------------------------- checkpoints


def latest_checkpoint(out_dir: str | Path) -> Path | None:
    d = Path(out_dir) / "checkpoints"
    if not d.is_dir():
        return None
    found = sorted((int(m.group(1)), p) for p in d.iterdir() if (m := CKPT_RE.match(p.name)))
    return found[-1][1] if found else None


def _write_json(path: Path, obj: Any) -> None:
    """A log or summary, written atomically: a run interrupted while writing keeps the previous one."""
    write_atomic(path, json.dumps(obj, indent=1))


def _save_state(model, opt, step: int, cfg: TrainConfig, log: dict) -> Path:
    d = Path(cfg.out_dir) / "checkpoints"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"step_{step:07d}.pth"
    with atomic_path(path) as tmp:  # a run killed while saving resumes from the previous checkpoint
        save_checkpoint(
            model, tmp, epoch=step, step=step, optimizer=opt.state_dict(), config=asdict(cfg),
            torch_rng=torch.get_rng_state(), log=json.dumps(log),
        )
    old = sorted(p for p in d.iterdir() if CKPT_RE.match(p.name))
    for p in old[: max(0, len(old) - max(1, cfg.keep_checkpoints))]:
        p.unlink()
    return path


# ----------------------------------------------------------------------------- training


def _init_weights(model: ETTrack) -> None:
    """From scratch only: start the box head at distances of ~32 px instead of relu(~0), so the IoU loss has gradients."""
    torch.nn.init.normal_(model.reg_pred_head.bbox_pred.weight, std=0.01)
    torch.nn.init.constant_(model.reg_pred_head.bbox_pred.bias, 2.0)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _plot(log: dict, path: Path) -> None:
    """The loss curves as ``loss.png``; without matplotlib (the ``plot`` extra) a note says it was not drawn."""
    try:
        matplotlib = optional_import("matplotlib", "plot", f"{path.name}, the training's loss plot,")
    except MissingExtraError as e:
        print(f"note: {e}", file=sys.stderr)
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rec = log["records"]
    if not rec:
        return
    steps = [r["step"] for r in rec]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key in ("loss", "cls", "reg"):
        ax.plot(steps, [r[key] for r in rec], label=key)
    if log["val"]:
        ax.plot([v["step"] for v in log["val"]], [v["val_loss"] for v in log["val"]], "o-", label="val loss")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Run (or resume) the training described by ``cfg``; return the summary written to ``summary.json``."""
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    device = _device(cfg.device)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % (2**32))

    model = ETTrack()
    if cfg.init_checkpoint:
        model.load_state_dict(read_state_dict(cfg.init_checkpoint), strict=True)
    else:
        _init_weights(model)
    model.to(device).train()
    opt = torch.optim.SGD(model.parameters(), lr=lr_at(0, cfg), momentum=cfg.momentum, weight_decay=cfg.weight_decay)

    log: dict[str, Any] = {"config": asdict(cfg), "photos": photos_available(), "records": [], "val": []}
    start = 0
    ckpt = latest_checkpoint(out) if cfg.resume else None
    if ckpt is not None:
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        model.load_state_dict(strip_module_prefix(state["state_dict"]), strict=True)
        opt.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        start = int(state["step"])
        old = json.loads(state["log"])
        log["records"] = [r for r in old["records"] if r["step"] <= start]
        log["val"] = [v for v in old["val"] if v["step"] <= start]
        log.setdefault("resumed", old.get("resumed", [])).append(start)
        for key in ("seed", "batch_size"):
            if state["config"].get(key) != getattr(cfg, key):
                print(f"warning: resuming a run with {key}={state['config'].get(key)} as {key}={getattr(cfg, key)}",
                      file=sys.stderr)

    if start >= cfg.steps and (out / "summary.json").is_file() and (out / "weights.pth").is_file():
        print(f"{out}: already trained for {start} steps (use --no-resume or more --steps to go on)", file=sys.stderr)
        return json.loads((out / "summary.json").read_text())

    pair_cfg = cfg.pair_config()
    data = PairBatches(cfg.seed, cfg.batch_size, cfg.steps, pair_cfg, cfg.cls_radius, negatives=cfg.negative_pairs())
    val_batch = max(1, min(cfg.batch_size, cfg.val_pairs))
    val_negatives = int(round(cfg.negatives * val_batch))
    val = PairBatches(cfg.seed + VAL_SEED_OFFSET, val_batch, math.ceil(cfg.val_pairs / val_batch), pair_cfg,
                      cfg.cls_radius, cache=True, negatives=val_negatives)
    end = cfg.steps if cfg.stop_after <= 0 else min(cfg.steps, start + cfg.stop_after)
    loader = DataLoader(data, batch_size=None, sampler=range(start, end), num_workers=cfg.workers)

    window: list[tuple[float, float, float]] = []
    step_times: list[float] = []
    t_run = time.perf_counter()
    bar = tqdm(total=cfg.steps, initial=start, disable=not cfg.progress, unit="step", dynamic_ncols=True,
               desc="train")
    step = start
    t0 = time.perf_counter()
    for batch in loader:
        lr = lr_at(step, cfg)
        for g in opt.param_groups:
            g["lr"] = lr
        loss, l_cls, l_reg, _, _ = losses(model, batch, cfg, device)
        opt.zero_grad(set_to_none=True)
        if torch.isfinite(loss):
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
        window.append((loss.item(), l_cls.item(), l_reg.item()))
        step += 1
        t1 = time.perf_counter()
        step_times.append(t1 - t0)
        t0 = t1
        m = np.mean(window[-cfg.log_every:], axis=0)
        bar.set_postfix(loss=f"{m[0]:.3f}", cls=f"{m[1]:.3f}", reg=f"{m[2]:.3f}", lr=f"{lr:.2e}", refresh=False)
        bar.update(1)
        if step % cfg.log_every == 0 or step == cfg.steps:
            log["records"].append({"step": step, "lr": lr, "loss": round(float(m[0]), 5), "cls": round(float(m[1]), 5),
                                   "reg": round(float(m[2]), 5), "s_per_step": round(float(np.mean(step_times[-cfg.log_every:])), 3),
                                   "elapsed_s": round(time.perf_counter() - t_run, 1)})
            window = window[-cfg.log_every:]
            _write_json(out / "train_log.json", log)
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:
            if len(val):
                v = {"step": step, **validate(model, val, cfg, device)}
                log["val"].append(v)
                bar.write(f"step {step}: " + ", ".join(f"{k} {x}" for k, x in v.items() if k != "step"))
            _save_state(model, opt, step, cfg, log)
            _write_json(out / "train_log.json", log)
            t0 = time.perf_counter()  # validation and saving are not step time
        elif step == end:  # stopped early: keep the state to resume from
            _save_state(model, opt, step, cfg, log)
            _write_json(out / "train_log.json", log)
    bar.close()
    if step < cfg.steps:
        print(f"stopped at step {step} of {cfg.steps}; run again to resume", file=sys.stderr)
        return {"steps": step, "stopped": True, "checkpoint": str(latest_checkpoint(out))}

    final = out / "weights.pth"
    with atomic_path(final) as tmp:
        save_checkpoint(model, tmp, epoch=step, step=step, recipe="ettrack.train synthetic pairs",
                        config=json.dumps(asdict(cfg)))
    last = log["records"][-1] if log["records"] else {}
    summary = {
        "weights": str(final),
        "steps": step,
        "batch_size": cfg.batch_size,
        "pairs_seen": step * cfg.batch_size,
        "device": str(device),
        "threads": torch.get_num_threads(),
        "photos": photos_available() and cfg.photos,
        "mean_s_per_step_this_session": round(float(np.mean(step_times)), 3) if step_times else None,
        "final_running": {k: last.get(k) for k in ("loss", "cls", "reg")},
        "final_val": log["val"][-1] if log["val"] else None,
        "resumed_at": log.get("resumed", []),
        "torch": torch.__version__,
    }
    _write_json(out / "summary.json", summary)
    _write_json(out / "train_log.json", log)
    _plot(log, out / "loss.png")
    return summary


def _parser() -> argparse.ArgumentParser:
    d = TrainConfig()
    ap = argparse.ArgumentParser(prog="python -m ettrack.train.train", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory (weights, logs, checkpoints)")
    ap.add_argument("--steps", type=int, default=d.steps)
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--lr", type=float, default=d.lr)
    ap.add_argument("--warmup-lr", type=float, default=d.warmup_lr)
    ap.add_argument("--warmup-steps", type=int, default=d.warmup_steps)
    ap.add_argument("--final-lr", type=float, default=d.final_lr)
    ap.add_argument("--schedule", choices=("log", "cosine"), default=d.schedule)
    ap.add_argument("--cls-weight", type=float, default=d.cls_weight)
    ap.add_argument("--reg-weight", type=float, default=d.reg_weight)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--scale-jitter", type=float, default=d.scale_jitter,
                    help="search-crop side times U(1 - s, 1 + s)")
    ap.add_argument("--shift", type=float, default=d.shift, help="max target shift in the search crop, px")
    ap.add_argument("--neg-weight", type=float, default=d.neg_weight, help="weight of the negative pairs' peak term")
    ap.add_argument("--neg-topk", type=int, default=d.neg_topk, help="largest logits of a negative map that term uses")
    ap.add_argument("--negatives", type=float, default=d.negatives,
                    help="fraction of each batch that are negative pairs (target absent, occluded, replaced, other scene)")
    ap.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every)
    ap.add_argument("--log-every", type=int, default=d.log_every)
    ap.add_argument("--val-pairs", type=int, default=d.val_pairs)
    ap.add_argument("--device", default=d.device)
    ap.add_argument("--threads", type=int, default=d.threads)
    ap.add_argument("--workers", type=int, default=d.workers)
    ap.add_argument("--init", dest="init_checkpoint", default=None, help="start from this checkpoint's weights")
    ap.add_argument("--no-photos", dest="photos", action="store_false", help="procedural textures only")
    ap.add_argument("--no-resume", dest="resume", action="store_false")
    ap.add_argument("--stop-after", type=int, default=0, help="end this session after N steps (resumable)")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    return ap


def run_cli(prog: str, body: Callable[[], int]) -> int:
    """Run a training command's body; a user's error (a missing or foreign checkpoint, an output folder that
    cannot be written) is one line on stderr and exit 2, never a traceback. The train commands share it."""
    try:
        return body()
    except EttrackError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return e.exit_code
    except OSError as e:
        print(f"{prog}: {e.strerror or e}{f' ({e.filename})' if e.filename else ''}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = vars(ap.parse_args(argv))
    names = {f.name for f in fields(TrainConfig)}
    cfg = TrainConfig(out_dir=args.pop("out"), **{k: v for k, v in args.items() if k in names})

    def body() -> int:
        print(json.dumps(train(cfg), indent=1))
        return 0

    return run_cli(ap.prog, body)


if __name__ == "__main__":
    raise SystemExit(main())
