"""Export a checkpoint to ``template.onnx`` + ``search.onnx`` + ``manifest.json`` and verify them."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import platform
import tempfile
import uuid
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch.export import Dim

from ettrack.common.params import IMAGENET_MEAN_RGB, IMAGENET_STD_RGB, StatusParams, TrackerParams
from ettrack.common.parity import FP32_BOUND, case_figures, summarise
from ettrack.common.util import ettrack_version, sha256_file
from ettrack.model import DEMO_STATUS, DEMO_WEIGHTS, ETTrack, checkpoint_note, load_model
from ettrack.model.preprocess import normalise
from ettrack.runtime.manifest import FORMAT_VERSION, MANIFEST_NAME, write_manifest
from ettrack.runtime.session import SessionConfig
from ettrack.runtime.verification import verification_crops

from .graphs import (
    CLS_OUT,
    REG_OUT,
    SEARCH_FEATURES_IN,
    SEARCH_FILE,
    SEARCH_IN,
    TEMPLATE_FILE,
    TEMPLATE_IN,
    TEMPLATE_OUT,
    ExportError,
    graph_spec,
    stamp_graph,
)
from .macs import count_macs
from .progress import Progress, progress_step, stderr_progress
from .rewrite import SearchGraph, TemplateGraph

__all__ = ["EXPORTER", "OPSET", "ExportConfig", "ExportError", "build_manifest", "export_search", "export_template",
           "graph_macs", "previous_files", "quiet_torch_export", "remove_stale_files", "run_export", "verify_parity"]

OPSET = 18
EXPORTER = "torch.onnx.export(dynamo=True)"


@dataclass
class ExportConfig:
    checkpoint: Path
    out_dir: Path
    color: str = "bgr"
    verify: bool = True
    verify_batches: tuple[int, ...] = (1, 3)
    tolerance: float = FP32_BOUND  # PyTorch vs onnxruntime fp32, in the network's units (its derivation: common.parity)
    params: TrackerParams = field(default_factory=TrackerParams)
    # The lost-target thresholds measured for these weights, recorded in the manifest ("status"); None: the demo
    # weights get theirs (ettrack.model.DEMO_STATUS, measured on them: docs/redetect.md), other weights record none.
    status: StatusParams | None = None

    @property
    def search_sizes(self) -> tuple[int, ...]:
        return (self.params.search_size, self.params.small_search_size)


@contextlib.contextmanager
def quiet_torch_export() -> Iterator[None]:
    """Silence the exporter's own chatter (warnings, [torch.onnx] lines); errors still propagate."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "torch._dynamo", "onnxscript")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, lv in zip(loggers, levels, strict=True):
            lg.setLevel(lv)


def export_template(model: ETTrack, path: Path, color: str) -> None:
    graph = TemplateGraph(model, color).eval()
    example = torch.zeros(2, 127, 127, 3, dtype=torch.uint8)
    n = Dim("N", min=1, max=4096)
    with quiet_torch_export(), torch.no_grad():
        torch.onnx.export(
            graph, (example,), str(path), dynamo=True, opset_version=OPSET, external_data=False,
            input_names=[TEMPLATE_IN], output_names=[TEMPLATE_OUT],
            dynamic_shapes={"template": {0: n}}, verbose=False,
        )


def export_search(model: ETTrack, path: Path, color: str) -> None:
    """One graph for every search size: the spatial side S is symbolic (256 and 288 both run)."""
    graph = SearchGraph(model, color).eval()
    features = torch.zeros(2, 96, 8, 8)
    example = torch.zeros(2, 256, 256, 3, dtype=torch.uint8)
    n, s = Dim("N", min=1, max=4096), Dim("S", min=64, max=1024)
    with quiet_torch_export(), torch.no_grad():
        torch.onnx.export(
            graph, (features, example), str(path), dynamo=True, opset_version=OPSET, external_data=False,
            input_names=[SEARCH_FEATURES_IN, SEARCH_IN], output_names=[CLS_OUT, REG_OUT],
            dynamic_shapes={"template_features": {0: n}, "search": {0: n, 1: s, 2: s}}, verbose=False,
        )


