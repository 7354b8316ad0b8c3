"""The arm64 sysroot ettrack's C++ tool is cross-built against and run in (scripts/aarch64/cpp.sh).

Debian bookworm's arm64 packages of OpenCV's module packages, nlohmann-json, glibc and libstdc++ and their whole
run-time dependency closure, resolved by apt against a private apt state (its own sources, lists and cache under
``--apt``: the host's apt configuration, architectures and package lists stay as they are), downloaded with
``apt-get install --download-only`` and unpacked with ``dpkg -x``. Unpacked, two things that a package's
maintainer scripts would have done are done here: the alternatives links of libraries (libblas.so.3,
liblapack.so.3: update-alternatives, run by their postinst) and absolute symbolic links made relative, so that
every link resolves inside the sysroot (for the cross linker and for ``qemu-aarch64-static -L SYSROOT``).

    python cpp_sysroot.py --apt .aarch64/cpp/apt --sysroot .aarch64/cpp/sysroot

Prints one line per step; a failure is one line on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

#: What the tool is compiled against (cpp/CMakeLists.txt) and with (the C and C++ runtimes of the target).
PACKAGES = ("libopencv-core-dev", "libopencv-imgproc-dev", "libopencv-imgcodecs-dev", "libopencv-videoio-dev",
            "nlohmann-json3-dev", "libc6-dev", "libstdc++-12-dev")
MIRROR = "http://deb.debian.org/debian"
SECURITY = "http://deb.debian.org/debian-security"
SUITES = ((MIRROR, "bookworm"), (MIRROR, "bookworm-updates"), (SECURITY, "bookworm-security"))
KEYRING = Path("/usr/share/keyrings/debian-archive-keyring.gpg")
#: Bounds on the network steps: apt's own per-connection timeout, and the whole command.
APT_TIMEOUT_S = 900
#: Documentation, manuals and translations: no build or run needs them.
PRUNE = ("usr/share/doc", "usr/share/man", "usr/share/info", "usr/share/locale", "usr/share/lintian")


class Failure(Exception):
    pass


def apt_config(apt: Path) -> Path:
    """A private apt state under ``apt``: arm64 only, Debian bookworm's suites, an empty dpkg status (nothing counts
    as installed, so the whole closure is downloaded). Returns its configuration file (for APT_CONFIG)."""
    for d in ("etc/apt/sources.list.d", "etc/apt/apt.conf.d", "etc/apt/preferences.d", "etc/apt/trusted.gpg.d",
              "var/lib/apt/lists/partial", "var/cache/apt/archives/partial", "var/lib/dpkg"):
        (apt / d).mkdir(parents=True, exist_ok=True)
    status = apt / "var/lib/dpkg/status"
    status.write_text("")
    (apt / "etc/apt/sources.list").write_text("".join(
        f"deb [arch=arm64 signed-by={KEYRING}] {url} {suite} main\n" for url, suite in SUITES))
    conf = apt / "apt.conf"
    conf.write_text(f'Dir "{apt}/";\n'
                    f'Dir::State::status "{status}";\n'
                    'APT::Architecture "arm64";\n'
                    'APT::Architectures { "arm64"; };\n'
                    'APT::Install-Recommends "false";\n'
                    'Acquire::Languages "none";\n'
                    'Acquire::http::Timeout "60";\n'
                    'Acquire::Retries "3";\n')
    return conf


def apt_get(conf: Path, *args: str) -> str:
    env = dict(os.environ, APT_CONFIG=str(conf), DEBIAN_FRONTEND="noninteractive", LC_ALL="C")
    try:
        r = subprocess.run(["apt-get", "-q", "-y", *args], env=env, capture_output=True, text=True,
                           timeout=APT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise Failure(f"apt-get {' '.join(args)} did not finish within {APT_TIMEOUT_S} s (is {MIRROR} reachable?)") from None
    if r.returncode != 0:
        tail = (r.stderr.strip() or r.stdout.strip()).splitlines()[-5:]
        raise Failure(f"apt-get {' '.join(args)} failed (exit {r.returncode}): " + " | ".join(tail))
    return r.stdout


def postinst_alternatives(deb: Path) -> list[tuple[str, str, int]]:
    """The literal ``update-alternatives --install LINK NAME PATH PRIORITY`` lines of ``deb``'s postinst:
    (link, path, priority); lines with shell variables are left out (none of this closure's libraries has one)."""
    ctrl = subprocess.run(["dpkg-deb", "--ctrl-tarfile", str(deb)], capture_output=True, check=True).stdout
    with tempfile.TemporaryFile() as f:
        f.write(ctrl)
        f.seek(0)
        with tarfile.open(fileobj=f) as tar:
            try:
                member = tar.extractfile("./postinst")
            except KeyError:
                return []
            script = member.read().decode(errors="replace") if member else ""
    found = []
    for line in script.replace("\\\n", " ").splitlines():
        if "update-alternatives" not in line or "--install" not in line or "$" in line:
            continue
        try:
            words = shlex.split(line, comments=True)
        except ValueError:
            continue
        i = words.index("--install") if "--install" in words else -1
        if i < 0 or len(words) < i + 5:
            continue
        link, _name, path, prio = words[i + 1:i + 5]
        if link.startswith("/") and path.startswith("/") and prio.isdigit():
            found.append((link, path, int(prio)))
    return found


def inside(sysroot: Path, absolute: str) -> Path:
    return sysroot / absolute.lstrip("/")


def relative_link(sysroot: Path, link: Path, target_abs: str) -> None:
    """``link`` (a path in the sysroot) pointing at the sysroot's ``target_abs``, relatively."""
    rel = os.path.relpath(inside(sysroot, target_abs), link.parent)
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(rel)


def make_alternatives(sysroot: Path, debs: list[Path]) -> list[str]:
    best: dict[str, tuple[str, int]] = {}
    for deb in debs:
        for link, path, prio in postinst_alternatives(deb):
            if inside(sysroot, path).exists() and (link not in best or prio > best[link][1]):
                best[link] = (path, prio)
    made = []
    for link, (path, _prio) in sorted(best.items()):
        where = inside(sysroot, link)
        where.parent.mkdir(parents=True, exist_ok=True)
        relative_link(sysroot, where, path)
        made.append(f"{link} -> {path}")
    return made


def relativize_links(sysroot: Path) -> int:
    """Absolute symbolic links in the sysroot point at the host's files: each is made to point at the sysroot's."""
    count = 0
    for dirpath, dirnames, filenames in os.walk(sysroot):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            if p.is_symlink():
                target = os.readlink(p)
                if target.startswith("/"):
                    relative_link(sysroot, p, target)
                    count += 1
    return count


def size_mib(folder: Path) -> float:
    """The bytes of ``folder``'s files, each counted once (dpkg -x keeps a package's hard links: Mesa's drivers)."""
    sizes: dict[int, int] = {}
    for dirpath, _dirnames, filenames in os.walk(folder):
        for name in filenames:
            st = (Path(dirpath) / name).lstat()
            sizes[st.st_ino] = st.st_size
    return sum(sizes.values()) / 2**20


def make(apt: Path, sysroot: Path) -> None:
    if not KEYRING.is_file():
        raise Failure(f"{KEYRING} not found (apt-get install debian-archive-keyring)")
    for exe in ("apt-get", "dpkg-deb", "dpkg"):
        if shutil.which(exe) is None:
            raise Failure(f"{exe} not found: this script needs a Debian host")
    conf = apt_config(apt.resolve())
    print(f"cpp_sysroot: apt-get update (arm64, {', '.join(s for _u, s in SUITES)})", flush=True)
    apt_get(conf, "update")
    apt_get(conf, "clean")
    print(f"cpp_sysroot: downloading {' '.join(PACKAGES)} and their dependency closure", flush=True)
    apt_get(conf, "install", "--download-only", *PACKAGES)
    debs = sorted((apt / "var/cache/apt/archives").glob("*.deb"))
    if not debs:
        raise Failure("apt downloaded no packages")
    partial = sysroot.with_name(sysroot.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    print(f"cpp_sysroot: unpacking {len(debs)} packages", flush=True)
    for deb in debs:
        r = subprocess.run(["dpkg", "-x", str(deb), str(partial)], capture_output=True, text=True)
        if r.returncode != 0:
            raise Failure(f"dpkg -x {deb.name} failed: {r.stderr.strip()[-500:]}")
    links = relativize_links(partial)
    alternatives = make_alternatives(partial, debs)
    for sub in PRUNE:
        shutil.rmtree(partial / sub, ignore_errors=True)
    # the package list with versions, for the record (docs, a bug report)
    (partial / "ettrack-packages.txt").write_text("".join(
        " ".join(deb.name.removesuffix(".deb").split("_")[:2]) + "\n" for deb in debs))
    shutil.rmtree(sysroot, ignore_errors=True)
    partial.rename(sysroot)
    apt_get(conf, "clean")  # the downloaded packages (~150 MiB): unpacked, they are not needed again
    print(f"cpp_sysroot: {sysroot}: {len(debs)} packages, {size_mib(sysroot):.0f} MiB; {links} absolute links made "
          f"relative; alternatives: {'; '.join(alternatives) or 'none'}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--apt", type=Path, required=True, help="folder of the private apt state (made if absent)")
    ap.add_argument("--sysroot", type=Path, required=True, help="the sysroot to make (replaced if present)")
    args = ap.parse_args(argv)
    try:
        make(args.apt.resolve(), args.sysroot.resolve())
    except (Failure, OSError, subprocess.CalledProcessError) as e:
        print(f"cpp_sysroot: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
