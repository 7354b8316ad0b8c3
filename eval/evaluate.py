"""Run the ONNX tracker (or an OpenCV peer) over a dataset and store results in the toolkits' own layouts.

Layouts (``ResultLayout``):

* ``pysot`` (OTB, UAV123, NFS, LaSOT, TrackingNet, VOT, folder):
  ``RESULTS/<tracker>/<seq>.txt``, one ``x,y,w,h`` line per frame, plus
  ``RESULTS/<tracker>/<seq>_time.txt`` (seconds per frame) for the FPS column.
* ``got10k``: ``RESULTS/<tracker>/<seq>/<seq>_001.txt`` + ``<seq>_time.txt``,
  as the GOT-10k toolkit writes and its server expects.

Beside them, ``<seq>_score.txt``: the tracker's score per frame (``nan`` on
frame 0, the init frame), from which the report derives the lost-target
status of every frame and scores it against absence labels. The toolkits
ignore the file; results without it (another tool's) are evaluated as before.
With re-detection (or a status quantity other than the score) the status
steers the tracking and cannot be rebuilt from the scores, so
``<seq>_status.txt`` stores it: one ``status,reacquired`` line per frame
(``tracking,0``; :meth:`ResultLayout.read_statuses`).

A sequence's result files are written to temporary names and renamed when the
sequence is complete (:func:`ettrack.common.util.write_atomic`), so an
interrupted run leaves no half file behind and the next run (resume) re-tracks
only what is missing.

One step and one resume rule serve every runner: :func:`track_one` tracks a
sequence and turns a bad input into a failed :class:`SequenceRun`, and
:func:`split_done` separates the sequences already done; the local pool here
and the Ray runner (:mod:`.ray_runner`) both use them, so they skip, track and
fail alike.

Our tracker's folder also records the lost-target rule it tracked with
(``RESULTS/<tracker>/tracking_rule.json``, :class:`TrackingRule`: the status
thresholds and re-detection), written before the first sequence
(:func:`claim_rule`, from :func:`split_done`). The rule steers the tracking
(re-detection, the status quantity) and the report scores the statuses by it,
while a resume skips the sequences already done: a run under another rule, or
into results whose rule is unknown (no record: ettrack 0.3, another tool), is
refused instead of pooling two rules in one report.
"""

from __future__ import annotations

import glob
import json
import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ettrack.common.errors import EttrackError, InputError
from ettrack.common.params import RedetectParams, StatusParams
from ettrack.common.util import write_atomic
from ettrack.runtime.loop import gather, read_image_files, track_sequence
from ettrack.runtime.status import STATUSES

from .peers import PeerSpec, PeerTracker

#: The file in a tracker's results folder that records its :class:`TrackingRule` (module docstring).
RULE_FILE = "tracking_rule.json"


@dataclass(frozen=True)
class TrackingRule:
    """The lost-target rule a results folder was tracked with: the status thresholds and re-detection (or None).

    Recorded beside the results (:data:`RULE_FILE`, :meth:`to_dict`'s JSON)
    because the results depend on it and the report scores by it; two runs
    match when their rules are equal.
    """

    status: StatusParams
    redetect: RedetectParams | None = None

    def to_dict(self) -> dict[str, Any]:
        """``{"status": StatusParams.to_dict(), "redetect": RedetectParams.to_dict() or null}``."""
        return {"status": self.status.to_dict(), "redetect": None if self.redetect is None else self.redetect.to_dict()}

    @classmethod
    def from_dict(cls, d: Any) -> TrackingRule:
        """From :meth:`to_dict`'s form; anything else is a :class:`ValueError` saying what is wrong."""
        if not isinstance(d, dict) or not isinstance(d.get("status"), dict) or set(d) - {"status", "redetect"}:
            raise ValueError('not a tracking rule: {"status": {...}, "redetect": {...} or null} expected')
        redetect = d.get("redetect")
        if redetect is not None and not isinstance(redetect, dict):
            raise ValueError(f"redetect is {redetect!r}, not an object or null")
        try:
            return cls(StatusParams.from_dict(d["status"]), None if redetect is None else RedetectParams(**redetect))
        except TypeError as e:  # a missing or unknown key
            raise ValueError(str(e)) from None

    def options(self) -> str:
        """The rule as ettrack-eval's options: what a message tells the user to give to resume under it."""
        s = self.status
        text = (f"--status-quantity {s.quantity} --lost-below {float(s.lost_below)!r} "
                f"--track-above {float(s.track_above)!r} --status-frames {int(s.frames)}")
        return text + (f" --redetect --redetect-budget {self.redetect.budget}" if self.redetect else " without --redetect")


