"""``ettrack-vot --onnx OUTDIR``: the E.T.Track runtime as a TraX server, for the VOT toolkit.

The VOT toolkit (``vot test``, ``vot evaluate``) starts this command with
``protocol = trax`` and talks to it over stdin/stdout. The server accepts
rectangle, polygon and mask regions (a polygon or mask becomes its axis-aligned
bounding box) and images as file paths, raw memory or encoded buffers, in the
color channel. Each ``initialize`` request (re)starts a :class:`Tracker` on its
image and region; each ``frame`` request is answered with the tracked
rectangle and its ``confidence`` (the tracker's score in [0, 1]), a frame
where the target is ``lost`` too: the VOT-LT convention, absence said by the
low confidence, which the toolkit's long-term analysis thresholds (an empty
region would count as found on absent frames in its recall: toolkit issue
122). ``ettrack-eval --vot-results`` writes the same trajectory.

The TraX bindings (PyPI ``vot-trax``, module ``trax``) are imported here only,
when the command runs: the rest of the runtime never needs them.

Exit codes: 0 the client ended the session; 2 bad input (no TraX bindings, a
bad ONNX folder, an unreadable image, an unusable region), with a one-line
message and no traceback; 3 the TraX session broke (the client went away or
sent something unexpected); 130 interrupted by Ctrl-C.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import click
import cv2
import numpy as np

from ettrack.common.errors import EttrackError, InputError
from ettrack.common.geometry import Box, polygon_to_box
from ettrack.common.util import optional_import
from ettrack.runtime.cli_options import backend_options, verify_option, version_option
from ettrack.runtime.session import load_backend
from ettrack.runtime.tracker import Tracker

PROG = "ettrack-vot"
EXIT_PROTOCOL = 3
EXIT_INTERRUPTED = 130

# TraX names (trax.Region.* / trax.Image.* / trax.ImageChannel.* in vot-trax 4).
REGION_FORMATS = ("rectangle", "polygon", "mask")
IMAGE_FORMATS = ("path", "memory", "buffer")
CHANNELS = ("color",)
TRACKER_NAME = "ettrack"
TRACKER_DESCRIPTION = "E.T.Track (Exemplar Transformers) on onnxruntime"
TRACKER_FAMILY = "siamese"

INSTALL_HINT = "pip install 'ettrack[vot]' (or: pip install vot-trax)"


class ProtocolError(EttrackError):
    """The TraX session broke: the client went away or sent something this server cannot answer."""

    exit_code = EXIT_PROTOCOL


def import_trax() -> Any:
    """The ``trax`` module of ``vot-trax``, or an :class:`InputError` saying how to install it."""
    try:
        trax = optional_import("trax", "vot", "the TraX protocol", name="the TraX bindings (vot-trax)", error=InputError)
    except OSError as exc:  # libtrax.so present but not loadable
        raise InputError(f"the TraX library could not be loaded: {exc}; {INSTALL_HINT}") from None
    if not hasattr(trax, "Server"):
        raise InputError(f"the 'trax' module at {getattr(trax, '__file__', '?')} is not vot-trax; {INSTALL_HINT}")
    return trax


# -- regions ----------------------------------------------------------------------------------------


def _kind(obj: Any) -> str:
    """``obj.type`` of a TraX region (a property) or image (a method in vot-trax 4)."""
    kind = obj.type
    return str(kind() if callable(kind) else kind)


def mask_to_box(mask: np.ndarray, offset: Sequence[int] = (0, 0)) -> Box:
    """Bounding box (x, y, w, h) of the non-zero pixels of ``mask`` placed at ``offset`` (x, y)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise InputError(f"a mask region must be 2-D, got shape {mask.shape}")
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        raise InputError("cannot start tracking on an empty mask region")
    x0, y0 = int(xs.min()), int(ys.min())
    ox, oy = int(offset[0]), int(offset[1])
    return (float(x0 + ox), float(y0 + oy), float(int(xs.max()) - x0 + 1), float(int(ys.max()) - y0 + 1))


def region_to_box(region: Any) -> Box:
    """Axis-aligned box (x, y, w, h) of a TraX region: a rectangle as is, a polygon's or mask's bounding box."""
    kind = _kind(region)
    if kind == "rectangle":
        x, y, w, h = region.bounds()
        return (float(x), float(y), float(w), float(h))
    if kind == "polygon":
        coords = [float(c) for point in region for c in point]
        if len(coords) != 8:
            raise InputError(f"unusable polygon region: {len(coords) // 2} points, a VOT polygon has 4")
        x, y, w, h = polygon_to_box(coords)
        if not all(math.isfinite(v) and v > 0 for v in (w, h)):
            raise InputError("unusable polygon region: it has no area")
        return (float(x), float(y), float(w), float(h))
    if kind == "mask":
        return mask_to_box(region.array(), region.offset())
    raise InputError(f"cannot start tracking on a {kind} region (rectangle, polygon or mask expected)")


# -- images -----------------------------------------------------------------------------------------


def color_image(images: Mapping[str, Any]) -> Any:
    """The color-channel image of a request (``request.image``: channel -> TraX image)."""
    if not images:
        raise ProtocolError("the request carries no image")
    if "color" in images:
        return images["color"]
    raise ProtocolError(f"the request has no color image (channels: {', '.join(sorted(images))})")


