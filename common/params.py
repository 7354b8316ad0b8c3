"""Tracker constants of the official E.T.Track configuration (docs/spec.md, "Constants")."""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class TrackerParams:
    """Hyper-parameters of the authors' tracker, with their official values.

    ``window_influence`` is 0.225: the value the reference really uses (a 0 in
    its parameter file is never read).
    """

    template_size: int = 127
    search_size: int = 256
    small_search_size: int = 288
    small_target_ratio: float = 0.004
    stride: int = 16
    context_amount: float = 0.5
    penalty_k: float = 0.007
    window_influence: float = 0.225
    lr: float = 0.616
    min_size: float = 10.0

    def score_size(self, search_size: int) -> int:
        """Side of the score map for a search crop of ``search_size``."""
        return int(round(search_size / self.stride))

    def to_dict(self) -> dict:
        return asdict(self)


#: ImageNet statistics in RGB order: the reference normalises RGB crops with them (x / 255 - mean) / std.
IMAGENET_MEAN_RGB: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD_RGB: tuple[float, float, float] = (0.229, 0.224, 0.225)


def is_real(value: object) -> bool:
    """A real number, not a bool (``True`` is an ``int`` to Python) nor a string: a threshold as a record holds it."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_integer(value: object) -> bool:
    """An integer (Python's or numpy's), not a bool nor a float: a count as a record holds it."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


#: The numbers read off a search crop's score map that the lost-target status can threshold
#: (``ettrack.runtime.redetect.peak_measures``): the sigmoid score at the tracker's cell, the raw logit there,
#: the map's largest logit, its margin over the map's mean, the logit map's peak-to-sidelobe ratio, and the
#: largest value, margin and PSR of the map the tracker picks from (after the cosine window and size penalty).
STATUS_QUANTITIES: tuple[str, ...] = ("score", "logit", "max_logit", "margin", "psr", "p_max", "p_margin", "p_psr")
#: Quantities bounded to [0, 1], whose thresholds must lie there too.
BOUNDED_QUANTITIES: tuple[str, ...] = ("score", "p_max", "p_margin")


