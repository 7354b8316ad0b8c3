"""``ettrack-eval --ray``'s runner against a real Ray cluster: two nodes of one CPU, never a mock.

The cluster (tests/raycluster.py) is started with ``ray start`` inside a
network + PID namespace of the test's own (loopback only, token auth on) and
stopped at the end with nothing left running. Drivers run inside it
(``python -m tests.raycluster drive``) and write a JSON line per sequence.
What is checked: a cluster run writes the same boxes as a local run, file by
file (ours and, with ../shared/peers, OpenCV's NanoTrack); a killed driver
resumes with only the rest; a killed worker costs nothing and doubles
nothing; a corrupt frame fails its sequence alone; a wrong token is refused;
a lost cluster is said so with the finished results kept; no Ray, a clear
message; ``ettrack-eval --ray local`` (and ``--ray`` alone) under strace in a
loopback-only namespace connects to nothing outside 127.0.0.0/8, turns Ray's
usage statistics off, prints no traceback, and a resumed run keeps the
cluster record. Every wait is bounded in time.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from ettrack.eval.datasets import load_dataset
from ettrack.eval.evaluate import RULE_FILE, EttrackFactory, PeerFactory, ResultLayout, run_sequences
from ettrack.eval.peers import PeerSpec

from .conftest import REPO, SHARED
from .raycluster import Namespace, RayCluster, namespaces_available

PEERS = SHARED / "peers"
OLD_MTIME = 1_000_000_000
DRIVE_TIMEOUT = 300


def _clip_frames() -> tuple[list[Path], list[str]]:
    from ettrack.runtime.data import BUNDLED_CLIP

    frames = sorted((BUNDLED_CLIP / "img").glob("*.jpg"))
    gt = [ln for ln in (BUNDLED_CLIP / "groundtruth_rect.txt").read_text().splitlines() if ln.strip()]
    return frames, gt


def make_clips(root: Path, windows: dict[str, tuple[int, int] | list[int]]) -> Path:
    """OTB layout: root/<seq>/img/0001.jpg.. + groundtruth_rect.txt from the bundled clip's frames.

    A window is ``(start, stop)`` or the list of frame indices to use (a longer clip plays it back and forth).
    """
    frames, gt = _clip_frames()
    for name, window in windows.items():
        picks = list(range(*window)) if isinstance(window, tuple) else window
        img = root / name / "img"
        img.mkdir(parents=True)
        for i, k in enumerate(picks, start=1):
            shutil.copy(frames[k], img / f"{i:04d}.jpg")
        (root / name / "groundtruth_rect.txt").write_text("\n".join(gt[k] for k in picks) + "\n")
    return root


# clipD, the whole bundled clip, is long enough to be killed mid-track (and, longest, it is handed out first)
CLIPS = {"clipA": (0, 16), "clipB": (10, 26), "clipC": (20, 36), "clipD": (0, 60)}


@pytest.fixture(scope="module")
def ray_cluster():
    pytest.importorskip("ray")
    why = namespaces_available()
    if why:
        pytest.skip(why)
    root = Path(tempfile.mkdtemp(prefix="ettrack-ray-", dir="/tmp"))  # short: Ray's socket paths live under it
    cluster = RayCluster(root, nodes=2, cpus=1).start()
    try:
        yield cluster
    finally:
        cluster.stop()  # raises if anything of it is left running
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def clips(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_clips(tmp_path_factory.mktemp("ray_ds") / "otb", CLIPS)


def peer_args() -> list[str]:
    return ["--peer", f"nanotrack={PEERS}"] if (PEERS / "nanotrack_backbone_sim.onnx").is_file() else []


@pytest.fixture(scope="module")
def local_results(demo_export: Path, clips: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same clips tracked by the local runner (eval.evaluate.run_sequences): the reference."""
    out = tmp_path_factory.mktemp("ray_local")
    sequences = load_dataset(clips, "otb").sequences
    factories = {"ettrack": EttrackFactory(str(demo_export), 1)}
    if peer_args():
        factories["nanotrack"] = PeerFactory(PeerSpec("nanotrack", PEERS))
    for name, factory in factories.items():
        runs = list(run_sequences(factory, sequences, ResultLayout(out, name)))
        assert all(r.error is None for r in runs), [r.error for r in runs]
    return out


