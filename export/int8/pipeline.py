"""``add_int8_variant``: the stages composed, from an fp32 export folder to its checked int8 variant.

Record calibration crops with the fp32 tracker (:mod:`.calibration`),
quantize the search graph (:mod:`.quantization`, nodes chosen by
:mod:`.selection`), open the staged variant with the runtime's loader and
measure it against fp32 (:mod:`.checks`), then install it (:mod:`.variant`).
What each stage does and why: docs/int8.md.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from ettrack.runtime.manifest import MANIFEST_NAME, load_manifest
from ettrack.runtime.session import GraphPair, SessionConfig

from ..progress import Progress, progress_step, stderr_progress
from .calibration import CalibrationError, CalibrationSource, collect_calibration, search_feeds, template_feeds
from .checks import in_network_units, output_difference, tracking_agreement
from .quantization import DEFAULT_CONFIG, QuantConfig, QuantizationError, quantize_graph
from .variant import INT8, install_variant, load_variant, stage_variant, variant_entry, variant_files

__all__ = ["add_int8_variant"]

HELD_OUT_NOTE = ("variant vs fp32 tracker on clips not used for calibration (--int8-check); mean/min_iou: "
                 "free-running, step_*: one update from the fp32 tracker's state")

TRACKING_NOTE = ("int8 vs fp32 tracker on the calibration clips (not held out; held-out clips: "
                 "python -m ettrack.bench.int8_study); mean/min_iou: free-running, "
                 "step_*: one update from the fp32 tracker's state")


def _as_sources(specs: Sequence[CalibrationSource | str | os.PathLike], max_frames: int | None) -> list[CalibrationSource]:
    sources = [s if isinstance(s, CalibrationSource) else CalibrationSource.parse(s) for s in specs]
    if not sources:
        raise CalibrationError("no calibration sources given")
    if max_frames is not None:
        sources = [s if s.max_frames is not None else replace(s, max_frames=max_frames) for s in sources]
    for s in sources:  # fail fast, before any tracking, on a source that cannot be opened
        s.open()[0].close()
    return sources


def add_int8_variant(
    out_dir: str | os.PathLike,
    calibration_sources: Sequence[CalibrationSource | str | os.PathLike],
    config: QuantConfig = DEFAULT_CONFIG,
    *,
    max_frames: int | None = None,
    frame_step: int = 1,
    holdout_every: int = 5,
    sizes: Sequence[int] | None = None,
    check_tracking: bool = True,
    threads: int | None = None,
    progress: Progress = stderr_progress,
    name: str = INT8,
    check_sources: Sequence[CalibrationSource | str | os.PathLike] = (),
) -> dict[str, Any]:
    """Quantize the export in ``out_dir`` by ``config`` and record it as ``manifest["variants"][name]``.

    ``name`` is the variant (and ``--precision``) name: ``int8`` with
    :data:`DEFAULT_CONFIG`, ``int8_full`` with :data:`FULL_CONFIG`; its graph is
    ``search.<name>.onnx``; the export's other variants are left as they are.

    ``calibration_sources``: :class:`CalibrationSource` objects or ``PATH`` /
    ``PATH@x,y,w,h`` strings; ``max_frames`` caps the frames tracked per source
    (a source's own ``max_frames`` wins); ``frame_step`` records every k-th
    frame; ``holdout_every``: every k-th recorded search crop is kept out of
    calibration for the parity figures. With ``check_tracking`` the int8
    tracker's agreement with the fp32 one on the calibration clips is recorded;
    ``check_sources`` are clips tracked the same way after calibration and
    recorded apart (``tracking_held_out``): the agreement on clips the ranges
    never saw (``ettrack-export --int8-check``).
    Returns the variant entry written. ``out_dir`` is left as it was (an
    earlier variant of that name included) unless every step succeeds.
    """
    out_dir = Path(out_dir)
    manifest = load_manifest(out_dir)  # also checks the fp32 graphs' checksums
    sources = _as_sources(calibration_sources, max_frames)
    held_out = _as_sources(check_sources, None) if check_sources else []
    total = 4 + bool(config.quantize_template)
    steps = iter(range(1, total + 1))
    t_spec, s_spec = manifest.template, manifest.search
    s_names = [t.name for t in s_spec.inputs]
    t_name = t_spec.inputs[0].name
    fp32 = GraphPair.load(out_dir, SessionConfig(threads=threads))
    search_file, template_file = variant_files(name)
    with tempfile.TemporaryDirectory(prefix=".int8-", dir=out_dir) as tmp:
        work = Path(tmp)
        staged = work / "variant"
        staged.mkdir()
        with progress_step(progress, f"{name} {next(steps)}", total, "recording calibration crops with the fp32 "
                           f"tracker ({', '.join(s.label for s in sources)})"):
            data = collect_calibration(out_dir, sources, sizes=sizes, frame_step=frame_step, backend=fp32)
            calib, held = data.split(holdout_every)
        progress(f"      {len(calib.searches)} search crops (sizes {', '.join(map(str, data.search_sizes()))}) "
                 f"and {len(calib.templates)} template crop(s) for calibration, {len(held.searches)} held out")
        with progress_step(progress, f"{name} {next(steps)}", total,
                           f"quantizing the search graph ({config.method} calibration, QDQ, {'+'.join(config.op_types)})"):
            info = quantize_graph(out_dir / s_spec.file, staged / search_file, config, work,
                                  feeds=search_feeds(calib, s_names), export_id=manifest.export_id, role="search")
        if config.quantize_template:
            with progress_step(progress, f"{name} {next(steps)}", total, "quantizing the template graph"):
                quantize_graph(out_dir / t_spec.file, staged / template_file, config.for_template(), work,
                               feeds=template_feeds(calib, t_name), export_id=manifest.export_id, role="template")
        with progress_step(progress, f"{name} {next(steps)}", total,
                           f"checking {name} against fp32 (held-out crops, tracking)"):
            entry = stage_variant(out_dir, staged, variant_entry(config, data, calib, frame_step=frame_step,
                                                                 float_nodes=info["float_nodes"], name=name))
            int8 = load_variant(staged, threads, name)  # the runtime's own loader: stamp, names, checksums
            check = held if held.searches else calib
            parity: dict[str, Any] = {
                "reference": "the fp32 graphs of this export (equal to PyTorch within the fp32 parity figures)",
                "crops": "held-out" if held.searches else "calibration (too few crops to hold any out)",
                **output_difference(fp32, int8, search_feeds(check, s_names)),
            }
            if config.quantize_template:
                tp = output_difference(fp32, int8, template_feeds(data, t_name), graph="template")
                parity["template_features_max_abs"] = tp[f"{t_spec.outputs[0].name}_max_abs"]
                parity = in_network_units(parity, manifest.stride)
            if not parity["finite"]:
                raise QuantizationError(f"the {name} search graph gives non-finite outputs on real crops")
            tracking = {"note": TRACKING_NOTE, **tracking_agreement(fp32, int8, sources)} if check_tracking else None
            held_tracking = ({"note": HELD_OUT_NOTE, **tracking_agreement(fp32, int8, held_out)} if held_out
                             else None)
        progress(f"      {name} vs fp32 on " + "%d %s crops: cls max abs %.3g, reg max abs %.3g (mean %.3g)" % (
            parity["count"], parity["crops"].split(" ")[0], parity["cls_max_abs"], parity["reg_max_abs"],
            parity["reg_mean_abs"]))
        for t in (held_tracking["sources"] if held_tracking is not None else []):
            progress(f"      {name} vs fp32 tracker on {t['source']} (held out): mean IoU {t['mean_iou']:.3f} "
                     f"(min {t['min_iou']:.3f}) free-running over {t['frames']} frames")
        if tracking is not None:
            progress(f"      {name} vs fp32 tracker on the calibration clips: mean IoU {tracking['mean_iou']:.3f} "
                     f"free-running, {tracking['step_mean_iou']:.3f} per step from the same state")
        with progress_step(progress, f"{name} {next(steps)}", total, f"writing {out_dir / MANIFEST_NAME}"):
            entry["parity"] = parity
            if tracking is not None:
                entry["tracking"] = tracking
            if held_tracking is not None:
                entry["tracking_held_out"] = held_tracking
            del int8  # its sessions hold the staged files open
            install_variant(out_dir, staged, entry)
    return entry
