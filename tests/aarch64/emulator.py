"""The emulated aarch64 Python of the aarch64 check: where it is, and one way to run it with a deadline.

Why a module of its own: every aarch64 test runs ettrack's code on ARM
through qemu-user (``qemu-aarch64-static -L ROOT ROOT/usr/bin/python3.11``,
no binfmt, no chroot), and an emulator that is missing, is not qemu, crashes
or hangs must end the test with one clear sentence, never a traceback from
deep inside subprocess nor a run that never ends. The folder is what
scripts/aarch64/python_env.sh builds (``root/``, ``site/``, ``project/``);
the emulator is ``ETTRACK_QEMU`` or ``qemu-aarch64-static`` on PATH
(scripts/aarch64/qemu.sh installs it), emulating :data:`DEFAULT_CPU` unless
``ETTRACK_QEMU_CPU`` names another.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: The emulator to use instead of the one on PATH.
QEMU_VAR = "ETTRACK_QEMU"
#: The folder python_env.sh built, instead of .aarch64/python of the checkout.
PYTHON_VAR = "ETTRACK_AARCH64_PYTHON"
QEMU_NAME = "qemu-aarch64-static"
#: The CPU qemu emulates, instead of :data:`DEFAULT_CPU`.
CPU_VAR = "ETTRACK_QEMU_CPU"
#: Neoverse N1 (ARMv8.2 + dotprod, no SVE): AWS Graviton2, Ampere Altra, the Cortex-A76 of a Raspberry Pi 5, so
#: the kernels onnxruntime and OpenVINO pick are the ones most ARM machines run. qemu's default ("max", every
#: extension) makes them pick SVE code, which qemu emulates slowly: OpenVINO's fp32 template graph took 17.5 s under
#: "max" against 3.7 s under neoverse-n1, onnxruntime's search graph 58 s against 38 s (the same loaded 2-core EPYC).
DEFAULT_CPU = "neoverse-n1"
BUILD_HINT = "bash scripts/aarch64/qemu.sh && bash scripts/aarch64/python_env.sh"
#: How long the smoke run (start the interpreter, print its machine) may take: it takes ~1 s on a quiet 2-core
#: AMD EPYC; 60 s covers a machine loaded 10x over and still ends a hung emulator within a minute.
SMOKE_TIMEOUT_S = 60.0


class EmulatorError(RuntimeError):
    """The emulated Python cannot run (missing, not qemu, crashed, timed out): the message says which and what to do."""


@dataclass(frozen=True)
class Emulator:
    """An emulator binary and the aarch64 Python folder it runs."""

    qemu: Path
    folder: Path

    @property
    def root(self) -> Path:
        return self.folder / "root"

    @property
    def python(self) -> Path:
        return self.root / "usr" / "bin" / "python3.11"

    def env(self) -> dict[str, str]:
        """The emulated process's environment: its own site folders only, no telemetry, no user site."""
        env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "QEMU_", "LD_"))}
        env.update(PYTHONPATH=f"{self.folder / 'project'}:{self.folder / 'site'}", PYTHONNOUSERSITE="1",
                   PYTHONDONTWRITEBYTECODE="1", ORT_DISABLE_TELEMETRY="1", OPENVINO_TELEMETRY_OPTOUT="1",
                   QEMU_CPU=os.environ.get(CPU_VAR) or DEFAULT_CPU)
        return env

    def run(self, args: Sequence[str], timeout_s: float, cwd: Path | None = None) -> subprocess.CompletedProcess:
        """Run the emulated ``python3.11 *args``; an :class:`EmulatorError` unless it exits 0 within ``timeout_s``.

        The process gets its own session, so a timeout kills everything it
        started (qemu runs the guest's threads in one host process, but a
        wrapper script may have children).
        """
        cmd = [str(self.qemu), "-L", str(self.root), str(self.python), *args]
        what = f"{QEMU_NAME} ({self.qemu}) running {self.python}"
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    env=self.env(), cwd=cwd, start_new_session=True)
        except OSError as e:
            raise EmulatorError(f"{what} could not start: {e.strerror or e} (set {QEMU_VAR} to a working "
                                f"{QEMU_NAME} >= 8, or run {BUILD_HINT})") from None
        try:
            out, err = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            raise EmulatorError(f"{what} did not finish within {timeout_s:g} s and was killed "
                                f"(a hung or broken emulator? check {QEMU_VAR} / {QEMU_NAME} >= 8)") from None
        if proc.returncode != 0:
            tail = " | ".join(line for line in (err or "").strip().splitlines()[-3:])
            raise EmulatorError(f"{what} exited {_describe_rc(proc.returncode)}: {tail or 'no message'}")
        return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process's whole session and reap it (bounded: a killed process ends at once)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
    try:
        proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        pass


def _describe_rc(rc: int) -> str:
    if rc < 0:
        try:
            return f"on signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"on signal {-rc}"
    return f"with status {rc}"


def find_qemu() -> Path:
    """``ETTRACK_QEMU`` if set (it must exist and be executable), else qemu-aarch64-static on PATH."""
    given = os.environ.get(QEMU_VAR)
    if given:
        path = Path(given)
        if not path.is_file():
            raise EmulatorError(f"{QEMU_VAR}={given}: no such file (point it at a {QEMU_NAME} >= 8, or unset it "
                                f"to use the one on PATH)")
        if not os.access(path, os.X_OK):
            raise EmulatorError(f"{QEMU_VAR}={given} is not executable")
        return path
    found = shutil.which(QEMU_NAME)
    if found is None:
        raise EmulatorError(f"{QEMU_NAME} is not on PATH: run bash scripts/aarch64/qemu.sh (or set {QEMU_VAR})")
    return Path(found)


def find_folder() -> Path:
    """The folder python_env.sh built (``ETTRACK_AARCH64_PYTHON`` or .aarch64/python), checked to be complete."""
    folder = Path(os.environ.get(PYTHON_VAR) or REPO / ".aarch64" / "python")
    missing = [p for p in ("root/usr/bin/python3.11", "site", "project/ettrack", "root.stamp", "site.stamp",
                           "project.stamp") if not (folder / p).exists()]
    if missing:
        raise EmulatorError(f"the aarch64 Python in {folder} is incomplete (no {', '.join(missing)}): run {BUILD_HINT}")
    return folder


def emulator(smoke_timeout_s: float = SMOKE_TIMEOUT_S) -> Emulator:
    """The emulator, checked by one short run that must report an aarch64 interpreter within ``smoke_timeout_s``."""
    emu = Emulator(find_qemu(), find_folder())
    t0 = time.monotonic()
    got = emu.run(["-c", "import platform, sys; print(platform.machine(), sys.version_info[:2])"], smoke_timeout_s)
    words = got.stdout.split()
    if not words or words[0] != "aarch64":
        raise EmulatorError(f"{emu.qemu} ran {emu.python} but it reported {got.stdout.strip()!r}, not aarch64 "
                            f"(after {time.monotonic() - t0:.1f} s): {QEMU_VAR} is not an aarch64 emulator?")
    return emu
