"""Choosing the backend and precision: ``load_backend``, its first-use check recorded in the user's cache (never in
the export folder), and ``--backend`` / ``--precision`` on ettrack-eval, ettrack-vot, ettrack-bench and
ettrack-export --verify-backend (the one writer of a manifest record, at export time).

ettrack-track's options are tested in test_cli_track.py (``-k backend``), with the helpers of this file.
OpenVINO tests skip where the extra is not installed; "without the extra" is what ``import openvino`` meets
when it is not installed (``sys.modules["openvino"] = None``), "a CPU without native bf16" a real
``/proc/cpuinfo`` text of one (an AMD EPYC Zen 3, tests/cpus.py) read through ``ettrack.common.cpu``. Every test here has a cache
of its own (``XDG_CACHE_HOME`` in its tmp_path): the checks counted are the ones it ran.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ettrack.common import cpu
from ettrack.common.errors import InputError
from ettrack.runtime import verification
from ettrack.runtime.manifest import load_manifest
from ettrack.runtime.session import OPENVINO_EXTRA, GraphPair, SessionConfig, load_backend
from ettrack.runtime.verification import BackendMismatchError, cache_dir, cache_key, cache_path, verification_crops

from .bounds import BF16_MAX_ABS, FP32_BOUND, FP32_IOU_MIN, UNREACHABLE_BOUND
from .conftest import export_copy, snapshot, unchanged
from .cpus import EPYC_ZEN3, pretend_cpu

HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
needs_openvino = pytest.mark.skipif(not HAS_OPENVINO, reason=f"openvino not installed ({OPENVINO_EXTRA})")
BIN = Path(sys.executable).parent


def manifest_raw(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def set_tolerance(folder: Path, tolerance: float) -> None:
    """An export whose bound is ``tolerance`` (UNREACHABLE_BOUND: OpenVINO fp32's real ~1e-5 differences are over it)."""
    raw = manifest_raw(folder)
    raw["parity"]["tolerance"] = tolerance
    (folder / "manifest.json").write_text(json.dumps(raw, indent=2))


def block_openvino(monkeypatch) -> None:
    """What ``import openvino`` meets when the extra is not installed."""
    monkeypatch.setitem(sys.modules, "openvino", None)


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch) -> Path:
    """This test's own user cache (``$XDG_CACHE_HOME/ettrack``), empty at the start."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg" / "ettrack"


def records(cache: Path) -> list[dict]:
    folder = cache / verification.CACHE_SUBDIR
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []


@pytest.fixture
def checks(monkeypatch) -> list[str]:
    """Every first-use check that really runs (the real ``verify_backend``, counted), as ``backend/precision``."""
    ran: list[str] = []
    real = verification.verify_backend

    def counted(onnx_dir, candidate, backend, precision, *args, **kwargs):
        ran.append(f"{backend}/{precision}")
        return real(onnx_dir, candidate, backend, precision, *args, **kwargs)

    monkeypatch.setattr(verification, "verify_backend", counted)
    return ran


@pytest.fixture(scope="module")
def seeded(demo_export, tmp_path_factory) -> Path:
    """A user cache holding this machine's real records for the session's export (OpenVINO fp32, and bf16 where
    the CPU has it), made once for the tests that need a record, not a check."""
    if not HAS_OPENVINO:
        pytest.skip(f"openvino not installed ({OPENVINO_EXTRA})")
    xdg = tmp_path_factory.mktemp("seeded_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(xdg))
        load_backend(demo_export, "openvino", threads=1, notify=lambda _m: None)
        if cpu.has_native_bf16():
            load_backend(demo_export, "openvino", "bf16", threads=1, notify=lambda _m: None)
    return xdg / "ettrack"


def use_cache(seeded: Path, cache: Path) -> None:
    """This test's cache starts as a copy of the seeded one."""
    shutil.copytree(seeded, cache)


@pytest.fixture
def cpu_without_bf16(tmp_path, monkeypatch):
    """This process (and its children) read the cpuinfo of an AMD EPYC Zen 3 (AVX2 only, no bf16; tests/cpus.py)."""
    with pretend_cpu(EPYC_ZEN3, tmp_path, monkeypatch):
        assert cpu.has_native_bf16() is False
        yield


@pytest.fixture
def own_copy(demo_export, tmp_path) -> Path:
    return export_copy(demo_export, tmp_path / "export")