def drive_command(cluster: RayCluster, demo_export: Path, dataset: Path, results: Path, out: Path,
                  *extra: str) -> list[str]:
    return cluster.python("-m", "tests.raycluster", "drive", "--address", cluster.address, "--onnx", demo_export,
                          "--dataset", dataset, "--results", results, "--out", out, *extra)


def drive(cluster: RayCluster, demo_export: Path, dataset: Path, results: Path, out: Path, *extra: str):
    r = cluster.run(drive_command(cluster, demo_export, dataset, results, out, *extra), timeout=DRIVE_TIMEOUT,
                    check=False)
    assert r.returncode == 0, f"driver exited {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r, read_lines(out)


def read_lines(out: Path) -> tuple[list[dict], dict | None]:
    lines = [json.loads(ln) for ln in out.read_text().splitlines() if ln.strip()] if out.is_file() else []
    runs = [ln for ln in lines if "summary" not in ln]
    summary = next((ln for ln in lines if "summary" in ln), None)
    return runs, summary


def result_files(folder: Path, name: str) -> list[str]:
    """The names of one sequence's result files in a pysot-layout folder (boxes, times and scores when written)."""
    return [f"{name}{suffix}" for suffix in (".txt", "_time.txt", "_score.txt") if (folder / f"{name}{suffix}").is_file()]


def assert_same_boxes(results: Path, local: Path, tracker: str, names) -> None:
    """The local run's files for these sequences, and only those, each equal byte for byte (boxes, scores),
    except the time files: one line per frame, the seconds of course differ."""
    for name in names:
        ref_files = result_files(local / tracker, name)
        assert f"{name}.txt" in ref_files and ref_files == result_files(results / tracker, name)
        for file in ref_files:
            ours, ref = results / tracker / file, local / tracker / file
            assert ours.is_file(), f"{tracker}/{file}: missing from the cluster run"
            if file.endswith("_time.txt"):
                assert len(ours.read_text().split()) == len(ref.read_text().split())
            else:
                assert ours.read_bytes() == ref.read_bytes(), f"{tracker}/{file}: differs from the local run"
    assert not list(results.rglob(".*.tmp")), "a temporary result file was left behind"


def model_folders() -> list[Path]:
    """The folders workers write our shipped export to while loading it (removed once loaded)."""
    return list(Path(tempfile.gettempdir()).glob("ettrack-export-*"))


def ray_module_dir() -> str:
    import ray

    return os.path.dirname(ray.__file__)


def namespace_pid(host_pid: int) -> int:
    """The PID a process has inside its namespace (what its os.getpid() says), from /proc's NSpid line."""
    for line in Path(f"/proc/{host_pid}/status").read_text().splitlines():
        if line.startswith("NSpid:"):
            return int(line.split()[-1])
    raise AssertionError(f"no NSpid for {host_pid}")


def driver_pid(cluster: RayCluster) -> int | None:
    found = cluster.find(f"{sys.executable} -m tests.raycluster drive")
    return found[0] if found else None


# -- the cluster run equals the local run -----------------------------------------------------------------


def test_cluster_run_equals_local_run(ray_cluster: RayCluster, demo_export: Path, clips: Path, local_results: Path,
                                      tmp_path: Path) -> None:
    results = tmp_path / "RESULTS"
    before = set(model_folders())
    _, (runs, summary) = drive(ray_cluster, demo_export, clips, results, tmp_path / "runs.jsonl", *peer_args())
    assert set(model_folders()) == before, "a worker left its copy of the export behind"
    trackers = ["ettrack"] + (["nanotrack"] if peer_args() else [])
    assert sorted((r["tracker"], r["name"]) for r in runs) == sorted((t, n) for t in trackers for n in CLIPS)
    assert all(r["error"] is None and not r["skipped"] for r in runs)
    for tracker in trackers:
        assert_same_boxes(results, local_results, tracker, CLIPS)
    # both nodes tracked, and the per-node counts add up to the work done
    nodes = summary["summary"]["nodes"]
    assert len(nodes) == 2 and all(n["sequences"] > 0 for n in nodes)
    assert sum(n["sequences"] for n in nodes) == len(runs)
    assert sum(n["frames"] for n in nodes) == len(trackers) * sum(b - a for a, b in CLIPS.values())


