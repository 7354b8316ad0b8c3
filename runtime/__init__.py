"""ettrack.runtime: the slim E.T.Track runtime (onnxruntime, numpy, OpenCV; never torch).

Everything a user of the Python API needs is importable from here::

    from ettrack.runtime import Tracker, open_source

    tracker = Tracker.from_export("out")          # an ettrack-export folder
    with open_source("clip.mp4") as frames:        # or LiveStream("rtsp://...")
        for f in frames:                           # every source yields Frame(index, image, captured_at, ...)
            if f.index == 0:
                tracker.init(f.image, (x, y, w, h))
            else:
                result = tracker.update(f.image)   # TrackResult: box, score, status

The tracker constants (``TrackerParams``) are not an input: they come from
the export's manifest (``tracker.params``), so this package no longer offers
them beside the options a user sets (``StatusParams``, ``RedetectParams``, ``StreamOptions``,
``SessionConfig``); the type lives in :mod:`ettrack.common.params`.
"""

import warnings

import ettrack.common  # noqa: F401  (first: turns the inference libraries' telemetry off)
from ettrack.common.errors import BoxError, EttrackError, InputError, MissingExtraError, ModelFileError
from ettrack.common.params import RedetectParams, StatusParams

from .live import LiveStream, StreamOptions, StreamStats
from .loop import FrameRecord, TrackedClip, track_clip, track_sequence
from .session import BACKENDS, PRECISIONS, Backend, GraphPair, SessionConfig, load_backend
from .sources import Frame, FrameSource, open_source
from .tracker import MultiTracker, TargetState, Tracker, TrackResult

__all__ = [
    # the trackers and what they return
    "Tracker", "MultiTracker", "TrackResult", "TargetState",
    # the options a user sets
    "StatusParams", "RedetectParams", "StreamOptions", "SessionConfig",
    # opening an export
    "load_backend", "Backend", "GraphPair", "BACKENDS", "PRECISIONS",
    # frames: files, folders and cameras; live streams; one Frame shape from both
    "open_source", "FrameSource", "LiveStream", "StreamStats", "Frame",
    # the one tracking loop
    "track_sequence", "track_clip", "FrameRecord", "TrackedClip",
    # the errors (the CLIs print the message and exit 2)
    "EttrackError", "InputError", "ModelFileError", "BoxError", "MissingExtraError",
]


def __getattr__(name: str) -> object:
    """0.2 exported ``TrackerParams`` here as if it were an input; it still imports, with a DeprecationWarning."""
    if name == "TrackerParams":
        warnings.warn("ettrack.runtime.TrackerParams is deprecated since ettrack 0.3: the tracker constants come "
                      "from the export (read tracker.params); the type is ettrack.common.params.TrackerParams",
                      DeprecationWarning, stacklevel=2)
        from ettrack.common.params import TrackerParams

        return TrackerParams
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