# -- load_backend: names, threads ------------------------------------------------------------------


def test_onnxruntime_has_no_bf16_and_says_who_has(demo_export):
    with pytest.raises(InputError) as e:
        load_backend(demo_export, "onnxruntime", "bf16")
    assert "--backend openvino" in str(e.value) and OPENVINO_EXTRA in str(e.value) and e.value.exit_code == 2
    with pytest.raises(InputError, match="unknown backend 'tensorrt'"):
        load_backend(demo_export, "tensorrt")
    with pytest.raises(InputError, match="unknown precision 'fp16'"):
        load_backend(demo_export, "openvino", "fp16")


def test_reference_is_not_checked_nor_recorded(demo_export, cache, checks):
    with unchanged(demo_export):
        assert isinstance(load_backend(demo_export), GraphPair)
    assert checks == [] and not cache.exists()


def test_threads_and_session_agree_or_are_refused(demo_export):
    """``threads=`` is never dropped for ``session=``: one count from either, two different counts refused."""
    def intra(pair):
        return pair.search.get_session_options().intra_op_num_threads

    assert intra(load_backend(demo_export, threads=1, session=SessionConfig(spinning=True))) == 1
    assert intra(load_backend(demo_export, session=SessionConfig(threads=1))) == 1
    assert intra(load_backend(demo_export, threads=1, session=SessionConfig(threads=1))) == 1
    with pytest.raises(InputError, match=r"threads=1 and session=SessionConfig\(threads=2\) disagree"):
        load_backend(demo_export, threads=1, session=SessionConfig(threads=2))
    with pytest.raises(InputError, match="the openvino backend does not have"):
        load_backend(demo_export, "openvino", threads=1, session=SessionConfig(spinning=True))


@needs_openvino
def test_openvino_takes_the_session_thread_count(demo_export):
    b = load_backend(demo_export, "openvino", session=SessionConfig(threads=1), verify=False)
    assert b.threads == 1 and b.search.config["INFERENCE_NUM_THREADS"] == 1


def test_verification_crops_are_the_exports():
    """The crops ettrack-export drew for its parity check (seed, order: per N the templates, then each size)."""
    rng = np.random.default_rng(20230103)
    for n, (z, searches) in zip((1, 3), verification_crops((1, 3), (256, 288)), strict=True):
        np.testing.assert_array_equal(z, rng.integers(0, 256, (n, 127, 127, 3), dtype=np.uint8))
        assert list(searches) == [256, 288]
        for s in (256, 288):
            np.testing.assert_array_equal(searches[s], rng.integers(0, 256, (n, s, s, 3), dtype=np.uint8))


# -- the first-use check, recorded in the user's cache -------------------------------------------------