#: Thresholds that make the demo tracker lost at once (every score is below 0.9995), so re-detection runs.
FORCE_LOST = "score,0.9995,0.9999,1"


def test_cluster_run_with_redetect_stores_the_local_statuses(ray_cluster: RayCluster, demo_export: Path,
                                                             clips: Path, tmp_path: Path) -> None:
    """--redetect on a cluster: the same boxes, scores, statuses and re-acquisition flags as the local runner."""
    from ettrack.common.params import StatusParams

    local = tmp_path / "LOCAL"
    status = StatusParams.parse(FORCE_LOST)
    factory = EttrackFactory(str(demo_export), 1, status=status, redetect_budget=1)
    runs = list(run_sequences(factory, load_dataset(clips, "otb").sequences, ResultLayout(local, "ettrack")))
    assert all(r.error is None for r in runs), [r.error for r in runs]
    results = tmp_path / "RESULTS"
    drive(ray_cluster, demo_export, clips, results, tmp_path / "runs.jsonl", "--status", FORCE_LOST,
          "--redetect-budget", "1")
    assert_same_boxes(results, local, "ettrack", CLIPS)
    for name in CLIPS:
        ref = ResultLayout(local, "ettrack").status_path(name)
        ours = ResultLayout(results, "ettrack").status_path(name)
        assert ref.is_file() and "lost" in ref.read_text(), name  # the thresholds did make it lost
        assert ours.read_bytes() == ref.read_bytes(), f"{name}: statuses differ from the local run"


def test_token_authentication_is_on(ray_cluster: RayCluster, tmp_path: Path) -> None:
    """A driver with another token is turned away (Ray's own message), with exit 2 from the runner."""
    wrong = tmp_path / "wrong_token"
    wrong.write_text("0" * 64)
    code = f"from ettrack.eval.ray_runner import RayRunner\nRayRunner({ray_cluster.address!r})"
    r = ray_cluster.run(ray_cluster.python("-c", code), timeout=120, check=False, RAY_AUTH_TOKEN_PATH=str(wrong))
    assert r.returncode != 0
    assert "ClusterConnectError: cannot connect to the Ray cluster at 127.0.0.1" in r.stderr, r.stderr
    assert "token" in r.stderr.lower()


def test_address_where_nothing_answers_is_a_clear_error() -> None:
    """Checked before ray.init, which would retry such an address for many minutes."""
    pytest.importorskip("ray")
    from ettrack.eval.ray_runner import ClusterConnectError, RayRunner

    t0 = time.monotonic()
    with pytest.raises(ClusterConnectError, match=r"at 127\.0\.0\.1:1: nothing answers there") as info:
        RayRunner("127.0.0.1:1")
    assert info.value.exit_code == 2 and time.monotonic() - t0 < 30


# -- resume: a killed driver loses only what was in flight ---------------------------------------------------


