#!/usr/bin/env bash
# ettrack's C++ tool cross-built for aarch64 Linux (issue 24), into .aarch64/cpp/build/ettrack-track-cpp:
#   1. Debian's cross compiler (g++-aarch64-linux-gnu), installed by apt when absent (root only);
#   2. the arm64 sysroot .aarch64/cpp/sysroot: Debian bookworm's arm64 OpenCV module packages, nlohmann-json,
#      glibc, libstdc++ and their run-time closure, unpacked with dpkg -x (scripts/aarch64/cpp_sysroot.py);
#   3. the OpenVINO aarch64 wheel of the version the venv's x86 one has, unpacked (.aarch64/cpp/openvino);
#   4. cmake with cpp/cmake/aarch64-toolchain.cmake, then an incremental build;
#   5. a check that every shared library the tool needs is found in the sysroot or the wheel, and, where
#      qemu-aarch64-static is installed, that the tool starts under it (--help).
# Each step is stamped: a second run redoes only what changed (seconds when nothing did).
# Run it on the emulator:  .aarch64/cpp/ettrack-track-cpp --onnx DIR INPUT --bbox x,y,w,h ...
#   (a wrapper: qemu-aarch64-static -cpu neoverse-n1 -L .aarch64/cpp/sysroot .aarch64/cpp/build/ettrack-track-cpp;
#   ETTRACK_QEMU_CPU names another CPU, as for tests/aarch64. Not qemu's default "max": its SVE makes OpenVINO pick
#   SVE kernels, which qemu emulates ~12x slower than NEON).
# Exit status 0: built; 1: a step failed (one line says which, and why).
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
ROOT=$REPO/.aarch64/cpp
SYSROOT=$ROOT/sysroot
OPENVINO=$ROOT/openvino
BUILD=$ROOT/build
STAMPS=$ROOT/stamps
PY=$REPO/.venv/bin/python
JOBS=${ETTRACK_CPP_JOBS:-2}
APT_TIMEOUT_S=900

say() { echo "cpp.sh: $*"; }
die() { echo "cpp.sh: error: $*" >&2; exit 1; }
since() { echo "$(( $(date +%s) - $1 )) s"; }

[ -x "$PY" ] || die "$PY not found: make the venv first (make setup)"
command -v cmake >/dev/null || die "cmake not found (apt-get install cmake)"
mkdir -p "$ROOT" "$STAMPS"
# one build at a time (a test run and a hand run would share these folders)
exec 9>"$ROOT/.lock"
flock -w 1800 9 || die "another cpp.sh has held $ROOT/.lock for 30 min"
start=$(date +%s)

# -- 1. the cross compiler -------------------------------------------------------------------------------------
if ! command -v aarch64-linux-gnu-g++ >/dev/null; then
  [ "$(id -u)" = 0 ] || die "aarch64-linux-gnu-g++ not found: apt-get install g++-aarch64-linux-gnu (as root)"
  say "installing the cross compiler (g++-aarch64-linux-gnu)"
  timeout "$APT_TIMEOUT_S" apt-get -o DPkg::Lock::Timeout=600 -o Acquire::http::Timeout=60 install -y -qq \
      --no-install-recommends g++-aarch64-linux-gnu >"$ROOT/cross-install.log" 2>&1 \
    || die "apt-get install g++-aarch64-linux-gnu failed (log: $ROOT/cross-install.log): $(tail -n 2 "$ROOT/cross-install.log" | tr '\n' ' ')"
  command -v aarch64-linux-gnu-g++ >/dev/null || die "aarch64-linux-gnu-g++ still not found after installing it"
fi
CXX_VERSION=$(aarch64-linux-gnu-g++ -dumpfullversion)

# -- 2. the sysroot ----------------------------------------------------------------------------------------------
sysroot_key="$(sha256sum "$REPO/scripts/aarch64/cpp_sysroot.py" | cut -d' ' -f1)"
if [ "$(cat "$STAMPS/sysroot" 2>/dev/null)" != "$sysroot_key" ] || [ ! -d "$SYSROOT" ]; then
  t=$(date +%s)
  rm -f "$STAMPS/sysroot"
  "$PY" "$REPO/scripts/aarch64/cpp_sysroot.py" --apt "$ROOT/apt" --sysroot "$SYSROOT" \
    || die "the arm64 sysroot could not be made (above: why)"
  echo "$sysroot_key" >"$STAMPS/sysroot"
  say "sysroot made in $(since "$t")"
fi

# -- 3. the OpenVINO aarch64 wheel -------------------------------------------------------------------------------
OV_VERSION=$("$PY" -c 'import importlib.metadata as m; print(m.version("openvino"))' 2>/dev/null) \
  || die "the venv has no openvino wheel (pip install 'ettrack[openvino]'): its version picks the aarch64 one"