def test_cache_dir_follows_xdg(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cache_dir() == tmp_path / "x" / "ettrack"
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == tmp_path / "home" / ".cache" / "ettrack"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # the XDG specification: a relative path is ignored
    assert cache_dir() == tmp_path / "home" / ".cache" / "ettrack"


def test_cache_key_changes_with_library_versions_cpu_and_cap():
    env = {"cpu": "Intel(R) Xeon(R)", "instruction_sets": ["AVX2", "AVX-512"], "native_bf16": False,
           "versions": {"onnxruntime": "1.32.0", "openvino": "2026.5.0", "ettrack": "0.3.0"},
           "onednn_max_cpu_isa": None}
    base = cache_path(cache_key("e1", "openvino", "fp32", env))
    variants = [
        {**env, "versions": {**env["versions"], "openvino": "2026.6.0"}},
        {**env, "versions": {**env["versions"], "ettrack": "0.3.1"}},
        {**env, "cpu": "AMD EPYC 7B13 64-Core Processor"},
        {**env, "instruction_sets": ["AVX2"]},
        {**env, "onednn_max_cpu_isa": "AVX2"},
    ]
    paths = {cache_path(cache_key("e1", "openvino", "fp32", v)) for v in variants}
    paths |= {cache_path(cache_key("e2", "openvino", "fp32", env)), cache_path(cache_key("e1", "openvino", "int8", env))}
    assert base not in paths and len(paths) == len(variants) + 2
    assert base == cache_path(cache_key("e1", "openvino", "fp32", {**env, "native_bf16": True}))  # follows the ISA


@needs_openvino
def test_first_use_is_checked_once_and_cached_never_in_the_export(demo_export, cache, checks, monkeypatch):
    said: list[str] = []
    with unchanged(demo_export):
        load_backend(demo_export, "openvino", threads=1, notify=said.append)
    assert checks == ["openvino/fp32"]
    first, result = said  # one line before it starts (what, how long, where, how to skip), then the figures
    assert first.startswith("checking openvino/fp32 against onnxruntime fp32 on the export's verification crops")
    assert verification.CHECK_TAKES in first and str(cache) in first and "--no-verify (verify=False)" in first
    assert result.startswith("openvino/fp32: max abs") and "passed" in result
    (entry,) = records(cache)
    manifest = load_manifest(demo_export)
    assert entry["passed"] is True and entry["bound"] == FP32_BOUND and entry["max_abs"] <= FP32_BOUND
    assert {(c["batch"], c["search_size"]) for c in entry["cases"]} == {(1, 256), (1, 288), (3, 256), (3, 288)}
    assert entry["units"].startswith("template features, cls logits, reg / 16") and "tracking" not in entry
    assert entry["export_id"] == manifest.export_id and entry["cpu"] == cpu.cpu_model()
    assert set(entry["versions"]) == {"onnxruntime", "openvino", "ettrack"} and entry["date"]
    assert entry["graphs"] == {"template": manifest.template.sha256, "search": manifest.search.sha256}
    assert "onednn_max_cpu_isa" in entry and isinstance(entry["instruction_sets"], list)

    said.clear()
    with unchanged(demo_export), unchanged(cache):
        load_backend(demo_export, "openvino", threads=1, notify=said.append)
    assert checks == ["openvino/fp32"] and said == []  # the record serves: not checked again

    # the record holds only for its key: other library versions, another bound, other graphs are checked again
    b = load_backend(demo_export, "openvino", threads=1, verify=False)
    env, graphs = verification.environment("openvino", b), {"template": manifest.template.sha256,
                                                             "search": manifest.search.sha256}
    assert verification.is_current(entry, env, graphs, FP32_BOUND)
    assert not verification.is_current({**entry, "versions": {**entry["versions"], "openvino": "2025.0.0"}},
                                       env, graphs, FP32_BOUND)
    assert not verification.is_current(entry, env, graphs, UNREACHABLE_BOUND)  # another bound
    assert not verification.is_current(entry, env, {**graphs, "search": "0" * 64}, FP32_BOUND)
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")  # a capped oneDNN is another key (read by the next process)
    assert not verification.is_current(entry, verification.environment("openvino", b), graphs, FP32_BOUND)


@needs_openvino
def test_another_cpu_is_another_key(demo_export, cache, checks, cpu_without_bf16):
    load_backend(demo_export, "openvino", threads=1, notify=lambda _m: None)
    (entry,) = records(cache)
    assert checks == ["openvino/fp32"] and entry["cpu"] == EPYC_ZEN3.model
    assert entry["instruction_sets"] == list(EPYC_ZEN3.instruction_sets) and entry["native_bf16"] is False


@needs_openvino
def test_verify_false_runs_nothing(demo_export, cache, checks):
    said: list[str] = []
    with unchanged(demo_export):
        load_backend(demo_export, "openvino", threads=1, verify=False, notify=said.append)
    assert checks == [] and said == [] and not cache.exists()


@needs_openvino
def test_a_matching_manifest_record_counts(own_copy, seeded, cache, checks):
    """A record ettrack-export --verify-backend left in the manifest serves when it matches: nothing is run, nothing
    is written (neither to the export nor to the cache)."""
    (entry,) = [r for r in records(seeded) if r["precision"] == "fp32"]
    raw = manifest_raw(own_copy)
    raw["backends"] = {"openvino/fp32": {k: v for k, v in entry.items() if k != "export_id"}}
    (own_copy / "manifest.json").write_text(json.dumps(raw, indent=2))
    with unchanged(own_copy):
        load_backend(own_copy, "openvino", threads=1, notify=lambda _m: None)
    assert checks == [] and not cache.exists()


@needs_openvino
def test_unwritable_cache_warns_and_loads(demo_export, tmp_path, monkeypatch, checks, capsys):
    """A cache that cannot be written (here XDG_CACHE_HOME is a file: even root cannot make a folder in it): one
    warning line, the backend loads. Without ``notify`` the lines go to stderr."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    with unchanged(demo_export):
        b = load_backend(demo_export, "openvino", threads=1)
    assert b.precision == "fp32" and checks == ["openvino/fp32"]
    checking, figures, warning = capsys.readouterr().err.splitlines()
    assert checking.startswith("ettrack: checking openvino/fp32") and figures.startswith("ettrack: openvino/fp32: max")
    assert warning.startswith("ettrack: warning: the openvino/fp32 figures could not be recorded in")
    assert "checked again on the next load" in warning and blocker.read_text() == ""


@needs_openvino
def test_bf16_differences_are_reported_not_held(seeded):
    if not cpu.has_native_bf16():
        pytest.skip(f"no native bf16 on this CPU ({cpu.features_summary()})")
    (entry,) = [r for r in records(seeded) if r["precision"] == "bf16"]
    assert entry["bound"] is None and entry["passed"] is None
    # bf16's differences show, far over the fp32 bound (not fp32 under another label), and stay well under the values
    assert FP32_BOUND < entry["max_abs"] < BF16_MAX_ABS
    print("openvino/bf16:", json.dumps({k: entry[k] for k in ("max_abs", "cases")}))


@needs_openvino
def test_fp32_outside_the_bound_fails_once_per_key(own_copy, checks):
    set_tolerance(own_copy, UNREACHABLE_BOUND)
    with pytest.raises(BackendMismatchError) as e:
        load_backend(own_copy, "openvino", threads=1, notify=lambda _m: None)
    msg = str(e.value)
    assert "differs from onnxruntime fp32" in msg and f"> {UNREACHABLE_BOUND:g}" in msg and "\n" not in msg and e.value.exit_code == 2
    with pytest.raises(BackendMismatchError):  # the failed record is this key's answer: not measured again
        load_backend(own_copy, "openvino", threads=1, notify=lambda _m: None)
    assert checks == ["openvino/fp32"]


_READ_ONLY_LOADS = textwrap.dedent("""
    import json, os, sys
    from pathlib import Path
    from ettrack.common.cpu import has_native_bf16
    from ettrack.runtime.session import load_backend
    folder = Path(sys.argv[1])
    try:
        (folder / "probe").write_text("")
        sys.exit("the export folder is writable")
    except OSError:
        pass
    said = []
    combos = [("onnxruntime", "fp32"), ("onnxruntime", "int8"), ("openvino", "fp32"), ("openvino", "int8")]
    combos += [("openvino", "bf16")] if has_native_bf16() else []
    for backend, precision in combos:
        for _ in range(2):
            load_backend(folder, backend, precision, threads=1, notify=said.append)
    print(json.dumps({"combos": ["/".join(c) for c in combos], "said": said}))
""")


def _read_only(folder: Path) -> list[str]:
    """A command prefix that runs its command with ``folder`` read-only: a read-only bind mount in a mount namespace
    of its own (root writes through any file mode), else the folder's mode."""
    if os.geteuid() != 0:
        return []
    prefix = ["unshare", "-m", "sh", "-c",
              'mount --bind "$0" "$0" && mount -o remount,ro,bind "$0" "$0" && exec "$@"', str(folder)]
    if not shutil.which("unshare") or subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:
        pytest.skip("cannot make a read-only folder as root here (unshare -m)")
    return prefix


@needs_openvino
@pytest.mark.slow
def test_read_only_export_loads_every_backend_and_precision(demo_int8_export, cache):
    """Every backend/precision loads (checked once each, twice loaded) from a read-only export: nothing written,
    nothing created there, the records in the cache."""
    folder = demo_int8_export
    before = snapshot(folder)
    if os.geteuid() != 0:
        folder.chmod(0o555)
    try:
        proc = subprocess.run([*_read_only(folder), sys.executable, "-c", _READ_ONLY_LOADS, str(folder)],
                              capture_output=True, text=True, timeout=900)
    finally:
        folder.chmod(0o755)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert snapshot(folder) == before
    checked = [m.split()[1] for m in out["said"] if m.startswith("checking ")]
    assert checked == [c for c in out["combos"] if c != "onnxruntime/fp32"], out["said"]  # once each
    assert not [m for m in out["said"] if m.startswith("warning")], out["said"]
    assert sorted(f"{r['backend']}/{r['precision']}" for r in records(cache)) == sorted(checked)
    fp32 = [r for r in records(cache) if r["precision"] == "fp32"]
    assert all(r["passed"] is True for r in fp32) and all(r["passed"] is None for r in records(cache)
                                                           if r["precision"] != "fp32")


# -- ettrack-eval -----------------------------------------------------------------------------------


def _otb(bundled_clip: Path, root: Path, frames: int = 6) -> Path:
    seq = root / "orbit"
    (seq / "img").mkdir(parents=True)
    for f in sorted((bundled_clip / "img").glob("*.jpg"))[:frames]:
        shutil.copy(f, seq / "img" / f.name)
    lines = (bundled_clip / "groundtruth_rect.txt").read_text().splitlines()[:frames]
    (seq / "groundtruth_rect.txt").write_text("\n".join(lines) + "\n")
    return root


def _eval(*args):
    from ettrack.eval.cli import main

    result = CliRunner().invoke(main, ["--no-progress", *map(str, args)])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    return result


@needs_openvino
def test_eval_on_openvino(demo_export, bundled_clip, tmp_path, cache):
    ds = _otb(bundled_clip, tmp_path / "ds")
    with unchanged(demo_export):
        r = _eval("--onnx", demo_export, "--dataset", ds, "--format", "otb", "--results", tmp_path / "res",
                  "--backend", "openvino", "--name", "ov")
    assert r.exit_code == 0, r.output
    assert len((tmp_path / "res" / "ov" / "orbit.txt").read_text().splitlines()) == 6
    assert "ettrack-eval: checking openvino/fp32" in r.stderr
    assert [(e["backend"], e["precision"], e["passed"]) for e in records(cache)] == [("openvino", "fp32", True)]


def test_eval_backend_errors(demo_export, bundled_clip, tmp_path, monkeypatch):
    ds = _otb(bundled_clip, tmp_path / "ds", frames=3)
    args = ["--onnx", demo_export, "--dataset", ds, "--format", "otb", "--results", tmp_path / "res"]
    r = _eval(*args, "--precision", "bf16")
    assert r.exit_code == 2 and "--backend openvino" in r.stderr, r.output
    block_openvino(monkeypatch)
    r = _eval(*args, "--backend", "openvino")
    assert r.exit_code == 2 and OPENVINO_EXTRA in r.stderr and r.stderr.startswith("ettrack-eval: error:"), r.output


@needs_openvino
def test_eval_bf16_refused_without_native_bf16(demo_export, bundled_clip, tmp_path, cpu_without_bf16):
    ds = _otb(bundled_clip, tmp_path / "ds", frames=3)
    r = _eval("--onnx", demo_export, "--dataset", ds, "--format", "otb", "--results", tmp_path / "res",
              "--backend", "openvino", "--precision", "bf16")
    assert r.exit_code == 2 and "needs a CPU with native bf16" in r.stderr and EPYC_ZEN3.model in r.stderr, r.output


# -- ettrack-vot ------------------------------------------------------------------------------------


def _vot(*args) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "ettrack-vot"), *map(str, args)], stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=300)


