"""Shared fixtures: paths into ../shared (tests skip cleanly without it) and the exports a run makes once.

A run exports at most three times, each once per run however many xdist
workers it has (tests/once.py): ``demo_export`` (the shipped demo weights,
fp32), ``demo_int8_export`` (the same graphs plus the int8 variant calibrated
on a few frames of the bundled clip) and ``ref_export`` (the fixture
checkpoint of ../shared; in a run with the wheel test, exported by the
installed wheel's ``ettrack-export``: tests/wheel_env.py). These folders are shared by every test that
asks for them, so no test may write into them: a test that writes gets its own
cheap copy with :func:`export_copy` (graphs hard-linked, manifest copied), and a
test that must prove nothing is written wraps the call in :func:`unchanged`.
At the end of the run each shared export is checked to be as it was made.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from . import once

# No test run sends telemetry, whatever it imports first (ettrack.common sets the same for users).
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")
# PyTorch's OpenMP threads sleep when they run out of work instead of spinning (set before torch is imported; the
# console scripts the tests start inherit it). ``make test`` runs one worker per core, so a 2-thread PyTorch run
# always shares its cores with the other worker: a spinning thread burns a core the other worker needs while it
# waits for a thread that cannot run. Measured on the 2-core AMD EPYC (busy machine): ettrack-bench --quick with
# its PyTorch rows 122 s of CPU spinning, 44 s passive (the 2-thread PyTorch search 4372 ms -> 133 ms); the
# results are the same (a wait policy changes no arithmetic).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

REPO = Path(__file__).resolve().parents[1]
# ETTRACK_SHARED=/nonexistent runs the suite as a fresh clone without ../shared would (counting its skips).
SHARED = Path(os.environ.get("ETTRACK_SHARED") or REPO.parent / "shared")
FIXTURES = SHARED / "fixtures"
REF_CKPT = FIXTURES / "ref_ckpt.pth"
DEV_ORBIT = FIXTURES / "seq_dev_orbit"
REF_TRACKS = FIXTURES / "ref_tracks_dev_orbit.json"
VOT_BAG = SHARED / "data" / "vot_bag"
OTB_CROSSING = SHARED / "data" / "otb_crossing"
# Frames of the bundled clip the shared int8 export is calibrated on: what the int8 tests used before they shared
# one export (test_openvino's --calibration-frames 10); the bench and the CLI default use the whole clip.
INT8_CALIBRATION_FRAMES = 10


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not available (../shared is absent)")
    return path


# ----------------------------------------------------------------------------- copies and write checks


def export_copy(src: Path, dst: Path) -> Path:
    """A private copy of the export ``src`` at ``dst``, as ettrack-export left it, for a test that writes.

    The ``.onnx`` graphs are hard-linked (no bytes copied, and nothing in
    ettrack writes a graph in place: a re-export replaces the file by a rename,
    which breaks the link and leaves ``src`` alone); every other file is
    copied, and the manifest loses any ``backends`` records earlier loads of
    ``src`` left. Falls back to a plain copy where ``dst`` is on another
    file system.
    """
    def copy(s: str, d: str) -> None:
        if s.endswith(".onnx"):
            try:
                os.link(s, d)
                return
            except OSError:
                pass
        shutil.copy2(s, d)

    shutil.copytree(src, dst, copy_function=copy)
    manifest = dst / "manifest.json"
    if manifest.is_file():
        raw = json.loads(manifest.read_text())
        if raw.pop("backends", None) is not None:
            manifest.write_text(json.dumps(raw, indent=2) + "\n")
    return dst


def reuse_graphs(monkeypatch: pytest.MonkeyPatch, src: Path) -> None:
    """Make ``run_export`` take ``src``'s graphs instead of tracing them again with torch.onnx.export (1-5 min each).

    Everything after the two torch.onnx.export calls (the export id stamped
    into the graphs, onnx.checker, the parity check unless skipped, the
    manifest) still runs for real on real graphs. The graphs are copied, not
    linked: the stamp rewrites the file it is given.
    """
    import ettrack.export.exporter as exporter

    monkeypatch.setattr(exporter, "export_template", lambda _m, path, _c: shutil.copy(src / "template.onnx", path))
    monkeypatch.setattr(exporter, "export_search", lambda _m, path, _c: shutil.copy(src / "search.onnx", path))


@pytest.fixture(name="export_copy", scope="session")
def export_copy_fixture() -> Callable[[Path, Path], Path]:
    """:func:`export_copy` as a fixture: ``export_copy(demo_export, tmp_path / "e")``."""
    return export_copy


def snapshot(folder: Path) -> dict[str, tuple[int, int, int]]:
    """Every file under ``folder`` with its size, mtime (ns) and inode: a write of any kind changes one."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            st = p.stat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def changes(before: dict[str, tuple[int, int, int]], after: dict[str, tuple[int, int, int]]) -> list[str]:
    """What differs between two snapshots, one phrase per file ("added x", "removed y", "rewrote z")."""
    out = [f"added {k}" for k in after.keys() - before.keys()]
    out += [f"removed {k}" for k in before.keys() - after.keys()]
    out += [f"rewrote {k}" for k in before.keys() & after.keys() if before[k] != after[k]]
    return sorted(out)


