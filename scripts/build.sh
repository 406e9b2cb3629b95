#!/usr/bin/env bash
# Configures and builds mlin into build/ (Release, -march=native unless
# MLIN_ARCH is set, e.g. MLIN_ARCH=x86-64-v3 for a portable build).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release \
  -DMLIN_ARCH="${MLIN_ARCH:-native}" ${MLIN_CMAKE_ARGS:-} >/dev/null
# MLIN_TARGETS: build only these targets (the quickstart builds just the
# coordinator); the configuration is the same either way.
cmake --build "$BUILD_DIR" -j"${JOBS:-$(nproc)}" ${MLIN_TARGETS:+--target $MLIN_TARGETS}
