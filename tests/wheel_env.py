"""The built wheel installed into a new virtual environment, once per run, and the reference export it makes.

What a new user does: build the wheel, ``pip install`` it (the runtime only,
then the ``export`` extra) and run the commands from some other folder.
``tests/test_wheel.py`` checks each step; the environment is made here, once
per run for all xdist workers (tests/once.py), because the installed
``ettrack-export`` is also what exports ``../shared``'s reference checkpoint
for the run's ``ref_export`` (tests/conftest.py): one torch.onnx trace (60-70 s
of CPU) serves both, where the run used to trace the demo weights a second time
in the new environment and the reference checkpoint on its own.

Kept cheap: the wheel is built once and installed once, into one environment
that gets the ``export`` extra on top of the base install, and pip does not
byte-compile what it installs (``--no-compile``: Python compiles the few modules
a command imports when it imports them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from . import once

REPO = Path(__file__).resolve().parents[1]
# Every install: quiet, no byte-compiling of the installed files (torch alone is ~15,000 of them).
PIP_FLAGS = ("--quiet", "--no-compile")
#: Frames of the installed bundled clip the installed ``ettrack-export --int8`` calibrates on (keeps it short).
CALIBRATION_FRAMES = 12
#: What the installed exporter's run of the reference export left: its command, folder and output (run_root).
REF_RECORD = "ref_export.wheel.json"


def env_of(venv: Path) -> dict[str, str]:
    """The new environment alone: its bin first on PATH, nothing of the checkout's environment or user site.

    Python writes its bytecode caches there as a user's Python does (PYTHONDONTWRITEBYTECODE, which some CI
    machines set, is not passed on): with ``--no-compile`` installs, each command would otherwise compile every
    module it imports again (torch, onnx and onnxruntime: ~4.5 s of CPU per command on the 2-core AMD EPYC).
    """
    env = {k: v for k, v in os.environ.items()
           if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "PYTHONDONTWRITEBYTECODE")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", PYTHONNOUSERSITE="1", VIRTUAL_ENV=str(venv))
    return env


def run(args: list[str | Path], cwd: Path, timeout: float, env: dict[str, str] | None = None,
        log: dict[str, float] | None = None) -> subprocess.CompletedProcess:
    """Run a command to completion within ``timeout`` seconds; a non-zero exit fails with its output."""
    t0 = time.perf_counter()
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if log is not None:
        log[f"{len(log) + 1}. " + " ".join(Path(str(a)).name for a in args[:5])] = time.perf_counter() - t0
    assert proc.returncode == 0, f"{args} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n" \
                                 f"stderr:\n{proc.stderr[-3000:]}"
    return proc


def installed(venv: Path, cwd: Path, code: str) -> str:
    """What ``code`` prints, run by the new environment's Python."""
    return run([venv / "bin" / "python", "-c", code], cwd, 60, env_of(venv)).stdout.strip()


#: What the base install can import, printed as JSON by its own Python.
FOUND = ("import importlib.util, json, ettrack.runtime\nfrom ettrack.runtime.data import BUNDLED_CLIP\n"
         "print(json.dumps({'runtime': ettrack.runtime.__file__, 'clip': str(BUNDLED_CLIP), **{m: "
         "importlib.util.find_spec(m) is not None for m in ('torch', 'onnx', 'onnxscript')}}))")


def wheel_env(config: pytest.Config, demo_export: Path) -> dict:
    """The run's wheel and environment, made by the first caller (tests/once.py); a record of what was made.

    Steps, each a failure of the run's wheel tests if it fails: ``pip wheel``
    (the checkout's setuptools, no build isolation), a new venv, the base
    install, what it imports (``found.json``), ``ettrack-track`` on
    ``demo_export`` from the base install (``base_boxes.txt``: the base install
    is gone once the extra is added), then the ``export`` extra on top (torch
    pinned to the CPU build by constraints.txt). Every command runs from
    ``elsewhere``, a folder with no checkout around it.
    """
    def build(folder: Path) -> None:
        log: dict[str, float] = {}
        wheel_dir, venv, cwd = folder / "wheel", folder / "venv", folder / "elsewhere"
        for d in (wheel_dir, cwd):
            d.mkdir(parents=True)
        assert REPO not in cwd.parents
        # --no-build-isolation: the checkout's setuptools (>= 68, as pyproject.toml's build-system asks) builds it,
        # instead of a throw-away build environment installed for this one build; the wheel is the same backend's.
        run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet", "-w", wheel_dir,
             REPO], cwd, 300, log=log)
        (whl,) = wheel_dir.glob("ettrack-*.whl")
        run([sys.executable, "-m", "venv", venv], cwd, 180, log=log)
        env = env_of(venv)
        run([venv / "bin" / "python", "-m", "pip", "install", *PIP_FLAGS, whl], cwd, 400, env, log)
        found = json.loads(installed(venv, cwd, FOUND))
        (folder / "found.json").write_text(json.dumps(found))
        boxes = folder / "base_boxes.txt"
        run([venv / "bin" / "ettrack-track", "--onnx", demo_export, found["clip"], "--max-frames", "10",
             "--output", boxes, "--no-progress"], cwd, 180, env, log)
        run([venv / "bin" / "python", "-m", "pip", "install", *PIP_FLAGS, "-c", REPO / "constraints.txt",
             f"{whl}[export]"], cwd, 600, env, log)
        (folder / "timings.json").write_text(json.dumps(log))

    folder = once.shared(config, "wheel_env", build)
    (whl,) = (folder / "wheel").glob("ettrack-*.whl")
    return {"wheel": whl, "venv": folder / "venv", "elsewhere": folder / "elsewhere",
            "found": json.loads((folder / "found.json").read_text()),
            "base_boxes": (folder / "base_boxes.txt").read_text().splitlines(),
            "timings": json.loads((folder / "timings.json").read_text())}


def export_reference(config: pytest.Config, demo_export: Path, checkpoint: Path, out: Path) -> None:
    """``ettrack-export CHECKPOINT OUT --int8`` by the installed wheel, from outside the checkout: the run's ref_export.

    No ``--calibration``: the int8 variant is calibrated on the installed
    bundled clip (:data:`CALIBRATION_FRAMES` frames), as a user's would be.
    The command, its folder and its output are recorded beside the export
    (:data:`REF_RECORD`) for tests/test_wheel.py's checks.
    """
    made = wheel_env(config, demo_export)
    venv, cwd = made["venv"], made["elsewhere"]
    argv = [venv / "bin" / "ettrack-export", checkpoint, out, "--int8", "--calibration-frames", str(CALIBRATION_FRAMES)]
    t0 = time.perf_counter()
    done = run(argv, cwd, 900, env_of(venv))
    record = {"argv": [str(a) for a in argv], "cwd": str(cwd), "seconds": time.perf_counter() - t0,
              "stdout": done.stdout[-3000:], "stderr": done.stderr[-3000:]}
    (once.run_root(config) / REF_RECORD).write_text(json.dumps(record))
