"""Which CPU this is and which of its instruction sets matter to the inference backends.

The backends' speed depends on the CPU more than on anything else we control:
AVX-512 VNNI speeds up int8, AMX and AVX512-BF16 make bf16 matrix products
native (OpenVINO's bf16 path is only worth running, and only honestly labelled
"bf16", where one of them is there). Reports name the CPU and these flags so a
reader knows which rows to expect on their machine. On ARM the same holds for
NEON's fp16 arithmetic, dot products (dotprod), int8 matrix multiply (i8mm),
bf16 and SVE, from the kernel's ``Features`` line, else from its HWCAP bits (what
the running process may use; an emulator that passes the host's x86
/proc/cpuinfo through, as older qemu-user does, leaves only those). Linux only reads them (``/proc/cpuinfo``); elsewhere the
flags are unknown (``None``), not absent. Pure stdlib.
"""

from __future__ import annotations

import ctypes
import os
import platform
from collections import Counter
from functools import lru_cache
from pathlib import Path

__all__ = ["ARM_FEATURES", "RELEVANT_FLAGS", "BF16_FLAGS", "CPUINFO_VAR", "cpuinfo_path", "cpu_model", "cpu_flags",
           "has_native_bf16", "features_summary", "instruction_sets"]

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

# The same on ARM (aarch64): the name in the kernel's Features line -> what a report calls it. asimd is NEON itself;
# asimdhp is its fp16 arithmetic (OpenVINO's and ncnn's fp16 paths), asimddp and i8mm the int8 dot products.
ARM_FEATURES: dict[str, str] = {
    "asimd": "NEON",
    "asimdhp": "FP16",
    "asimddp": "dotprod",
    "i8mm": "i8mm",
    "bf16": "BF16",
    "sve": "SVE",
    "sve2": "SVE2",
}
# Their bits in the aux vector (Linux arch/arm64/include/uapi/asm/hwcap.h): (AT_HWCAP = 16 or AT_HWCAP2 = 26, bit).
_HWCAP_BITS: dict[str, tuple[int, int]] = {
    "asimd": (16, 1), "asimdhp": (16, 10), "asimddp": (16, 20), "sve": (16, 22),
    "sve2": (26, 1), "i8mm": (26, 13), "bf16": (26, 14),
}
# (CPU implementer, CPU part) -> core name: ARM Ltd's cores of the boards ettrack documents (docs/arm.md) and the
# Neoverse servers; NVIDIA's Carmel (Jetson Xavier). Others are named by their numbers.
_ARM_PARTS: dict[tuple[int, int], str] = {
    (0x41, 0xD03): "Cortex-A53", (0x41, 0xD04): "Cortex-A35", (0x41, 0xD05): "Cortex-A55",
    (0x41, 0xD07): "Cortex-A57", (0x41, 0xD08): "Cortex-A72", (0x41, 0xD09): "Cortex-A73",
    (0x41, 0xD0A): "Cortex-A75", (0x41, 0xD0B): "Cortex-A76", (0x41, 0xD0C): "Neoverse-N1",
    (0x41, 0xD0D): "Cortex-A77", (0x41, 0xD40): "Neoverse-V1", (0x41, 0xD41): "Cortex-A78",
    (0x41, 0xD42): "Cortex-A78AE", (0x41, 0xD44): "Cortex-X1", (0x41, 0xD46): "Cortex-A510",
    (0x41, 0xD47): "Cortex-A710", (0x41, 0xD48): "Cortex-X2", (0x41, 0xD49): "Neoverse-N2",
    (0x41, 0xD4B): "Cortex-A78C", (0x41, 0xD4F): "Neoverse-V2", (0x41, 0xD80): "Cortex-A520",
    (0x41, 0xD81): "Cortex-A720", (0x4E, 0x004): "NVIDIA Carmel",
}


def _cpuinfo_blocks(text: str) -> list[dict[str, str]]:
    """Every blank-line separated block of ``key: value`` lines (one per processor, then the board's on ARM)."""
    blocks: list[dict[str, str]] = [{}]
    for line in text.splitlines():
        if not line.strip():
            if blocks[-1]:
                blocks.append({})
            continue
        key, sep, value = line.partition(":")
        if sep:
            blocks[-1].setdefault(key.strip(), value.strip())
    return [b for b in blocks if b]


def _cpuinfo_fields(text: str) -> dict[str, str]:
    """The first processor's ``key: value`` lines (x86 cores of one machine report the same model and flags)."""
    blocks = _cpuinfo_blocks(text)
    return blocks[0] if blocks else {}


def _arm_cores(blocks: list[dict[str, str]]) -> str | None:
    """The ARM cores by name and count, big.LITTLE included (e.g. ``4x Cortex-A55 + 4x Cortex-A76``); None off ARM."""
    parts: Counter[str] = Counter()
    for b in blocks:
        if "CPU part" not in b:
            continue
        try:
            key = (int(b.get("CPU implementer", "0"), 16), int(b["CPU part"], 16))
        except ValueError:
            continue
        parts[_ARM_PARTS.get(key, f"ARM core 0x{key[0]:x}/0x{key[1]:03x}")] += 1
    if not parts:
        return None
    return " + ".join(f"{n}x {name}" for name, n in parts.items())