@dataclass(frozen=True)
class StatusParams:
    """Thresholds of the lost-target signal (``ettrack.runtime.status``): two levels, a frame count, a quantity.

    A target becomes ``lost`` once its ``quantity`` stays below ``lost_below``
    for ``frames`` updates in a row, and is ``tracking`` again only after it
    stays at or above ``track_above`` for ``frames`` updates; ``uncertain`` is
    reported after ``frames`` updates below ``track_above`` that are not (yet)
    a loss. The gap between the levels and the run length are what keep one
    bad frame from flipping the status. ``quantity`` is one of
    :data:`STATUS_QUANTITIES`; ``"score"`` is the sigmoid score reported
    with every box (0.2's rule, thresholds 0.85 / 0.95).

    The defaults are 0.2's rule, for an export that records no thresholds of
    its own (the authors' weights, say). An export's manifest may record its
    own (``"status"``), which then replace them: every export of the demo
    weights records ``ettrack.model.DEMO_STATUS``, measured on them
    (docs/redetect.md, "Thresholds"); those weights were trained with negative
    pairs so that their score falls when the target is gone.
    """

    lost_below: float = 0.85
    track_above: float = 0.95
    frames: int = 3
    quantity: str = "score"

    def __post_init__(self) -> None:
        if not isinstance(self.quantity, str) or self.quantity not in STATUS_QUANTITIES:
            raise ValueError(f"status quantity {self.quantity!r} is not one of: {', '.join(STATUS_QUANTITIES)}")
        for name in ("lost_below", "track_above"):
            value = getattr(self, name)
            if not is_real(value):
                raise ValueError(f"status {name} must be a number, got {value!r}")
        lo, hi = float(self.lost_below), float(self.track_above)
        bounded = self.quantity in BOUNDED_QUANTITIES
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (not bounded or (0.0 <= lo and hi <= 1.0))):
            rule = "0 <= lost_below <= track_above <= 1" if bounded else "finite lost_below <= track_above"
            raise ValueError(
                f"status thresholds for {self.quantity!r} need {rule}, "
                f"got lost_below={self.lost_below}, track_above={self.track_above}"
            )
        if not is_integer(self.frames) or self.frames < 1:
            raise ValueError(f"status frames must be a whole number >= 1, got {self.frames!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "StatusParams":
        """From :meth:`to_dict`'s keys (an export manifest's ``"status"``); unknown keys are an error.

        The values are checked as given (:meth:`__post_init__`), not coerced:
        a manifest's ``"frames": true`` or ``"lost_below": "0.5"`` is a broken
        record, not a 1 or a 0.5.
        """
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown status parameter {unknown[0]!r}")
        return cls(**d)

    def format(self) -> str:
        """The one text form, ``QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES`` (``score,0.85,0.95,3``): :meth:`parse`'s input.

        The floats are written with ``repr``, the shortest text that reads
        back as the same number, so ``parse(p.format()) == p``.
        """
        return f"{self.quantity},{float(self.lost_below)!r},{float(self.track_above)!r},{int(self.frames)}"

    @classmethod
    def parse(cls, text: str) -> "StatusParams":
        """``QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES`` (e.g. ``score,0.85,0.95,3``) as given on a command line.

        One format, the quantity always first and never left out (a bare
        ``0.85,0.95,3`` would read as levels of whichever quantity a reader
        assumes). Anything else is a :class:`ValueError` whose message names
        the text, the format and what is wrong, fit for a one-line error.
        """
        parts = [p.strip() for p in str(text).split(",")]
        where = f"status {text!r} (QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES, e.g. {cls().format()})"
        if len(parts) != 4:
            raise ValueError(f"{where}: {len(parts)} field{'s' if len(parts) != 1 else ''} given, 4 needed")
        quantity, lost_below, track_above, frames = parts
        levels = []
        for name, value in (("LOST_BELOW", lost_below), ("TRACK_ABOVE", track_above)):
            try:
                levels.append(float(value))
            except ValueError:
                raise ValueError(f"{where}: {name} {value!r} is not a number") from None
        if not re.fullmatch(r"[0-9]+", frames):
            raise ValueError(f"{where}: FRAMES {frames!r} is not a whole number")
        try:
            return cls(levels[0], levels[1], int(frames), quantity)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None


@dataclass(frozen=True)
class RedetectParams:
    """Re-detection of a lost target (``Tracker.from_export(..., redetect=RedetectParams())``).

    While a target is ``lost``, search crops tiled over the frame
    (``ettrack.runtime.redetect``) go through the search graph as one batch
    beside the local search; the best peak becomes a candidate, tracked until
    it is confirmed (the tracker jumps there) or dropped. docs/redetect.md has
    the figures behind each field. The defaults are 0.3's search:

    * ``budget``: search crops per lost frame; ``None``: as many as fit in
      ``cost`` times a tracked frame's time (measured as it runs, so the
      crops per frame follow the machine: not reproducible bit for bit).
    * ``scales``: tile sides relative to the last local search's (1: the
      target's last size); several scales are interleaved frame by frame.
    * ``order``: ``"raster"`` (row by row) or ``"prior"`` (nearest first to
      where the target was lost or to a frame border, where targets return).
    * ``confirm_scales``: crops on a pending candidate, relative to its size;
      the best value each update carries the candidate on.
    * ``confirm``: updates at or above ``track_above`` that accept a
      candidate (``None``: the status rule's ``frames`` in a row, 0.3's
      rule); ``patience``: updates below it in a row a candidate survives;
      ``far``/``far_confirm``: a candidate farther than ``far`` search sides
      from where the target was lost needs ``far_confirm`` more (``None``:
      no such rule).
    """

    budget: int | None = 1
    cost: float = 4.0
    scales: tuple[float, ...] = (1.0,)
    order: str = "raster"
    confirm_scales: tuple[float, ...] = (1.0,)
    confirm: int | None = None
    patience: int = 0
    far: float | None = None
    far_confirm: int = 0

    def __post_init__(self) -> None:
        if self.budget is not None and (not is_integer(self.budget) or self.budget < 1):
            raise ValueError(f"redetect budget must be a whole number >= 1, got {self.budget!r}")
        if not (isinstance(self.cost, numbers.Real) and self.cost > 1):
            raise ValueError(f"redetect cost must be a number > 1 (a lost frame's time over a tracked one's), "
                             f"got {self.cost!r}")
        for name in ("scales", "confirm_scales"):
            v = getattr(self, name)
            if not v or not all(isinstance(x, numbers.Real) and 0 < x < math.inf for x in v):
                raise ValueError(f"redetect {name} must be positive finite numbers, got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if self.order not in ("raster", "prior"):
            raise ValueError(f"redetect order must be 'raster' or 'prior', got {self.order!r}")
        if self.confirm is not None and (not is_integer(self.confirm) or self.confirm < 1):
            raise ValueError(f"redetect confirm must be a whole number >= 1, got {self.confirm!r}")
        for name in ("patience", "far_confirm"):
            v = getattr(self, name)
            if not is_integer(v) or v < 0:
                raise ValueError(f"redetect {name} must be a whole number >= 0, got {v!r}")
        if self.far is not None and not (isinstance(self.far, numbers.Real) and 0 < self.far < math.inf):
            raise ValueError(f"redetect far must be a number > 0 (search sides), got {self.far!r}")

    @property
    def legacy(self) -> bool:
        """0.3's search: a fixed budget of raster tiles at the last scale, one crop on a candidate, dropped on
        one low update, accepted by the status rule."""
        return (self.budget is not None and self.scales == (1.0,) and self.order == "raster"
                and self.confirm_scales == (1.0,) and self.confirm is None and self.patience == 0
                and self.far_confirm == 0)

    def to_dict(self) -> dict:
        """The budget, and every other field that is not its default: 0.3's records (``{"budget": N}``) stay as
        they were, and ``RedetectParams(**d)`` reads either back."""
        d = asdict(self)
        return {f.name: d[f.name] for f in fields(self) if f.name == "budget" or d[f.name] != f.default}