def image_to_frame(image: Any) -> np.ndarray:
    """A TraX image as an HxWx3 uint8 BGR frame (or HxW gray, which the tracker converts)."""
    kind = _kind(image)
    if kind == "path":
        path = image.path()
        frame = cv2.imread(path, cv2.IMREAD_COLOR)
        if frame is None:
            what = "does not exist" if not Path(path).exists() else "is not a readable image"
            raise InputError(f"image {path} {what}")
        return frame
    if kind == "buffer":
        data = np.frombuffer(image.buffer(), dtype=np.uint8)
        frame = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        if frame is None:
            raise InputError(f"an encoded image buffer ({data.size} bytes) could not be decoded")
        return frame
    if kind == "memory":
        return memory_to_frame(image.array())
    raise InputError(f"unsupported TraX image type {kind!r} (path, memory or buffer expected)")


def memory_to_frame(array: np.ndarray) -> np.ndarray:
    """A TraX memory image (RGB HxWx3 uint8, gray8 HxWx1 or gray16 HxWx1 uint16) as a tracker frame."""
    array = np.asarray(array)
    if array.dtype == np.uint16:  # gray16: keep the high byte
        array = (array >> 8).astype(np.uint8)
    if array.dtype != np.uint8:
        raise InputError(f"unsupported memory image dtype {array.dtype}")
    if array.ndim == 3 and array.shape[2] == 3:
        return cv2.cvtColor(np.ascontiguousarray(array), cv2.COLOR_RGB2BGR)  # TraX memory images are RGB
    if array.ndim == 3 and array.shape[2] == 1:
        return np.ascontiguousarray(array[:, :, 0])
    if array.ndim == 2:
        return array
    raise InputError(f"unsupported memory image shape {array.shape}")


def confidence(score: float) -> float:
    """The score as reported to the toolkit: finite, in [0, 1]."""
    return min(max(float(score), 0.0), 1.0) if math.isfinite(score) else 0.0


# -- the server loop --------------------------------------------------------------------------------


def serve(server: Any, tracker: Tracker, trax: Any) -> int:
    """Answer ``server``'s requests until the client quits; returns the number of frames tracked."""
    initialized = False
    frames = 0
    while True:
        try:
            request = server.wait()
        except trax.TraxException as exc:
            raise ProtocolError(f"the TraX session broke: the client closed the connection or sent an "
                                f"invalid message ({exc})") from None
        if request.type == "quit":
            return frames
        if request.type == "initialize":
            objects = request.objects or []
            if len(objects) != 1:
                raise ProtocolError(f"initialize carries {len(objects)} objects; this tracker follows exactly one")
            region, _properties = objects[0]
            tracker.init(image_to_frame(color_image(request.image)), region_to_box(region))
            initialized = True
            reply = [(region, {})]  # the initial state is the region given, as the VOT wrapper does
        elif request.type == "frame":
            if not initialized:
                raise ProtocolError("a frame arrived before initialize")
            if request.objects:
                raise ProtocolError("a frame request added new objects; this tracker follows exactly one")
            result = tracker.update(image_to_frame(color_image(request.image)))
            frames += 1
            conf = confidence(result.score)
            x, y, w, h = result.box
            reply = [(trax.Rectangle.create(x, y, w, h), {"confidence": conf})]
        else:
            raise ProtocolError(f"unexpected TraX request {request.type!r}")
        try:
            server.status(reply)
        except trax.TraxException as exc:
            raise ProtocolError(f"the TraX session broke while replying ({exc})") from None


def _close(server: Any, trax: Any, reason: str | None = None) -> None:
    """Send TraX quit (with ``reason`` on errors); the client may already be gone, which is fine."""
    if server is None or getattr(server, "_handle", None) is None:
        return
    try:
        server.quit(reason=reason)
    except (trax.TraxException, OSError):
        pass


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option(PROG)
@click.option("--onnx", "onnx_dir", required=True, type=click.Path(path_type=Path),
              help="Folder written by ettrack-export (manifest.json, template.onnx, search.onnx).")
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="Inference threads (default: the backend's choice).")
@backend_options
@verify_option
def main(onnx_dir: Path, threads: int | None, backend: str, precision: str, no_verify: bool) -> None:
    """Serve E.T.Track over the TraX protocol on stdin/stdout, for the VOT toolkit (protocol = trax)."""
    trax = server = None
    try:
        trax = import_trax()
        # stdout is the TraX channel: the first-use check's messages go to stderr (the toolkit's log)
        tracker = Tracker(load_backend(onnx_dir, backend, precision, threads=threads, verify=not no_verify,
                                       notify=lambda m: click.echo(f"{PROG}: {m}", err=True)))
        if sys.stdin.isatty():
            click.echo(f"{PROG}: waiting for a TraX client on stdin/stdout; run it from the VOT toolkit "
                       "(e.g. `vot test ettrack`), Ctrl-C to stop", err=True)
        try:
            server = trax.Server(list(REGION_FORMATS), list(IMAGE_FORMATS), list(CHANNELS),
                                 tracker_name=TRACKER_NAME, tracker_description=TRACKER_DESCRIPTION,
                                 tracker_family=TRACKER_FAMILY)
        except trax.TraxException as exc:
            raise ProtocolError(f"could not start the TraX server ({exc})") from None
        # stdout is the TraX channel from here on: anything Python prints goes to stderr (the toolkit's log).
        sys.stdout = sys.stderr
        serve(server, tracker, trax)
        _close(server, trax)
    except EttrackError as e:
        if trax is not None:
            _close(server, trax, reason=str(e))
        click.echo(f"{PROG}: error: {e}", err=True)
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        if trax is not None:
            _close(server, trax, reason="interrupted")
        click.echo(f"{PROG}: interrupted", err=True)
        sys.exit(EXIT_INTERRUPTED)
    sys.exit(0)


if __name__ == "__main__":
    main()