@dataclass(frozen=True)
class ResultLayout:
    """Where one tracker's results for one sequence live."""

    root: Path
    tracker: str
    style: str = "pysot"  # or "got10k"

    def boxes_path(self, seq: str) -> Path:
        if self.style == "got10k":
            return self.root / self.tracker / seq / f"{seq}_001.txt"
        return self.root / self.tracker / f"{seq}.txt"

    def times_path(self, seq: str) -> Path:
        if self.style == "got10k":
            return self.root / self.tracker / seq / f"{seq}_time.txt"
        return self.root / self.tracker / f"{seq}_time.txt"

    def scores_path(self, seq: str) -> Path:
        if self.style == "got10k":
            return self.root / self.tracker / seq / f"{seq}_score.txt"
        return self.root / self.tracker / f"{seq}_score.txt"

    def status_path(self, seq: str) -> Path:
        if self.style == "got10k":
            return self.root / self.tracker / seq / f"{seq}_status.txt"
        return self.root / self.tracker / f"{seq}_status.txt"

    def rule_path(self) -> Path:
        return self.root / self.tracker / RULE_FILE

    def holds_results(self) -> bool:
        """Whether the tracker's folder holds a result file of any sequence (this dataset's or another's)."""
        folder = self.root / self.tracker
        return folder.is_dir() and any(folder.glob("*/*.txt" if self.style == "got10k" else "*.txt"))

    def read_rule(self) -> TrackingRule | None:
        """The recorded :class:`TrackingRule`, None without a record; a record that cannot be read is an
        :class:`InputError` naming it (never guessed: it decides what may be pooled)."""
        path = self.rule_path()
        if not path.is_file():
            return None
        try:
            return TrackingRule.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise InputError(f"cannot read the tracking rule {path}: {e} (docs/eval.md has its form)") from None

    def is_done(self, seq: str, n_frames: int) -> bool:
        """Complete, readable result file: one box per frame (a damaged one is re-tracked)."""
        if not self.boxes_path(seq).is_file():
            return False
        try:
            boxes, _ = self.read(seq)
        except InputError:
            return False
        return len(boxes) == n_frames

    def write(self, seq: str, boxes: np.ndarray, times: np.ndarray, scores: np.ndarray | None = None,
              statuses: list[str] | None = None, reacquired: np.ndarray | None = None) -> None:
        """Write the files atomically (temporary name, then rename), the boxes last: they mark the sequence done.

        A temporary file of this sequence left by a killed run (``.<file>.*tmp``: the kill came between write and
        rename, where nothing could remove it) is removed first: one writer tracks a sequence at a time.
        ``statuses`` (with ``reacquired``, per frame) go to the status file; without them an earlier run's status
        file is removed, so the report never reads statuses of other boxes."""
        bp, tp = self.boxes_path(seq), self.times_path(seq)
        bp.parent.mkdir(parents=True, exist_ok=True)
        files = [(tp, "".join(f"{t:.6f}\n" for t in times))]
        if scores is not None:
            files.append((self.scores_path(seq), "".join(f"{float(v):.6f}\n" for v in scores)))
        if statuses is not None:
            flags = np.zeros(len(statuses), bool) if reacquired is None else np.asarray(reacquired, bool)
            files.append((self.status_path(seq), "".join(f"{st},{int(r)}\n" for st, r in zip(statuses, flags,
                                                                                            strict=True))))
        else:
            self.status_path(seq).unlink(missing_ok=True)
        files.append((bp, "".join(",".join(f"{v:.4f}" for v in b) + "\n" for b in boxes)))
        for path, _ in files:
            for stale in path.parent.glob(f".{glob.escape(path.name)}.*tmp"):
                stale.unlink(missing_ok=True)
        for path, text in files:
            write_atomic(path, text)

    def read(self, seq: str) -> tuple[np.ndarray, np.ndarray | None]:
        """Boxes (T,4) and per-frame seconds (T,) if a time file exists; raises InputError if missing."""
        from ettrack.runtime.boxes import read_ground_truth

        p = self.boxes_path(seq)
        if not p.is_file():
            raise InputError(f"no result for sequence {seq!r} in {p.parent}")
        boxes = read_ground_truth(p)
        tp = self.times_path(seq)
        times = None
        if tp.is_file():
            try:
                times = np.loadtxt(tp, ndmin=1)
            except ValueError:  # an unparsable time file (another tool's, hand-edited) only loses the FPS
                times = None
        return boxes, times

    def read_statuses(self, seq: str) -> tuple[list[str], np.ndarray] | None:
        """Stored per-frame statuses and re-acquisition flags (T,), or ``None`` without a readable status file."""
        path = self.status_path(seq)
        if not path.is_file():
            return None
        statuses, flags = [], []
        try:
            for line in path.read_text().splitlines():
                st, _, flag = line.strip().partition(",")
                if st not in STATUSES or flag not in ("0", "1"):
                    return None
                statuses.append(st)
                flags.append(flag == "1")
        except (OSError, UnicodeDecodeError):
            return None
        return statuses, np.asarray(flags, dtype=bool)

    def read_scores(self, seq: str) -> np.ndarray | None:
        """Per-frame scores (T,), NaN on frame 0, or ``None`` without a readable score file (another tool's results)."""
        path = self.scores_path(seq)
        if not path.is_file():
            return None
        try:
            return np.loadtxt(path, ndmin=1, dtype=np.float64)
        except ValueError:
            return None


