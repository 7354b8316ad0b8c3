"""Which CPU this is and which of its instruction sets matter to the inference backends.

The backends' speed depends on the CPU more than on anything else we control:
AVX-512 VNNI speeds up int8, AMX and AVX512-BF16 make bf16 matrix products
native (OpenVINO's bf16 path is only worth running, and only honestly labelled
"bf16", where one of them is there). Reports name the CPU and these flags so a
reader knows which rows to expect on their machine. Linux only reads them
(``/proc/cpuinfo``); elsewhere the flags are unknown (``None``), not absent.
Pure stdlib.
"""

from __future__ import annotations

import os
import platform
from functools import lru_cache
from pathlib import Path

__all__ = ["RELEVANT_FLAGS", "BF16_FLAGS", "CPUINFO_VAR", "cpuinfo_path", "cpu_model", "cpu_flags", "has_native_bf16", "features_summary"]

CPUINFO = Path("/proc/cpuinfo")

# Flag name in /proc/cpuinfo -> what a report calls it, in the order reports list them.
RELEVANT_FLAGS: dict[str, str] = {
    "avx2": "AVX2",
    "avx512f": "AVX-512",
    "avx512_vnni": "AVX512-VNNI",
    "avx_vnni": "AVX-VNNI",
    "avx512_bf16": "AVX512-BF16",
    "amx_tile": "AMX",
    "amx_bf16": "AMX-BF16",
    "amx_int8": "AMX-INT8",
}
# Either one makes bf16 matrix products native (AMX tiles, or AVX-512 dot products on bf16 pairs).
BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def _cpuinfo_fields(text: str) -> dict[str, str]:
    """The first processor's ``key: value`` lines (every core of one machine reports the same model and flags)."""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break
            continue
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


#: A file read instead of /proc/cpuinfo (the C++ runtime reads the same variable): how the tests run both answers
#: of every CPU-dependent branch (bf16 refused or not, a report's instruction sets) on whichever CPU they are on.
CPUINFO_VAR = "ETTRACK_CPUINFO"


def cpuinfo_path() -> Path:
    """Where the flags are read from: ``$ETTRACK_CPUINFO`` when set, else :data:`CPUINFO`."""
    return Path(os.environ.get(CPUINFO_VAR) or CPUINFO)


@lru_cache(maxsize=1)
def _fields() -> dict[str, str] | None:
    try:
        return _cpuinfo_fields(cpuinfo_path().read_text(errors="replace"))
    except OSError:
        return None


def cpu_model() -> str:
    """The CPU's marketing name (``model name``), else what the platform module says, else ``"unknown CPU"``."""
    fields = _fields() or {}
    for key in ("model name", "Model", "cpu model", "Hardware"):
        if fields.get(key):
            return fields[key]
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_flags() -> frozenset[str] | None:
    """Every flag ``/proc/cpuinfo`` lists (``flags`` on x86, ``Features`` on ARM); ``None`` where it cannot be read."""
    fields = _fields()
    if fields is None:
        return None
    return frozenset((fields.get("flags") or fields.get("Features") or "").split())


def has_native_bf16() -> bool | None:
    """True with AMX-BF16 or AVX512-BF16, False without either, None where the flags cannot be read."""
    flags = cpu_flags()
    if flags is None:
        return None
    return any(f in flags for f in BF16_FLAGS)


def features_summary() -> str:
    """One line for reports: the CPU, its core count and which of :data:`RELEVANT_FLAGS` it has.

    E.g. ``Intel(R) Xeon(R) Processor, 2 logical cores: AVX2, AVX-512, AVX512-VNNI, AVX512-BF16, AMX, AMX-BF16,
    AMX-INT8 (native bf16: yes)``.
    """
    flags = cpu_flags()
    cores = os.cpu_count() or 0
    head = f"{cpu_model()}, {cores} logical core{'s' if cores != 1 else ''}"
    if flags is None:
        return f"{head}: instruction sets unknown (no /proc/cpuinfo)"
    present = [name for flag, name in RELEVANT_FLAGS.items() if flag in flags]
    native = "yes" if has_native_bf16() else "no"
    return f"{head}: {', '.join(present) or 'none of ' + ', '.join(RELEVANT_FLAGS.values())} (native bf16: {native})"
