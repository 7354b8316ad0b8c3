#!/usr/bin/env bash
# The emulated aarch64 Python of the aarch64 check (tests/aarch64), built in .aarch64/python/ of the checkout.
#
# Why this shape: the check runs ettrack's own code on ARM without an ARM machine, under qemu-user (no binfmt,
# no chroot: `qemu-aarch64-static -L root root/usr/bin/python3.11`). Three parts, each with a stamp holding the
# sha256 of what it was built from, so a second run only hashes (seconds) and a change rebuilds its part alone:
#   root/     Debian bookworm arm64 Python 3.11 (debootstrap --foreign, then dpkg -x of every deb it fetched);
#   site/     the aarch64 wheels pip resolves for pyproject.toml's runtime lines (base dependencies plus the
#             openvino extra), for CPython 3.11 on glibc <= 2.36 (bookworm's);
#   project/  ettrack itself: a py3-none-any wheel built on x86 from the checkout's files, installed --no-deps.
# Needs root for debootstrap's first install (apt-get). Exit 0 with the folder on stdout, else one line and 1.
set -u -o pipefail

REPO=$(cd "$(dirname "$0")/../.." && pwd)
OUT=${ETTRACK_AARCH64_PYTHON:-$REPO/.aarch64/python}
ROOT=$OUT/root
SITE=$OUT/site
PROJECT=$OUT/project
PY=$REPO/.venv/bin/python
SUITE=bookworm
MIRROR=http://deb.debian.org/debian
GLIBC_MINOR_MAX=36   # bookworm's glibc 2.36: manylinux_2_17 .. manylinux_2_36 wheels run on it
# The package folders of the wheel (pyproject.toml's package-dir) and the files that shape it.
PROJECT_FILES=(pyproject.toml README.md common runtime eval model export train bench)

die() { echo "scripts/aarch64/python_env.sh: $*" >&2; exit 1; }
say() { echo "scripts/aarch64/python_env.sh: $*" >&2; }
[ -x "$PY" ] || die "$PY is missing: run make setup first"
SELF_HASH=$(sha256sum "$0" | cut -c1-64)

# stamp_ok PART HASH: the part was built from HASH
stamp_ok() { [ -f "$OUT/$1.stamp" ] && [ "$(cat "$OUT/$1.stamp")" = "$2" ]; }
stamp() { echo "$2" > "$OUT/$1.stamp"; }
mkdir -p "$OUT" || die "cannot create $OUT"

