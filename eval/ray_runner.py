"""``ettrack-eval --ray``: one Ray task per (tracker, sequence) across a cluster; the driver writes the results.

Why Ray core tasks: tracking a sequence is sequential and stateful (each frame
moves the target state), so the sequence is the unit of work. Ray places the
units on the cluster's CPUs and runs one again when its worker or node dies.

How a cluster run keeps a local run's guarantees:

* The model travels once, through the object store: the driver puts the bytes
  of the export's manifest and graphs (or a peer's ONNX files); each worker
  process checks them against their sha256 and writes them to a local folder
  to load them from (ours: removed once loaded), so no node needs the export
  folder. Frames are read by the worker from the dataset path, which every
  node must see under the same name.
* The driver writes each sequence with :class:`~.evaluate.ResultLayout` when
  its task finishes (``ray.wait``, not submission order): a driver that is
  interrupted loses only the sequences in flight and the next run skips the
  written ones, exactly as a local run resumes: through the same
  :func:`~.evaluate.split_done`, which also records our tracker's status rule
  beside the results and refuses a resume under another one.
* An input problem (an unreadable frame, the dataset not visible on a node)
  comes back as a failed :class:`~.evaluate.SequenceRun` and is not retried;
  a worker or node that dies is a system failure that Ray retries
  (``max_retries``). The driver gets one result per task and writes only that,
  so nothing is written twice.
* Tracking goes through :func:`ettrack.runtime.loop.track_clip`, the same loop
  as a local run, so the boxes written are the same.

Ray is imported only here, and only when ``--ray`` is given: the slim runtime
install does not need it (``pip install 'ettrack[ray]'`` adds it).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from ettrack.common.errors import EttrackError, InputError, ModelFileError
from ettrack.common.util import ettrack_version, optional_import, sha256_file, write_atomic

from .evaluate import EttrackFactory, PeerFactory, ResultLayout, SequenceRun, rule_of, split_done, track_one
from .peers import NANOTRACK_FILES, VITTRACK_FILE, PeerSpec, peer_model_files

__all__ = ["EXIT_CLUSTER_LOST", "LOCAL_NODE_IP", "RAY_EXTRA", "ClusterConnectError", "ClusterLostError",
           "RayMissingError", "RayRunner", "describe_nodes", "import_ray", "merge_cluster_record", "ray_address_file",
           "starts_local_ray"]

RAY_EXTRA = "pip install 'ettrack[ray]'"
EXIT_CLUSTER_LOST = 4
# Ray's driver gives up on an unreachable GCS after 60 s (gcs_rpc_server_reconnect_timeout_s) and ends the
# process without a word; the watchdog speaks first.
DEFAULT_LOST_AFTER_S = 45.0
PROBE_EVERY_S = 5.0
# ray.init retries an address where nothing answers for many minutes: the address is tried first, and
# ray.init itself is given this long.
CONNECT_TIMEOUT_S = 60.0


class RayMissingError(InputError):
    """``--ray`` was given but Ray is not installed (exit 2, with the extra to install)."""


class ClusterConnectError(InputError):
    """No Ray cluster at the address given (or the token does not match): exit 2."""


class ClusterLostError(EttrackError):
    """The driver lost its cluster mid-run; every sequence finished before that is written."""

    exit_code = EXIT_CLUSTER_LOST


# -- a Ray that makes no call outside this machine --------------------------------------------------------------

#: The node address of the local Ray ettrack starts (``--ray local``): loopback, so nothing else can reach it.
LOCAL_NODE_IP = "127.0.0.1"
# What Ray 2.61 does unless told otherwise, measured with `strace -f -e trace=connect` (tests/test_ray.py):
# * usage statistics: on unless RAY_USAGE_STATS_ENABLED=0 (`ray start --disable-usage-stats` sets the same);
# * its own IP: ray.util.get_node_ip_address() asks the routing table for 8.8.8.8:53 (a UDP connect) in the driver,
#   and in the runtime-env agent even when the node was given --node-ip-address; ray.init(_node_ip_address=
#   "127.0.0.1") is mapped back through that same probe (services.resolve_ip_for_localhost). Ray's own switch for a
#   one-machine Ray on 127.0.0.1 (its default on Windows and macOS) turns the probe off in every process it starts;
#   it must be set before `import ray`, which reads it once;
# * the head's dashboard process (started even with include_dashboard=False, for its UsageStatsHead module) asks
#   the cloud metadata address 169.254.169.254 and resolves metadata.google.internal once, to name the cloud,
#   whatever the usage setting. It does so through `requests`, which honours the proxy variables: for the local
#   Ray's start only, HTTP goes to a closed loopback port (9, discard) and fails at once, while Ray's own gRPC on
#   127.0.0.1 is exempt (no_proxy).
USAGE_STATS_ENV = "RAY_USAGE_STATS_ENABLED"
_LOOPBACK_RAY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
_DEAD_PROXY = "http://127.0.0.1:9"
_NO_PROXY = "127.0.0.1,localhost,::1"


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """``os.environ`` updated for the block, then as it was (what Ray's processes inherit when they start)."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def ray_address_file() -> Path:
    """Where ``ray start`` records the cluster started on this machine (Ray's ``get_ray_address_file(None)``).

    Mirrored, not imported: it decides whether a local Ray is started, which must be known before
    ``import ray`` (a test checks the two agree)."""
    temp = os.environ.get("RAY_TMPDIR") or (os.environ.get("TMPDIR") if sys.platform.startswith("linux") else None)
    return Path(temp or "/tmp") / "ray" / "ray_current_cluster"


def _recorded_address() -> str:
    try:
        return ray_address_file().read_text().strip() or "auto"
    except OSError:
        return "auto"


def starts_local_ray(address: str | None) -> bool:
    """Whether ``ray.init(address)`` starts a new Ray on this machine (Ray's rule): ``"local"``, or no address with
    neither ``RAY_ADDRESS`` nor a cluster started here by ``ray start``."""
    if address is None:
        address = os.environ.get("RAY_ADDRESS") or None
        if address is None:
            return not ray_address_file().is_file()
    return address == "local"


def import_ray(local: bool = False):
    """The ``ray`` module, or :class:`RayMissingError` naming the extra that installs it.

    Usage statistics are off unless the environment says otherwise; with ``local`` (a Ray started here for the
    run) Ray is told it is a one-machine Ray on 127.0.0.1 before it is imported (see above)."""
    os.environ.setdefault(USAGE_STATS_ENV, "0")
    values = {_LOOPBACK_RAY_ENV: os.environ.get(_LOOPBACK_RAY_ENV, "0")} if local else {}
    with _environment(values):
        return optional_import("ray", "ray", "--ray", name="Ray", error=RayMissingError)


# -- the model, shipped through the object store ------------------------------------------------------------


@dataclass(frozen=True)
class ShippedModel:
    """A tracker factory whose model files travel as bytes in Ray's object store instead of by path.

    ``blobs`` holds one ObjectRef (of ``{file name: bytes}``) inside a list, so
    Ray passes the reference to the task instead of resolving it for every
    task: a worker process fetches the bytes once, for its first sequence.
    """

    kind: str  # "ettrack" or a peer kind (peers.PEER_KINDS)
    files: tuple[tuple[str, str], ...]  # (file name, sha256), in the order written
    blobs: list
    factory: object  # the driver's factory; its paths are replaced by the worker's folder

    def make(self, folder: Path):
        if isinstance(self.factory, EttrackFactory):
            return replace(self.factory, onnx_dir=str(folder))()
        return PeerFactory(PeerSpec(self.kind, folder))()


def _model_files(factory) -> tuple[str, list[tuple[str, Path, str | None]]]:
    """(kind, [(name on the worker, path here, sha256 the manifest states or None)]) for a factory."""
    if isinstance(factory, EttrackFactory):
        from ettrack.runtime.manifest import MANIFEST_NAME, load_manifest

        # Every graph the manifest lists (fp32 and its variants): which one a backend and precision load is the
        # backend's business (OpenVINO's bf16 runs the fp32 graphs), and the folder shipped is then complete.
        onnx_dir = Path(factory.onnx_dir)
        manifest = load_manifest(onnx_dir, verify_files=False)
        graphs = {g.file: g.sha256 for pair in manifest.variants.values() for g in pair}
        return "ettrack", [(MANIFEST_NAME, onnx_dir / MANIFEST_NAME, None)] + [
            (name, onnx_dir / name, sha) for name, sha in graphs.items()]
    if isinstance(factory, PeerFactory):
        spec = factory.spec
        paths = peer_model_files(spec)
        names = NANOTRACK_FILES if spec.kind == "nanotrack" else (VITTRACK_FILE,)
        return spec.kind, [(n, p, None) for n, p in zip(names, paths, strict=True)]
    raise TypeError(f"cannot ship a {type(factory).__name__} to a Ray cluster")


def ship(ray, factory) -> ShippedModel:
    """Read the factory's model files once, check a graph's bytes against the manifest, and put them in the object
    store; a missing file is the ModelFileError / InputError the local loaders raise."""
    kind, entries = _model_files(factory)
    blobs, files = {}, []
    for name, path, stated in entries:
        try:
            data = path.read_bytes()
        except OSError as e:
            raise ModelFileError(f"cannot read {path}: {e.strerror or e}") from None
        digest = hashlib.sha256(data).hexdigest()
        if stated is not None and digest != stated:
            raise ModelFileError(f"{path}: sha256 {digest} does not match the manifest's {stated} "
                                 "(damaged, or not the file this export wrote)")
        blobs[name] = data
        files.append((name, digest))
    return ShippedModel(kind, tuple(files), [ray.put(blobs)], factory)


# -- the worker side ----------------------------------------------------------------------------------------

# Per worker process: one tracker per shipped model (as a local worker process keeps one tracker).
_TRACKERS: dict[tuple, object] = {}


def _node() -> dict[str, str]:
    import ray

    return {"node_id": ray.get_runtime_context().get_node_id(), "ip": ray.util.get_node_ip_address(),
            "hostname": socket.gethostname(), "pid": os.getpid()}


def _node_label(node: dict[str, str]) -> str:
    return f"{node['hostname']} ({node['ip']}, node {node['node_id'][:8]})"


def _tracker_for(model: ShippedModel, node: dict[str, str]):
    """This process's tracker for ``model``: the bytes fetched, checked and written to a private folder once."""
    import ray

    key = (model.kind, model.files, repr(model.factory))
    if key in _TRACKERS:
        return _TRACKERS[key]
    blobs = ray.get(model.blobs[0])
    for name, sha in model.files:
        digest = hashlib.sha256(blobs[name]).hexdigest()
        if digest != sha:
            raise ModelFileError(f"{name} arrived damaged on {_node_label(node)}: sha256 {digest}, sent {sha}")
    if model.kind == "ettrack":
        # Only while loading: the onnxruntime sessions hold the graphs once made, and Ray ends idle workers
        # with SIGKILL, so a folder kept for the process's life would be left behind (tens of MB each time).
        folder = Path(tempfile.mkdtemp(prefix="ettrack-export-"))
        try:
            for name, _ in model.files:  # a folder of this process alone: no reader sees a half file
                (folder / name).write_bytes(blobs[name])
            _TRACKERS[key] = model.make(folder)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    else:
        # OpenCV's trackers read their files again at every init(): one folder per model and node, named by
        # the files' hashes and shared by the node's workers (a few MB; written once, by atomic renames).
        tag = hashlib.sha256("".join(sha for _, sha in model.files).encode()).hexdigest()[:16]
        folder = Path(tempfile.gettempdir()) / "ettrack-peer-models" / f"{model.kind}-{tag}"
        folder.mkdir(parents=True, exist_ok=True)
        for name, sha in model.files:
            path = folder / name
            if not path.is_file() or sha256_file(path) != sha:
                write_atomic(path, blobs[name])
        _TRACKERS[key] = model.make(folder)
    return _TRACKERS[key]


@dataclass
class TaskResult:
    """What one task sends back: the sequence's run and where and how long it ran."""

    run: SequenceRun
    node: dict[str, str]
    frames: int
    seconds: float


def track_task(model: ShippedModel, name: str, frames: list[str], init_box: tuple[float, ...],
               driver_version: str) -> TaskResult:
    """Track one sequence on a worker. Input problems return a failed run; only system failures raise."""
    t0 = time.perf_counter()
    node = _node()

    def tracker():
        here = ettrack_version()
        if here != driver_version:
            raise InputError(f"{_node_label(node)} has ettrack {here}, the driver {driver_version}: "
                             "install the same version on every node")
        if frames and not os.path.exists(frames[0]):
            raise InputError(f"{_node_label(node)} cannot see {Path(frames[0]).parent}: every node must see the "
                             "dataset under the same path (a shared file system)")
        return _tracker_for(model, node)

    run = track_one(tracker, name, frames, init_box)  # the local runner's step: the same loop, the same failures
    return TaskResult(run, node, 0 if run.error else len(frames), time.perf_counter() - t0)


# -- the driver side ----------------------------------------------------------------------------------------


@dataclass
class Progress:
    """Frames done across the cluster in the current ``run``: the bar's FPS and ETA."""

    total_frames: int = 0
    done_frames: int = 0
    started: float = field(default_factory=time.perf_counter)

    @property
    def fps(self) -> float | None:
        elapsed = time.perf_counter() - self.started
        return self.done_frames / elapsed if self.done_frames and elapsed > 0 else None

    @property
    def eta_seconds(self) -> float | None:
        fps = self.fps
        return (self.total_frames - self.done_frames) / fps if fps else None

    def postfix(self) -> dict[str, str]:
        """For tqdm's ``set_postfix``: cluster frames per second and the ETA from the frames left."""
        fps, eta = self.fps, self.eta_seconds
        if fps is None or eta is None:
            return {}
        return {"fps": f"{fps:.1f}", "eta": time.strftime("%H:%M:%S", time.gmtime(eta))}


class _Watchdog(threading.Thread):
    """Calls ``on_lost`` when the driver's loop has not heard from Ray for ``after`` seconds."""

    def __init__(self, after: float, on_lost: Callable[[float], None]):
        super().__init__(daemon=True, name="ettrack-ray-watchdog")
        self.after, self.on_lost = after, on_lost
        self.last = time.monotonic()
        self.paused = False
        # not `_stop`: threading.Thread has a method of that name, which fork handlers call
        self._halt = threading.Event()

    def beat(self) -> None:
        self.last = time.monotonic()

    def stop(self) -> None:
        self._halt.set()

    def run(self) -> None:
        while not self._halt.wait(0.5):
            silent = time.monotonic() - self.last
            if not self.paused and silent > self.after:
                self.on_lost(silent)
                return


def _check_reachable(address: str) -> None:
    """A ``HOST:PORT`` (or ``ray://HOST:PORT``) where nothing listens: a clear error now, not ray.init's retries."""
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto", "local": Ray resolves them on this machine
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
    except OSError as e:
        raise ClusterConnectError(f"cannot connect to the Ray cluster at {address}: nothing answers there "
                                  f"({e.strerror or e}); is the head node started (ray start --head) and the port "
                                  "open?") from None


def _first_line(e: BaseException) -> str:
    return (str(e).strip().splitlines() or [type(e).__name__])[0]


class RayRunner:
    """Connects to a Ray cluster (or starts a local one) and tracks sequences as tasks on it.

    ``address`` as :func:`ray.init` resolves it: ``None`` is ``RAY_ADDRESS``
    when set, else the cluster last started with ``ray start`` on this
    machine, else a local Ray started for the run (stopped by :meth:`close`);
    ``"auto"`` the same without the local fallback; ``"local"`` always a new
    local Ray; ``"HOST:PORT"`` a head node. Each task takes ``threads`` CPUs of its node
    and runs onnxruntime with as many threads, so no node is oversubscribed.
    """

    def __init__(self, address: str | None = None, threads: int = 1, max_retries: int = 3,
                 lost_after: float = DEFAULT_LOST_AFTER_S, connect_timeout: float = CONNECT_TIMEOUT_S,
                 log: Callable[[str], None] | None = None):
        self.local = starts_local_ray(address)
        self.ray = ray = import_ray(local=self.local)
        self.threads, self.max_retries, self.lost_after = threads, max_retries, lost_after
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        # until connected: what was asked for (no address: RAY_ADDRESS, else the one `ray start` recorded here)
        self.address = "local" if self.local else address or os.environ.get("RAY_ADDRESS") or _recorded_address()
        self.version = ettrack_version()
        # "tracker/sequence" -> the node and worker process whose result was written, and its seconds
        self.placements: dict[str, dict] = {}
        self.progress = Progress()
        self.written = 0
        t0 = time.perf_counter()
        _check_reachable(self.address)
        watchdog = _Watchdog(connect_timeout, self._no_connection)
        watchdog.start()
        try:
            if self.local:
                # The node IP given, no dashboard (nothing here uses it), and the start's outside probes refused
                # (see LOCAL_NODE_IP); the variables reach the processes Ray starts now, and are restored after.
                with _environment({_LOOPBACK_RAY_ENV: os.environ.get(_LOOPBACK_RAY_ENV, "0"),
                                   **{k: _DEAD_PROXY for k in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY")},
                                   **{k: _NO_PROXY for k in ("no_proxy", "NO_PROXY")}}):
                    ray.init(address="local", logging_level=logging.WARNING, include_dashboard=False,
                             _node_ip_address=LOCAL_NODE_IP)
            else:
                ray.init(address=address, logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise ClusterConnectError(f"cannot connect to the Ray cluster at {self.address}: {e}") from None
        finally:
            watchdog.stop()
        self.address = ray.get_runtime_context().gcs_address
        self._remote = ray.remote(track_task)
        self._shipped: dict[object, ShippedModel] = {}
        self._known = self._alive()
        alive = list(self._known.values())
        cpus = [n.get("Resources", {}).get("CPU", 0) for n in alive]
        if not cpus or max(cpus) < threads:
            self.close()
            raise InputError(f"--threads {threads}: no node of the Ray cluster at {self.address} has that many CPUs "
                             f"(largest: {max(cpus, default=0):g}); each sequence's task takes --threads CPUs")
        self.startup_seconds = time.perf_counter() - t0
        self.log(f"ray: {len(alive)} node(s), {sum(cpus):g} CPUs at {self.address} "
                 f"({threads} per task: up to {sum(int(c // threads) for c in cpus)} sequences at once; "
                 f"connected in {self.startup_seconds:.1f} s)")

    def __enter__(self) -> RayRunner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect; a local Ray started for the run is stopped with it."""
        if self.ray.is_initialized():
            self.ray.shutdown()

    def node_summary(self) -> dict:
        """This run's record for the report's JSON: per node the sequences, frames and task seconds, and per
        ``tracker/sequence`` the node that ran its task (:func:`merge_cluster_record` merges it with an earlier
        run's)."""
        placements = {key: {k: v for k, v in p.items() if k != "pid"} for key, p in self.placements.items()}
        return {"address": self.address, "startup_seconds": round(self.startup_seconds, 3),
                "nodes": _nodes_of(placements), "placements": placements}

    def _alive(self) -> dict[str, dict]:
        return {n["NodeID"]: n for n in self.ray.nodes() if n.get("Alive")}

    def _probe_nodes(self) -> None:
        """Ask the cluster which nodes are alive; say when one has left (Ray retries its tasks elsewhere)."""
        alive = self._alive()
        for node_id in self._known.keys() - alive.keys():
            n = self._known[node_id]
            self.log(f"ray: node {n['NodeManagerAddress']} ({node_id[:8]}) left the cluster; "
                     f"its sequences are retried on the others (up to {self.max_retries} times)")
        self._known = alive

    def _count(self, res: TaskResult, tracker: str) -> None:
        self.placements[f"{tracker}/{res.run.name}"] = {**res.node, "frames": res.frames,
                                                        "seconds": round(res.seconds, 3)}

    def _no_connection(self, silent: float) -> None:
        """ray.init still trying after ``connect_timeout``: say so and end the process (exit 2)."""
        sys.stderr.write(f"\nettrack-eval: error: cannot connect to the Ray cluster at {self.address}: no answer "
                         f"within {silent:.0f} s\n")
        sys.stderr.flush()
        os._exit(ClusterConnectError.exit_code)

    def _lost(self, silent: float) -> None:
        """Called from the watchdog while the main thread is stuck inside Ray: say so and end the process."""
        sys.stderr.write(f"\nettrack-eval: error: {self._lost_message(f'no answer for {silent:.0f} s')}\n")
        sys.stderr.flush()
        os._exit(EXIT_CLUSTER_LOST)

    def _lost_message(self, why: str) -> str:
        return (f"lost the Ray cluster at {self.address} ({why}); the {self.written} sequence(s) finished in this run "
                "are written, rerun the same command to track the rest")

    def run(self, factory, sequences, layout: ResultLayout, force: bool = False,
            on_lost: Callable[[float], None] | None = None) -> Iterator[SequenceRun]:
        """Track every sequence not already done (unless ``force``) on the cluster; yields runs as they finish.

        The same contract as :func:`~.evaluate.run_sequences`: a finished
        sequence is written before it is yielded, a done one is yielded as
        ``skipped``, a failed one carries its ``error`` and writes nothing.
        """
        ray = self.ray
        done, todo = split_done(sequences, layout, force, rule_of(factory))  # the local runner's rule check too
        yield from done
        self.progress = Progress(total_frames=sum(len(s.frames) for s in todo))
        if not todo:
            return
        # Longest first: the run ends when its last sequence does, and a long one started last would run on
        # alone while the other CPUs idle (LaSOT's sequences go from 1,000 to over 10,000 frames).
        todo.sort(key=lambda s: -len(s.frames))
        model = self._shipped.get(factory)
        if model is None:  # once per tracker and run, however many sequences
            model = self._shipped[factory] = ship(ray, factory)
        options = {"num_cpus": self.threads, "max_retries": self.max_retries, "retry_exceptions": False}
        pending = {}
        for seq in todo:
            frames = [os.path.abspath(f) for f in seq.frames]
            init_box = tuple(float(v) for v in seq.init_box)
            ref = self._remote.options(name=f"ettrack:{layout.tracker}:{seq.name}", **options).remote(
                model, seq.name, frames, init_box, self.version)
            pending[ref] = seq
        watchdog = _Watchdog(self.lost_after, on_lost or self._lost)
        watchdog.start()
        probed = time.monotonic()
        try:
            while pending:
                try:
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                    if time.monotonic() - probed > PROBE_EVERY_S:
                        # ray.wait answers from this process alone; the cluster's control store (GCS) is asked
                        # here, and a call that hangs because it is gone is what the watchdog notices.
                        self._probe_nodes()
                        probed = time.monotonic()
                except (ConnectionError, ray.exceptions.RaySystemError, ray.exceptions.RpcError) as e:
                    raise ClusterLostError(self._lost_message(_first_line(e))) from None
                watchdog.beat()
                for ref in ready:
                    seq = pending.pop(ref)
                    run = self._collect(ref, seq, layout)
                    watchdog.paused = True  # the caller's time between two results is not Ray's silence
                    yield run
                    watchdog.paused = False
                    watchdog.beat()
        finally:
            watchdog.stop()
            for ref in pending:  # an interrupted driver: stop what is still queued or running
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # best effort: the end of the job stops them anyway
                    pass

    def _collect(self, ref, seq, layout: ResultLayout) -> SequenceRun:
        ray = self.ray
        try:
            res: TaskResult = ray.get(ref)
        except ray.exceptions.RayTaskError as e:  # our code raised something it does not expect: not retried
            cause = e.cause if getattr(e, "cause", None) is not None else e
            return SequenceRun(seq.name, error=f"{type(cause).__name__} on the cluster: {_first_line(cause)}")
        except ray.exceptions.RaySystemError as e:  # the connection itself
            raise ClusterLostError(self._lost_message(_first_line(e))) from None
        except ray.exceptions.RayError as e:  # the worker or node died every time (Ray retried it max_retries times)
            return SequenceRun(seq.name, error=f"{type(e).__name__} on the cluster after {self.max_retries} "
                                               f"retries: {_first_line(e)}")
        self._count(res, layout.tracker)
        run = res.run
        if run.error is None:
            layout.write(seq.name, run.boxes, run.times, run.scores, run.statuses, run.reacquired)
            self.written += 1
            self.progress.done_frames += res.frames
        else:
            self.progress.total_frames -= len(seq.frames)
        return run


def _nodes_of(placements: dict[str, dict]) -> list[dict]:
    """Per node, from the ``tracker/sequence`` placements: sequences (each task once, a failed one too), frames
    tracked, task seconds, sequences per tracker."""
    nodes: dict[str, dict] = {}
    for key, p in sorted(placements.items()):
        where = {k: p[k] for k in ("node_id", "ip", "hostname")}
        n = nodes.setdefault(p["node_id"], {**where, "sequences": 0, "frames": 0, "seconds": 0.0, "trackers": {}})
        tracker = key.split("/", 1)[0]
        n["sequences"] += 1
        n["frames"] += p["frames"]
        n["seconds"] = round(n["seconds"] + p["seconds"], 3)
        n["trackers"][tracker] = n["trackers"].get(tracker, 0) + 1
    return sorted(nodes.values(), key=lambda n: (n["hostname"], n["ip"], n["node_id"]))


def _is_placement(p) -> bool:
    return (isinstance(p, dict) and all(isinstance(p.get(k), str) for k in ("node_id", "ip", "hostname"))
            and all(isinstance(p.get(k), (int, float)) for k in ("frames", "seconds")))


def merge_cluster_record(earlier: dict | None, current: dict | None, retracked: set[str] = frozenset()) -> dict | None:
    """The ``cluster`` record of a report whose results may come from several runs (resume, ``--force``, local).

    Keyed by ``tracker/sequence``: this run's placements replace the earlier run's for the same sequence, the
    earlier ones stand for the sequences this run skipped, and ``retracked`` names the sequences tracked here
    without Ray (a local resume), whose earlier placements no longer describe their results. The per-node
    counts are recomputed from what is left, so they describe the results in RESULTS/. An earlier record without
    placements (ettrack 0.2) is kept whole when this run tracked nothing on a cluster, else replaced.
    ``None`` when no result came from a cluster.
    """
    earlier = earlier if isinstance(earlier, dict) and isinstance(earlier.get("nodes"), list) else None
    if earlier is not None and not isinstance(earlier.get("placements"), dict):
        if current is None or not current["placements"]:
            return earlier if not retracked else None
        return current
    placements = {k: v for k, v in (earlier or {}).get("placements", {}).items()
                  if k not in retracked and _is_placement(v)}  # a hand-edited entry is dropped, not a traceback
    placements.update((current or {}).get("placements", {}))
    if not placements:
        return current if current is not None else None
    base = current if current is not None and (current["placements"] or earlier is None) else earlier
    return {"address": base["address"], "startup_seconds": base.get("startup_seconds"),
            "nodes": _nodes_of(placements), "placements": placements}


def describe_nodes(summary: dict) -> list[str]:
    """One line per node for the terminal: sequences, frames and their frames per second."""
    lines = []
    for n in summary["nodes"]:
        fps = n["frames"] / n["seconds"] if n["seconds"] else float("nan")
        lines.append(f"  {n['hostname']} {n['ip']} node {n['node_id'][:8]}: {n['sequences']} sequence(s), "
                     f"{n['frames']} frames in {n['seconds']:.1f} s ({fps:.1f} fps)")
    return lines