@needs_openvino
def test_vot_serves_on_openvino(demo_export, seeded, cache):
    """The server starts on the OpenVINO backend (its record read from the child's XDG cache: not checked again),
    then finds no client (exit 3)."""
    pytest.importorskip("trax")
    use_cache(seeded, cache)
    with unchanged(demo_export), unchanged(cache):
        proc = _vot("--onnx", demo_export, "--backend", "openvino", "--threads", "1")
    assert proc.returncode == 3 and proc.stdout.startswith("@@TRAX:hello"), proc.stderr
    assert "checking" not in proc.stderr and "Traceback" not in proc.stderr


def test_vot_backend_errors(demo_export, monkeypatch):
    from ettrack.eval.vot import main

    pytest.importorskip("trax")
    r = CliRunner().invoke(main, ["--onnx", str(demo_export), "--precision", "bf16"])
    assert r.exit_code == 2 and "--backend openvino" in r.stderr, r.output
    block_openvino(monkeypatch)
    r = CliRunner().invoke(main, ["--onnx", str(demo_export), "--backend", "openvino"])
    assert r.exit_code == 2 and OPENVINO_EXTRA in r.stderr and "Traceback" not in r.output, r.output


# -- ettrack-bench ----------------------------------------------------------------------------------


def _bench(*args):
    from ettrack.bench.cli import main

    return CliRunner().invoke(main, list(map(str, args)))