def test_killed_driver_resumes_with_the_rest(ray_cluster: RayCluster, demo_export: Path, clips: Path,
                                             local_results: Path, tmp_path: Path) -> None:
    results, out = tmp_path / "RESULTS", tmp_path / "first.jsonl"
    folder = results / "ettrack"
    first = ray_cluster.popen(drive_command(ray_cluster, demo_export, clips, results, out))
    try:
        ray_cluster.wait_for(lambda: folder.is_dir() and list(folder.glob("clip?.txt")), DRIVE_TIMEOUT,
                             "a first finished sequence")
        pid = ray_cluster.wait_for(lambda: driver_pid(ray_cluster), 10, "the driver's process")
        os.kill(pid, signal.SIGKILL)  # the driver we started, by its PID
        first.wait(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
    done = sorted(p.stem for p in folder.glob("clip?.txt"))
    assert 1 <= len(done) < len(CLIPS), done
    for p in folder.iterdir():
        os.utime(p, (OLD_MTIME, OLD_MTIME))

    _, (runs, _) = drive(ray_cluster, demo_export, clips, results, tmp_path / "second.jsonl")
    assert sorted(r["name"] for r in runs if r["skipped"]) == done
    assert sorted(r["name"] for r in runs if not r["skipped"]) == sorted(set(CLIPS) - set(done))
    for name in done:  # not written again
        assert (folder / f"{name}.txt").stat().st_mtime == OLD_MTIME
    assert_same_boxes(results, local_results, "ettrack", CLIPS)


# -- fault: a worker process killed while it tracks ------------------------------------------------------------


def test_killed_worker_is_retried_once_and_nothing_doubles(ray_cluster: RayCluster, demo_export: Path, clips: Path,
                                                           local_results: Path, tmp_path: Path) -> None:
    results, out = tmp_path / "RESULTS", tmp_path / "runs.jsonl"
    proc = ray_cluster.popen(drive_command(ray_cluster, demo_export, clips, results, out))
    try:
        # Ray titles a worker process "ray::<task name>" while it runs the task
        workers = ray_cluster.wait_for(lambda: ray_cluster.find("ray::ettrack:ettrack:clipD"), DRIVE_TIMEOUT,
                                       "a worker tracking clipD")
        victim = workers[0]
        victim_ns_pid = namespace_pid(victim)
        time.sleep(0.5)  # mid-sequence: 60 frames take seconds
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=DRIVE_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    runs, summary = read_lines(out)
    # the killed sequence's result came from another worker process: Ray ran the task again
    placement = next(r["placement"] for r in runs if r["name"] == "clipD")
    assert placement["pid"] != victim_ns_pid
    assert sorted(r["name"] for r in runs) == sorted(CLIPS), "each sequence exactly once"
    assert all(r["error"] is None for r in runs), runs
    assert sum(n["sequences"] for n in summary["summary"]["nodes"]) == len(CLIPS)
    assert_same_boxes(results, local_results, "ettrack", CLIPS)


# -- a corrupt frame fails its sequence alone ------------------------------------------------------------------


def test_corrupt_frame_fails_alone_not_retried(ray_cluster: RayCluster, demo_export: Path, local_results: Path,
                                               tmp_path: Path) -> None:
    dataset = make_clips(tmp_path / "ds", {"clipA": CLIPS["clipA"], "broken": (0, 12)})
    (dataset / "broken" / "img" / "0005.jpg").write_bytes(b"\xff\xd8 this is not a JPEG " * 10)
    results = tmp_path / "RESULTS"
    _, (runs, summary) = drive(ray_cluster, demo_export, dataset, results, tmp_path / "runs.jsonl")
    by_name = {r["name"]: r for r in runs}
    assert sorted(by_name) == ["broken", "clipA"] and len(runs) == 2
    assert by_name["clipA"]["error"] is None
    error = by_name["broken"]["error"]
    assert error.startswith("cannot read image") and "broken/img/0005.jpg" in error, error
    # the broken clip left no file: only clipA's and the folder's record of its tracking rule
    assert sorted(p.name for p in (results / "ettrack").iterdir()) == sorted(
        [*result_files(local_results / "ettrack", "clipA"), RULE_FILE])
    assert_same_boxes(results, local_results, "ettrack", ["clipA"])
    # returned by the task, not raised: one attempt, counted on the node that ran it
    assert sum(n["sequences"] for n in summary["summary"]["nodes"]) == 2


# -- a node that cannot see the dataset ------------------------------------------------------------------------


def test_node_that_cannot_see_the_dataset_names_itself(ray_cluster: RayCluster, demo_export: Path, clips: Path,
                                                       tmp_path: Path) -> None:
    """The driver alone sees the dataset (bind-mounted in a mount namespace of its own): each sequence fails
    with the node's name and the path, once, and no result is written."""
    hidden = tmp_path / "only_the_driver_sees_this"
    hidden.mkdir()
    results, out = tmp_path / "RESULTS", tmp_path / "runs.jsonl"
    driver = " ".join(map(str, drive_command(ray_cluster, demo_export, hidden, results, out)))
    r = ray_cluster.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                         f"mount --bind {clips} {hidden} && exec {driver}"], timeout=DRIVE_TIMEOUT, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    runs, _ = read_lines(out)
    assert sorted(x["name"] for x in runs) == sorted(CLIPS)
    for x in runs:
        assert "(127.0.0.1, node " in x["error"], x["error"]
        assert f"cannot see {hidden / x['name'] / 'img'}: every node must see the dataset" in x["error"]
    written = {p.name for p in (results / "ettrack").iterdir()} if (results / "ettrack").exists() else set()
    assert written <= {RULE_FILE}, written  # no result: at most the folder's record of its tracking rule


