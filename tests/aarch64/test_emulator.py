"""A missing or broken emulator ends the aarch64 check with one clear sentence, in bounded time, never a hang.

Why: the check's first step is an emulator that CI installs; a wrong
ETTRACK_QEMU, a qemu that crashes or one that hangs must say so at once
rather than leave a run that ends at CI's 90-minute limit. The bad
emulators here are real executables (a missing path, a script that hangs, one
that exits with an error), run through the same code the check uses.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

if os.environ.get("ETTRACK_AARCH64") != "1":
    pytest.skip("the aarch64 check runs with ETTRACK_AARCH64=1 (bash scripts/aarch64/test.sh)",
                allow_module_level=True)

from ..raycluster import process_alive
from .emulator import QEMU_VAR, REPO, EmulatorError, emulator

#: The smoke run's deadline in these tests, and the most the error may take beyond it: killing and reaping the
#: process group is immediate, so 10 s covers a loaded machine's scheduling.
HANG_TIMEOUT_S = 3.0
KILL_SLACK_S = 10.0


def _script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)
    return path


def test_missing_emulator(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(QEMU_VAR, str(tmp_path / "no-such-qemu"))
    t0 = time.monotonic()
    with pytest.raises(EmulatorError, match=f"{QEMU_VAR}=.*no-such-qemu: no such file") as err:
        emulator()
    assert time.monotonic() - t0 < KILL_SLACK_S
    assert "\n" not in str(err.value)


def test_not_executable(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    plain = tmp_path / "qemu"
    plain.write_text("not a program\n")
    monkeypatch.setenv(QEMU_VAR, str(plain))
    with pytest.raises(EmulatorError, match="is not executable"):
        emulator()


def test_hanging_emulator_is_killed(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A qemu that never returns: the error comes after the deadline, and what it started is killed too."""
    pidfile = tmp_path / "child.pid"
    monkeypatch.setenv(QEMU_VAR, str(_script(tmp_path / "qemu", f"sleep 600 & echo $! > {pidfile}; wait")))
    t0 = time.monotonic()
    with pytest.raises(EmulatorError, match=f"did not finish within {HANG_TIMEOUT_S:g} s and was killed") as err:
        emulator(smoke_timeout_s=HANG_TIMEOUT_S)
    took = time.monotonic() - t0
    assert HANG_TIMEOUT_S <= took < HANG_TIMEOUT_S + KILL_SLACK_S, took
    assert "\n" not in str(err.value)
    child = int(pidfile.read_text())
    deadline = time.monotonic() + KILL_SLACK_S
    while process_alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not process_alive(child), f"the hung emulator's child {child} was left running"


def test_crashing_emulator(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(QEMU_VAR, str(_script(tmp_path / "qemu", "echo 'Segmentation fault' >&2; exit 139")))
    with pytest.raises(EmulatorError, match="exited with status 139: Segmentation fault"):
        emulator()


def test_emulator_of_another_machine(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """An "emulator" that runs but is not aarch64 (here it prints x86_64): refused, not trusted."""
    monkeypatch.setenv(QEMU_VAR, str(_script(tmp_path / "qemu", "echo x86_64 '(3, 11)'")))
    with pytest.raises(EmulatorError, match="not aarch64"):
        emulator()


@pytest.mark.parametrize("body", [None, "sleep 600"], ids=["missing", "hangs"])
def test_qemu_sh_refuses_a_bad_emulator(tmp_path: Path, body: str | None) -> None:
    """scripts/aarch64/qemu.sh with a bad ETTRACK_QEMU: exit 1 and one line, within its 20 s version deadline."""
    qemu = tmp_path / "qemu" if body is None else _script(tmp_path / "qemu", body)
    t0 = time.monotonic()
    got = subprocess.run(["bash", str(REPO / "scripts" / "aarch64" / "qemu.sh")], capture_output=True, text=True,
                         env={**os.environ, QEMU_VAR: str(qemu)}, timeout=60)
    assert time.monotonic() - t0 < 20 + KILL_SLACK_S
    assert got.returncode == 1 and got.stdout == ""
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "is not an executable qemu-aarch64-static >= 8" in lines[0], got.stderr
