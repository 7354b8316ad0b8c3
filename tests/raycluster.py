"""A real Ray cluster for the tests: a head node and more nodes joining it, each started with ``ray start``.

Ray advertises the host's interface address whatever it is told, so the
cluster lives in namespaces the test makes itself (``unshare``, as root):

* a network namespace with only loopback up, so every node and driver talks
  over 127.0.0.1 and nothing reaches or is reached from outside;
* a PID namespace (with its own /proc), so ``ray stop`` inside sees only this
  cluster's processes, and ending the namespace's first process ends every
  process in it: nothing is left running, and nothing outside is touched.

Token authentication stays on, as Ray 2.61 has it by default, and the token is
handled the way the README tells a user: ``ray get-auth-token --generate`` on
the head (its own ``HOME``), the file copied to the other node's
``~/.ray/auth_token``, and drivers pointed at it with ``RAY_AUTH_TOKEN_PATH``.

``python -m tests.raycluster drive ...`` is the driver the tests run inside
the namespace: it tracks a dataset through :class:`ettrack.eval.ray_runner.RayRunner`
and writes one JSON line per sequence as it comes (a killed driver leaves the
lines it got to), then one summary line.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from ettrack.common.params import StatusParams

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
# The namespace's first process: reaps orphans (Ray's daemons end up its children) and exits on SIGTERM.
INIT = """import os, signal, sys, time
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    try:
        os.waitpid(-1, 0)
    except ChildProcessError:
        time.sleep(0.2)
"""
NAMESPACE = ["unshare", "--net", "--pid", "--fork", "--mount-proc", "--kill-child"]
# What docs/cluster.md tells a user to run on each machine (HEAD_IP / THIS_MACHINE_IP there), less the
# test's --num-cpus and --temp-dir: the node's own address given (Ray does not look for it), usage statistics off,
# no dashboard. NODE_ENV: the variables docs/cluster.md sets for them: usage statistics off, and the one notice
# that a `ray start` head still sends when they are off (a "disabled" report to Ray's server) sent nowhere.
HEAD_COMMAND = "start --head --port={port} --node-ip-address={ip} --disable-usage-stats --include-dashboard=false"
NODE_COMMAND = "start --address={head} --node-ip-address={ip} --disable-usage-stats"
NODE_ENV = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_USAGE_STATS_REPORT_URL": "http://127.0.0.1:9/"}


def namespaces_available() -> str | None:
    """None when this machine lets us make the namespaces, else why not (the tests skip with it)."""
    if shutil.which("unshare") is None or shutil.which("nsenter") is None:
        return "unshare/nsenter not installed"
    try:
        r = subprocess.run([*NAMESPACE, "ip", "link", "set", "lo", "up"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"cannot create a network namespace: {e}"
    return None if r.returncode == 0 else f"cannot create a network namespace (root needed): {r.stderr.strip()}"


class Namespace:
    """A private network + PID namespace with only loopback up (``root``: its folders), and commands run inside.

    The environment of a command inside is this process's without any ``RAY_*`` variable (so what a
    test checks is what ettrack and Ray do by themselves), ``HOME`` a folder of the namespace's.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        self.driver_home = self.root / "home-driver"
        self.proc: subprocess.Popen | None = None
        self.init_pid: int | None = None

    def env(self, home: Path | None = None, **extra: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
        env.update(PATH=f"{BIN}{os.pathsep}{env.get('PATH', '')}", HOME=str(home or self.driver_home),
                   PYTHONUNBUFFERED="1")
        env.update(extra)
        return env

    def open(self) -> Namespace:
        """Start the namespace's first process and bring loopback up."""
        self.root.mkdir(parents=True, exist_ok=True)
        self.driver_home.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen([*NAMESPACE, sys.executable, "-c", INIT], stdin=subprocess.DEVNULL)
        children = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children")
        self.init_pid = int(self.wait_for(lambda: children.read_text().split(), 20, "namespace init")[0])
        try:
            self.run(["ip", "link", "set", "lo", "up"], timeout=20)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """End the namespace (the kernel ends every process in it); raises if any of its processes is left."""
        if self.proc is None:
            return
        left = self.pids()
        if self.init_pid is not None and self.proc.poll() is None:
            os.kill(self.init_pid, signal.SIGTERM)  # the kernel then kills every process in the namespace
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.kill(self.init_pid, signal.SIGKILL)
                self.proc.wait(timeout=15)
        self.proc = None
        still = [p for p in left if Path(f"/proc/{p}").exists() and process_alive(p)]
        if still:
            raise RuntimeError(f"processes of the test namespace still running: {still}")

    # -- running things inside ------------------------------------------------------------------------------

    def command(self, args: list[str]) -> list[str]:
        assert self.init_pid is not None, "cluster not started"
        return ["nsenter", f"--target={self.init_pid}", "--net", "--pid", "--mount", f"--wd={REPO}", *map(str, args)]

    def run(self, args: list, timeout: float, home: Path | None = None, check: bool = True,
            **extra_env: str) -> subprocess.CompletedProcess:
        r = subprocess.run(self.command(args), env=self.env(home, **extra_env), capture_output=True, text=True,
                           timeout=timeout)
        if check and r.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, args))} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
        return r

    def popen(self, args: list, home: Path | None = None, **extra_env: str) -> subprocess.Popen:
        return subprocess.Popen(self.command(args), env=self.env(home, **extra_env), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)

    def python(self, *args: object) -> list[str]:
        return [sys.executable, *map(str, args)]

    # -- processes ------------------------------------------------------------------------------------------

    def _ns(self) -> str | None:
        try:
            return os.readlink(f"/proc/{self.init_pid}/ns/pid")
        except OSError:
            return None

    def pids(self) -> list[int]:
        """Host PIDs of every process in the cluster's namespace."""
        ns = self._ns()
        out = []
        if ns is None:
            return out
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                try:
                    if os.readlink(f"/proc/{entry}/ns/pid") == ns:
                        out.append(int(entry))
                except OSError:
                    continue
        return out

    def find(self, cmdline_prefix: str) -> list[int]:
        """Host PIDs of the namespace's processes whose command line (or Ray's process title) starts so."""
        found = []
        for pid in self.pids():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if cmd.startswith(cmdline_prefix):
                found.append(pid)
        return found

    def wait_for(self, predicate, timeout: float, what: str, every: float = 0.05):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(every)
        raise TimeoutError(f"{what}: not within {timeout:.0f} s")



