"""Every shared library an aarch64 program needs, found as its loader will find it under
``qemu-aarch64-static -L SYSROOT`` (scripts/aarch64/cpp.sh runs this after the build).

The loader's order, for each object: its own DT_RUNPATH (``$ORIGIN`` expanded; an absolute folder is looked
for in the sysroot first, then on the host, as qemu's -L does), then the arm64 glibc's system search path
(/lib/aarch64-linux-gnu, /usr/lib/aarch64-linux-gnu, /lib, /usr/lib) inside the sysroot. No ld.so.cache is read:
the sysroot has none (dpkg -x runs no ldconfig), so a library reachable only through /etc/ld.so.conf.d would
not load; this check reports it like a missing one.

    python cpp_libs.py --sysroot .aarch64/cpp/sysroot .aarch64/cpp/build/ettrack-track-cpp

Exit status 0 when all are found (one summary line), 1 with one line per missing library (and who needs it).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

SYSTEM_DIRS = ("/lib/aarch64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/lib", "/usr/lib")
_DYN = re.compile(r"\((NEEDED|RUNPATH|RPATH)\)\s+.*?\[(.*)\]")


def dynamic(path: Path) -> tuple[list[str], list[str]]:
    """(needed, runpath folders) of an ELF file, from readelf (binutils reads any architecture's ELF)."""
    r = subprocess.run(["readelf", "-dW", str(path)], capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise ValueError(f"readelf cannot read {path}: {r.stderr.strip()}")
    needed, runpath = [], []
    for kind, value in _DYN.findall(r.stdout):
        if kind == "NEEDED":
            needed.append(value)
        else:
            runpath += [d.replace("$ORIGIN", str(path.parent)) for d in value.split(":") if d]
    return needed, runpath


def candidates(sysroot: Path, folder: str) -> list[Path]:
    here = Path(folder)
    in_root = sysroot / folder.lstrip("/")
    return [in_root, here] if here.is_absolute() else [here]


def find(sysroot: Path, name: str, runpath: list[str]) -> Path | None:
    folders = [c for d in runpath for c in candidates(sysroot, d)] + [sysroot / d.lstrip("/") for d in SYSTEM_DIRS]
    for folder in folders:
        p = folder / name
        if p.exists():
            return p.resolve()
    return None


def check(sysroot: Path, program: Path) -> tuple[set[Path], list[str]]:
    """The libraries found and the lines for those missing, over the whole closure of ``program``."""
    found: set[Path] = set()
    missing: list[str] = []
    todo = [program.resolve()]
    seen: set[Path] = set()
    while todo:
        obj = todo.pop()
        if obj in seen:
            continue
        seen.add(obj)
        needed, runpath = dynamic(obj)
        for name in needed:
            lib = find(sysroot, name, runpath)
            if lib is None:
                missing.append(f"{name} (needed by {obj})")
            else:
                found.add(lib)
                todo.append(lib)
    return found, missing


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sysroot", type=Path, required=True)
    ap.add_argument("program", type=Path)
    args = ap.parse_args(argv)
    if shutil.which("readelf") is None:
        print("cpp_libs: readelf not found (apt-get install binutils)", file=sys.stderr)
        return 1
    for p, what in ((args.sysroot, "sysroot"), (args.program, "program")):
        if not p.exists():
            print(f"cpp_libs: the {what} {p} does not exist", file=sys.stderr)
            return 1
    try:
        found, missing = check(args.sysroot.resolve(), args.program)
    except ValueError as e:
        print(f"cpp_libs: {e}", file=sys.stderr)
        return 1
    for line in sorted(set(missing)):
        print(f"cpp_libs: not found: {line}", file=sys.stderr)
    if missing:
        return 1
    print(f"cpp_libs: {args.program.name}: all {len(found)} shared libraries of its closure found")
    return 0


if __name__ == "__main__":
    sys.exit(main())
