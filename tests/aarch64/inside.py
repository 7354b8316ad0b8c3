"""The aarch64 check's work, run twice with this one code: in the emulated aarch64 Python and in the x86 pytest.

Why one module for both sides: a difference the tests find must come from
the CPU (its kernels, OpenCV's ARM code paths), not from two ways of doing
the work. The emulated side runs ``python3.11 inside.py JOB.json`` (one
process for all of it, so numpy / OpenCV / onnxruntime / OpenVINO are
imported once: ~25 s of the ~10x emulation); the x86 side imports
:func:`run_job` and calls it on the same job. Only ettrack, numpy and OpenCV
are imported here (not the tests package: the emulated Python has only the
runtime's wheels).

A job (JSON) names an input ``.npz`` (arrays), an output ``.npz`` and a
report ``.json``, and the parts to run:

* ``crops``: each ``{"frame", "center", "side", "out"}`` cropped from
  ``frames`` (the x86-decoded frames) with the runtime's ``crop_patch``;
* ``networks``: ``[{"name", "export", "backend", "precision"}]``, each run on
  ``template_crops`` and on ``features`` (x86's fp32 template features) with
  each ``search_<S>`` crop batch, so the search graph is compared on the same
  inputs whatever the template graph gave; a backend that cannot load writes
  its one-line refusal into the report instead;
* ``track``: the fp32 tracker from ``box`` over ``frames``;
* ``video``: the first ``frames`` frames of ``path`` decoded by OpenCV;
* ``images``: JPEG files decoded by ``cv2.imread``.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np


def _crops(job: dict[str, Any], arrays: dict[str, np.ndarray], out: dict[str, np.ndarray]) -> None:
    from ettrack.runtime.crop import crop_patch

    frames = arrays["frames"]
    pad = np.asarray(job["pad"], dtype=np.float64)
    for i, spec in enumerate(job.get("crops", [])):
        out[f"crop_{i}"] = crop_patch(frames[spec["frame"]], spec["center"], spec["side"], spec["out"], pad)


def _network(spec: dict[str, Any], arrays: dict[str, np.ndarray], out: dict[str, np.ndarray], threads: int) -> str | None:
    """One backend's outputs on the job's crops into ``out`` (``<name>_template``, ``<name>_cls_<S>``, ...).

    Returns None, or the backend's refusal as one line where it cannot load or run here.
    """
    from ettrack.common.errors import EttrackError
    from ettrack.runtime import load_backend

    name = spec["name"]
    try:
        backend = load_backend(spec["export"], spec["backend"], spec["precision"], threads=threads, verify=False)
        out[f"{name}_template"] = backend.template_features(arrays["template_crops"])
        for key in sorted(k for k in arrays if k.startswith("search_")):
            cls_, reg = backend.search_maps(arrays["features"], arrays[key])
            size = key.split("_", 1)[1]
            out[f"{name}_cls_{size}"], out[f"{name}_reg_{size}"] = cls_, reg
    except EttrackError as e:  # ettrack's own refusals: the message is the product's one line
        return f"{type(e).__name__}: {e}".splitlines()[0]
    except RuntimeError as e:  # a runtime library that loads but cannot compile or run here
        return f"{type(e).__name__}: {e}".splitlines()[0]
    return None


def _track(job: dict[str, Any], arrays: dict[str, np.ndarray], threads: int) -> list[list[float]]:
    from ettrack.runtime import Tracker, load_backend

    spec = job["track"]
    tracker = Tracker(load_backend(spec["export"], "onnxruntime", "fp32", threads=threads, verify=False))
    frames = arrays["frames"]
    tracker.init(frames[0], spec["box"])
    return [list(tracker.update(f).box) for f in frames[1:]]


def _video(job: dict[str, Any]) -> np.ndarray:
    spec = job["video"]
    cap = cv2.VideoCapture(spec["path"])
    frames = []
    try:
        while len(frames) < spec["frames"]:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(frame)
    finally:
        cap.release()
    if len(frames) < spec["frames"]:
        raise RuntimeError(f"{spec['path']}: only {len(frames)} of {spec['frames']} frames decoded")
    return np.stack(frames)


def _images(job: dict[str, Any]) -> np.ndarray:
    """JPEG frames as ``cv2.imread`` decodes them: the image-folder layouts (OTB, LaSOT, GOT-10k) ettrack reads."""
    frames = [cv2.imread(p) for p in job["images"]["paths"]]
    if any(f is None for f in frames):
        raise RuntimeError(f"cannot read {job['images']['paths']}")
    return np.stack(frames)


def versions() -> dict[str, str]:
    """The machine and the libraries' versions, as this interpreter sees them."""
    import onnxruntime

    from ettrack.common import cpu

    hwcap = cpu._hwcap_features()
    out = {"machine": platform.machine(), "cpu": cpu.features_summary(),
           "hwcap": " ".join(sorted(hwcap)) if hwcap is not None else "none", "python": platform.python_version(), "numpy": np.__version__,
           "opencv": cv2.__version__, "onnxruntime": onnxruntime.__version__}
    try:
        import openvino

        out["openvino"] = openvino.__version__
    except ImportError:
        out["openvino"] = "not installed"
    return out


def run_job(job: dict[str, Any], arrays: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Every part the job names, on ``arrays``: the output arrays and the report (versions, refusals, boxes, times)."""
    threads = int(job.get("threads", 1))
    out: dict[str, np.ndarray] = {}
    report: dict[str, Any] = {"versions": versions(), "refusals": {}, "seconds": {}}
    parts: list[tuple[str, Any]] = [("crops", lambda: _crops(job, arrays, out))]
    for spec in job.get("networks", []):
        parts.append((spec["name"], lambda spec=spec: _network(spec, arrays, out, threads)))
    if "track" in job:
        parts.append(("track", lambda: report.__setitem__("boxes", _track(job, arrays, threads))))
    if "video" in job:
        parts.append(("video", lambda: out.__setitem__("video", _video(job))))
    if "images" in job:
        parts.append(("images", lambda: out.__setitem__("images", _images(job))))
    for name, part in parts:
        t0 = time.perf_counter()
        refusal = part()
        if refusal is not None:
            report["refusals"][name] = refusal
        report["seconds"][name] = round(time.perf_counter() - t0, 2)
    return out, report


def main(argv: list[str]) -> int:
    """``inside.py JOB.json``: run the job, write its arrays and report; exit 2 with one line on a bad job."""
    if len(argv) != 1:
        print("usage: inside.py JOB.json", file=sys.stderr)
        return 2
    try:
        job = json.loads(Path(argv[0]).read_text())
        with np.load(job["inputs"]) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, KeyError) as e:
        print(f"inside.py: cannot read the job {argv[0]}: {e}", file=sys.stderr)
        return 2
    out, report = run_job(job, arrays)
    np.savez(job["output"], **out)
    Path(job["report"]).write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
