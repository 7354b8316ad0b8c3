"""Training targets and losses, as LightTrack / Ocean (which E.T.Track's training follows).

Labels live on the tracker's own score grid (``score_grid``: cell j of a 256
crop at stride 16 sits at crop pixel 16 * j, 0..240), so what the heads learn
is what the tracker decodes. Classification: positives within block distance
``radius`` of the true centre, Ocean's weighted BCE. Regression: distances to
the four box sides at the points inside the box, FCOS's IoU loss. Details:
docs/training.md, "Labels and losses".
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = [
    "grid_points",
    "cls_label",
    "reg_label",
    "make_targets",
    "weighted_bce",
    "hard_negative_bce",
    "iou_loss",
    "reg_iou_loss",
]


def grid_points(score_size: int = 16, search_size: int = 256, stride: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(gx, gy), each float64 (S, S): search-crop pixel of every score cell (the tracker's grid)."""
    s = int(score_size)
    g = (np.arange(s, dtype=np.float64) - np.floor(s // 2)) * stride + int(search_size) // 2
    gx, gy = np.meshgrid(g, g)
    return gx, gy


def cls_label(
    box_xyxy, score_size: int = 16, search_size: int = 256, stride: int = 16, radius: float = 16.0
) -> np.ndarray:
    """Classification target float32 (S, S): 1 within block distance ``radius`` px of the box centre."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    gx, gy = grid_points(score_size, search_size, stride)
    dist = np.abs(gx - cx) + np.abs(gy - cy)
    return (dist <= radius).astype(np.float32)


def reg_label(
    box_xyxy, score_size: int = 16, search_size: int = 256, stride: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """Regression target float32 (4, S, S) as (l, t, r, b) and its weight float32 (S, S) (1 inside the box)."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    gx, gy = grid_points(score_size, search_size, stride)
    reg = np.stack([gx - x1, gy - y1, x2 - gx, y2 - gy]).astype(np.float32)
    weight = (reg.min(axis=0) > 0).astype(np.float32)
    return reg, weight


def make_targets(
    boxes_xyxy: np.ndarray, score_size: int = 16, search_size: int = 256, stride: int = 16, radius: float = 16.0,
    positive: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Targets of a batch of search boxes (B, 4): ``cls`` (B,S,S), ``reg`` (B,4,S,S), ``reg_weight`` (B,S,S).

    Rows where ``positive`` (B,) is False are negative pairs (the target is
    not in the crop): every cell a negative and no regression target, as
    SiamRPN++ / DaSiamRPN label them.
    """
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    cls = np.stack([cls_label(b, score_size, search_size, stride, radius) for b in boxes])
    regs = [reg_label(b, score_size, search_size, stride) for b in boxes]
    reg_weight = np.stack([w for _, w in regs])
    if positive is not None:
        keep = np.asarray(positive, dtype=bool).reshape(-1, 1, 1)
        cls, reg_weight = cls * keep, reg_weight * keep
    return {"cls": cls, "reg": np.stack([r for r, _ in regs]), "reg_weight": reg_weight}


def weighted_bce(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Ocean's weighted BCE: 0.5 * BCE over the positives + 0.5 * BCE over the negatives (batch-wide means).

    ``logits`` (B,1,S,S) or (B,S,S); ``label`` of the same number of elements,
    1 for positives and 0 for negatives. A class that has no element
    contributes 0, as in Ocean.
    """
    pred = logits.reshape(-1)
    lab = label.reshape(-1).to(pred.dtype)
    loss = pred.new_zeros(())
    for select in (lab == 1, lab == 0):
        if bool(select.any()):
            loss = loss + 0.5 * F.binary_cross_entropy_with_logits(pred[select], lab[select])
    return loss


def hard_negative_bce(logits: torch.Tensor, k: int = 9) -> torch.Tensor:
    """BCE toward 0 of the ``k`` largest logits of each negative pair's map (``logits`` (B,1,S,S) or (B,S,S)).

    In the batch-wide mean of :func:`weighted_bce` a negative crop's few
    target-like cells (a look-alike, the object that replaced the target)
    weigh 1 / (thousands of negatives); what the tracker reads is its peak.
    This term trains that peak directly (hard-negative mining on the top
    ``k`` cells, about the 3x3 block around it); 0 when there is no map.
    """
    if logits.shape[0] == 0:
        return logits.sum() * 0.0
    flat = logits.reshape(logits.shape[0], -1)
    top = flat.topk(min(int(k), flat.shape[1]), dim=1).values
    return F.softplus(top).mean()  # BCE with label 0 is softplus(logit)


def iou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """FCOS IoU loss of (N, 4) (l, t, r, b) distances from the same points: mean of -log((I+1)/(U+1))."""
    pl, pt, pr, pb = pred.unbind(-1)
    tl, tt, tr, tb = target.unbind(-1)
    target_area = (tl + tr) * (tt + tb)
    pred_area = (pl + pr) * (pt + pb)
    w_i = torch.min(pl, tl) + torch.min(pr, tr)
    h_i = torch.min(pb, tb) + torch.min(pt, tt)
    inter = w_i * h_i
    union = target_area + pred_area - inter
    return (-torch.log((inter + 1.0) / (union + 1.0))).mean()


def reg_iou_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """IoU loss over the valid points: ``pred``/``target`` (B,4,S,S), ``weight`` (B,S,S); 0 when none is valid."""
    p = pred.permute(0, 2, 3, 1).reshape(-1, 4)
    t = target.permute(0, 2, 3, 1).reshape(-1, 4).to(p.dtype)
    keep = weight.reshape(-1) > 0
    if not bool(keep.any()):
        return pred.sum() * 0.0
    return iou_loss(p[keep], t[keep])