@needs_openvino
def test_bench_every_backend_interleaved(demo_export, bundled_clip, tmp_path, seeded, cache):
    """The bench checks each backend first (here the records are in the cache already) and never modifies the export."""
    use_cache(seeded, cache)
    out = tmp_path / "b.json"
    with unchanged(demo_export):
        r = _bench("--onnx", demo_export, "--clip", bundled_clip, "--quick", "--threads", "1", "--json", out)
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    names = [row["variant"] for row in data["rows"]]
    want = ["onnx-fp32", "openvino-fp32"] + (["openvino-bf16"] if cpu.has_native_bf16() else [])
    assert names == want, names  # the export has no int8 variant: no int8 rows
    for row in data["rows"][1:]:
        assert row["parity"]["against"] == "onnx-fp32 (1 thr)" and row["track"]["fps"] > 0
        assert f"{row['variant']} / onnx-fp32 track FPS (best threads each)" in data["ratios"]
    ov = data["rows"][1]
    assert ov["parity"]["max_abs"] <= FP32_BOUND, ov["parity"]  # the network's units: reg / 16
    assert ov["parity"]["iou_min"] >= FP32_IOU_MIN
    m = data["machine"]
    assert m["cpu"] == cpu.cpu_model() and isinstance(m["instruction_sets"], list) and m["versions"]["openvino"]
    assert m["cpu_summary"] in r.output and "| openvino-fp32 | 1 |" in r.output
    assert {f"{e['backend']}/{e['precision']}" for e in records(cache)} == {n.replace("-", "/") for n in want[1:]}


