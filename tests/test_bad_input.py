"""Bad input to the commands: exit 2 and one line saying what is wrong, never a traceback (and the fixes around it).

Each case runs the real command: the installed console script in a
subprocess where the process as a whole matters (native libraries writing to
fd 2, an extra made unimportable, ``--version``), click's CliRunner on the
same ``main`` where in-process is equivalent and a fixture must be patched in
(the re-export reuses the session's traced graphs).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from .conftest import export_copy, reuse_graphs

COMMANDS = ("ettrack-track", "ettrack-export", "ettrack-eval", "ettrack-vot", "ettrack-bench")
CLIP_BOX = "228,102,44,36"  # the bundled clip's first ground-truth box


def script(name: str) -> str:
    path = Path(sys.executable).with_name(name)
    if not path.is_file():
        pytest.skip(f"{name} is not installed in this environment (pip install -e .)")
    return str(path)


def run(name: str, *args: object, env: dict[str, str] | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([script(name), *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env)


def one_error_line(prog: str, stderr: str, stdout: str = "") -> str:
    """The one ``PROG: error: ...`` line that stderr holds (nothing else), with no traceback anywhere."""
    assert "Traceback" not in stderr + stdout, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line, got {len(lines)}:\n{stderr}"
    assert lines[0].startswith(f"{prog}: error: "), lines[0]
    return lines[0]


def assert_cli_error(result: Result, prog: str, *needles: str) -> str:
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 2, result.output
    line = one_error_line(prog, result.stderr, result.stdout)
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    return line


# ----------------------------------------------------------------------------- --version


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_has_version(name):
    proc = run(name, "--version", timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"{name}, ettrack {version('ettrack')}"


# ----------------------------------------------------------------------------- checkpoints that are not


def _text(p: Path) -> None:
    p.write_text("model weights: see the README\n")


def _random(p: Path) -> None:
    p.write_bytes(os.urandom(4096))


def _truncated(p: Path) -> None:
    from ettrack.model import DEMO_WEIGHTS

    with open(DEMO_WEIGHTS, "rb") as f:
        p.write_bytes(f.read(1 << 20))  # a real checkpoint cut at 1 MiB: the zip's directory is gone


def _folder(p: Path) -> None:
    p.mkdir()


def _empty(p: Path) -> None:
    p.write_bytes(b"")


def _foreign_pickle(p: Path) -> None:
    import pickle

    p.write_bytes(pickle.dumps({"weights": {1, 2}}, protocol=4))  # a set: not something weights_only loads


def _not_a_state_dict(p: Path) -> None:
    import torch

    torch.save([1, 2, 3], p)


def _other_architecture(p: Path) -> None:
    import torch

    torch.save({"state_dict": {"fc.weight": torch.zeros(2, 2)}}, p)


CHECKPOINTS = {
    "text": (_text, "is not a PyTorch checkpoint (a text file"),
    "random-bytes": (_random, "is not a PyTorch checkpoint"),
    "truncated": (_truncated, "corrupt or truncated"),
    "folder": (_folder, "is a folder, not a .pth file"),
    "empty": (_empty, "checkpoint is empty"),
    "foreign-pickle": (_foreign_pickle, "holds Python objects other than tensors"),
    "not-a-state-dict": (_not_a_state_dict, "holds no state dict"),
    "other-architecture": (_other_architecture, "does not match the E.T.Track architecture"),
}


@pytest.mark.parametrize("case", ["text", "truncated"])
def test_bad_checkpoint_real_process(case, tmp_path):
    """A text file as .pth was ``KeyError: 101`` and exit 1; now one line, exit 2, and no output folder made."""
    pytest.importorskip("torch")
    make, needle = CHECKPOINTS[case]
    ckpt = tmp_path / "model.pth"
    make(ckpt)
    proc = run("ettrack-export", ckpt, tmp_path / "out", "--no-verify")
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.strip().splitlines() if not line.startswith("[1/5] loading checkpoint")]
    line = one_error_line("ettrack-export", "\n".join(lines), proc.stdout)
    assert needle in line and str(ckpt) in line
    assert proc.stdout == "" and not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", sorted(CHECKPOINTS))
def test_bad_checkpoint(case, tmp_path):
    pytest.importorskip("torch")
    from ettrack.export.cli import main

    make, needle = CHECKPOINTS[case]
    ckpt = tmp_path / "model.pth"
    make(ckpt)
    result = CliRunner().invoke(main, [str(ckpt), str(tmp_path / "out"), "--no-verify"])
    err = "\n".join(line for line in result.stderr.splitlines() if not line.startswith("[1/5]"))
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert err.count("\n") == 0 and err.startswith("ettrack-export: error: ") and needle in err, err
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- ettrack-export without its extra

BLOCK_EXPORT_EXTRA = r"""
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):
    # what Python raises for a package that is not installed
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "onnx", "onnxscript"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, Block())
from ettrack.export.cli import main