# -- the driver losing its cluster -----------------------------------------------------------------------------


def test_lost_cluster_is_said_and_finished_results_kept(demo_export: Path, tmp_path: Path) -> None:
    """The head's control store killed mid-run: exit 4 with the message, the finished sequence kept.

    A cluster of its own (one node of two CPUs): this one is broken on purpose.
    """
    pytest.importorskip("ray")
    why = namespaces_available()
    if why:
        pytest.skip(why)
    back_and_forth = (list(range(60)) + list(range(59, -1, -1))) * 5  # 600 frames: far longer than the wait
    dataset = make_clips(tmp_path / "ds", {"a_short": (0, 6), "b_long": back_and_forth})
    results = tmp_path / "RESULTS"
    root = Path(tempfile.mkdtemp(prefix="ettrack-ray-", dir="/tmp"))
    cluster = RayCluster(root, nodes=1, cpus=2).start()
    try:
        # two CPUs: both sequences at once, a_short done long before b_long
        proc = cluster.popen(drive_command(cluster, demo_export, dataset, results, tmp_path / "runs.jsonl",
                                           "--lost-after", "10"))
        try:
            cluster.wait_for(lambda: (results / "ettrack" / "a_short.txt").is_file(), DRIVE_TIMEOUT,
                             "a_short's result")
            gcs = cluster.find(str(Path(ray_module_dir()) / "core" / "src" / "ray" / "gcs" / "gcs_server"))
            assert len(gcs) == 1, gcs
            os.kill(gcs[0], signal.SIGKILL)
            _, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        if proc.returncode == 0:  # "long" finished before the loss was noticed: nothing was lost
            pytest.fail("the driver finished: the control store was killed too late to test the loss")
        assert proc.returncode == 4, stderr
        assert "ettrack-eval: error: lost the Ray cluster at 127.0.0.1:6379" in stderr
        assert "rerun the same command" in stderr
        assert len((results / "ettrack" / "a_short.txt").read_text().splitlines()) == 6
        assert not (results / "ettrack" / "b_long.txt").exists()
    finally:
        cluster.stop()
        shutil.rmtree(root, ignore_errors=True)


# -- no Ray installed --------------------------------------------------------------------------------------------

BLOCK_RAY = """
import sys
class BlockRay:
    def find_spec(self, name, path=None, target=None):
        if name == "ray" or name.startswith("ray."):
            raise ModuleNotFoundError("No module named 'ray'", name="ray")
sys.meta_path.insert(0, BlockRay())
"""


