"""The two CPU kinds the suite must pass on, as the /proc/cpuinfo text ettrack reads, and a way to pretend to be one.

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

    def cpuinfo(self) -> str:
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
