"""The E.T.Track tracker on onnxruntime (or OpenVINO): ``Tracker`` (one target) and ``MultiTracker`` (K targets).

Modelled on OpenCV's ``TrackerNano``: two graphs, ``init(frame, box)`` then
``update(frame)`` per frame, and one way to make a tracker:
``Tracker.from_export(folder, backend=, precision=, threads=, verify=, color=,
status=)`` opens an ``ettrack-export`` folder; a backend already loaded
(:func:`~.session.load_backend`, a test's recorder, the bench's PyTorch one)
goes to the constructor, ``Tracker(backend, color=, status=)``. All targets
of a :class:`MultiTracker` share one batched template call at init and one
batched search call per frame and per search size (targets smaller than
0.4% of the frame use the 288 crop). The steps follow docs/spec.md, "Init"
and "Track step". Every result also carries the lost-target status
(:mod:`.status`, thresholds ``status=``, else the export's recorded ones,
else the defaults) and the number it was read from (``confidence``).
``redetect=`` (opt-in) searches the whole frame for a lost target
(:mod:`.redetect`, docs/redetect.md); until it re-acquires one, the boxes
are those of the tracker without it, bit for bit.
"""

from __future__ import annotations

import inspect
import os
import time
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from ettrack.common.errors import InputError, ModelFileError
from ettrack.common.params import RedetectParams, StatusParams, TrackerParams

from . import redetect as rd
from . import track_math as tm
from .boxes import validate_box
from .crop import channel_means, crop_batch
from .session import Backend, SessionConfig, load_backend
from .sources import to_bgr
from .status import LOST, TRACKING, TargetStatuses


@dataclass(frozen=True)
class StepTiming:
    """Where the last ``update`` spent its time: crops (pre), the search graph, decoding (post)."""

    pre_s: float
    network_s: float
    post_s: float


@dataclass(frozen=True)
class TrackResult:
    """One target's outcome for one frame: box (x, y, w, h) in pixels, score in [0, 1] and status.

    ``score`` is the reference tracker's (the sigmoid at its chosen cell).
    ``status`` is the lost-target signal (:mod:`.status`): ``"tracking"``,
    ``"uncertain"`` or ``"lost"``, from ``confidence`` with hysteresis;
    ``confidence`` is the number the status reads, the measure
    ``StatusParams.quantity`` names (:mod:`.redetect`). Without re-detection
    the box is the reference tracker's whatever the status. With it
    (``redetect=``), ``searched`` lists the crops (x, y, w, h, frame px)
    searched beyond the local window this frame, and ``reacquired`` is True
    on the frame the tracker jumped to a re-detected target.
    """

    box: tuple[float, float, float, float]
    score: float
    status: str = TRACKING
    confidence: float = float("nan")
    reacquired: bool = False
    searched: tuple[tuple[float, float, float, float], ...] = ()


@dataclass(frozen=True)
class TargetState:
    """What the tracker carries from frame to frame for each target: centres (K, 2) and sizes (K, 2), frame px.

    The template features and search size stay as ``init`` set them; copying the
    state of one tracker into another (``set_state``) makes the next ``update``
    of both start from the same boxes, as teacher-forced comparisons need.
    """

    centers: np.ndarray
    sizes: np.ndarray


@dataclass
class _Search:
    """A lost target's search: the next tile to scan, and the candidate being confirmed (None: none yet).

    ``anchor``/``anchor_size``: where the target was, and its size, when it
    was lost (the prior order's centre and the scales' base); ``tiles``: per
    scale (centres, side, scale, target size), in scan order, with its own
    ``cursors``; ``highs``/``misses``: the candidate's updates at or above
    ``track_above`` so far, and below it in a row; ``needed``: highs that
    accept it.
    """

    cursor: int = 0
    center: np.ndarray | None = None
    size: np.ndarray | None = None
    anchor: np.ndarray | None = None
    anchor_size: np.ndarray | None = None
    tiles: list | None = None
    cursors: list | None = None
    turn: int = 0
    highs: int = 0
    misses: int = 0
    needed: int = 0
    confirmed: bool = False


def export_status(backend: Backend) -> StatusParams:
    """The status thresholds an export records (its manifest's ``"status"``), else :class:`StatusParams`' defaults.

    The quantity an absent target drives down and its levels depend on the
    weights, so an export may carry those measured for its own
    (docs/redetect.md); a backend without a manifest gets the defaults.
    """
    return manifest_status(getattr(backend, "manifest", None))


