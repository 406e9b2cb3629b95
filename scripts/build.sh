#!/usr/bin/env bash
# Configures and builds mlin into build/ (Release). MLIN_ARCH sets -march for
# the code outside the kernels (default: CMake's portable x86-64-v2; "native"
# is an option); the numerics are the same bits either way.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release \
  ${MLIN_ARCH:+-DMLIN_ARCH="$MLIN_ARCH"} ${MLIN_CMAKE_ARGS:-} >/dev/null
# MLIN_TARGETS: build only these targets (the quickstart builds just the
# coordinator); the configuration is the same either way.
cmake --build "$BUILD_DIR" -j"${JOBS:-$(nproc)}" ${MLIN_TARGETS:+--target $MLIN_TARGETS}
