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
(:mod:`.status`, thresholds ``status=``).
"""

from __future__ import annotations

import inspect
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from ettrack.common.errors import InputError
from ettrack.common.params import StatusParams, TrackerParams

from . import track_math as tm
from .boxes import validate_box
from .crop import channel_means, crop_batch
from .session import Backend, SessionConfig, load_backend
from .sources import to_bgr
from .status import TRACKING, TargetStatuses


@dataclass(frozen=True)
class StepTiming:
    """Where the last ``update`` spent its time: crops (pre), the search graph, decoding (post)."""

    pre_s: float
    network_s: float
    post_s: float


@dataclass(frozen=True)
class TrackResult:
    """One target's outcome for one frame: box (x, y, w, h) in pixels, confidence in [0, 1] and status.

    ``status`` is the lost-target signal (:mod:`.status`): ``"tracking"``,
    ``"uncertain"`` or ``"lost"``, from the score with hysteresis. It is only
    reported; the box is the reference tracker's whatever the status.
    """

    box: tuple[float, float, float, float]
    score: float
    status: str = TRACKING


@dataclass(frozen=True)
class TargetState:
    """What the tracker carries from frame to frame for each target: centres (K, 2) and sizes (K, 2), frame px.

    The template features and search size stay as ``init`` set them; copying the
    state of one tracker into another (``set_state``) makes the next ``update``
    of both start from the same boxes, as teacher-forced comparisons need.
    """

    centers: np.ndarray
    sizes: np.ndarray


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

    def __init__(self, backend: Backend, /, *, color: str = "bgr", status: StatusParams | None = None) -> None:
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
        the lost-target thresholds (:class:`~ettrack.common.params.StatusParams`).
        The tracker constants are not an argument: they are the export's own
        (:attr:`params`).
        """
        loaded = load_backend(onnx_dir, backend, precision, threads=threads, verify=verify, notify=notify)
        return cls(loaded, color=color, status=status)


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
                 status: StatusParams | None = None, **kwargs) -> None:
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
        self.status_params = status or StatusParams()
        self._status = TargetStatuses(self.status_params)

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

    def update(self, frame: np.ndarray) -> list[TrackResult]:
        """Track every target into ``frame``; returns one :class:`TrackResult` per target, in init order."""
        if self._pad is None:
            raise RuntimeError("call init() before update()")
        t0 = time.perf_counter()
        frame = prepare_frame(frame)
        h, w = frame.shape[:2]
        p = self.params
        scores = np.zeros(self.num_targets)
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
            center, size, score, _valid = tm.hold_invalid(self._center[idx], self._size[idx], step)
            self._center[idx], self._size[idx], scores[idx] = center, size, score
            t3 = time.perf_counter()
            crop_s, net_s, post_s = crop_s + (t1 - t0), net_s + (t2 - t1), post_s + (t3 - t2)
            t0 = t3
        boxes = tm.report_box(self._center, self._size)
        statuses = self._status.update(scores.tolist())
        results = [TrackResult(tuple(float(v) for v in b), float(s), st)
                   for b, s, st in zip(boxes, scores, statuses, strict=True)]
        self.last_timing = StepTiming(pre_s=crop_s, network_s=net_s, post_s=post_s + time.perf_counter() - t0)
        return results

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
                 status: StatusParams | None = None, **kwargs) -> None:
        backend, color, status = _constructor_args("Tracker", backend, args, kwargs, color, status)
        self._multi = MultiTracker(backend, color=color, status=status)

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
