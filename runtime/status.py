"""The lost-target signal: a status per target and frame, ``tracking``, ``uncertain`` or ``lost``, from one number.

Siamese trackers always return a box, and a score that can stay high after
the target has gone (the peak of the response map moves to whatever looks
most like the template). An application needs a yes/no it can act on (stop
steering, re-detect), and one noisy frame must not flip it. So the status is
a Schmitt trigger with a run length (``StatusParams``) over one number per
update, the quantity ``StatusParams.quantity`` names (the reported score, the
raw logit or a peak-shape measure: ``ettrack.runtime.redetect``; the tracker
reports it as ``TrackResult.confidence``), called "the score" below:

* ``lost`` after ``frames`` updates in a row with a score below ``lost_below``;
* back to ``tracking`` only after ``frames`` updates in a row at or above
  ``track_above`` (a score between the two levels never ends a loss);
* ``uncertain``: not lost, but the score has been below ``track_above`` for
  ``frames`` updates in a row; it ends like a loss, after ``frames`` good ones.

A non-finite score counts as below both levels. The init frame is
``tracking`` (the user gave the box). The status is reported only: boxes,
scores and the tracker's state are untouched, so tracking stays exact to the
reference (re-detection, opt-in, is what acts on it). :func:`status_sequence` applies the same rule to stored values,
which is how ``ettrack-eval`` and the threshold measurement score it
without tracking again.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from ettrack.common.params import StatusParams

__all__ = ["TRACKING", "UNCERTAIN", "LOST", "STATUSES", "StatusFilter", "TargetStatuses", "status_sequence"]

TRACKING = "tracking"
UNCERTAIN = "uncertain"
LOST = "lost"
#: Every status, from best to worst.
STATUSES: tuple[str, ...] = (TRACKING, UNCERTAIN, LOST)


class StatusFilter:
    """One target's status over its update scores (module docstring); :meth:`reset` at init."""

    def __init__(self, params: StatusParams | None = None) -> None:
        self.params = params or StatusParams()
        self.reset()

    def reset(self) -> None:
        """Back to ``tracking`` with no history: a new target (``init``)."""
        self.status = TRACKING
        self._low = 0  # updates in a row below lost_below
        self._weak = 0  # updates in a row below track_above
        self._good = 0  # updates in a row at or above track_above

    def update(self, score: float) -> str:
        """Take one update's score; return the status after it."""
        p = self.params
        s = float(score)
        if not math.isfinite(s):
            s = -math.inf
        self._low = self._low + 1 if s < p.lost_below else 0
        self._weak = self._weak + 1 if s < p.track_above else 0
        self._good = self._good + 1 if s >= p.track_above else 0
        if self._low >= p.frames:
            self.status = LOST
        elif self._good >= p.frames:
            self.status = TRACKING
        elif self.status == TRACKING and self._weak >= p.frames:
            self.status = UNCERTAIN
        return self.status


class TargetStatuses:
    """The statuses of K targets tracked together (one :class:`StatusFilter` each), as ``MultiTracker`` keeps them."""

    def __init__(self, params: StatusParams | None = None, num_targets: int = 0) -> None:
        self.params = params or StatusParams()
        self._filters = [StatusFilter(self.params) for _ in range(num_targets)]

    def reset(self, num_targets: int) -> None:
        """New targets (``init``): ``num_targets`` filters, all ``tracking``."""
        self._filters = [StatusFilter(self.params) for _ in range(int(num_targets))]

    def update(self, scores: Sequence[float]) -> list[str]:
        """One update's scores, in target order; returns the statuses after it."""
        if len(scores) != len(self._filters):
            raise ValueError(f"{len(scores)} scores for {len(self._filters)} targets")
        return [f.update(s) for f, s in zip(self._filters, scores, strict=True)]

    @property
    def statuses(self) -> list[str]:
        return [f.status for f in self._filters]


def status_sequence(scores: Iterable[float], params: StatusParams | None = None) -> list[str]:
    """The status of every frame of one target's clip, from its per-frame scores (frame 0 = init, ignored).

    Frame 0 is ``tracking`` whatever its value (``TrackedClip.scores`` holds
    NaN there); frames 1.. go through a :class:`StatusFilter`, exactly what
    the tracker reports live.
    """
    f = StatusFilter(params)
    out: list[str] = []
    for i, s in enumerate(scores):
        out.append(TRACKING if i == 0 else f.update(s))
    return out