class RayCluster(Namespace):
    """``nodes`` Ray nodes of ``cpus`` CPUs each, in a private network + PID namespace, on 127.0.0.1:``port``.

    Started with the commands docs/cluster.md gives a user (:data:`HEAD_COMMAND`, :data:`NODE_COMMAND`:
    the node IP given, usage statistics off, no dashboard)."""

    def __init__(self, root: Path, nodes: int = 2, cpus: int = 1, port: int = 6379):
        super().__init__(root)
        self.nodes, self.cpus, self.port = nodes, cpus, port
        self.address = f"127.0.0.1:{port}"
        self.homes = [self.root / f"home-node{i}" for i in range(nodes)]
        self.token_path = self.homes[0] / ".ray" / "auth_token"  # the driver has none of its own: it reads this
        self.startup_seconds: float | None = None

    def env(self, home: Path | None = None, **extra: str) -> dict[str, str]:
        env = super().env(home, **NODE_ENV)
        if home is None:
            env["RAY_AUTH_TOKEN_PATH"] = str(self.token_path)
        env.update(extra)
        return env

    # -- life cycle -----------------------------------------------------------------------------------------

    def start(self, timeout: float = 180.0) -> RayCluster:
        t0 = time.perf_counter()
        self.open()
        try:
            for home in self.homes:
                home.mkdir(parents=True, exist_ok=True)
            self.run([BIN / "ray", "get-auth-token", "--generate"], timeout=60, home=self.homes[0])
            for home in self.homes[1:]:  # the token shared with the node that joins, as a user copies it
                (home / ".ray").mkdir(mode=0o700, exist_ok=True)
                shutil.copy2(self.token_path, home / ".ray" / "auth_token")
            ip = "127.0.0.1"
            self.run([BIN / "ray", *HEAD_COMMAND.format(port=self.port, ip=ip).split(), f"--num-cpus={self.cpus}",
                      f"--temp-dir={self.root / 'ray'}"], timeout=timeout, home=self.homes[0])
            for home in self.homes[1:]:
                self.run([BIN / "ray", *NODE_COMMAND.format(head=self.address, ip=ip).split(),
                          f"--num-cpus={self.cpus}"], timeout=timeout, home=home)
            self.run(self.python("-m", "tests.raycluster", "wait", "--address", self.address,
                                 "--nodes", self.nodes, "--timeout", timeout), timeout=timeout + 30)
        except BaseException:
            self.stop()
            raise
        self.startup_seconds = time.perf_counter() - t0
        return self

    def stop(self, timeout: float = 60.0) -> None:
        """``ray stop`` inside, then end the namespace; raises if any of its processes is still there."""
        if self.proc is None:
            return
        try:
            if self.proc.poll() is None:
                self.run([BIN / "ray", "stop", "--grace-period", "10"], timeout=timeout, check=False,
                         home=self.homes[0])
        except subprocess.TimeoutExpired:
            pass
        finally:
            self.close()