def manifest_status(manifest) -> StatusParams:
    """:func:`export_status` of a loaded manifest (None: the defaults); what ``ettrack-eval`` scores stored
    results of an export with, so the report's lost figures use the thresholds the tracker ran with."""
    recorded = getattr(manifest, "raw", {}).get("status") if manifest is not None else None
    if recorded is None:
        return StatusParams()
    try:
        return StatusParams.from_dict(dict(recorded))
    except (TypeError, ValueError) as e:
        raise ModelFileError(f"the export's manifest records invalid status thresholds: {e}") from None


def prepare_frame(frame: np.ndarray) -> np.ndarray:
    """Validate a frame and bring it to HxWx3 uint8 BGR: :func:`~.sources.to_bgr`, the one conversion.

    The tracker takes exactly what the frame sources deliver (gray, BGR, BGRA,
    8 or 16 bit); anything else, an empty frame included, is an InputError.
    """
    return to_bgr(frame)


def _tracker_0_2(onnx_dir: str | os.PathLike | None = None, threads: int | None = None, color: str = "bgr",
                 session: SessionConfig | None = None, backend: Backend | str | None = None,
                 precision: str = "fp32", status: StatusParams | None = None) -> None:
    """The 0.2 constructor's signature, that a deprecated call is bound against (never run)."""


_SIGNATURE_0_2 = inspect.signature(_tracker_0_2)


def _is_backend(obj: object) -> bool:
    """A loaded backend (what the constructor takes), not a folder or a backend name (0.2's calls)."""
    return obj is not None and not isinstance(obj, (str, os.PathLike))


def _constructor_args(cls_name: str, first: object, args: tuple, kwargs: dict, color: str,
                      status: StatusParams | None) -> tuple[Backend, str, StatusParams | None]:
    """The backend, color and status of a constructor call: a 0.3 call as it is, a 0.2 call opened with a warning.

    0.3: ``Cls(backend)`` or ``Cls(backend=backend)``, with ``color=`` and
    ``status=``. 0.2: ``Cls(onnx_dir, threads=, color=, session=, backend=,
    precision=, status=)`` (``backend`` a name or an object); it opens the
    export as 0.2 did (:func:`~.session.load_backend`, ``verify`` on) after a
    DeprecationWarning that names the new call.
    """
    if first is None and not args and kwargs.get("backend") is None and kwargs.get("onnx_dir") is None:
        raise TypeError(f"{cls_name}() needs a backend: {cls_name}.from_export(onnx_dir, ...) opens an "
                        f"ettrack-export folder, {cls_name}(backend) takes one already loaded")
    loaded = kwargs.get("backend") if first is None else first
    if not args and set(kwargs) <= {"backend"} and not (first is not None and kwargs) and _is_backend(loaded):
        return loaded, color, status
    positional = ((first,) if first is not None else ()) + tuple(args)
    named = dict(kwargs)
    if len(positional) < 3:  # 0.2's third positional parameter was color, its seventh status
        named["color"] = color
    if len(positional) < 7:
        named["status"] = status
    try:
        bound = _SIGNATURE_0_2.bind(*positional, **named)
    except TypeError as e:
        raise TypeError(f"{cls_name}(): {e}; use {cls_name}.from_export(onnx_dir, backend=..., precision=..., "
                        f"threads=...) or {cls_name}(loaded_backend)") from None
    bound.apply_defaults()
    a = bound.arguments
    warnings.warn(
        f"{cls_name}(onnx_dir, threads=, session=, backend=, precision=) is deprecated since ettrack 0.3: use "
        f"{cls_name}.from_export(onnx_dir, backend=..., precision=..., threads=..., color=..., status=...), "
        f"or {cls_name}(backend) with a backend already loaded (load_backend)",
        DeprecationWarning, stacklevel=3,
    )
    backend = a["backend"]
    if not _is_backend(backend):  # a name: "onnxruntime" (the default) or "openvino"
        if a["onnx_dir"] is None:
            raise ValueError("give onnx_dir (an ettrack-export folder) or a backend")
        backend = load_backend(a["onnx_dir"], backend or "onnxruntime", a["precision"], threads=a["threads"],
                               session=a["session"])
    return backend, a["color"], a["status"]


