"""The install lines the README gives resolve what it says: torch's CPU build with the export extra, no torch at all
without it, and ``make demo`` installs only what the demo runs.

pip resolves for real (``--dry-run --ignore-installed --report``: what a new
environment would get, nothing installed), against the indexes pip is
configured with, as a user's ``pip install`` would.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

from .conftest import REPO

pytestmark = pytest.mark.slow

CUDA_PREFIXES = ("nvidia-", "cuda-", "triton")


def resolve(*args: str) -> dict[str, str]:
    """``pip install --dry-run ARGS`` from the checkout: {package: version} it would install in a new environment."""
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet",
                           "--report", "-", *args], cwd=REPO, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0 and "No matching distribution" in proc.stderr:
        pytest.skip(f"pip cannot reach a package it needs here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    return {i["metadata"]["name"].lower(): i["metadata"]["version"] for i in report["install"]}


def test_readme_export_line_gets_the_cpu_torch():
    """``pip install -c constraints.txt '.[export]'``: torch's CPU build and not one CUDA wheel (without the
    constraint pip picks the default Linux wheel, torch with ~18 nvidia/cuda wheels, about 3 GB)."""
    got = resolve("-c", "constraints.txt", ".[export]")
    assert {"torch", "onnx", "onnxscript", "onnxruntime", "ettrack"} <= set(got)
    cuda = sorted(n for n in got if n.startswith(CUDA_PREFIXES))
    assert cuda == [], f"CUDA wheels in the export install: {cuda}"
    if sys.platform == "linux" and platform.machine() == "x86_64":
        assert got["torch"].endswith("+cpu"), got["torch"]


def test_readme_base_line_is_the_runtime_only():
    """``pip install -c constraints.txt .``: onnxruntime, numpy, OpenCV, click, tqdm (and theirs); no torch, no onnx."""
    got = resolve("-c", "constraints.txt", ".")
    assert {"onnxruntime", "numpy", "opencv-python-headless", "click", "tqdm", "ettrack"} <= set(got)
    assert not {"torch", "onnx", "onnxscript"} & set(got)


def test_make_demo_installs_only_the_export_extra(tmp_path):
    """``make demo`` on a new machine: one pip line, the export extra with the constraint, none of the test extras."""
    proc = subprocess.run(["make", "-n", "-B", "demo", f"VENV={tmp_path / 'venv'}"], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    if proc.returncode != 0 and "not found" in proc.stderr:
        pytest.skip("make is not installed")
    assert proc.returncode == 0, proc.stderr
    pip_lines = [line for line in proc.stdout.splitlines() if "pip install" in line]
    assert len(pip_lines) == 1, pip_lines
    assert "-c constraints.txt" in pip_lines[0] and "'.[export]'" in pip_lines[0], pip_lines[0]