@contextmanager
def unchanged(folder: Path) -> Iterator[None]:
    """Fail if the block adds, removes or rewrites any file under ``folder``.

    The check a test uses to prove nothing is written (file modes cannot: the
    suite may run as root, for whom a read-only file is writable).
    """
    before = snapshot(folder)
    yield
    diff = changes(before, snapshot(folder))
    assert not diff, f"{folder} was written to: {', '.join(diff)}"


def _shared(folder: Path) -> Iterator[Path]:
    """Yield a session export, then check no test wrote into it (a test that writes must use export_copy)."""
    before = snapshot(folder)
    yield folder
    diff = changes(before, snapshot(folder))
    assert not diff, (f"a test wrote into the shared export {folder} ({', '.join(diff)}): "
                      "tests that write must work on export_copy(...)")


# ----------------------------------------------------------------------------- the session's exports


@pytest.fixture(scope="session")
def ref_ckpt() -> Path:
    return need(REF_CKPT)


def _needed(session: pytest.Session, fixtures: set[str]) -> bool:
    return any(fixtures.intersection(getattr(item, "fixturenames", ())) for item in session.items)


def _export_tool() -> Path | None:
    tool = Path(sys.executable).parent / "ettrack-export"
    return tool if tool.is_file() and importlib.util.find_spec("torch") is not None else None


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the run's two traces in the background as soon as its tests are known, where one needs them.

    ``ettrack-export`` in a subprocess traces the demo weights and the
    reference checkpoint (1-2 min each) while the first tests run, once per
    run however many xdist workers there are (tests/once.py): no worker sits
    waiting on a trace it could have overlapped. The CLI's defaults are
    ``ExportConfig``'s, so these are the in-process exports' twins. The
    reference checkpoint is not traced here when the wheel test runs: its
    installed ``ettrack-export`` makes ``ref_export`` (:func:`_ref_by_wheel`).
    """
    tool = _export_tool()
    if tool is None:
        return
    from ettrack.model import DEMO_WEIGHTS

    root = once.run_root(session.config)
    # the demo export is the one most tests wait for: it gets the CPU first; the reference export, needed by three
    # files late in the run, takes what the workers leave (a test waiting on it leaves a core), unless the wheel
    # test's installed ettrack-export makes it (_ref_by_wheel)
    jobs = [("demo_export", DEMO_WEIGHTS, {"demo_export", "demo_int8_export"}, 0)]
    if not _ref_by_wheel(session):
        jobs.append(("ref_export", REF_CKPT, {"ref_export"}, 10))
    for name, ckpt, fixtures, nice in jobs:
        if Path(ckpt).is_file() and _needed(session, fixtures):
            once.start_background(session.config, name, [str(tool), str(ckpt), str(root / name)], nice=nice)


def _session_export(request: pytest.FixtureRequest, name: str, ckpt: Path) -> Path:
    """The export ``name`` of ``ckpt``: the background trace's (waited for), else made here once for the run."""
    config = request.config
    if once.started(config, name):
        rc, log = once.wait_background(config, name)
        if rc != 0:
            pytest.fail(f"ettrack-export of {ckpt} failed (exit {rc}): {log}")
        return once.run_root(config) / name

    def build(out: Path) -> None:
        from ettrack.export.exporter import ExportConfig, run_export

        run_export(ExportConfig(checkpoint=ckpt, out_dir=out), progress=lambda _m: None)

    return once.shared(config, name, build)