def verify_parity(
    model: ETTrack, template_path: Path, search_path: Path, config: ExportConfig
) -> dict[str, Any]:
    """onnxruntime vs the faithful PyTorch model on seeded crops at every N and search size.

    The figures and the verdict are :mod:`ettrack.common.parity`'s, the one
    comparison of two backends: template features, cls logits and reg divided
    by the stride (the box conv's own output; reg in pixels would put the bound
    at float32's relative precision), against ``config.tolerance``
    (:data:`~ettrack.common.parity.FP32_BOUND` by default). The result is the
    manifest's ``parity`` record: ``tolerance``, ``max_abs``, ``passed``,
    ``units`` and one ``cases`` entry per N and search size.
    """
    opts = SessionConfig().options()  # the runtime's settings; the files are not in a manifest yet
    t_sess = ort.InferenceSession(str(template_path), opts, providers=["CPUExecutionProvider"])
    s_sess = ort.InferenceSession(str(search_path), opts, providers=["CPUExecutionProvider"])
    cases: list[dict[str, Any]] = []
    # the runtime draws the same crops to check its other backends against onnxruntime (runtime.verification)
    for z, searches in verification_crops(config.verify_batches, config.search_sizes):
        with torch.no_grad():
            zf_ref = model.template(normalise(z, config.color))
        (zf,) = t_sess.run(None, {TEMPLATE_IN: z})
        for size, x in searches.items():
            with torch.no_grad():
                cls_ref, reg_ref = model.track(zf_ref, normalise(x, config.color))
            cls, reg = s_sess.run(None, {SEARCH_FEATURES_IN: zf, SEARCH_IN: x})
            reference = {"template_features": zf_ref.numpy(), "cls": cls_ref.numpy(), "reg": reg_ref.numpy()}
            cases.append(case_figures(reference, {"template_features": zf, "cls": cls, "reg": reg},
                                      batch=int(z.shape[0]), search_size=int(size)))
    figures = summarise(cases, float(model.stride), config.tolerance)
    return {k: figures[k] for k in ("tolerance", "max_abs", "passed", "units", "cases")}


def _checkpoint_entry(path: Path) -> dict[str, Any]:
    """The manifest's record of the checkpoint: file, sha256 and, when it carries one, its note."""
    entry: dict[str, Any] = {"file": path.name, "sha256": sha256_file(path)}
    note = checkpoint_note(path)
    if note:
        entry["note"] = note
    return entry


def build_manifest(
    config: ExportConfig, export_id: str, template_path: Path, search_path: Path, parity: dict[str, Any] | None
) -> dict[str, Any]:
    graphs = {"template": graph_spec(template_path), "search": graph_spec(search_path)}
    p = config.params
    return {
        "format_version": FORMAT_VERSION,
        "export_id": export_id,
        "model": "E.T.Track (Exemplar Transformers, WACV 2023), official configuration",
        "graphs": graphs,
        "pixels": {
            "dtype": "uint8",
            "layout": "NHWC",
            "color": config.color,
            "normalisation": "inside the graphs: rgb = pixels in RGB order; x = (rgb / 255 - mean) / std",
            "mean_rgb": list(IMAGENET_MEAN_RGB),
            "std_rgb": list(IMAGENET_STD_RGB),
        },
        "outputs": {
            "template_features": "backbone features of the template crop with neck BN_z applied; feed to search",
            "cls": "raw classification logits (already x0.1); score = sigmoid(cls)",
            "reg": "distances in search-crop pixels from each grid point to the left, top, right, bottom box sides",
            "grid": "grid point (row i, column j) sits at ((j - floor(S/2)) * stride + search_size // 2, "
                    "(i - floor(S/2)) * stride + search_size // 2) in the search crop",
        },
        "batch": "dimension N = number of targets, symbolic in both graphs",
        "template_size": p.template_size,
        "search_sizes": list(config.search_sizes),
        "score_sizes": {str(s): p.score_size(s) for s in config.search_sizes},
        "search_size_rule": f"{p.small_search_size} when w*h/(frame W*H) < {p.small_target_ratio} at init, "
                            f"else {p.search_size}; one graph serves both (symbolic spatial size S)",
        "stride": p.stride,
        "tracker": p.to_dict(),
        **({"status": (config.status or DEMO_STATUS).to_dict()}
           if config.status is not None or Path(config.checkpoint).resolve() == Path(DEMO_WEIGHTS).resolve() else {}),
        "checkpoint": _checkpoint_entry(config.checkpoint),
        "exporter": {"api": EXPORTER, "opset": OPSET},
        "versions": {
            "ettrack": ettrack_version(),
            "torch": torch.__version__,
            "onnx": onnx.__version__,
            "onnxruntime": ort.__version__,
            "python": platform.python_version(),
        },
        "parity": parity if parity is not None else {"skipped": True},
        "macs": graph_macs(template_path, search_path, config.search_sizes),
    }