def test_without_ray_a_clear_message() -> None:
    """ettrack.eval imports Ray only for --ray; without it, the runner names the extra (exit code 2)."""
    code = BLOCK_RAY + """
import ettrack.eval.cli, ettrack.eval.evaluate, ettrack.eval.ray_runner as rr
assert "ray" not in sys.modules, "ettrack.eval imported ray without --ray"
try:
    rr.RayRunner(None)
except rr.RayMissingError as e:
    print(e.exit_code, e)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("2 --ray needs Ray, which is not installed here"), r.stdout
    assert "pip install 'ettrack[ray]'" in r.stdout


# -- ettrack-eval --ray (once eval/cli.py has the option) ------------------------------------------------------


def cli_has_ray() -> bool:
    from ettrack.eval.cli import main

    return any("--ray" in p.opts for p in main.params)


needs_cli = pytest.mark.skipif(not cli_has_ray(), reason="eval/cli.py has no --ray option yet")


@needs_cli
def test_cli_on_the_cluster_corrupt_frame_exit_3(ray_cluster: RayCluster, demo_export: Path, local_results: Path,
                                                 tmp_path: Path) -> None:
    dataset = make_clips(tmp_path / "ds", {"clipA": CLIPS["clipA"], "broken": (0, 12)})
    (dataset / "broken" / "img" / "0005.jpg").write_bytes(b"\xff\xd8 this is not a JPEG " * 10)
    results = tmp_path / "RESULTS"
    r = ray_cluster.run([Path(sys.executable).parent / "ettrack-eval", "--onnx", demo_export, "--dataset", dataset,
                         "--format", "otb", "--results", results, "--ray", ray_cluster.address, "--no-progress"],
                        timeout=DRIVE_TIMEOUT, check=False)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "ettrack-eval: 1 sequence(s) failed: ettrack/broken" in r.stderr
    failed = (results / "summary.md").read_text().split("## Failed sequences", 1)[1]
    assert "* ettrack/broken: cannot read image" in failed and "0005.jpg" in failed
    summary = json.loads((results / "summary.json").read_text())
    assert summary["cluster"]["address"] == ray_cluster.address
    assert sum(n["sequences"] for n in summary["cluster"]["nodes"]) == 2
    assert_same_boxes(results, local_results, "ettrack", ["clipA"])


@needs_cli
def test_cli_ray_without_the_extra_exit_2(demo_export: Path, clips: Path, tmp_path: Path) -> None:
    code = BLOCK_RAY + """