sys.argv[0] = "ettrack-export"
main()
"""


def test_export_on_a_base_install_names_the_extra(tmp_path):
    """torch and onnx unimportable, as on ``pip install ettrack``: exit 2, the extra named; --help still works."""
    proc = subprocess.run([sys.executable, "-c", BLOCK_EXPORT_EXTRA, str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    line = one_error_line("ettrack-export", proc.stderr, proc.stdout)
    assert "needs torch" in line and "pip install 'ettrack[export]'" in line
    assert not (tmp_path / "out").exists()
    helped = subprocess.run([sys.executable, "-c", BLOCK_EXPORT_EXTRA, "--help"], capture_output=True, text=True,
                            timeout=60)
    assert helped.returncode == 0 and "OUT_DIR" in helped.stdout, helped.stderr


# ----------------------------------------------------------------------------- output folders


@pytest.mark.parametrize("option", ["--output", "--json", "--output-video"])
def test_track_output_into_a_missing_folder_is_refused(option, bundled_clip, tmp_path):
    """No folder is made for a mistyped path: exit 2 before the export is even opened (it does not exist here)."""
    target = tmp_path / "new" / "dir" / ("b.mp4" if option == "--output-video" else "b.txt")
    proc = run("ettrack-track", "--no-progress", "--onnx", tmp_path / "no_export", bundled_clip, option, target)
    assert proc.returncode == 2, proc.stderr
    line = one_error_line("ettrack-track", proc.stderr, proc.stdout)
    assert f"cannot write {option} {target}" in line and f"folder {target.parent} does not exist" in line
    assert "--mkdirs" in line
    assert proc.stdout == "" and not (tmp_path / "new").exists()


def test_track_output_under_a_file_is_refused(bundled_clip, tmp_path):
    (tmp_path / "f").write_text("x")
    target = tmp_path / "f" / "sub" / "b.txt"
    result = CliRunner().invoke(_track_main(), ["--no-progress", "--onnx", str(tmp_path / "none"), str(bundled_clip),
                                                "--json", str(target), "--mkdirs"])
    assert_cli_error(result, "ettrack-track", f"{tmp_path / 'f'} is a file, not a folder")


def _track_main():
    from ettrack.runtime.cli import main

    return main


def test_track_mkdirs_creates_the_folders(demo_export, bundled_clip, tmp_path):
    outs = {"--output": tmp_path / "a" / "b.txt", "--json": tmp_path / "c" / "d" / "t.jsonl",
            "--output-video": tmp_path / "e" / "v.avi"}
    args = [a for k, v in outs.items() for a in (k, str(v))]
    result = CliRunner().invoke(_track_main(), ["--no-progress", "--onnx", str(demo_export), str(bundled_clip),
                                                "--max-frames", "3", "--mkdirs", *args])
    assert result.exit_code == 0, result.output
    assert len(outs["--output"].read_text().splitlines()) == 3
    assert len(outs["--json"].read_text().splitlines()) == 3
    assert outs["--output-video"].stat().st_size > 0


def test_bench_output_into_a_missing_folder_is_refused_before_measuring(tmp_path):
    """ettrack-bench's --json/--markdown: refused at once (the export is not even looked at), not after minutes."""
    target = tmp_path / "results" / "latest.json"
    proc = run("ettrack-bench", "--onnx", tmp_path / "no_export", "--quick", "--json", target)
    assert proc.returncode == 2, proc.stderr
    line = one_error_line("ettrack-bench", proc.stderr, proc.stdout)
    assert f"cannot write --json {target}" in line and "--mkdirs" in line
    assert not (tmp_path / "results").exists()


