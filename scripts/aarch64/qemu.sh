#!/usr/bin/env bash
# qemu-user-static >= 8 for the aarch64 check (tests/aarch64): installed once, then only checked.
#
# Why backports: bookworm's own qemu-user-static 7.2 crashes at `import onnxruntime` (1.2x) under
# emulation; bookworm-backports' 10.x runs it. The emulator is used as `qemu-aarch64-static -L ROOT`,
# so no binfmt registration is needed (none is made). Idempotent: a second run only checks the version.
# Exit 0 and the binary's path on stdout when a good qemu is there; a one-line message and exit 1 when not.
set -u -o pipefail

MIN_MAJOR=8
BACKPORTS_LINE="deb http://deb.debian.org/debian bookworm-backports main"
BACKPORTS_LIST=/etc/apt/sources.list.d/ettrack-bookworm-backports.list

die() { echo "scripts/aarch64/qemu.sh: $*" >&2; exit 1; }

# The version of the qemu-aarch64-static at $1 (MAJOR.MINOR.PATCH, or nothing) into QEMU_VERSION; at most 20 s,
# written to a file, not a pipe, so a hung binary's children cannot keep the script waiting.
QEMU_VERSION=
qemu_version() {
    local tmp
    tmp=$(mktemp) || die "mktemp failed"
    timeout -k 2 20 "$1" --version >"$tmp" 2>/dev/null </dev/null
    QEMU_VERSION=$(sed -n 's/^qemu-aarch64 version \([0-9][0-9.]*\).*/\1/p' "$tmp" | head -n1)
    rm -f "$tmp"
}

good() {
    QEMU_VERSION=
    [ -x "$1" ] || return 1
    qemu_version "$1"
    [ -n "$QEMU_VERSION" ] && [ "${QEMU_VERSION%%.*}" -ge "$MIN_MAJOR" ]
}

QEMU=${ETTRACK_QEMU:-}
if [ -n "$QEMU" ]; then
    # an explicit emulator is checked, never replaced by an install
    good "$QEMU" || die "ETTRACK_QEMU=$QEMU is not an executable qemu-aarch64-static >= $MIN_MAJOR (version: '${QEMU_VERSION:-none}')"
    echo "$QEMU"; exit 0
fi

QEMU=$(command -v qemu-aarch64-static || true)
if [ -n "$QEMU" ] && good "$QEMU"; then
    echo "$QEMU"; exit 0
fi

[ "$(id -u)" -eq 0 ] || die "qemu-aarch64-static >= $MIN_MAJOR is missing (found: '${QEMU:-none}' ${QEMU_VERSION:+version $QEMU_VERSION}) and installing it needs root: apt-get install -t bookworm-backports qemu-user-static"
command -v apt-get >/dev/null || die "qemu-aarch64-static >= $MIN_MAJOR is missing and this is not a Debian system (no apt-get): install qemu-user-static >= $MIN_MAJOR and set ETTRACK_QEMU"
. /etc/os-release 2>/dev/null || true
[ "${VERSION_CODENAME:-}" = bookworm ] || die "qemu-aarch64-static >= $MIN_MAJOR is missing; the install here is for Debian bookworm (this is '${VERSION_CODENAME:-unknown}'): install qemu-user-static >= $MIN_MAJOR yourself and set ETTRACK_QEMU"

if ! grep -rqsE '^[^#]*bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/; then
    echo "$BACKPORTS_LINE" > "$BACKPORTS_LIST" || die "cannot write $BACKPORTS_LIST"
fi
echo "scripts/aarch64/qemu.sh: installing qemu-user-static from bookworm-backports" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null 2>&1 || die "apt-get update failed (no network to deb.debian.org?)"
apt-get install -y -qq --no-install-recommends -t bookworm-backports qemu-user-static >/dev/null 2>&1 \
    || die "apt-get install -t bookworm-backports qemu-user-static failed"
QEMU=$(command -v qemu-aarch64-static || true)
[ -n "$QEMU" ] || die "qemu-user-static installed but qemu-aarch64-static is not on PATH"
good "$QEMU" || die "installed $QEMU is version '${QEMU_VERSION:-none}', < $MIN_MAJOR"
echo "$QEMU"