from ettrack.eval.cli import main
main(sys.argv[1:])
"""
    args = ["--onnx", demo_export, "--dataset", clips, "--format", "otb", "--results", tmp_path / "R", "--ray"]
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, timeout=120,
                       cwd=REPO)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "ettrack-eval: error: --ray needs Ray" in r.stderr and "pip install 'ettrack[ray]'" in r.stderr
    assert "Traceback" not in r.stderr


# -- ettrack's own local Ray: no traceback, no outside connect, usage statistics off, the record kept on resume -----

CONNECT = re.compile(r'connect\(\d+, \{sa_family=(AF_INET6?),.*?(?:inet_addr\("([^"]+)"\)|inet_pton\(AF_INET6, "([^"]+)")')


def outside_connects(trace: Path) -> list[str]:
    """The strace ``connect`` lines (``-e trace=connect``) to an IPv4/IPv6 address outside loopback."""
    out = []
    for line in trace.read_text().splitlines():
        m = CONNECT.search(line)
        if m is None:
            continue  # AF_UNIX, AF_NETLINK: not the network
        addr = ipaddress.ip_address(m.group(2) or m.group(3))
        if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
            addr = addr.ipv4_mapped
        if not addr.is_loopback:
            out.append(line)
    return out


def inet_connects(trace: Path) -> int:
    """How many IPv4/IPv6 ``connect`` lines the trace holds, loopback included (Ray's own connections are some)."""
    return sum(1 for line in trace.read_text().splitlines() if CONNECT.search(line))


def test_outside_connects_reads_strace_lines(tmp_path: Path) -> None:
    """The parser the next test relies on, on the lines strace wrote when Ray 2.61 probed (before the fix)."""
    trace = tmp_path / "t.txt"
    trace.write_text(
        '9775  connect(6, {sa_family=AF_INET, sin_port=htons(53), sin_addr=inet_addr("8.8.8.8")}, 16) = 0\n'
        '9980  connect(60, {sa_family=AF_INET, sin_port=htons(80), sin_addr=inet_addr("169.254.169.254")}, 16) = -1\n'
        '9850  connect(7, {sa_family=AF_INET6, sin6_port=htons(37087), sin6_flowinfo=htonl(0), '
        'inet_pton(AF_INET6, "::ffff:192.0.2.2", &sin6_addr), sin6_scope_id=0}, 28) = -1 EINPROGRESS\n'
        '9851  connect(7, {sa_family=AF_INET6, sin6_port=htons(37087), sin6_flowinfo=htonl(0), '
        'inet_pton(AF_INET6, "::ffff:127.0.0.1", &sin6_addr), sin6_scope_id=0}, 28) = 0\n'
        '9852  connect(3, {sa_family=AF_INET, sin_port=htons(9), sin_addr=inet_addr("127.0.0.1")}, 16) = -1\n'
        '9853  connect(3, {sa_family=AF_UNIX, sun_path="/tmp/ray/session/sockets/raylet"}, 110) = 0\n')
    assert [ln.split()[0] for ln in outside_connects(trace)] == ["9775", "9980", "9850"]


def test_ray_address_file_is_rays(monkeypatch: pytest.MonkeyPatch) -> None:
    """ettrack decides before `import ray` whether a local Ray starts, from the file Ray itself looks at."""
    pytest.importorskip("ray")
    from ray._common.utils import get_ray_address_file

    from ettrack.eval.ray_runner import ray_address_file

    for env in ({}, {"TMPDIR": "/var/tmp/x"}, {"RAY_TMPDIR": "/srv/raytmp", "TMPDIR": "/var/tmp/x"}):
        for key in ("TMPDIR", "RAY_TMPDIR"):
            monkeypatch.delenv(key, raising=False)
        for key, value in env.items():
            monkeypatch.setenv(key, value)
        assert ray_address_file() == Path(get_ray_address_file(None)), env


def test_starts_local_ray(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from ettrack.eval.ray_runner import starts_local_ray

    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert starts_local_ray("local") and starts_local_ray(None)
    assert not starts_local_ray("auto") and not starts_local_ray("10.0.0.1:6379")
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")
    assert not starts_local_ray(None) and starts_local_ray("local")
    monkeypatch.delenv("RAY_ADDRESS")
    (tmp_path / "ray").mkdir()
    (tmp_path / "ray" / "ray_current_cluster").write_text("127.0.0.1:6379")  # what `ray start` leaves
    assert not starts_local_ray(None)


def _placement(node: str, frames: int, seconds: float = 1.0) -> dict:
    return {"node_id": node, "ip": "10.0.0.1", "hostname": f"host-{node}", "frames": frames, "seconds": seconds}


def test_merge_cluster_record() -> None:
    """Per sequence: this run's placements replace the earlier's, the earlier stand for what was skipped, a local
    re-track drops its sequence; the per-node counts are recomputed from what is left."""
    from ettrack.eval.ray_runner import merge_cluster_record

    first = {"address": "a:1", "startup_seconds": 1.0, "nodes": [],
             "placements": {"ettrack/s1": _placement("n1", 10), "ettrack/s2": _placement("n2", 20)}}
    first = merge_cluster_record(None, first)
    assert [(n["node_id"], n["sequences"], n["frames"]) for n in first["nodes"]] == [("n1", 1, 10), ("n2", 1, 20)]

    # a resumed run that found everything done: the earlier record, whole (its address too)
    nothing = {"address": "b:2", "startup_seconds": 0.5, "nodes": [], "placements": {}}
    assert merge_cluster_record(first, nothing) == first
    # --results-only (no Ray at all): kept
    assert merge_cluster_record(first, None) == first

    # a resumed run that tracked s2 again on node n3 and s3 anew: s1 stays n1's
    second = {"address": "b:2", "startup_seconds": 0.5, "nodes": [],
              "placements": {"ettrack/s2": _placement("n3", 20), "ettrack/s3": _placement("n3", 5)}}
    merged = merge_cluster_record(first, second)
    assert merged["address"] == "b:2"
    assert sorted(merged["placements"]) == ["ettrack/s1", "ettrack/s2", "ettrack/s3"]
    assert [(n["node_id"], n["sequences"], n["frames"], n["trackers"]) for n in merged["nodes"]] == [
        ("n1", 1, 10, {"ettrack": 1}), ("n3", 2, 25, {"ettrack": 2})]

    # a local run that re-tracked s1: its placement goes; everything local: no record
    local = merge_cluster_record(merged, None, retracked={"ettrack/s1"})
    assert sorted(local["placements"]) == ["ettrack/s2", "ettrack/s3"] and len(local["nodes"]) == 1
    assert merge_cluster_record(merged, None, retracked=set(merged["placements"])) is None

    # an ettrack 0.2 record (no placements): kept while nothing is tracked on a cluster, else replaced
    old = {"address": "a:1", "nodes": [{"node_id": "n1", "sequences": 2}]}
    assert merge_cluster_record(old, None) == old and merge_cluster_record(old, nothing) == old
    assert merge_cluster_record(old, second) == second


def test_local_ray_no_traceback_no_outside_connect_resume_keeps_record(demo_export: Path, tmp_path: Path) -> None:
    """`ettrack-eval --ray local`, then `--ray` alone after one result is lost, each under strace in a network
    namespace with loopback only and no RAY_* variable set: exit 0, no traceback or "Exception ignored", no
    connect outside 127.0.0.0/8 in any process (the driver, Ray's daemons, workers), Ray's usage statistics off
    as its own log says, the node at 127.0.0.1, and the second report's cluster record holding both runs'
    sequences."""
    pytest.importorskip("ray")
    why = namespaces_available()
    if why:
        pytest.skip(why)
    if shutil.which("strace") is None:
        pytest.skip("strace is not installed (apt-get install strace)")
    dataset = make_clips(tmp_path / "ds", {"clipA": CLIPS["clipA"], "clipB": CLIPS["clipB"]})
    results = tmp_path / "RESULTS"
    root = Path(tempfile.mkdtemp(prefix="ettrack-ns-", dir="/tmp"))  # short: Ray's socket paths live under it
    ns = Namespace(root).open()
    try:
        def run(trace: Path, *ray_args: str) -> subprocess.CompletedProcess:
            args = [Path(sys.executable).parent / "ettrack-eval", "--onnx", demo_export, "--dataset", dataset,
                    "--format", "otb", "--results", results, "--no-progress", *ray_args]
            # RAY_TMPDIR: this test's Ray folder, and no `ray start` record of another cluster on this machine.
            # --seccomp-bpf: the traced processes stop only at connect(), not at every system call (the same lines;
            # measured: the test's CPU 24 -> 18 s, its system time 12.6 -> 5.3 s, on the 2-core AMD EPYC).
            r = ns.run(["strace", "-f", "--seccomp-bpf", "-qq", "-e", "trace=connect", "-o", trace, *args],
                       timeout=DRIVE_TIMEOUT, check=False, RAY_TMPDIR=str(root / "t"))
            assert r.returncode == 0, r.stdout + r.stderr
            assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
            assert outside_connects(trace) == [], "\n".join(outside_connects(trace))
            assert inet_connects(trace) > 0, "strace saw no connect at all: the check above would hold vacuously"
            log = (root / "t" / "ray" / "session_latest" / "logs" / "dashboard.log").read_text()
            assert "Usage reporting is disabled." in log
            return r

        r = run(tmp_path / "first.txt", "--ray", "local")
        assert "ettrack: tracked 2 sequence(s)" in r.stderr
        first = json.loads((results / "summary.json").read_text())["cluster"]
        assert [(n["ip"], n["sequences"]) for n in first["nodes"]] == [("127.0.0.1", 2)]
        assert sorted(first["placements"]) == ["ettrack/clipA", "ettrack/clipB"]

        for f in result_files(results / "ettrack", "clipB"):
            (results / "ettrack" / f).unlink()
        r = run(tmp_path / "second.txt", "--ray")
        assert "ettrack: tracked 1 sequence(s)" in r.stderr and "(1 already done, skipped" in r.stderr
        second = json.loads((results / "summary.json").read_text())["cluster"]
        assert second["placements"]["ettrack/clipA"] == first["placements"]["ettrack/clipA"]  # the earlier run's
        assert second["placements"]["ettrack/clipB"]["node_id"] != first["placements"]["ettrack/clipB"]["node_id"]
        assert sum(n["sequences"] for n in second["nodes"]) == 2 and len(second["nodes"]) == 2
        assert sum(n["frames"] for n in second["nodes"]) == sum(b - a for a, b in (CLIPS["clipA"], CLIPS["clipB"]))
    finally:
        ns.close()  # raises if a process of the local Ray was left running
        shutil.rmtree(root, ignore_errors=True)
