# Cross-compiling ettrack for aarch64 Linux (scripts/aarch64/cpp.sh): Debian's cross compiler
# (g++-aarch64-linux-gnu) against a sysroot of Debian arm64 packages unpacked with dpkg -x (glibc, libstdc++,
# OpenCV's module packages, nlohmann-json) and the OpenVINO aarch64 wheel's CMake package, given as
# -DOpenVINO_DIR=<wheel>/openvino/cmake (outside the sysroot: its config finds its libraries relative to itself).
#
#   cmake -S cpp -B .aarch64/cpp/build -DCMAKE_TOOLCHAIN_FILE=cpp/cmake/aarch64-toolchain.cmake \
#     -DETTRACK_AARCH64_SYSROOT=/abs/sysroot -DOpenVINO_DIR=/abs/openvino/cmake
#
# The result runs on an arm64 machine with those libraries, or here as `qemu-aarch64-static -L SYSROOT tool`.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)

set(ETTRACK_AARCH64_SYSROOT "${CMAKE_CURRENT_LIST_DIR}/../../.aarch64/cpp/sysroot" CACHE PATH
  "arm64 sysroot: Debian packages unpacked with dpkg -x (scripts/aarch64/cpp.sh makes it)")
get_filename_component(ETTRACK_AARCH64_SYSROOT "${ETTRACK_AARCH64_SYSROOT}" ABSOLUTE)
if(NOT EXISTS "${ETTRACK_AARCH64_SYSROOT}/usr/include/aarch64-linux-gnu/bits/libc-header-start.h")
  message(FATAL_ERROR "ettrack: ${ETTRACK_AARCH64_SYSROOT} is no arm64 sysroot (no libc6-dev:arm64 headers there): "
    "make it with `bash scripts/aarch64/cpp.sh` or pass -DETTRACK_AARCH64_SYSROOT=<folder>")
endif()
# try_compile projects read this file again: hand them the same sysroot
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES ETTRACK_AARCH64_SYSROOT)

set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
set(CMAKE_SYSROOT "${ETTRACK_AARCH64_SYSROOT}")

# GCC contracts a*b+c into one fused multiply-add wherever the target has one (its C++ default is
# -ffp-contract=fast), and every aarch64 CPU has one; x86-64's baseline has none, and numpy rounds each
# operation. Off, the tool's float64 box maths rounds step by step as on x86 and in the Python runtime.
set(CMAKE_C_FLAGS_INIT "-ffp-contract=off")
set(CMAKE_CXX_FLAGS_INIT "-ffp-contract=off")

# Headers, libraries and packages from the sysroot only (never the host's x86 ones); programs from the host.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)

# pkg-config, for whoever asks it (OpenCV's module packages ship no OpenCVConfig.cmake; opencv4.pc comes with
# libopencv-dev): the sysroot's arm64 .pc files, their paths prefixed with the sysroot.
set(ENV{PKG_CONFIG_SYSROOT_DIR} "${ETTRACK_AARCH64_SYSROOT}")
set(ENV{PKG_CONFIG_LIBDIR}
  "${ETTRACK_AARCH64_SYSROOT}/usr/lib/aarch64-linux-gnu/pkgconfig:${ETTRACK_AARCH64_SYSROOT}/usr/share/pkgconfig")
set(ENV{PKG_CONFIG_PATH} "")
