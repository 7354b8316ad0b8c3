"""Slow session work (an export, a build, a background trace) done once per test run, however many workers it has.

``make test`` runs pytest-xdist workers, each a pytest session of its own, so
a session fixture would otherwise export the demo weights, trace the
reference checkpoint or build the C++ tool once per worker. Here the work
lives in a folder common to the run's workers (:func:`run_root`): the first
worker to ask does it under a file lock, the others wait for that lock and
reuse the result; a failure is recorded, so the others fail with its message
instead of trying again. Without xdist the run has one worker and the same
code does the work once, as before.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from filelock import FileLock

#: Runs ``argv`` (at ``nice``) with its output in ``log`` and writes the exit status to ``rc_file`` (by a rename: a reader never
#: sees half of it). The waiting workers poll for that file: the starter's Popen handle is its process's alone.
_WRAPPER = """
import os, subprocess, sys
rc_file, log, nice, argv = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
os.nice(nice)
with open(log, "w") as out:
    rc = subprocess.call(argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
with open(rc_file + ".tmp", "w") as f:
    f.write(str(rc))
os.replace(rc_file + ".tmp", rc_file)
"""


def is_worker(config: pytest.Config) -> bool:
    return hasattr(config, "workerinput")


def run_root(config: pytest.Config) -> Path:
    """The folder all of this run's workers share: the controller's base temp (a worker's is a folder inside it)."""
    base = config._tmp_path_factory.getbasetemp()  # type: ignore[attr-defined]
    return base.parent if is_worker(config) else base


def shared(config: pytest.Config, name: str, build: Callable[[Path], None], timeout: float = 1800) -> Path:
    """``run_root/name``, made by ``build(folder)`` by the run's first caller; every later caller gets it as made.

    A build that raised is recorded beside it and fails every later caller with the same message.
    """
    root = run_root(config)
    folder, done, failed = root / name, root / f"{name}.done", root / f"{name}.failed"
    with FileLock(str(root / f"{name}.lock"), timeout=timeout):
        if failed.exists():
            pytest.fail(f"{name}: the run's first attempt failed: {failed.read_text()}")
        if not done.exists():
            try:
                build(folder)
            except BaseException as e:  # a skip or failure here is every worker's: recorded, then raised
                failed.write_text(f"{type(e).__name__}: {e}"[-4000:])
                raise
            done.touch()
    return folder


def start_background(config: pytest.Config, name: str, argv: Sequence[str], nice: int = 0) -> None:
    """Start ``argv`` in the background, once per run (the first worker to ask starts it, the others see it started).

    ``nice`` lowers its priority (work needed later yields the CPU to the tests). It runs in a process group of its
    own, so the run's end (:func:`stop_background`) can stop what it started.
    """
    root = run_root(config)
    with FileLock(str(root / f"{name}.lock")):
        pid_file = root / f"{name}.pid"
        if pid_file.exists() or (root / f"{name}.rc").exists():
            return
        proc = subprocess.Popen([sys.executable, "-c", _WRAPPER, str(root / f"{name}.rc"), str(root / f"{name}.log"),
                                 str(nice), *argv], stdin=subprocess.DEVNULL, start_new_session=True)
        pid_file.write_text(str(proc.pid))


def started(config: pytest.Config, name: str) -> bool:
    root = run_root(config)
    return (root / f"{name}.pid").exists() or (root / f"{name}.rc").exists()


def wait_background(config: pytest.Config, name: str, timeout: float = 1800) -> tuple[int, str]:
    """Wait (bounded) for the background work ``name``: its exit status and the tail of its output."""
    root = run_root(config)
    rc_file, deadline = root / f"{name}.rc", time.monotonic() + timeout
    while not rc_file.exists():
        if time.monotonic() > deadline:
            pytest.fail(f"{name} did not finish within {timeout:.0f} s")
        time.sleep(0.2)
    log = root / f"{name}.log"
    return int(rc_file.read_text()), log.read_text(errors="replace")[-3000:] if log.exists() else ""


def stop_background(config: pytest.Config) -> None:
    """At the end of the run (its controller, or the only process): stop background work still running."""
    if is_worker(config):
        return
    root = run_root(config)
    for pid_file in root.glob("*.pid"):
        if (root / f"{pid_file.stem}.rc").exists():
            continue
        try:
            os.killpg(int(pid_file.read_text()), signal.SIGKILL)
        except (OSError, ValueError):
            pass