@dataclass
class SequenceRun:
    """What tracking one sequence produced (or why it failed)."""

    name: str
    boxes: np.ndarray | None = None
    times: np.ndarray | None = None
    error: str | None = None
    skipped: bool = False
    scores: np.ndarray | None = None
    statuses: list[str] | None = None  # stored only where they cannot be rebuilt from the scores (module docstring)
    reacquired: np.ndarray | None = None  # (T,) bool: the frames a lost target was re-acquired (re-detection)


@dataclass(frozen=True)
class EttrackFactory:
    """Makes our ONNX tracker from an ``ettrack-export`` folder (picklable, for the worker processes).

    ``backend`` / ``precision`` as :func:`ettrack.runtime.session.load_backend`
    takes them; ``verify=False`` where the caller has checked that combination
    already (``ettrack-eval`` does, once, before its workers start).
    ``status``: the lost-target thresholds (None: the export's recorded ones);
    ``redetect_budget``: re-detection on with that budget (None: off, the
    authors' tracker).
    """

    onnx_dir: str
    threads: int | None = 1
    precision: str = "fp32"
    backend: str = "onnxruntime"
    verify: bool = True
    status: StatusParams | None = None
    redetect_budget: int | None = None

    def __call__(self):
        from ettrack.runtime.session import load_backend
        from ettrack.runtime.tracker import Tracker

        backend = load_backend(self.onnx_dir, self.backend, self.precision, threads=self.threads, verify=self.verify)
        return Tracker(backend, status=self.status, redetect=self.redetect())

    def redetect(self) -> RedetectParams | None:
        return RedetectParams(self.redetect_budget) if self.redetect_budget is not None else None

    def rule(self) -> TrackingRule:
        """The rule the tracker runs with: ``status``, else the export's recorded thresholds (read from its
        manifest, no graph loaded), and re-detection."""
        from ettrack.runtime.manifest import load_manifest
        from ettrack.runtime.tracker import manifest_status

        status = self.status or manifest_status(load_manifest(self.onnx_dir, verify_files=False))
        return TrackingRule(status, self.redetect())


@dataclass(frozen=True)
class PeerFactory:
    """Makes one of OpenCV's trackers (:mod:`.peers`): the same frames, the same result layout."""

    spec: PeerSpec

    def __call__(self):
        return PeerTracker(self.spec)


# One tracker per worker process, created once by the pool initializer.
_WORKER: dict[str, object] = {}


def _init_worker(factory) -> None:
    _WORKER["tracker"] = factory()


def track_one(tracker: Callable[[], object], name: str, frames: Sequence[str], init_box: Sequence[float]) -> SequenceRun:
    """Track one sequence through the one loop (:func:`ettrack.runtime.loop.track_clip`); writes nothing.

    ``tracker()`` gives the tracker; it is called inside, so a problem in
    making it (a damaged model on a Ray worker, a node that cannot see the
    dataset) fails this sequence like an unreadable frame does: an input
    problem is a failed run with its reason, never an exception. Anything
    else (a bug, a dying process) propagates, for the runner (Ray retries it).
    """
    try:
        t = tracker()
        reacquired: list[bool] = []

        def records():
            for rec in track_sequence(t, read_image_files(list(frames)), [tuple(float(v) for v in init_box)]):
                last = getattr(t, "last_result", None) if rec.index else None  # this frame's (generator waits)
                reacquired.append(bool(getattr(last, "reacquired", False)))
                yield rec

        clip = gather(records(), 1)
        run = SequenceRun(name, clip.first_target, clip.seconds, scores=clip.scores[:, 0])
        if stores_statuses(t):
            run.statuses = [st[0] for st in clip.statuses]
            run.reacquired = np.asarray(reacquired, dtype=bool)
        return run
    except EttrackError as e:
        return SequenceRun(name, error=str(e))
    except (cv2.error, ValueError, OSError) as e:
        return SequenceRun(name, error=f"{type(e).__name__}: {e}")


