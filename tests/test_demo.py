"""The demo path of `make demo`: the shipped demo weights -> export (the default) -> track the bundled clip.

The weights are trained (``make train-demo``), so this test asserts tracking,
not only a working pipeline: the boxes follow the object of demo/orbit, a clip
the training never saw, against its ground truth.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .bounds import DEMO_LAST_IOU, DEMO_MEAN_IOU, DEMO_MIN_IOU, FP32_BOUND
from .conftest import REPO, reuse_graphs

pytest.importorskip("torch")

from ettrack.eval.metrics import iou
from ettrack.model import DEMO_NOTE, DEMO_WEIGHTS

ORBIT = REPO / "runtime" / "data" / "orbit"


def test_demo_weights_are_shipped_compactly():
    assert DEMO_WEIGHTS.is_file(), f"{DEMO_WEIGHTS} is missing: the demo has no weights"
    assert DEMO_WEIGHTS.stat().st_size <= 20 * 2**20
    figures = json.loads(DEMO_WEIGHTS.with_suffix(".json").read_text())
    assert figures["bytes"] == DEMO_WEIGHTS.stat().st_size  # the record is of this file


@pytest.mark.slow
def test_demo_exports_the_demo_weights_and_tracks_the_bundled_clip(tmp_path: Path, demo_export: Path, monkeypatch):
    """``make demo``'s two commands: ``ettrack-export OUT`` (no checkpoint: the demo weights), ``ettrack-track``.

    The export is the CLI's own run with its default checkpoint; the graphs it would trace are the session's
    ``demo_export`` (the same weights through the same ``run_export``, traced once per run); the rest of the export
    runs for real, parity check included. ettrack-track runs as the installed console script, as in ``make demo``.
    """
    from click.testing import CliRunner

    from ettrack.export.cli import main as export_main

    reuse_graphs(monkeypatch, demo_export)
    exp = CliRunner().invoke(export_main, [str(tmp_path / "onnx")])  # verified, as make demo's export is
    assert exp.exit_code == 0, exp.output
    assert "no checkpoint given: exporting the demo weights" in exp.stderr
    assert f"note: {DEMO_NOTE}" in exp.stdout
    manifest = json.loads((tmp_path / "onnx" / "manifest.json").read_text())
    assert manifest["checkpoint"]["note"] == DEMO_NOTE and manifest["checkpoint"]["file"] == DEMO_WEIGHTS.name
    assert manifest["parity"]["passed"] and manifest["parity"]["max_abs"] <= FP32_BOUND

    bindir = Path(sys.executable).parent
    out = subprocess.run(
        [str(bindir / "ettrack-track"), "--onnx", str(tmp_path / "onnx"), str(ORBIT),
         "--output", str(tmp_path / "boxes.txt"), "--json", str(tmp_path / "t.jsonl"),
         "--output-video", str(tmp_path / "a.mp4"), "--no-progress"],
        capture_output=True, text=True,
    )
    assert out.returncode == 0, out.stderr
    assert "demo weights, trained on synthetic data" in out.stderr  # never passes for the authors' weights
    boxes = np.loadtxt(tmp_path / "boxes.txt", delimiter=",")
    gt = np.loadtxt(ORBIT / "groundtruth_rect.txt", delimiter=",")
    assert boxes.shape == gt.shape == (60, 4)
    overlap = iou(boxes, gt)
    assert overlap.mean() >= DEMO_MEAN_IOU, overlap.round(2)
    assert overlap.min() >= DEMO_MIN_IOU, overlap.round(2)  # on the object in every frame
    assert overlap[-1] >= DEMO_LAST_IOU, overlap.round(2)  # still on the object at the end of the orbit
    records = [json.loads(r) for r in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert len(records) == 60
    assert (tmp_path / "a.mp4").stat().st_size > 0
