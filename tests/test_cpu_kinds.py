"""Every CPU-dependent branch, run for both CPU kinds the suite must pass on, on whichever CPU it is on.

The flags are injected (``tests/cpus.py``: ``ETTRACK_CPUINFO``), so the Xeon's
answer (native bf16, AVX-512, AMX) and the AMD EPYC Zen 3's (AVX2 only) are
both asserted here on either machine. What an injected flag cannot change, the
kernels OpenVINO really compiles, is asserted where the test reads it from
OpenVINO itself (both answers written out).
"""

from __future__ import annotations

import importlib.util

import pytest

from ettrack.common import cpu
from ettrack.runtime import verification
from ettrack.runtime.openvino_backend import BackendUnavailableError, onednn_isa_cap
from ettrack.runtime.session import load_backend

from .cpus import ARM_KINDS, CPU_KINDS, RK3588, XEON_AMX, CpuKind, pretend_cpu

HAS_OPENVINO = importlib.util.find_spec("openvino") is not None
needs_openvino = pytest.mark.skipif(not HAS_OPENVINO, reason="openvino not installed (pip install 'ettrack[openvino]')")
kinds = pytest.mark.parametrize("kind", CPU_KINDS, ids=lambda k: k.name)


@kinds
def test_flags_bf16_and_summary(kind: CpuKind, tmp_path, monkeypatch):
    with pretend_cpu(kind, tmp_path, monkeypatch):
        assert cpu.cpu_model() == kind.model
        assert cpu.has_native_bf16() is kind.native_bf16
        summary = cpu.features_summary()
        assert summary.startswith(kind.model) and summary.endswith(f"(native bf16: {'yes' if kind.native_bf16 else 'no'})")
        assert ("AVX-512" in summary) is (kind is XEON_AMX)


@pytest.mark.parametrize("kind", ARM_KINDS, ids=lambda k: k.name)
def test_arm_cores_and_features(kind: CpuKind, tmp_path, monkeypatch):
    """ARM: the cores by name (both kinds of a big.LITTLE board), NEON/FP16/dotprod/i8mm/BF16/SVE from Features."""
    with pretend_cpu(kind, tmp_path, monkeypatch):
        assert cpu.cpu_model() == kind.model
        assert cpu.instruction_sets() == list(kind.instruction_sets)
        assert cpu.has_native_bf16() is False
        assert cpu.features_summary().endswith(": " + ", ".join(kind.instruction_sets))
        assert cpu.features_summary().startswith(kind.model + ", ")


def test_hwcap_bits_are_the_kernels(monkeypatch):
    """The aux vector's bits as arch/arm64/include/uapi/asm/hwcap.h numbers them (HWCAP_ASIMD 1 << 1, HWCAP_ASIMDHP
    1 << 10, HWCAP_ASIMDDP 1 << 20, HWCAP_SVE 1 << 22; HWCAP2_SVE2 1 << 1, HWCAP2_I8MM 1 << 13, HWCAP2_BF16 1 << 14),
    read as on an aarch64 Linux with a getauxval of those words."""
    words = {16: 1 << 1 | 1 << 10 | 1 << 20 | 1 << 0 | 1 << 21, 26: 1 << 13 | 1 << 0}

    class GetAuxval:  # ctypes' function object: restype/argtypes are set on it, then it is called with the word
        restype = argtypes = None

        def __call__(self, word):
            return words[int(word)]

    monkeypatch.setattr(cpu.platform, "machine", lambda: "aarch64")
    monkeypatch.setattr(cpu.platform, "system", lambda: "Linux")
    monkeypatch.setattr(cpu.ctypes, "CDLL", lambda _name: type("L", (), {"getauxval": GetAuxval()})())
    assert cpu._hwcap_features() == {"asimd", "asimdhp", "asimddp", "i8mm"}
    words[16] |= 1 << 22
    words[26] |= 1 << 1 | 1 << 14
    assert cpu._hwcap_features() == {"asimd", "asimdhp", "asimddp", "i8mm", "sve", "sve2", "bf16"}