def test_eval_results_into_a_missing_folder_is_refused_before_any_work(bundled_clip, tmp_path):
    """ettrack-eval's --results follows the same rule: a missing parent is one line naming --results and --mkdirs,
    before the export is opened (it does not exist here) or anything is tracked; nothing is created."""
    target = tmp_path / "runs" / "today" / "RESULTS"
    proc = run("ettrack-eval", "--no-progress", "--onnx", tmp_path / "no_export", "--dataset", bundled_clip,
               "--format", "otb", "--results", target)
    assert proc.returncode == 2, proc.stderr
    line = one_error_line("ettrack-eval", proc.stderr, proc.stdout)
    assert f"cannot write --results {target}: folder {target.parent} does not exist" in line and "--mkdirs" in line
    assert proc.stdout == "" and not (tmp_path / "runs").exists()


# ----------------------------------------------------------------------------- re-export into an old folder


def _reexport(monkeypatch, src: Path, out: Path) -> Result:
    """``ettrack-export DEMO out --no-verify`` with the session's traced graphs (the tracing is not what is tested)."""
    from ettrack.export.cli import main
    from ettrack.model import DEMO_WEIGHTS

    reuse_graphs(monkeypatch, src)
    return CliRunner().invoke(main, [str(DEMO_WEIGHTS), str(out), "--no-verify"])


def test_reexport_removes_the_old_int8_variant(demo_int8_export, demo_export, tmp_path, monkeypatch):
    """Without --int8 into an export that had it: the old variant's files go (said), nothing else of the folder."""
    out = export_copy(demo_int8_export, tmp_path / "exp")
    old = json.loads((out / "manifest.json").read_text())
    int8_files = sorted({old["variants"]["int8"][r]["file"] for r in ("template", "search")} - {"template.onnx"})
    assert "search.int8.onnx" in int8_files
    (out / "notes.txt").write_text("the user's own file")
    os.link(out / "manifest.json", tmp_path / "old-manifest.json")  # an in-place write would change this one too
    result = _reexport(monkeypatch, demo_export, out)
    assert result.exit_code == 0, result.output
    assert f"removed the previous export's int8 variant: {int8_files[0]} (" in result.stderr
    assert all(not (out / f).exists() for f in int8_files)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "notes.txt", "search.onnx", "template.onnx"]
    new = json.loads((out / "manifest.json").read_text())
    assert "variants" not in new and new["export_id"] != old["export_id"]
    assert json.loads((tmp_path / "old-manifest.json").read_text()) == old  # replaced by a rename: atomic
    from ettrack.common.errors import ModelFileError
    from ettrack.runtime.manifest import load_manifest

    with pytest.raises(ModelFileError, match="no 'int8' graphs"):
        load_manifest(out).graphs_for("int8")


def test_reexport_leaves_a_file_the_old_manifest_did_not_write(demo_int8_export, demo_export, tmp_path,
                                                               monkeypatch):
    """A file under the old variant's name whose contents are not the recorded ones is not ettrack's to remove."""
    out = export_copy(demo_int8_export, tmp_path / "exp")
    user = out / "search.int8.onnx"
    user.unlink()  # a hard link to the session's export: replace it, never write through it
    user.write_bytes(b"someone else's file")
    result = _reexport(monkeypatch, demo_export, out)
    assert result.exit_code == 0, result.output
    assert "left search.int8.onnx: the old manifest named it, but the file has changed since" in result.stderr
    assert user.read_bytes() == b"someone else's file"


def test_export_over_an_unreadable_old_manifest_removes_nothing(demo_export, tmp_path, monkeypatch):
    out = export_copy(demo_export, tmp_path / "exp")
    (out / "manifest.json").write_text("{ not json")
    shutil.copy(out / "search.onnx", out / "search.int8.onnx")
    result = _reexport(monkeypatch, demo_export, out)
    assert result.exit_code == 0, result.output
    assert (out / "search.int8.onnx").exists() and "removed" not in result.stderr
