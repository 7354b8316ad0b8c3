"""The demo path: untrained checkpoint -> export -> track the bundled clip, every box finite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import REPO

pytest.importorskip("torch")


@pytest.mark.slow
def test_demo_pipeline_on_bundled_clip(tmp_path: Path):
    ckpt = tmp_path / "untrained.pth"
    subprocess.run([sys.executable, str(REPO / "scripts" / "make_random_checkpoint.py"), str(ckpt)], check=True)
    bindir = Path(sys.executable).parent
    subprocess.run([str(bindir / "ettrack-export"), str(ckpt), str(tmp_path / "onnx")], check=True,
                   capture_output=True)
    out = subprocess.run(
        [str(bindir / "ettrack-track"), "--onnx", str(tmp_path / "onnx"), str(REPO / "demo" / "orbit"),
         "--output", str(tmp_path / "boxes.txt"), "--json", str(tmp_path / "t.jsonl"),
         "--output-video", str(tmp_path / "a.mp4"), "--no-progress"],
        capture_output=True, text=True,
    )
    assert out.returncode == 0, out.stderr
    lines = (tmp_path / "boxes.txt").read_text().splitlines()
    assert len(lines) == 60
    assert all("nan" not in line.lower() for line in lines)
    records = [json.loads(r) for r in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert all(all(v is not None for v in r["boxes"][0]) for r in records)
    assert (tmp_path / "a.mp4").stat().st_size > 0