# ----------------------------------------------------------------------------- root: arm64 Python 3.11
ROOT_HASH=$(printf '%s\n' "$SELF_HASH" "$SUITE arm64 minbase python3.11" | sha256sum | cut -c1-64)
if ! stamp_ok root "$ROOT_HASH" || [ ! -x "$ROOT/usr/bin/python3.11" ]; then
    if ! command -v debootstrap >/dev/null; then
        [ "$(id -u)" -eq 0 ] || die "debootstrap is missing and installing it needs root: apt-get install debootstrap"
        say "installing debootstrap"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null 2>&1 \
            || { apt-get update -qq >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null 2>&1; } \
            || die "apt-get install debootstrap failed"
    fi
    say "debootstrap $SUITE arm64 (minbase + python3.11) into $ROOT"
    rm -rf "$ROOT" "$OUT/root.stamp"
    log=$OUT/debootstrap.log
    debootstrap --foreign --arch=arm64 --variant=minbase --include=python3.11 "$SUITE" "$ROOT" "$MIRROR" >"$log" 2>&1 \
        || die "debootstrap failed (last lines of $log: $(tail -n 2 "$log" | tr '\n' ' '))"
    # --foreign unpacks only the required set; python3.11 and its libraries are fetched, not unpacked: dpkg -x all
    for deb in "$ROOT"/var/cache/apt/archives/*.deb; do
        dpkg -x "$deb" "$ROOT" || die "dpkg -x $deb failed"
    done
    rm -f "$ROOT"/var/cache/apt/archives/*.deb
    [ -x "$ROOT/usr/bin/python3.11" ] || die "debootstrap left no $ROOT/usr/bin/python3.11"
    stamp root "$ROOT_HASH"
fi

# ----------------------------------------------------------------------------- site: the aarch64 wheels
# The runtime's requirement lines, as pyproject.toml states them: dependencies + optional-dependencies.openvino.
REQS=$("$PY" - "$REPO/pyproject.toml" <<'PYEOF'
import sys, tomllib
p = tomllib.load(open(sys.argv[1], "rb"))["project"]
print("\n".join(p["dependencies"] + p["optional-dependencies"]["openvino"]))
PYEOF
) || die "cannot read the dependency lines of $REPO/pyproject.toml"
PLATFORMS=(--platform manylinux2014_aarch64)
for m in $(seq 17 "$GLIBC_MINOR_MAX"); do PLATFORMS+=(--platform "manylinux_2_${m}_aarch64"); done
SITE_HASH=$(printf '%s\n' "$SELF_HASH" "$REQS" | sha256sum | cut -c1-64)
if ! stamp_ok site "$SITE_HASH" || [ ! -d "$SITE" ]; then
    say "pip: aarch64 wheels for $(echo "$REQS" | tr '\n' ' ')"
    rm -rf "$SITE" "$OUT/site.stamp"
    mapfile -t REQ_ARGS <<<"$REQS"
    log=$OUT/pip-site.log
    "$PY" -m pip install --quiet --disable-pip-version-check --no-compile --target "$SITE" --only-binary=:all: \
        --python-version 3.11 --implementation cp --abi cp311 --abi abi3 --abi none "${PLATFORMS[@]}" \
        "${REQ_ARGS[@]}" >"$log" 2>&1 \
        || die "pip could not install the aarch64 wheels (last lines of $log: $(grep -v '^WARNING: Location' "$log" | tail -n 2 | tr '\n' ' '))"
    # byte-compile here with the x86 Python 3.11 (the same bytecode): the emulated one imports ~3x faster then
    "$PY" -m compileall -q -j 0 "$SITE" >/dev/null 2>&1 || true
    stamp site "$SITE_HASH"
fi

# ----------------------------------------------------------------------------- project: ettrack's own wheel
cd "$REPO" || die "cannot enter $REPO"
mapfile -t FILES < <(git ls-files -co --exclude-standard -- "${PROJECT_FILES[@]}" | sort)
[ "${#FILES[@]}" -gt 0 ] || die "git ls-files found none of ${PROJECT_FILES[*]} in $REPO"
PROJECT_HASH=$( { echo "$SELF_HASH"; for f in "${FILES[@]}"; do [ -f "$f" ] && echo "$f $(sha256sum < "$f" | cut -c1-64)"; done; } | sha256sum | cut -c1-64)
if ! stamp_ok project "$PROJECT_HASH" || [ ! -d "$PROJECT/ettrack" ]; then
    say "building ettrack's wheel from the checkout and installing it into $PROJECT"
    rm -rf "$PROJECT" "$OUT/project.stamp"
    tmp=$(mktemp -d) || die "mktemp failed"
    trap 'rm -rf "$tmp"' EXIT
    # a copy of the files, so the build's own folders (build/, *.egg-info) never touch the checkout
    mkdir -p "$tmp/src"
    for f in "${FILES[@]}"; do [ -f "$f" ] && echo "$f"; done | tar -cf - -T - | tar -xf - -C "$tmp/src" \
        || die "copying the project's files failed"
    log=$OUT/pip-project.log
    "$PY" -m pip wheel --quiet --disable-pip-version-check --no-deps --no-build-isolation --no-index \
        -w "$tmp/dist" "$tmp/src" >"$log" 2>&1 || die "building ettrack's wheel failed (see $log)"
    "$PY" -m pip install --quiet --disable-pip-version-check --no-deps --no-index --target "$PROJECT" \
        "$tmp"/dist/ettrack-*-py3-none-any.whl >>"$log" 2>&1 || die "installing ettrack's wheel failed (see $log)"
    stamp project "$PROJECT_HASH"
fi
echo "$OUT"
