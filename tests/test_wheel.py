"""The built wheel, installed into a new virtual environment, works from a folder outside the checkout.

What a new user does: build the wheel, ``pip install`` it (the runtime only,
then the ``export`` extra) and run every command from some other folder, so
any default that resolves against the working directory, ``../shared`` or
the checkout shows up here as a failure. The export the base install tracks
is the session's ``demo_export`` (made with the repository's own environment).

Kept cheap (it is the suite's longest test): the wheel is built once and
installed once, into one environment that gets the ``export`` extra on top of
the base install; pip does not byte-compile what it installs (``--no-compile``:
Python compiles the few modules a command imports when it imports them); and
the installed ``ettrack-export`` traces the graphs once, with ``--int8`` (the
fp32 export, its parity check and the int8 variant in one run, as a user makes
an int8 export), not once per precision.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from .bounds import FP32_BOUND
from .conftest import REPO

pytestmark = pytest.mark.slow
# Every install: quiet, no byte-compiling of the installed files (torch alone is ~15,000 of them).
PIP_FLAGS = ("--quiet", "--no-compile")

PACKAGE_DATA = ("ettrack/runtime/data/orbit/groundtruth_rect.txt", "ettrack/runtime/data/orbit/img/0001.jpg",
                "ettrack/model/weights/ettrack_demo.pth")


def _env(venv: Path) -> dict[str, str]:
    """The new environment alone: its bin first on PATH, nothing of the checkout's environment or user site."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", PYTHONNOUSERSITE="1", VIRTUAL_ENV=str(venv))
    return env


def _run(args: list[str | Path], cwd: Path, timeout: float, env: dict[str, str] | None = None,
         log: dict[str, float] | None = None) -> subprocess.CompletedProcess:
    """Run a command to completion within ``timeout`` seconds; a non-zero exit fails with its output."""
    t0 = time.perf_counter()
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if log is not None:
        log[f"{len(log) + 1}. " + " ".join(Path(str(a)).name for a in args[:5])] = time.perf_counter() - t0
    assert proc.returncode == 0, f"{args} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n" \
                                 f"stderr:\n{proc.stderr[-3000:]}"
    return proc


def _installed(venv: Path, cwd: Path, code: str) -> str:
    return _run([venv / "bin" / "python", "-c", code], cwd, 60, _env(venv)).stdout.strip()


@pytest.fixture(scope="module")
def timings() -> dict[str, float]:
    """Seconds per command, printed at the end (``pytest -s``) to keep the test's duration in view."""
    log: dict[str, float] = {}
    yield log
    print("\n".join(f"  {v:6.1f} s  {k}" for k, v in log.items()))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory, timings) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # --no-build-isolation: the checkout's setuptools (>= 68, as pyproject.toml's build-system asks) builds it, instead of
    # a throw-away build environment installed for this one build; the wheel is the same backend's.
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet", "-w", out, REPO], out,
         300, log=timings)
    (whl,) = out.glob("ettrack-*.whl")
    return whl


