"""The CPU kinds the suite must pass on (and ARM boards), as the /proc/cpuinfo text ettrack reads, and a way to pretend to be one.

A branch on the CPU (bf16 refused or not, a report's instruction sets) would
otherwise only run the answer of the CPU the suite happens to be on, so a
test could pass on the Xeon and fail on an AMD EPYC, or the other way round.
:func:`pretend_cpu` points ``ETTRACK_CPUINFO`` (read by ``ettrack.common.cpu``
and by the C++ runtime, and inherited by child processes) at one of these
texts, so every test that branches on the CPU runs both answers on any CPU.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from ettrack.common import cpu


@dataclass(frozen=True)
class CpuKind:
    name: str
    model: str
    flags: str
    native_bf16: bool
    instruction_sets: tuple[str, ...]  # what ettrack's reports list (common.cpu.RELEVANT_FLAGS, in its order)

    text: str = ""  # the whole /proc/cpuinfo, where it is not the x86 layout cpuinfo() writes (ARM boards)

    def cpuinfo(self) -> str:
        if self.text:
            return self.text
        return "".join(f"processor\t: {i}\nmodel name\t: {self.model}\nflags\t\t: {self.flags}\n\n" for i in range(2))


#: The Intel Xeon the suite was developed on (AVX-512, VNNI, AMX, AVX512-BF16), flags as its /proc/cpuinfo lists them.
XEON_AMX = CpuKind(
    "xeon-amx", "Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz",
    "fpu sse sse2 ssse3 sse4_1 sse4_2 avx f16c avx2 fma bmi2 avx512f avx512dq avx512cd avx512bw avx512vl "
    "avx512_vnni avx_vnni avx512_bf16 amx_bf16 amx_tile amx_int8",
    True, ("AVX2", "AVX-512", "AVX512-VNNI", "AVX-VNNI", "AVX512-BF16", "AMX", "AMX-BF16", "AMX-INT8"))
#: The AMD EPYC Zen 3 of issue 23 (AVX2 and FMA only: no AVX-512, no VNNI, no bf16).
EPYC_ZEN3 = CpuKind(
    "epyc-zen3", "AMD EPYC 7B13 64-Core Processor",
    "fpu sse sse2 ssse3 sse4_1 sse4_2 avx f16c avx2 fma bmi2 sha_ni vaes vpclmulqdq",
    False, ("AVX2",))
CPU_KINDS = (XEON_AMX, EPYC_ZEN3)


def _arm_cpuinfo(cores: list[tuple[str, str, str]], features: str, board: str = "") -> str:
    """An aarch64 kernel's /proc/cpuinfo: a block per core (variant, part, revision), no model name, the board last."""
    text = "".join(f"processor\t: {i}\nBogoMIPS\t: 108.00\nFeatures\t: {features}\nCPU implementer\t: 0x41\n"
                   f"CPU architecture: 8\nCPU variant\t: {v}\nCPU part\t: {part}\nCPU revision\t: {r}\n\n"
                   for i, (v, part, r) in enumerate(cores))
    return text + (f"Revision\t: d04170\nModel\t\t: {board}\n" if board else "")


_A76_FEATURES = "fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp"
#: The ARM boards of docs/arm.md and a Neoverse server, as their kernels print /proc/cpuinfo (the layout and the
#: Features of each core type as the boards' published dumps show them): the parser's cases: no ARM board is here,
#: and qemu-user 10 synthesizes one text only, its emulated CPU's (tests/aarch64 checks that one). ``native_bf16``
#: is x86's AMX / AVX512-BF16 path, never ARM's.
RPI5 = CpuKind("rpi5", "4x Cortex-A76 (Raspberry Pi 5 Model B Rev 1.0)", _A76_FEATURES, False,
               ("NEON", "FP16", "dotprod"),
               _arm_cpuinfo([("0x4", "0xd0b", "1")] * 4, _A76_FEATURES, "Raspberry Pi 5 Model B Rev 1.0"))
RK3588 = CpuKind("rk3588", "4x Cortex-A55 + 4x Cortex-A76", _A76_FEATURES, False, ("NEON", "FP16", "dotprod"),
                 _arm_cpuinfo([("0x2", "0xd05", "0")] * 4 + [("0x4", "0xd0b", "0")] * 4, _A76_FEATURES))
_ORIN_FEATURES = _A76_FEATURES + " uscat ilrcpc flagm paca pacg"
JETSON_ORIN = CpuKind("jetson-orin", "6x Cortex-A78AE", _ORIN_FEATURES, False, ("NEON", "FP16", "dotprod"),
                      _arm_cpuinfo([("0x1", "0xd42", "1")] * 6, _ORIN_FEATURES))
_V1_FEATURES = ("fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm jscvt fcma lrcpc dcpop "
                "sha3 sm3 sm4 asimddp sha512 sve asimdfhm dit uscat ilrcpc flagm ssbs paca pacg dcpodp svei8mm svebf16 "
                "i8mm bf16 dgh rng")
GRAVITON3 = CpuKind("graviton3", "2x Neoverse-V1", _V1_FEATURES, False, ("NEON", "FP16", "dotprod", "i8mm", "BF16", "SVE"),
                    _arm_cpuinfo([("0x1", "0xd40", "1")] * 2, _V1_FEATURES))
ARM_KINDS = (RPI5, RK3588, JETSON_ORIN, GRAVITON3)


@contextmanager
def pretend_cpu(kind: CpuKind, folder: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[CpuKind]:
    """This process and its children read ``kind``'s cpuinfo instead of the real one, for the block."""
    path = folder / f"cpuinfo-{kind.name}"
    path.write_text(kind.cpuinfo())
    with monkeypatch.context() as mp:
        mp.setenv(cpu.CPUINFO_VAR, str(path))
        cpu._fields.cache_clear()
        try:
            yield kind
        finally:
            cpu._fields.cache_clear()
    cpu._fields.cache_clear()