#: The test whose installed ``ettrack-export`` (the built wheel in a new environment) exports the reference checkpoint.
WHEEL_EXPORT_TEST = "test_wheel.py::test_export_extra_every_command_from_outside"


def _ref_by_wheel(session: pytest.Session) -> bool:
    """Whether this run's ``ref_export`` is the wheel test's export (tests/wheel_env.py) rather than a trace of its own.

    One torch.onnx trace (60-70 s of CPU) instead of two: the wheel test must run an installed ``ettrack-export``,
    and the reference export must be ``ettrack-export``'s, so one run of the installed tool on the reference
    checkpoint is both. Only where the run has the wheel test (else the reference export is traced as before) and
    the checkpoint is there (else the wheel test exports the demo weights, and the reference tests skip).
    """
    return REF_CKPT.is_file() and any(item.nodeid.endswith(WHEEL_EXPORT_TEST) for item in session.items)


def _wheel_ref_export(request: pytest.FixtureRequest, ckpt: Path) -> Path:
    """The reference export made once for the run by the installed wheel's ``ettrack-export ... --int8``.

    Where the wheel or its environment cannot be made, the wheel tests fail with the reason, and the reference
    export is made here in-process instead, so the tests of the reference export still test it.
    """
    config = request.config

    def build(out: Path) -> None:
        from .wheel_env import export_reference

        try:
            export_reference(config, request.getfixturevalue("demo_export"), ckpt, out)
        except (Exception, pytest.fail.Exception) as e:
            (once.run_root(config) / "ref_export.wheel-failed").write_text(f"{type(e).__name__}: {e}"[-4000:])
            shutil.rmtree(out, ignore_errors=True)
            from ettrack.export.exporter import ExportConfig, run_export

            run_export(ExportConfig(checkpoint=ckpt, out_dir=out), progress=lambda _m: None)

    return once.shared(config, "ref_export", build)


@pytest.fixture(scope="session")
def ref_export(request: pytest.FixtureRequest, ref_ckpt: Path) -> Iterator[Path]:
    """template.onnx + search.onnx + manifest.json exported (and verified) from the fixture checkpoint; read-only.

    In a run with the wheel test it is the installed wheel's ``ettrack-export --int8`` (so it also holds an int8
    variant, calibrated on the installed bundled clip); otherwise ``ettrack-export`` of this environment.
    """
    pytest.importorskip("torch")
    if _ref_by_wheel(request.session):
        yield from _shared(_wheel_ref_export(request, ref_ckpt))
    else:
        yield from _shared(_session_export(request, "ref_export", ref_ckpt))


@pytest.fixture(scope="session")
def demo_export(request: pytest.FixtureRequest) -> Iterator[Path]:
    """The shipped demo weights exported (and verified), fp32; read-only.

    For tests that need trained weights without ../shared.
    """
    pytest.importorskip("torch")
    from ettrack.model import DEMO_WEIGHTS

    yield from _shared(_session_export(request, "demo_export", DEMO_WEIGHTS))


@pytest.fixture(scope="session")
def demo_int8_export(request: pytest.FixtureRequest, demo_export: Path, bundled_clip: Path) -> Iterator[Path]:
    """``demo_export`` with the int8 variant added, as ``ettrack-export --int8`` adds it; read-only.

    The fp32 graphs are ``demo_export``'s own (hard-linked: the same export,
    made once); the variant is calibrated on the first
    :data:`INT8_CALIBRATION_FRAMES` frames of the bundled clip by the
    exporter's own ``add_int8_variant``, checks included.
    """
    pytest.importorskip("onnxruntime.quantization")
    from ettrack.export.int8 import CalibrationSource, add_int8_variant

    def build(out: Path) -> None:
        export_copy(demo_export, out)
        add_int8_variant(out, [CalibrationSource(bundled_clip, max_frames=INT8_CALIBRATION_FRAMES)],
                         progress=lambda _m: None)

    yield from _shared(once.shared(request.config, "demo_int8_export", build))


@pytest.fixture(scope="session")
def bundled_clip() -> Path:
    """The clip shipped as package data (runtime/data/orbit), present in every checkout."""
    from ettrack.runtime.data import BUNDLED_CLIP

    return BUNDLED_CLIP