def process_alive(pid: int) -> bool:
    """The process exists and is not a zombie waiting to be reaped (also tests/aarch64's emulator checks)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


# -- scripts run inside the namespace ------------------------------------------------------------------------


def _wait(args) -> None:
    """Until ``--nodes`` nodes are alive (``ray start`` returns before a joining node has registered)."""
    import ray

    ray.init(address=args.address, logging_level="WARNING")
    deadline = time.monotonic() + args.timeout
    while sum(1 for n in ray.nodes() if n.get("Alive")) < args.nodes:
        if time.monotonic() > deadline:
            sys.exit(f"only {sum(1 for n in ray.nodes() if n.get('Alive'))} of {args.nodes} nodes came up")
        time.sleep(0.25)
    ray.shutdown()


def _drive(args) -> None:
    """Track ``--dataset`` (OTB layout) on the cluster; one JSON line per sequence, then a summary line."""
    from ettrack.eval.datasets import load_dataset
    from ettrack.eval.evaluate import EttrackFactory, PeerFactory, ResultLayout
    from ettrack.eval.peers import parse_peer
    from ettrack.eval.ray_runner import RayRunner

    sequences = load_dataset(args.dataset, "otb").sequences
    jobs = []
    if args.onnx:
        jobs.append(("ettrack", EttrackFactory(args.onnx, args.threads, status=args.status,
                                               redetect_budget=args.redetect_budget)))
    for value in args.peer:
        spec = parse_peer(value)
        jobs.append((spec.kind, PeerFactory(spec)))
    with open(args.out, "a") as out, RayRunner(args.address, threads=args.threads, lost_after=args.lost_after) as runner:
        t0 = time.perf_counter()
        for name, factory in jobs:
            for run in runner.run(factory, sequences, ResultLayout(Path(args.results), name), force=args.force):
                out.write(json.dumps({"tracker": name, "name": run.name, "skipped": run.skipped, "error": run.error,
                                      "placement": runner.placements.get(f"{name}/{run.name}")}) + "\n")
                out.flush()
        out.write(json.dumps({"summary": runner.node_summary(), "tracking_seconds": time.perf_counter() - t0}) + "\n")


def _status(text: str) -> StatusParams:
    """``--status``: :meth:`StatusParams.parse`, whose ValueError becomes argparse's one-line error (exit 2)."""
    try:
        return StatusParams.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m tests.raycluster")
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("wait")
    w.add_argument("--address", required=True)
    w.add_argument("--nodes", type=int, required=True)
    w.add_argument("--timeout", type=float, default=120)
    d = sub.add_parser("drive")
    d.add_argument("--address")
    d.add_argument("--onnx")
    d.add_argument("--peer", action="append", default=[])
    d.add_argument("--dataset", required=True)
    d.add_argument("--results", required=True)
    d.add_argument("--out", required=True)
    d.add_argument("--threads", type=int, default=1)
    d.add_argument("--lost-after", type=float, default=45.0)
    d.add_argument("--force", action="store_true")
    d.add_argument("--status", type=_status, metavar="QUANTITY,LOST_BELOW,TRACK_ABOVE,FRAMES",
                   help="status thresholds for our tracker (StatusParams.parse; default: the export's)")
    d.add_argument("--redetect-budget", type=int, default=None, help="re-detection on, with this budget")
    args = p.parse_args(argv)
    {"wait": _wait, "drive": _drive}[args.cmd](args)


if __name__ == "__main__":
    main()