if [ "$(cat "$STAMPS/openvino" 2>/dev/null)" != "$OV_VERSION" ] || [ ! -f "$OPENVINO/openvino/cmake/OpenVINOConfig.cmake" ]; then
  t=$(date +%s)
  rm -f "$STAMPS/openvino"
  rm -rf "$ROOT/wheel" "$OPENVINO.partial"
  # the aarch64 wheels are tagged manylinux_2_35 (glibc 2.35; bookworm has 2.36): pip's --platform names that tag
  say "downloading the openvino $OV_VERSION aarch64 wheel"
  timeout "$APT_TIMEOUT_S" "$PY" -m pip download -q --no-deps --only-binary=:all: --platform manylinux_2_35_aarch64 \
      --python-version 3.11 --implementation cp "openvino==$OV_VERSION" -d "$ROOT/wheel" >"$ROOT/wheel.log" 2>&1 \
    || die "pip download openvino==$OV_VERSION (manylinux_2_35_aarch64) failed: $(grep -v WARNING "$ROOT/wheel.log" | tail -n 2 | tr '\n' ' ')"
  wheel=$(ls "$ROOT"/wheel/openvino-*aarch64*.whl 2>/dev/null | head -n 1)
  [ -n "$wheel" ] || die "pip download left no openvino aarch64 wheel in $ROOT/wheel"
  # only what a C++ build and run need: the libraries, the headers and the CMake package
  "$PY" - "$wheel" "$OPENVINO.partial" <<'EOF' || die "could not unpack $wheel"
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    z.extractall(sys.argv[2], [n for n in z.namelist() if n.startswith(("openvino/libs/", "openvino/include/", "openvino/cmake/"))])
EOF
  rm -rf "$OPENVINO" && mv "$OPENVINO.partial" "$OPENVINO"
  echo "$OV_VERSION" >"$STAMPS/openvino"
  say "openvino $OV_VERSION aarch64 unpacked in $(since "$t") ($(basename "$wheel"))"
fi

# -- 4. configure (again when the sysroot, the wheel or the compiler changed) and build --------------------------
config_key="$sysroot_key $OV_VERSION $CXX_VERSION $(sha256sum "$REPO/cpp/cmake/aarch64-toolchain.cmake" | cut -d' ' -f1)"
if [ "$(cat "$STAMPS/configure" 2>/dev/null)" != "$config_key" ] || [ ! -f "$BUILD/CMakeCache.txt" ]; then
  rm -rf "$BUILD" "$STAMPS/configure"
  cmake -S "$REPO/cpp" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_TOOLCHAIN_FILE="$REPO/cpp/cmake/aarch64-toolchain.cmake" -DETTRACK_AARCH64_SYSROOT="$SYSROOT" \
      -DOpenVINO_DIR="$OPENVINO/openvino/cmake" >"$ROOT/configure.log" 2>&1 \
    || die "cmake configure failed (log: $ROOT/configure.log): $(grep -m 3 -A 3 'Error' "$ROOT/configure.log" | tr '\n' ' ')"
  echo "$config_key" >"$STAMPS/configure"
fi
t=$(date +%s)
nice -n 5 cmake --build "$BUILD" -j "$JOBS" >"$ROOT/build.log" 2>&1 \
  || die "the build failed (log: $ROOT/build.log): $(grep -m 3 -B 1 -A 3 'error' "$ROOT/build.log" | tr '\n' ' ' | cut -c 1-1500)"
TOOL=$BUILD/ettrack-track-cpp
[ -x "$TOOL" ] || die "the build made no $TOOL"
say "built in $(since "$t"): $TOOL ($(file -b "$TOOL" | cut -d, -f1-2))"

# -- 5. the libraries it needs, and a start under the emulator ---------------------------------------------------
"$PY" "$REPO/scripts/aarch64/cpp_libs.py" --sysroot "$SYSROOT" "$TOOL" \
  || die "the tool needs libraries that neither the sysroot nor the wheel holds (above)"
cat >"$ROOT/ettrack-track-cpp.tmp" <<EOF
#!/bin/sh
# ettrack-track-cpp for aarch64 on this x86 machine, under the emulator (scripts/aarch64/cpp.sh writes this).
command -v qemu-aarch64-static >/dev/null || { echo "ettrack-track-cpp (aarch64): qemu-aarch64-static not found (bash scripts/aarch64/qemu.sh)" >&2; exit 127; }
exec qemu-aarch64-static -cpu "\${ETTRACK_QEMU_CPU:-neoverse-n1}" -L "$SYSROOT" "$TOOL" "\$@"
EOF
chmod +x "$ROOT/ettrack-track-cpp.tmp" && mv "$ROOT/ettrack-track-cpp.tmp" "$ROOT/ettrack-track-cpp"
if command -v qemu-aarch64-static >/dev/null; then
  timeout 120 "$ROOT/ettrack-track-cpp" --help >"$ROOT/help.log" 2>&1 \
    || die "the tool does not start under qemu-aarch64-static (log: $ROOT/help.log): $(tail -n 3 "$ROOT/help.log" | tr '\n' ' ')"
  say "it starts under $(qemu-aarch64-static --version | head -n 1)"
else
  say "qemu-aarch64-static not installed: the tool is built but not started (bash scripts/aarch64/qemu.sh installs it)"
fi
say "done in $(since "$start"): run it as $ROOT/ettrack-track-cpp"