@pytest.fixture(scope="session")
def ref_tracks() -> dict:
    return json.loads(need(REF_TRACKS).read_text())["dev_orbit"]


@pytest.fixture(scope="session")
def dev_orbit() -> Path:
    return need(DEV_ORBIT)


# ----------------------------------------------------------------------------- the run as a whole

#: Fixtures that export (a torch.onnx.export trace, 1-5 min on 2 cores) or add an int8 variant: every test that uses
#: one, directly or through another fixture, is ``slow`` whatever its file says, so ``make test-fast`` never exports.
EXPORTING_FIXTURES = frozenset({"ref_export", "demo_export", "demo_int8_export"})


def pytest_configure(config: pytest.Config) -> None:
    """Backend first-use checks record into a cache of this run's own, not the developer's ~/.cache/ettrack.

    A record left by an earlier run would otherwise decide whether a test sees the check run. Subprocesses (the
    console scripts) inherit the folder. Every other tool's cache in it (pip's wheels, matplotlib's fonts) is a
    link to the developer's own, so nothing else is rebuilt or downloaded again.
    """

    real = os.environ.get("XDG_CACHE_HOME", "")
    real_cache = Path(real) if real and os.path.isabs(real) else Path.home() / ".cache"
    run_cache = Path(tempfile.mkdtemp(prefix="ettrack-test-cache-"))
    if real_cache.is_dir():
        for entry in real_cache.iterdir():
            if entry.name != "ettrack":
                (run_cache / entry.name).symlink_to(entry)
    config._ettrack_cache = str(run_cache)  # type: ignore[attr-defined]
    os.environ["XDG_CACHE_HOME"] = str(run_cache)


def pytest_unconfigure(config: pytest.Config) -> None:
    folder = getattr(config, "_ettrack_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
    once.stop_background(config)  # the background traces of pytest_collection_finish, if still running


#: The order ``make test`` hands whole files to its xdist workers (``--dist loadscope --no-loadscope-reorder``, each
#: worker taking the next as it runs dry), from the timelines of whole runs on a 2-core AMD EPYC Zen 3 (docs/testing.md):
#: - first the files that need no export (the C++ build, the training and install tests, the unit tests), while the
#:   demo weights are traced in the background: nothing waits on the trace that could have run meanwhile;
#: - then the longest first (longest-processing-time-first: no long file runs alone at the end while the other
#:   worker idles), the Ray cluster tests (which wait on their cluster more than they compute) and the wheel (whose
#:   own trace must not meet the demo trace at the start);
#: - the files that need the reference export late: it is traced at a lower priority, in the time the workers leave.
#: Files not named keep their order, between the no-export files and the rest.
NO_EXPORT_FIRST = ("test_cpp.py", "test_train.py", "test_install.py", "test_boxes.py", "test_crop.py", "test_resize.py",
                   "test_track_math.py", "test_metrics.py", "test_status.py", "test_sources.py", "test_datasets.py",
                   "test_model.py", "test_architecture.py", "test_results.py", "test_live.py")
LONGEST_NEXT = ("test_ray.py", "test_wheel.py", "test_backends.py", "test_int8.py", "test_bench.py", "test_openvino.py",
                "test_redetect_cli.py", "test_eval.py", "test_nncf.py", "test_cli_live.py", "test_redetect.py",
                "test_api.py", "test_bad_input.py", "test_vot.py", "test_isa.py", "test_absence.py", "test_demo.py",
                "test_cli_track.py", "test_tracker.py", "test_export.py")
FILE_ORDER = NO_EXPORT_FIRST + LONGEST_NEXT


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``slow`` every test that needs an export (before ``-m`` deselects by mark); files in :data:`FILE_ORDER`."""
    for item in items:
        if EXPORTING_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(FILE_ORDER)}
    unnamed = len(NO_EXPORT_FIRST) - 0.5  # after the no-export files, before the rest
    items.sort(key=lambda item: rank.get(item.path.name, unnamed))  # stable: a file's tests keep their order



def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """A run that collected nothing fails loudly: exit status 5 is not a pass (``make test`` and CI check it too)."""
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED:
        tr = session.config.pluginmanager.get_plugin("terminalreporter")
        if tr is not None:
            tr.write_line("ettrack: no tests were collected: this run checked nothing and fails (exit 5)", red=True)