_T = TypeVar("_T", bound="_FromExport")


class _FromExport:
    """The one way to open an export, :meth:`from_export`, shared by :class:`Tracker` and :class:`MultiTracker`."""

    def __init__(self, backend: Backend, /, *, color: str = "bgr", status: StatusParams | None = None,
                 redetect: RedetectParams | bool | None = None) -> None:
        raise NotImplementedError

    @classmethod
    def from_export(
        cls: type[_T],
        onnx_dir: str | os.PathLike,
        *,
        backend: str = "onnxruntime",
        precision: str = "fp32",
        threads: int | None = None,
        verify: bool = True,
        color: str = "bgr",
        status: StatusParams | None = None,
        notify: Callable[[str], None] | None = None,
        redetect: RedetectParams | bool | None = None,
    ) -> _T:
        """A tracker on the ``ettrack-export`` folder ``onnx_dir``, opened by :func:`~.session.load_backend`.

        ``backend``: ``"onnxruntime"`` (the reference, in the base install) or
        ``"openvino"`` (``pip install 'ettrack[openvino]'``). ``precision``:
        ``"fp32"``, ``"int8"`` (an export made with ``--int8``) or OpenVINO's
        ``"bf16"``. ``threads``: inference threads (``None``: the runtime's
        choice). ``verify``: check any combination but onnxruntime fp32
        against it the first time it runs (``notify`` gets that step's
        one-line messages); ``False`` skips it. ``color``: the channel order
        of the frames you pass, ``"bgr"`` (OpenCV's) or ``"rgb"``. ``status``:
        the lost-target thresholds (:class:`~ettrack.common.params.StatusParams`;
        ``None``: those the export's manifest records, else the defaults).
        ``redetect``: search for a lost target beyond the local window
        (:class:`~ettrack.common.params.RedetectParams`, ``True`` for its
        defaults; off by default, so the boxes are the reference tracker's).
        The tracker constants are not an argument: they are the export's own
        (:attr:`params`).
        """
        loaded = load_backend(onnx_dir, backend, precision, threads=threads, verify=verify, notify=notify)
        return cls(loaded, color=color, status=status, redetect=redetect)