def test_bench_backend_errors(demo_export, bundled_clip, monkeypatch, tmp_path):
    r = _bench("--onnx", demo_export, "--clip", bundled_clip, "--quick", "--backend", "onnxruntime",
               "--precision", "bf16")
    assert r.exit_code == 2 and "--precision bf16: no backend named offers it" in r.output, r.output
    r = _bench("--onnx", demo_export, "--clip", bundled_clip, "--quick", "--precision", "int8")
    assert r.exit_code == 2 and "--int8" in r.output, r.output
    block_openvino(monkeypatch)
    r = _bench("--onnx", demo_export, "--clip", bundled_clip, "--quick", "--backend", "openvino")
    assert r.exit_code == 2 and OPENVINO_EXTRA in r.output, r.output


@needs_openvino
def test_bench_bf16_refused_without_native_bf16(demo_export, bundled_clip, cpu_without_bf16):
    r = _bench("--onnx", demo_export, "--clip", bundled_clip, "--quick", "--threads", "1",
               "--backend", "openvino", "--precision", "bf16")
    assert r.exit_code == 2 and "needs a CPU with native bf16" in r.output, r.output


# -- ettrack-export --verify-backend ----------------------------------------------------------------


def test_export_verify_backend_without_the_extra_fails_first(tmp_path, monkeypatch):
    from ettrack.export.cli import main

    block_openvino(monkeypatch)
    r = CliRunner().invoke(main, [str(tmp_path / "out"), "--verify-backend", "openvino"])
    assert r.exit_code == 2 and OPENVINO_EXTRA in r.output, r.output
    assert not (tmp_path / "out" / "manifest.json").exists()  # refused before a minute of exporting


@needs_openvino
@pytest.mark.slow
def test_export_verify_backend_records_in_the_manifest(own_copy, cache, checks):
    """ettrack-export --verify-backend's step (export time, the one writer of a record into the manifest) on a copy
    of the session's export: every precision OpenVINO offers here, tracking included; a later load uses the record."""
    from ettrack.export.cli import verify_backend as export_verify

    lines = [export_verify(own_copy, "openvino", p) for p in ("fp32", "bf16", "int8")]
    assert lines[0].startswith("openvino/fp32: max abs") and "passed" in lines[0] and "tracker IoU" in lines[0]
    assert lines[2] == "openvino/int8: not checked: the export has no int8 variant (--int8 adds it)"
    recorded = manifest_raw(own_copy)["backends"]
    assert recorded["openvino/fp32"]["passed"] is True and recorded["openvino/fp32"]["tracking"]["min_iou"] >= FP32_IOU_MIN
    assert ("openvino/bf16" in recorded) == bool(cpu.has_native_bf16())
    load_manifest(own_copy)  # every check of the manifest still holds
    done = len(checks)
    with unchanged(own_copy):
        load_backend(own_copy, "openvino", threads=1, notify=lambda _m: None)
    assert len(checks) == done and not cache.exists()  # the export's record serves: nothing run, nothing cached
