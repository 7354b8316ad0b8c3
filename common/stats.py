"""One rank statistic shared by training's validation and the absence measurement scripts."""

from __future__ import annotations

import numpy as np

__all__ = ["auroc"]


def auroc(high: np.ndarray, low: np.ndarray) -> float:
    """P(a value of ``high`` > a value of ``low``), ties counted half (Mann-Whitney); 0.5 is chance.

    Non-finite values rank lowest (a NaN score says nothing for its frame); nan
    when either group is empty. Average ranks over ties, so it is exact and
    O((n + m) log(n + m)) however many values there are.
    """
    h = np.asarray(high, np.float64).reshape(-1)
    lo = np.asarray(low, np.float64).reshape(-1)
    if h.size == 0 or lo.size == 0:
        return float("nan")
    v = np.concatenate([h, lo])
    v = np.where(np.isfinite(v), v, -np.inf)
    order = np.argsort(v, kind="mergesort")
    sv = v[order]
    starts = np.flatnonzero(np.r_[True, sv[1:] != sv[:-1]])  # first index of each run of equal values
    ends = np.r_[starts[1:], len(v)]
    ranks = np.empty(len(v))
    ranks[order] = np.repeat((starts + ends - 1) / 2 + 1, ends - starts)  # 1-based average rank of each run
    n1 = h.size
    return float((ranks[:n1].sum() - n1 * (n1 + 1) / 2) / (n1 * lo.size))