def graph_macs(template_path: Path, search_path: Path, sizes: tuple[int, ...]) -> dict[str, Any]:
    """Multiply-adds per target (N=1), counted on the ONNX graphs (Conv, MatMul, Gemm)."""
    z = np.zeros((1, 127, 127, 3), np.uint8)
    out: dict[str, Any] = {"template": count_macs(template_path, {TEMPLATE_IN: z})["total"], "search": {}}
    for size in sizes:
        feeds = {SEARCH_FEATURES_IN: np.zeros((1, 96, 8, 8), np.float32), SEARCH_IN: np.zeros((1, size, size, 3), np.uint8)}
        out["search"][str(size)] = count_macs(search_path, feeds)
    return out


def _prepare_out_dir(out_dir: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out_dir, prefix=".write-test-"):
            pass
    except OSError as e:
        raise ExportError(f"cannot write to output folder {out_dir}: {e.strerror or e}") from None


def previous_files(out_dir: Path) -> dict[str, dict[str, str]]:
    """The files an earlier export's manifest in ``out_dir`` names: ``{file: {"sha256", "what"}}``; ``{}`` if none.

    ``what`` says whose file it is (``"fp32 graphs"``, ``"int8 variant"``).
    Only plain file names inside the folder count; a manifest that cannot be
    read recognises nothing, so nothing of it is ever removed.
    """
    try:
        raw = json.loads((out_dir / MANIFEST_NAME).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(raw, dict):
        return {}
    groups: list[tuple[str, Any]] = [("fp32 graphs", raw.get("graphs"))]
    variants = raw.get("variants")
    if isinstance(variants, dict):
        groups += [(f"{name} variant", v) for name, v in variants.items()]
    found: dict[str, dict[str, str]] = {}
    for what, entry in groups:
        if not isinstance(entry, dict):
            continue
        for role in ("template", "search"):
            spec = entry.get(role)
            # a graph's file, and an OpenVINO IR's weights file beside its .xml
            for ref in (spec, spec.get("weights")) if isinstance(spec, dict) else ():
                name = ref.get("file") if isinstance(ref, dict) else None
                sha = ref.get("sha256") if isinstance(ref, dict) else None
                if (isinstance(name, str) and isinstance(sha, str) and name == Path(name).name
                        and not name.startswith(".") and name != MANIFEST_NAME):
                    found.setdefault(name, {"sha256": sha, "what": what})
    return found


def remove_stale_files(out_dir: Path, previous: dict[str, dict[str, str]], kept: set[str],
                       progress: Progress) -> list[str]:
    """Remove the files of ``previous`` (:func:`previous_files`) that the new export does not use; returns their names.

    Re-exporting into an old folder would otherwise leave its int8 variant
    (``search.int8.onnx``, 24 MB) behind, belonging to graphs that no longer
    exist and named by no manifest. Only a file whose sha256 is still the one
    the old manifest recorded is ettrack's own and removed; anything else of
    that name is left, and each outcome is one progress line.
    """
    removed: list[tuple[str, str, int]] = []  # (whose, name, bytes)
    for name, info in previous.items():
        path = out_dir / name
        if name in kept or not path.is_file():
            continue
        if sha256_file(path) != info["sha256"]:
            progress(f"      left {name}: the old manifest named it, but the file has changed since (not removed)")
            continue
        size = path.stat().st_size
        path.unlink()
        removed.append((info["what"], name, size))
    for what in dict.fromkeys(w for w, _, _ in removed):
        files = ", ".join(f"{n} ({b / 1e6:.1f} MB)" for w, n, b in removed if w == what)
        progress(f"      removed the previous export's {what}: {files} (made for the graphs this export replaced)")
    return [n for _, n, _ in removed]


def run_export(config: ExportConfig, progress: Progress = stderr_progress) -> dict[str, Any]:
    """The whole ``ettrack-export`` job; returns the manifest it wrote.

    Graphs are written to temporary names and moved into place only after they
    pass every check, so a failed export never leaves a half-valid folder. The
    manifest is replaced atomically; then the files of an earlier export in
    the folder that the new one does not use (an old int8 variant) are removed
    (:func:`remove_stale_files`).
    """
    total = 6 if config.verify else 5
    out_dir = config.out_dir
    with progress_step(progress, 1, total, f"loading checkpoint {config.checkpoint}"):
        model = load_model(config.checkpoint)  # first: a bad checkpoint leaves no new folder behind
        _prepare_out_dir(out_dir)
    previous = previous_files(out_dir)
    export_id = uuid.uuid4().hex
    tmp_t, tmp_s = out_dir / f".{TEMPLATE_FILE}.tmp", out_dir / f".{SEARCH_FILE}.tmp"
    try:
        with progress_step(progress, 2, total, "exporting template graph"):
            export_template(model, tmp_t, config.color)
            stamp_graph(tmp_t, export_id, "template")
        with progress_step(progress, 3, total, "exporting search graph (symbolic batch and search size)"):
            export_search(model, tmp_s, config.color)
            stamp_graph(tmp_s, export_id, "search")
        with progress_step(progress, 4, total, "onnx.checker"):
            for p in (tmp_t, tmp_s):
                onnx.checker.check_model(onnx.load(p), full_check=True)
        parity = None
        if config.verify:
            with progress_step(progress, 5, total, "verifying onnxruntime against PyTorch (N=%s, sizes %s)" % (
                    ",".join(map(str, config.verify_batches)), ",".join(map(str, config.search_sizes)))):
                parity = verify_parity(model, tmp_t, tmp_s, config)
            progress(f"      max abs difference {parity['max_abs']:.3g} (tolerance {config.tolerance:g}, "
                     f"{parity['units']})")
            if not parity["passed"]:
                worst = ", ".join(
                    f"N={c['batch']} S={c['search_size']}: features {c['template_features_max_abs']:.3g}, "
                    f"cls {c['cls_max_abs']:.3g}, reg {c['reg_max_abs']:.3g}" for c in parity["cases"]
                )
                raise ExportError(
                    f"onnxruntime disagrees with PyTorch by {parity['max_abs']:.3g} > {config.tolerance:g} "
                    f"({parity['units']}; {worst})"
                )
        with progress_step(progress, total, total, f"writing {out_dir / MANIFEST_NAME}"):
            t_path, s_path = out_dir / TEMPLATE_FILE, out_dir / SEARCH_FILE
            os.replace(tmp_t, t_path)
            os.replace(tmp_s, s_path)
            manifest = build_manifest(config, export_id, t_path, s_path, parity)
            write_manifest(out_dir, manifest)
    finally:
        for p in (tmp_t, tmp_s):
            p.unlink(missing_ok=True)
    remove_stale_files(out_dir, previous, {TEMPLATE_FILE, SEARCH_FILE}, progress)
    return manifest