def test_emulated_aarch64_reads_the_aux_vector_not_the_hosts_flags(tmp_path, monkeypatch):
    """An emulator that passes the x86 host's /proc/cpuinfo through (older qemu-user): the model says so and the
    flags come from HWCAP."""
    (tmp_path / "cpuinfo").write_text(XEON_AMX.cpuinfo())
    monkeypatch.setattr(cpu, "cpuinfo_path", lambda: tmp_path / "cpuinfo")  # the host's text, not an injection
    monkeypatch.delenv(cpu.CPUINFO_VAR, raising=False)
    monkeypatch.setattr(cpu.platform, "machine", lambda: "aarch64")
    monkeypatch.setattr(cpu, "_hwcap_features", lambda: frozenset({"asimd", "asimdhp", "asimddp"}))
    cpu._fields.cache_clear()
    try:
        assert cpu.cpu_model() == f"aarch64 emulated on {XEON_AMX.model}"
        assert cpu.instruction_sets() == ["NEON", "FP16", "dotprod"]
        assert cpu.has_native_bf16() is False
    finally:
        cpu._fields.cache_clear()


@pytest.mark.parametrize("kind", (*CPU_KINDS, RK3588), ids=lambda k: k.name)
def test_reports_name_the_cpu_they_ran_on(kind: CpuKind, tmp_path, monkeypatch):
    """The first-use record and the bench's machine record: the CPU's name, its instruction sets, native bf16."""
    from ettrack.bench.measure import machine

    with pretend_cpu(kind, tmp_path, monkeypatch):
        env = verification.environment("onnxruntime", None)
        bench = machine()
    assert env["cpu"] == bench["cpu"] == kind.model
    assert env["instruction_sets"] == bench["instruction_sets"] == list(kind.instruction_sets)
    assert env["native_bf16"] is bench["native_bf16"] is kind.native_bf16


@kinds
def test_bench_rows_follow_native_bf16(kind: CpuKind, tmp_path, monkeypatch, demo_export):
    """The OpenVINO study and the per-op profile run a bf16 row exactly where the CPU has native bf16."""
    from ettrack.bench.op_profile import _openvino_plan
    from ettrack.bench.openvino_study import variants

    with pretend_cpu(kind, tmp_path, monkeypatch):
        rows, skipped = variants(demo_export, has_int8=False)
        plan = _openvino_plan(demo_export)
    assert ("OpenVINO bf16" in rows) is kind.native_bf16 and ("OpenVINO bf16" in skipped) is not kind.native_bf16
    if not kind.native_bf16:
        assert kind.model in skipped["OpenVINO bf16"]
    assert ("bf16" in plan) is kind.native_bf16 and plan["fp32"] == ("fp32", "f32")


@needs_openvino
@kinds
@pytest.mark.parametrize("cap", [None, "AVX2"])
def test_bf16_through_load_backend(kind: CpuKind, cap: str | None, tmp_path, monkeypatch, demo_export):
    """bf16 refused without native bf16 whatever the cap; with it, refused under an AVX2 cap (oneDNN cannot run it
    there), and uncapped loaded exactly where OpenVINO's plugin lists BF16 on the real CPU."""
    import openvino

    if cap:
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", cap)  # read by ettrack before anything compiles (onednn_isa_cap)
    else:
        monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
        monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    assert onednn_isa_cap() == cap
    listed = "BF16" in openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    with pretend_cpu(kind, tmp_path, monkeypatch):
        try:
            backend = load_backend(demo_export, "openvino", "bf16", threads=1, verify=False)
            refusal = None
        except BackendUnavailableError as e:
            refusal = str(e)
    if not kind.native_bf16:
        assert refusal is not None and "has neither" in refusal and kind.model in refusal, refusal
    elif cap:
        assert refusal is not None and "capped to AVX2" in refusal and "ONEDNN_MAX_CPU_ISA" in refusal, refusal
    elif listed:  # a real bf16 CPU told it is one
        assert refusal is None and backend.describe()["precision"] == "bf16"
    else:  # an AVX2 CPU told it has AMX: OpenVINO's own capability list still refuses it
        assert refusal is not None and "reports no BF16 capability" in refusal, refusal
    assert refusal is None or "\n" not in refusal

