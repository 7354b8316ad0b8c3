"""The built wheel, installed into a new virtual environment, works from a folder outside the checkout.

What a new user does: build the wheel, ``pip install`` it (the runtime only,
then the ``export`` extra) and run every command from some other folder, so
any default that resolves against the working directory, ``../shared`` or
the checkout shows up here as a failure. The environment is made once per run
(tests/wheel_env.py); the export the base install tracks is the session's
``demo_export`` (made with the repository's own environment).

The installed ``ettrack-export --int8`` traces once: where ../shared has the
reference checkpoint, that run is the session's ``ref_export`` (tests/conftest.py:
one trace serves both), and the default checkpoint (the installed demo weights)
is checked by the notice the command prints before it traces; without
../shared it exports the demo weights here, as a user without a checkpoint
does.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from . import once
from .bounds import FP32_BOUND
from .conftest import REF_CKPT, REPO, export_copy
from .wheel_env import CALIBRATION_FRAMES, REF_RECORD, env_of, installed, run, wheel_env

pytestmark = pytest.mark.slow

PACKAGE_DATA = ("ettrack/runtime/data/orbit/groundtruth_rect.txt", "ettrack/runtime/data/orbit/img/0001.jpg",
                "ettrack/model/weights/ettrack_demo.pth")


@pytest.fixture(scope="module")
def made(request: pytest.FixtureRequest, demo_export: Path) -> dict:
    """The run's wheel and environment (tests/wheel_env.py); its commands' seconds printed at the end (``-s``)."""
    record = wheel_env(request.config, demo_export)
    yield record
    print("\n".join(f"  {v:6.1f} s  {k}" for k, v in record["timings"].items()))


@pytest.fixture(scope="module")
def outside(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The working folder of this file's commands: a temporary folder, no checkout around it."""
    cwd = tmp_path_factory.mktemp("elsewhere")
    assert REPO not in cwd.parents
    return cwd


def test_wheel_holds_the_package_data(made):
    names = set(zipfile.ZipFile(made["wheel"]).namelist())
    assert set(PACKAGE_DATA) <= names
    assert not any(n.startswith(("tests/", "demo/", "scripts/")) for n in names)


def test_base_install_tracks_without_torch(made):
    """The runtime alone: imported from the new environment (not the checkout), no torch or onnx, tracking."""
    venv, found = made["venv"], made["found"]
    assert Path(found["runtime"]).is_relative_to(venv) and Path(found["clip"]).is_relative_to(venv)
    assert not found["torch"] and not found["onnx"] and not found["onnxscript"]
    assert len(made["base_boxes"]) == 10


def test_export_extra_every_command_from_outside(made, outside, request):
    """ettrack-export --int8 (calibrated on the bundled clip by default), -track, -bench --quick, -eval."""
    from ettrack.common.util import sha256_file
    from ettrack.model import DEMO_WEIGHTS

    venv = made["venv"]
    env = env_of(venv)
    bin_ = venv / "bin"
    clip = Path(installed(venv, outside, "from ettrack.runtime.data import BUNDLED_CLIP; print(BUNDLED_CLIP)"))
    assert clip.is_relative_to(venv)
    weights = Path(installed(venv, outside, "from ettrack.model import DEMO_WEIGHTS; print(DEMO_WEIGHTS)"))
    assert weights.is_relative_to(venv) and sha256_file(weights) == sha256_file(DEMO_WEIGHTS)  # the shipped file

    # No --calibration: the installed bundled clip (12 frames keep it short). One trace of the graphs; the fp32
    # parity check runs in the new environment, then the int8 variant is added.
    if REF_CKPT.is_file():
        # The run's ref_export is this command's (tests/wheel_env.py): the installed ettrack-export, run from a
        # folder outside the checkout on ../shared's reference checkpoint.
        failed = once.run_root(request.config) / "ref_export.wheel-failed"
        shared = request.getfixturevalue("ref_export")
        assert not failed.exists(), f"the installed ettrack-export could not make ref_export: {failed.read_text()}"
        record = json.loads((once.run_root(request.config) / REF_RECORD).read_text())
        assert record["argv"][:2] == [str(bin_ / "ettrack-export"), str(REF_CKPT)] and "--int8" in record["argv"]
        assert REPO not in Path(record["cwd"]).parents
        want_checkpoint = REF_CKPT.name
        # No checkpoint: the installed demo weights, named before any work (a missing clip then stops the command
        # in a second, before the trace; the default checkpoint's export is test_demo.py's, in this environment).
        nothing = outside / "no-checkpoint"
        r = subprocess.run([str(bin_ / "ettrack-export"), str(nothing), "--int8", "--calibration",
                            str(outside / "no-such-clip")], cwd=outside, env=env, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2, r.stderr
        assert f"no checkpoint given: exporting the demo weights ({weights})" in r.stderr
        assert "calibration source not found" in r.stderr and not nothing.exists()
        out = export_copy(shared, outside / "onnx")  # the commands below get a copy of their own, as before
    else:
        # No checkpoint: the installed demo weights.
        out = outside / "onnx"
        done = run([bin_ / "ettrack-export", out, "--int8", "--calibration-frames", str(CALIBRATION_FRAMES)],
                   outside, 900, env, made["timings"])
        assert f"no checkpoint given: exporting the demo weights ({weights})" in done.stderr
        want_checkpoint = "ettrack_demo.pth"
    manifest = json.loads((out / "manifest.json").read_text())
    assert (out / "template.onnx").is_file() and (out / "search.onnx").is_file()
    assert manifest["parity"]["passed"] and manifest["parity"]["max_abs"] <= FP32_BOUND
    assert manifest["checkpoint"]["file"] == want_checkpoint
    assert "int8" in manifest["variants"]
    assert (out / manifest["variants"]["int8"]["search"]["file"]).is_file()
    sources = manifest["variants"]["int8"]["calibration"]["sources"]
    assert [s["source"] for s in sources] == [str(clip)] and sources[0]["frames"] == CALIBRATION_FRAMES  # installed

    run([bin_ / "ettrack-track", "--onnx", out, clip, "--precision", "int8", "--max-frames", "10",
          "--output", outside / "boxes.txt", "--json", outside / "track.jsonl", "--no-progress"],
         outside, 180, env, made["timings"])
    assert len((outside / "boxes.txt").read_text().splitlines()) == 10
    assert len((outside / "track.jsonl").read_text().splitlines()) == 10

    run([bin_ / "ettrack-bench", "--onnx", out, "--quick", "--json", outside / "bench.json",
          "--markdown", outside / "bench.md"], outside, 400, env, made["timings"])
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
    run([bin_ / "ettrack-eval", "--onnx", out, "--dataset", seq.parent, "--format", "otb", "--results", results,
          "--no-progress"], outside, 300, env, made["timings"])
    assert (results / "summary.md").is_file() and (results / "summary.json").is_file()
    assert len((results / "ettrack" / "orbit8.txt").read_text().splitlines()) == 8