@pytest.fixture(scope="module")
def outside(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The working folder of every command: a temporary folder, no checkout around it."""
    cwd = tmp_path_factory.mktemp("elsewhere")
    assert REPO not in cwd.parents
    return cwd


@pytest.fixture(scope="module")
def base_venv(wheel: Path, outside: Path, demo_export: Path, timings) -> dict:
    """A new environment with the base install, what it can import, and ``ettrack-track`` run in it."""
    venv = outside.parent / "venv"
    _run([sys.executable, "-m", "venv", venv], outside, 180, log=timings)
    _run([venv / "bin" / "python", "-m", "pip", "install", *PIP_FLAGS, wheel], outside, 400, _env(venv), timings)
    found = json.loads(_installed(venv, outside, (
        "import importlib.util, json, ettrack.runtime\nfrom ettrack.runtime.data import BUNDLED_CLIP\n"
        "print(json.dumps({'runtime': ettrack.runtime.__file__, 'clip': str(BUNDLED_CLIP), **{m: "
        "importlib.util.find_spec(m) is not None for m in ('torch', 'onnx', 'onnxscript')}}))")))
    boxes = outside / "base_boxes.txt"
    _run([venv / "bin" / "ettrack-track", "--onnx", demo_export, found["clip"], "--max-frames", "10",
          "--output", boxes, "--no-progress"], outside, 180, _env(venv), timings)
    return {"venv": venv, "found": found, "boxes": boxes.read_text().splitlines()}


def test_wheel_holds_the_package_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert set(PACKAGE_DATA) <= names
    assert not any(n.startswith(("tests/", "demo/", "scripts/")) for n in names)


def test_base_install_tracks_without_torch(base_venv):
    """The runtime alone: imported from the new environment (not the checkout), no torch or onnx, tracking."""
    venv, found = base_venv["venv"], base_venv["found"]
    assert Path(found["runtime"]).is_relative_to(venv) and Path(found["clip"]).is_relative_to(venv)
    assert not found["torch"] and not found["onnx"] and not found["onnxscript"]
    assert len(base_venv["boxes"]) == 10


@pytest.fixture(scope="module")
def export_venv(base_venv: dict, wheel: Path, outside: Path, timings) -> Path:
    """The same environment with the ``export`` extra added (torch pinned to the CPU build on this disk)."""
    venv = base_venv["venv"]
    _run([venv / "bin" / "python", "-m", "pip", "install", *PIP_FLAGS, "-c", REPO / "constraints.txt",
          f"{wheel}[export]"], outside, 600, _env(venv), timings)
    return venv


def test_export_extra_every_command_from_outside(export_venv, outside, timings):
    """ettrack-export --int8 (calibrated on the bundled clip by default), -track, -bench --quick, -eval."""
    venv, env = export_venv, _env(export_venv)
    bin_ = venv / "bin"
    clip = Path(_installed(venv, outside, "from ettrack.runtime.data import BUNDLED_CLIP; print(BUNDLED_CLIP)"))
    assert clip.is_relative_to(venv)
    out = outside / "onnx"

    # No checkpoint: the installed demo weights; no --calibration: the installed bundled clip (12 frames keep it short).
    # One trace of the graphs; the fp32 parity check runs in the new environment, then the int8 variant is added.
    done = _run([bin_ / "ettrack-export", out, "--int8", "--calibration-frames", "12"], outside, 900, env, timings)
    assert "no checkpoint given: exporting the demo weights" in done.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert (out / "template.onnx").is_file() and (out / "search.onnx").is_file()
    assert manifest["parity"]["passed"] and manifest["parity"]["max_abs"] <= FP32_BOUND
    assert manifest["checkpoint"]["file"] == "ettrack_demo.pth"
    assert "int8" in manifest["variants"]
    assert (out / manifest["variants"]["int8"]["search"]["file"]).is_file()
    sources = manifest["variants"]["int8"]["calibration"]["sources"]
    assert [s["source"] for s in sources] == [str(clip)] and sources[0]["frames"] == 12  # the installed clip

    _run([bin_ / "ettrack-track", "--onnx", out, clip, "--precision", "int8", "--max-frames", "10",
          "--output", outside / "boxes.txt", "--json", outside / "track.jsonl", "--no-progress"],
         outside, 180, env, timings)
    assert len((outside / "boxes.txt").read_text().splitlines()) == 10
    assert len((outside / "track.jsonl").read_text().splitlines()) == 10

    _run([bin_ / "ettrack-bench", "--onnx", out, "--quick", "--json", outside / "bench.json",
          "--markdown", outside / "bench.md"], outside, 400, env, timings)
    bench = json.loads((outside / "bench.json").read_text())
    assert bench["clip"]["path"] == str(clip)
    assert {(r["variant"], r["threads"]) for r in bench["rows"]} == {
        (v, t) for v in ("onnx-fp32", "onnx-int8") for t in (1, 2)}
    assert "roofline" in bench and "| onnx-int8 | 2 |" in (outside / "bench.md").read_text()

    # A generated OTB-layout dataset: a few frames of the installed bundled clip
    seq = outside / "dataset" / "orbit8"
    (seq / "img").mkdir(parents=True)
    for f in sorted((clip / "img").glob("*.jpg"))[:8]:
        shutil.copy(f, seq / "img" / f.name)
    gt = (clip / "groundtruth_rect.txt").read_text().splitlines()[:8]
    (seq / "groundtruth_rect.txt").write_text("\n".join(gt) + "\n")
    results = outside / "eval"
    _run([bin_ / "ettrack-eval", "--onnx", out, "--dataset", seq.parent, "--format", "otb", "--results", results,
          "--no-progress"], outside, 300, env, timings)
    assert (results / "summary.md").is_file() and (results / "summary.json").is_file()
    assert len((results / "ettrack" / "orbit8.txt").read_text().splitlines()) == 8