def _runs_on_aarch64() -> bool:
    """This process runs aarch64 code (natively or emulated), whatever the cpuinfo text says."""
    return platform.machine().lower() in ("aarch64", "arm64")


def _hwcap_features() -> frozenset[str] | None:
    """The ARM features this process may use, from the aux vector (aarch64 Linux only; None elsewhere)."""
    if not _runs_on_aarch64() or platform.system() != "Linux":
        return None
    try:
        getauxval = ctypes.CDLL(None).getauxval
    except (OSError, AttributeError):
        return None
    getauxval.restype = ctypes.c_ulong
    getauxval.argtypes = [ctypes.c_ulong]
    words = {16: int(getauxval(16)), 26: int(getauxval(26))}
    return frozenset(name for name, (word, bit) in _HWCAP_BITS.items() if words[word] >> bit & 1)


#: A file read instead of /proc/cpuinfo (the C++ runtime reads the same variable): how the tests run both answers
#: of every CPU-dependent branch (bf16 refused or not, a report's instruction sets) on whichever CPU they are on.
CPUINFO_VAR = "ETTRACK_CPUINFO"


def cpuinfo_path() -> Path:
    """Where the flags are read from: ``$ETTRACK_CPUINFO`` when set, else :data:`CPUINFO`."""
    return Path(os.environ.get(CPUINFO_VAR) or CPUINFO)


@lru_cache(maxsize=1)
def _fields() -> list[dict[str, str]] | None:
    """The cpuinfo blocks, read once (``cache_clear`` after pointing :data:`CPUINFO_VAR` elsewhere)."""
    try:
        return _cpuinfo_blocks(cpuinfo_path().read_text(errors="replace"))
    except OSError:
        return None


def _is_arm() -> bool:
    """ARM flags apply: the cpuinfo is an ARM one (``Features``), or this process runs on aarch64 (where an emulator
    passes the host's x86 cpuinfo through, only the aux vector tells the truth)."""
    blocks = _fields() or [{}]
    if "Features" in blocks[0]:
        return True
    return os.environ.get(CPUINFO_VAR) is None and _runs_on_aarch64()


def cpu_model() -> str:
    """The CPU's marketing name (``model name``); on ARM its cores by name, with the board where the kernel names it;
    else what the platform module says, else ``"unknown CPU"``."""
    blocks = _fields() or []
    first = blocks[0] if blocks else {}
    board = next((b[k] for b in blocks for k in ("Model", "Hardware") if b.get(k)), None)
    if first.get("model name") and "Features" not in first:
        name = first["model name"]
        if _runs_on_aarch64() and "flags" in first:
            return f"aarch64 emulated on {name}"  # an emulator passing the host's cpuinfo through
        return name
    cores = _arm_cores(blocks)
    if cores:
        return f"{cores} ({board})" if board else cores
    for key in ("model name", "cpu model"):
        if first.get(key):
            return first[key]
    return board or platform.processor() or platform.machine() or "unknown CPU"


def cpu_flags() -> frozenset[str] | None:
    """Every flag the CPU reports (``flags`` on x86, ``Features`` on ARM, or there the aux vector's bits when the
    cpuinfo is not an ARM one); ``None`` where neither can be read."""
    blocks = _fields()
    first = blocks[0] if blocks else {}
    if "Features" in first:
        return frozenset(first["Features"].split())
    if _is_arm():
        hwcap = _hwcap_features()
        if hwcap is not None:
            return hwcap
    if blocks is None:
        return None
    return frozenset((first.get("flags") or "").split())


def instruction_sets() -> list[str] | None:
    """What reports list: the names of :data:`RELEVANT_FLAGS` (x86) or :data:`ARM_FEATURES` (ARM) the CPU has, in
    that order; ``None`` where the flags cannot be read."""
    flags = cpu_flags()
    if flags is None:
        return None
    names = ARM_FEATURES if _is_arm() else RELEVANT_FLAGS
    return [name for flag, name in names.items() if flag in flags]


def has_native_bf16() -> bool | None:
    """True with AMX-BF16 or AVX512-BF16, False without either, None where the flags cannot be read."""
    flags = cpu_flags()
    if flags is None:
        return None
    return any(f in flags for f in BF16_FLAGS)


def features_summary() -> str:
    """One line for reports: the CPU, its core count and which of :data:`RELEVANT_FLAGS` it has.

    E.g. ``Intel(R) Xeon(R) Processor, 2 logical cores: AVX2, AVX-512, AVX512-VNNI, AVX512-BF16, AMX, AMX-BF16,
    AMX-INT8 (native bf16: yes)``, or on an RK3588 ``4x Cortex-A55 + 4x Cortex-A76, 8 logical cores: NEON, FP16,
    dotprod``.
    """
    present = instruction_sets()
    cores = os.cpu_count() or 0
    head = f"{cpu_model()}, {cores} logical core{'s' if cores != 1 else ''}"
    if present is None:
        return f"{head}: instruction sets unknown (no /proc/cpuinfo)"
    if _is_arm():  # the bf16 note is about x86's AMX / AVX512-BF16 paths; ARM's BF16 is listed with the rest
        return f"{head}: {', '.join(present) or 'none of ' + ', '.join(ARM_FEATURES.values())}"
    native = "yes" if has_native_bf16() else "no"
    return f"{head}: {', '.join(present) or 'none of ' + ', '.join(RELEVANT_FLAGS.values())} (native bf16: {native})"