def stores_statuses(tracker: object) -> bool:
    """Whether ``tracker``'s statuses must be stored: re-detection on, or a status quantity other than the score
    (either way they cannot be rebuilt from the stored scores; module docstring)."""
    status = getattr(tracker, "status_params", None)
    return getattr(tracker, "redetect_params", None) is not None or (
        status is not None and status.quantity != "score")


def rule_of(factory: object) -> TrackingRule | None:
    """The :class:`TrackingRule` of ``factory``'s tracker (:meth:`EttrackFactory.rule`), None for a tracker that
    has none (OpenCV's peers: their boxes do not depend on a status rule)."""
    rule = getattr(factory, "rule", None)
    return rule() if callable(rule) else None


def claim_rule(layout: ResultLayout, rule: TrackingRule, record: bool = True) -> None:
    """Check that ``layout``'s results were tracked with ``rule`` and, with ``record``, record it if not yet.

    A resume skips the sequences already done, so results of another rule
    would be pooled with this run's in one report without a word: a record
    of another rule, or results without a record (their rule unknown), is an
    :class:`InputError` naming both. A record without any result beside it (a
    run stopped before its first sequence) is replaced. ``record=False`` only
    checks (``ettrack-eval`` does, before any work; the runners record).
    """
    folder = layout.root / layout.tracker
    has_results = layout.holds_results()
    try:
        recorded = layout.read_rule()
    except InputError:
        if has_results:
            raise
        recorded = None
    if recorded == rule:
        return
    if has_results:
        if recorded is None:
            raise InputError(f"{folder} holds results but no {RULE_FILE}: the status rule they were tracked with "
                             f"is unknown (ettrack 0.3 or another tool wrote them), so this run's ({rule.options()}) "
                             "cannot resume them; track into another --name or --results, or record their rule "
                             "(docs/eval.md)")
        raise InputError(f"{folder} holds results tracked with {recorded.options()}; this run tracks with "
                         f"{rule.options()}: give the same options to resume, or track into another --name or "
                         "--results")
    if record:
        folder.mkdir(parents=True, exist_ok=True)
        write_atomic(layout.rule_path(), json.dumps(rule.to_dict(), indent=2) + "\n")


def split_done(sequences: list, layout: ResultLayout, force: bool = False,
               rule: TrackingRule | None = None) -> tuple[list[SequenceRun], list]:
    """(runs of the sequences already done, marked ``skipped``; the sequences to track), in the given order.

    Done means a complete, readable result (:meth:`ResultLayout.is_done`);
    ``force`` tracks everything again. The resume rule of every runner. With
    ``rule`` (:func:`rule_of` the runner's factory) the folder's rule is
    claimed first (:func:`claim_rule`): results of another rule are refused,
    even with ``force`` (it re-tracks these sequences, not the folder's others).
    """
    if rule is not None:
        claim_rule(layout, rule)
    done, todo = [], []
    for seq in sequences:
        if not force and layout.is_done(seq.name, len(seq.frames)):
            done.append(SequenceRun(seq.name, *layout.read(seq.name), skipped=True))
        else:
            todo.append(seq)
    return done, todo


def _run_one(job: tuple[str, list[str], tuple[float, ...], ResultLayout]) -> SequenceRun:
    name, frames, init_box, layout = job
    run = track_one(lambda: _WORKER["tracker"], name, frames, init_box)
    if run.error is None:
        try:
            layout.write(name, run.boxes, run.times, run.scores, run.statuses, run.reacquired)
        except OSError as e:  # a results folder that cannot be written fails the sequence, as before
            return SequenceRun(name, error=f"cannot write {e.filename or layout.boxes_path(name)}: {e.strerror or e}")
    return run


def run_sequences(
    factory,
    sequences: list,
    layout: ResultLayout,
    workers: int = 1,
    force: bool = False,
) -> Iterator[SequenceRun]:
    """Track every sequence not already done (unless ``force``); yields runs as they finish.

    ``factory()`` makes a tracker (:class:`EttrackFactory`, :class:`PeerFactory`);
    each of the ``workers`` processes makes one and tracks its share of the
    sequences (for ours, 1 onnxruntime thread a process by default:
    processes, not threads, use the cores best here).
    """
    done, pending = split_done(sequences, layout, force, rule_of(factory))
    yield from done
    todo = [(seq.name, [str(f) for f in seq.frames], tuple(float(v) for v in seq.init_box), layout) for seq in pending]
    if not todo:
        return
    if workers <= 1:
        _init_worker(factory)
        for job in todo:
            yield _run_one(job)
        return
    # spawn, not fork: the parent may already run onnxruntime/OpenVINO thread pools (the backend check, an earlier
    # tracker), and a forked child that inherits them without their threads deadlocks when it frees them.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                             initargs=(factory,)) as pool:
        for future in as_completed([pool.submit(_run_one, job) for job in todo]):
            yield future.result()
