"""``ettrack-export --verify-backend``'s check: a backend's figures plus the tracker's agreement, in the manifest.

Why here and not beside the load-time check (``ettrack.runtime.verification``):
that one runs under ``load_backend``, which the tracker opens its backend
with, so it must not need the tracker; the export-time check also tracks the
bundled clip with both backends (a report; only the crop figures decide), so
it needs the tracker, and belongs to the exporter, which builds on the
runtime. The figures, the bound and the refusal are the runtime's
verification's, one implementation for both checks.

This is the one writer of a ``backends`` record into an export's manifest:
export time only (loading never writes to an export folder).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ettrack.common.geometry import iou
from ettrack.runtime import verification
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.data import BUNDLED_CLIP
from ettrack.runtime.loop import read_image_files, track_clip
from ettrack.runtime.manifest import MANIFEST_NAME, write_manifest
from ettrack.runtime.session import GraphPair, SessionConfig
from ettrack.runtime.tracker import Tracker
from ettrack.runtime.verification import BACKENDS_KEY, Notify, describe, refuse_mismatch, say

__all__ = ["record_backend_check", "track_bundled"]


def track_bundled(reference: Any, candidate: Any) -> dict[str, Any]:
    """Mean / min per-frame IoU of the candidate's tracker vs the reference's on the bundled clip (frame 0 left out)."""
    frames = list(read_image_files(sorted((BUNDLED_CLIP / "img").glob("*.jpg"))))
    box = read_init_file(BUNDLED_CLIP / "groundtruth_rect.txt")
    ref = track_clip(Tracker(backend=reference), frames, [box]).first_target
    got = track_clip(Tracker(backend=candidate), frames, [box]).first_target
    overlap = iou(got[1:], ref[1:])
    return {"clip": f"bundled {BUNDLED_CLIP.name} (ettrack.runtime.data.BUNDLED_CLIP)", "frames": len(frames),
            "mean_iou": float(overlap.mean()), "min_iou": float(overlap.min())}


def record_in_manifest(onnx_dir: Path, key: str, entry: dict[str, Any], export_id: str) -> bool:
    """Write ``entry`` into the manifest as it is now on disk; False if the folder now holds another export."""
    raw = json.loads((onnx_dir / MANIFEST_NAME).read_text())
    if raw.get("export_id") != export_id:
        return False  # the folder was exported anew meanwhile: this record is not about its graphs
    raw.setdefault(BACKENDS_KEY, {})[key] = entry
    write_manifest(onnx_dir, raw)
    return True


def record_backend_check(onnx_dir: str | Path, loaded: Any, backend: str, precision: str,
                         threads: int | None = None, notify: Notify = None) -> dict[str, Any] | None:
    """Check ``loaded`` against the export's onnxruntime fp32 and record it in the manifest; returns the record.

    Always runs (a record already there is replaced), tracks the bundled clip
    too, and records in ``onnx_dir``'s manifest (a failure to write is a
    warning). onnxruntime fp32, the reference, has nothing to check (None).
    ``notify`` receives the one-line messages, else stderr. Raises
    :class:`~ettrack.runtime.verification.BackendMismatchError` when fp32 is outside the
    export's bound, after recording the figures.
    """
    if (backend, precision) == verification.REFERENCE:
        return None
    onnx_dir = Path(onnx_dir)
    name = f"{backend}/{precision}"
    say(notify, f"checking {name} against onnxruntime fp32 on the export's verification crops and the bundled "
                f"clip, recorded in {onnx_dir / MANIFEST_NAME} ...")
    reference = GraphPair.load(onnx_dir, SessionConfig(threads=threads))
    entry = {**verification.verify_backend(reference, loaded, backend, precision),
             "tracking": track_bundled(reference, loaded)}
    say(notify, f"{name}: {describe(entry)}")
    try:
        if not record_in_manifest(onnx_dir, name, entry, loaded.manifest.export_id):
            say(notify, f"{onnx_dir / MANIFEST_NAME} now belongs to another export: the {name} figures were "
                        "not recorded", warning=True)
    except (OSError, ValueError) as e:
        say(notify, f"the {name} figures could not be recorded in {onnx_dir / MANIFEST_NAME} "
                    f"({getattr(e, 'strerror', None) or e})", warning=True)
    refuse_mismatch(name, entry)
    return entry