class MultiTracker(_FromExport):
    """K targets tracked together: one batched template call at init, one search call per frame and size.

    Make one with :meth:`from_export` (an ``ettrack-export`` folder), or
    ``MultiTracker(backend, color=, status=)`` with a backend already loaded
    (:func:`~.session.load_backend`). ``color``: the channel order of the
    frames given to ``init`` / ``update`` (``"bgr"``, OpenCV's, or ``"rgb"``);
    ``status``: the lost-target thresholds. The 0.2 call ``MultiTracker(onnx_dir,
    threads=, ...)`` still works, with a DeprecationWarning.
    """

    def __init__(self, backend: Backend | None = None, /, *args, color: str = "bgr",
                 status: StatusParams | None = None, redetect: RedetectParams | bool | None = None,
                 **kwargs) -> None:
        backend, color, status = _constructor_args("MultiTracker", backend, args, kwargs, color, status)
        if color not in ("bgr", "rgb"):
            raise ValueError(f"color must be 'bgr' or 'rgb', got {color!r}")
        self.backend: Backend = backend
        self.color = color
        # Crops are taken in the frame's channel order and flipped only if the graph wants the other one.
        self._flip = color != backend.color
        self._center = np.zeros((0, 2))
        self._size = np.zeros((0, 2))
        self._instance = np.zeros(0, dtype=np.int64)
        self._features = np.zeros((0, 96, 8, 8), np.float32)
        self._pad: np.ndarray | None = None
        self._frame_wh: tuple[int, int] | None = None
        self._geometry: dict[int, tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]] = {}
        self.last_timing: StepTiming | None = None
        # The lost-target signal's thresholds (tracker parameters) and each target's hysteresis state.
        self.status_params = status or export_status(backend)
        self._status = TargetStatuses(self.status_params)
        self.redetect_params: RedetectParams | None = (
            RedetectParams() if redetect is True else (redetect or None))
        self._lost_search: dict[int, _Search] = {}  # per lost target: the scan's cursor and a pending candidate
        # a time budget's yardsticks (RedetectParams.budget None): recent local-search and scan-crop seconds
        self._frame_s: deque[float] = deque(maxlen=15)
        self._crop_s: deque[float] = deque(maxlen=15)
        self.last_results: list[TrackResult] = []

    @property
    def params(self) -> TrackerParams:
        """The tracker constants: the export's own (its manifest, checked against its graphs), read-only.

        Not an input: the graphs were traced at these crop sizes and stride,
        and the reference tracker's boxes come from these values, so no
        tracker takes others.
        """
        return self.backend.params

    @property
    def graphs(self) -> Backend:
        """0.2's name of :attr:`backend` (deprecated)."""
        warnings.warn("MultiTracker.graphs is deprecated since ettrack 0.3: use MultiTracker.backend",
                      DeprecationWarning, stacklevel=2)
        return self.backend

    @property
    def num_targets(self) -> int:
        return int(self._center.shape[0])

    def _to_graph_order(self, crops: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(crops[..., ::-1]) if self._flip else crops

    def _window_and_grid(self, instance: int) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        if instance not in self._geometry:
            s = self.params.score_size(instance)
            self._geometry[instance] = (tm.hann_window(s), tm.score_grid(s, instance, self.params.stride))
        return self._geometry[instance]

    def init(self, frame: np.ndarray, boxes: Sequence[Sequence[float]]) -> None:
        """Start tracking ``boxes`` (x, y, w, h each) on ``frame``; replaces any earlier targets."""
        frame = prepare_frame(frame)
        h, w = frame.shape[:2]
        if len(boxes) == 0:
            raise InputError("at least one box is needed to start tracking")
        checked = np.array([validate_box(tuple(float(v) for v in b), w, h) for b in boxes], dtype=np.float64)
        center, size = tm.box_to_center_size(checked)
        p = self.params
        self._instance = np.array(
            [p.small_search_size if tm.is_small_target(bw, bh, w, h, p.small_target_ratio) else p.search_size
             for bw, bh in size],
            dtype=np.int64,
        )
        self._pad = channel_means(frame)
        sides = tm.template_side(size, p.context_amount)
        crops = crop_batch(frame, center, sides, p.template_size, self._pad)
        self._features = self.backend.template_features(self._to_graph_order(crops))
        self._center, self._size, self._frame_wh = center, size, (w, h)
        self._status.reset(len(checked))
        self._lost_search = {}
        self.last_results = []

    def _values(self, cls_: np.ndarray, reg: np.ndarray, size: np.ndarray, scale: np.ndarray, window: np.ndarray,
                grid: tuple[np.ndarray, np.ndarray], peak_rc: np.ndarray | None, score: np.ndarray) -> np.ndarray:
        """The status quantity (``StatusParams.quantity``) of K crops; ``peak_rc`` None: no chosen cell (a scan)."""
        q = self.status_params.quantity
        if q == "score" and peak_rc is not None:
            return np.asarray(score, dtype=np.float64)
        pscore = rd.penalised_map(cls_, reg, size, scale, window, grid, self.params) if q.startswith("p_") else None
        idx = None if peak_rc is None else peak_rc[:, 0] * window.shape[1] + peak_rc[:, 1]
        return rd.measure(q, cls_, pscore, idx)

    def update(self, frame: np.ndarray) -> list[TrackResult]:
        """Track every target into ``frame``; returns one :class:`TrackResult` per target, in init order."""
        if self._pad is None:
            raise RuntimeError("call init() before update()")
        t0 = time.perf_counter()
        frame = prepare_frame(frame)
        h, w = frame.shape[:2]
        p = self.params
        scores = np.zeros(self.num_targets)
        values = np.zeros(self.num_targets)
        crop_s = net_s = post_s = 0.0
        for instance in np.unique(self._instance):
            idx = np.flatnonzero(self._instance == instance)
            instance = int(instance)
            scale, sides = tm.search_geometry(self._size[idx], p, instance)
            crops = self._to_graph_order(crop_batch(frame, self._center[idx], sides, instance, self._pad))
            t1 = time.perf_counter()
            cls_, reg = self.backend.search_maps(self._features[idx], crops)
            t2 = time.perf_counter()
            window, grid = self._window_and_grid(instance)
            step = tm.track_step(cls_, reg, self._center[idx], self._size[idx], scale, window, grid,
                                 instance, (w, h), p)
            center, size, score, valid = tm.hold_invalid(self._center[idx], self._size[idx], step)
            v = self._values(cls_, reg, self._size[idx], scale, window, grid, step.peak_rc, score)
            values[idx] = np.where(valid, v, np.nan)
            self._center[idx], self._size[idx], scores[idx] = center, size, score
            t3 = time.perf_counter()
            crop_s, net_s, post_s = crop_s + (t1 - t0), net_s + (t2 - t1), post_s + (t3 - t2)
            t0 = t3
        searched: dict[int, list[tuple[float, float, float, float]]] = {}
        fed = values
        if self.redetect_params is not None:
            self._frame_s.append(crop_s + net_s + post_s)
        if self.redetect_params is not None and LOST in self._status.statuses:
            fed = values.copy()
            timing = self._search_lost(frame, values, fed, searched)
            crop_s, net_s = crop_s + timing[0], net_s + timing[1]
            t0 = time.perf_counter()
        statuses = self._status.update(fed.tolist())
        reacquired = set()
        for i in list(self._lost_search):
            pending = self._lost_search[i]
            if pending.confirmed:  # confirmed by its own count (RedetectParams.confirm): tracked from here
                self._status._filters[i].reset()  # a fresh hysteresis (tracking), as at init: the box is new
                statuses[i] = TRACKING
            if statuses[i] == LOST:
                continue
            if pending.center is not None and statuses[i] == TRACKING:  # the hysteresis accepted the candidate
                self._center[i], self._size[i] = pending.center, pending.size
                reacquired.add(i)
            del self._lost_search[i]
        boxes = tm.report_box(self._center, self._size)
        results = [TrackResult(tuple(float(v) for v in b), float(s), st, float(c), i in reacquired,
                               tuple(searched.get(i, ())))
                   for i, (b, s, st, c) in enumerate(zip(boxes, scores, statuses, values, strict=True))]
        self.last_timing = StepTiming(pre_s=crop_s, network_s=net_s, post_s=post_s + time.perf_counter() - t0)
        self.last_results = results
        return results

    def _search_lost(self, frame: np.ndarray, values: np.ndarray, fed: np.ndarray,
                     searched: dict[int, list[tuple[float, float, float, float]]]) -> tuple[float, float]:
        """Search for every lost target beyond its window (docs/redetect.md); (crop, network) seconds spent.

        A target with a pending candidate tracks it with crops centred on it
        (one per ``confirm_scales``, the reference step from the candidate's
        centre, the best value carries it on); one without scans tiles (the
        budget's count, :meth:`_scan_tiles`) and takes the best peak. A
        candidate's value replaces the local one in ``values`` (reported)
        and ``fed`` (what the status reads: with its own ``confirm`` count,
        held just below ``track_above`` until it is confirmed, so that only
        that count accepts it). A candidate below ``track_above`` more than
        ``patience`` updates in a row is dropped.
        """
        assert self.redetect_params is not None and self._frame_wh is not None
        rp, p = self.redetect_params, self.params
        hi = self.status_params.track_above
        own_count = not rp.legacy
        lost = [i for i, st in enumerate(self._status.statuses) if st == LOST]
        crop_s = net_s = 0.0
        for instance in sorted({int(self._instance[i]) for i in lost}):
            t0 = time.perf_counter()
            group = [i for i in lost if self._instance[i] == instance]
            owners, centers, sides, scales, sizes = [], [], [], [], []
            for i in group:
                search = self._lost_search.get(i)
                if search is None:
                    search = self._lost_search[i] = _Search(anchor=self._center[i].copy(),
                                                            anchor_size=self._size[i].copy())
                if search.center is not None:
                    sz = search.size[None, :] * np.asarray(rp.confirm_scales)[:, None]
                    sc, sd = tm.search_geometry(sz, p, instance)
                    at = np.repeat(search.center[None, :], len(sz), axis=0)
                else:
                    at, sd, sc, sz = self._scan_tiles(search, i, instance)
                owners += [i] * len(at)
                centers.append(at)
                sides.append(sd)
                scales.append(sc)
                sizes.append(sz)
            c_all, s_all, sc_all = np.concatenate(centers), np.concatenate(sides), np.concatenate(scales)
            sz_all = np.concatenate(sizes)
            own = np.asarray(owners)
            crops = self._to_graph_order(crop_batch(frame, c_all, s_all, instance, self._pad))
            t1 = time.perf_counter()
            cls_, reg = self.backend.search_maps(self._features[own], crops)
            t2 = time.perf_counter()
            crop_s, net_s = crop_s + (t1 - t0), net_s + (t2 - t1)
            self._crop_s.append((t2 - t0) / len(own))
            window, grid = self._window_and_grid(instance)
            for i in group:
                j = np.flatnonzero(own == i)
                search = self._lost_search[i]
                searched[i] = [(float(c[0] - sd / 2), float(c[1] - sd / 2), float(sd), float(sd))
                               for c, sd in zip(c_all[j], s_all[j], strict=True)]
                if search.center is not None:  # follow the candidate with the reference's own step
                    step = tm.track_step(cls_[j], reg[j], c_all[j], sz_all[j], sc_all[j], window, grid,
                                         instance, self._frame_wh, p)
                    v = self._values(cls_[j], reg[j], sz_all[j], sc_all[j], window, grid, step.peak_rc, step.score)
                    ok = (np.isfinite(v) & np.isfinite(step.center).all(axis=1) & np.isfinite(step.size).all(axis=1))
                    k = int(np.argmax(np.where(ok, v, -np.inf))) if ok.any() else -1
                    good = k >= 0 and v[k] >= hi
                    if good or (own_count and k >= 0 and search.misses < rp.patience):
                        search.center, search.size, values[i] = step.center[k], step.size[k], float(v[k])
                        search.highs, search.misses = (search.highs + 1, 0) if good else (search.highs,
                                                                                          search.misses + 1)
                    else:
                        search.center = search.size = None
                        search.highs = search.misses = 0
                        continue
                else:
                    v = self._values(cls_[j], reg[j], sz_all[j], sc_all[j], window, grid, None, np.zeros(len(j)))
                    best = rd.best_candidate(v, rd.peak_center(cls_[j], reg[j], c_all[j], sc_all[j], grid, instance))
                    if best is None or best.value < hi:
                        continue
                    search.center, search.size = np.array(best.center), sz_all[j][best.index].copy()
                    values[i], search.highs, search.misses = best.value, 1, 0
                    far = (rp.far is not None and float(np.hypot(*(search.center - search.anchor)))
                           > rp.far * float(tm.search_geometry(search.anchor_size[None, :], p, instance)[1][0]))
                    search.needed = (rp.confirm or self.status_params.frames) + (rp.far_confirm if far else 0)
                fed[i] = values[i]
                if own_count:
                    search.confirmed = search.highs >= search.needed
                    if not search.confirmed:
                        fed[i] = min(values[i], float(np.nextafter(hi, -np.inf)))
        return crop_s, net_s

    def _scan_tiles(self, search: _Search, i: int, instance: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This frame's scan crops for target ``i``: centres (N, 2), sides, scales and target sizes (N, 2).

        0.3's raster scan at the current scale where ``scales`` is (1,) and
        ``order`` raster; else the tiles of every scale, laid out once at the
        loss (``search.anchor_size``), each scale in its own order, taken in
        turn. N: ``budget``, or what fits in ``cost`` (:func:`.redetect.crops_in_time`).
        """
        rp, p = self.redetect_params, self.params
        assert rp is not None and self._frame_wh is not None
        if rp.scales == (1.0,) and rp.order == "raster":
            scale, side = tm.search_geometry(self._size[i:i + 1], p, instance)
            tiles = rd.tile_centers(self._frame_wh, float(side[0]))
            n = rp.budget or rd.crops_in_time(rp.cost, float(np.median(self._frame_s)),
                                              float(np.median(self._crop_s)) if self._crop_s else 0.0, len(tiles))
            take, search.cursor = rd.scan_order(len(tiles), n, search.cursor)
            return (tiles[take], np.repeat(side, len(take)), np.repeat(scale, len(take)),
                    np.repeat(self._size[i:i + 1], len(take), axis=0))
        if search.tiles is None:
            search.tiles, search.cursors = [], []
            for f in rp.scales:
                size = search.anchor_size * f
                scale, side = tm.search_geometry(size[None, :], p, instance)
                tiles = rd.tile_centers(self._frame_wh, float(side[0]))
                if rp.order == "prior":
                    tiles = rd.prior_order(tiles, tuple(search.anchor), self._frame_wh)
                search.tiles.append((tiles, int(side[0]), float(scale[0]), size))
                search.cursors.append(0)
        total = sum(len(t[0]) for t in search.tiles)
        n = rp.budget or rd.crops_in_time(rp.cost, float(np.median(self._frame_s)),
                                          float(np.median(self._crop_s)) if self._crop_s else 0.0, total)
        at, sd, sc, sz = [], [], [], []
        for _ in range(min(n, total)):
            k = search.turn % len(search.tiles)
            search.turn += 1
            tiles, side, scale, size = search.tiles[k]
            at.append(tiles[search.cursors[k] % len(tiles)])
            search.cursors[k] += 1
            sd.append(side)
            sc.append(scale)
            sz.append(size)
        return np.asarray(at), np.asarray(sd, np.int64), np.asarray(sc), np.asarray(sz)

    def state(self) -> TargetState:
        """A copy of the targets' centres and sizes (after the last ``init``/``update``)."""
        return TargetState(self._center.copy(), self._size.copy())

    def set_state(self, state: TargetState) -> None:
        """Continue from ``state`` (another tracker's, or an earlier one) for the targets given at ``init``."""
        if self._pad is None:
            raise RuntimeError("call init() before set_state()")
        centers = np.asarray(state.centers, dtype=np.float64).reshape(-1, 2)
        sizes = np.asarray(state.sizes, dtype=np.float64).reshape(-1, 2)
        if len(centers) != self.num_targets or len(sizes) != self.num_targets:
            raise ValueError(f"state has {len(centers)} targets, this tracker {self.num_targets}")
        self._center, self._size = centers.copy(), sizes.copy()

    @property
    def search_sizes(self) -> list[int]:
        """Search crop side chosen at init for each target (256, or 288 for small targets)."""
        return [int(i) for i in self._instance]

    @property
    def statuses(self) -> list[str]:
        """Each target's status after the last ``init``/``update`` (``TrackResult.status``)."""
        return self._status.statuses


class Tracker(_FromExport):
    """Single-target E.T.Track: ``init(frame, box)``, then ``update(frame) -> TrackResult``.

    Make one with :meth:`from_export` (``Tracker.from_export("out",
    precision="int8", threads=2)``), or ``Tracker(backend, color=, status=)``
    with a backend already loaded (:func:`~.session.load_backend`). Frames are
    HxWx3 uint8 BGR (OpenCV's order; gray, BGRA and 16-bit are converted)
    unless ``color="rgb"``. The 0.2 call ``Tracker(onnx_dir, threads=, ...)``
    still works, with a DeprecationWarning.
    """

    def __init__(self, backend: Backend | None = None, /, *args, color: str = "bgr",
                 status: StatusParams | None = None, redetect: RedetectParams | bool | None = None,
                 **kwargs) -> None:
        backend, color, status = _constructor_args("Tracker", backend, args, kwargs, color, status)
        self._multi = MultiTracker(backend, color=color, status=status, redetect=redetect)

    @property
    def backend(self) -> Backend:
        """The loaded backend the tracker runs (:class:`~.session.GraphPair` on onnxruntime)."""
        return self._multi.backend

    @property
    def params(self) -> TrackerParams:
        """The export's tracker constants (:attr:`MultiTracker.params`), read-only."""
        return self._multi.params

    @property
    def color(self) -> str:
        """The channel order of the frames this tracker takes (``"bgr"`` or ``"rgb"``)."""
        return self._multi.color

    @property
    def search_size(self) -> int:
        return self._multi.search_sizes[0]

    @property
    def status_params(self) -> StatusParams:
        """The lost-target signal's thresholds (:class:`~ettrack.common.params.StatusParams`)."""
        return self._multi.status_params

    @property
    def redetect_params(self) -> RedetectParams | None:
        """Re-detection's settings, or None when it is off (the default)."""
        return self._multi.redetect_params

    def init(self, frame: np.ndarray, box: Sequence[float]) -> None:
        self._multi.init(frame, [box])

    def update(self, frame: np.ndarray) -> TrackResult:
        return self._multi.update(frame)[0]

    def state(self) -> TargetState:
        return self._multi.state()

    def set_state(self, state: TargetState) -> None:
        self._multi.set_state(state)

    @property
    def last_timing(self) -> StepTiming | None:
        return self._multi.last_timing

    @property
    def last_result(self) -> TrackResult | None:
        """The last ``update``'s result (None before the first), for callers that get only the boxes."""
        return self._multi.last_results[0] if self._multi.last_results else None
