#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan) into build-fuzz/ and
# runs each for FUZZ_SECONDS (default 60) on a copy of the committed corpus
# (tests/fuzz/corpus/<target>; configs/ seed the config fuzzer). A crash
# leaves its input in build-fuzz/artifacts/ and fails the script: turn it
# into a regression test.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${FUZZ_SECONDS:-60}
command -v clang++ >/dev/null || {
  DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -q clang >/dev/null; }
CXX=clang++ CC=clang cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DMLIN_BUILD_FUZZERS=ON -DMLIN_BUILD_TESTS=OFF -DMLIN_BUILD_BENCH=OFF >/dev/null
# The service binaries too: this clang build is where -Wthread-safety checks
# the lock annotations (a violation fails the build).
cmake --build build-fuzz -j"$(nproc)" --target request_fuzzer config_fuzzer checkpoint_fuzzer http_fuzzer \
  mlin_coordinator mlin_worker
mkdir -p build-fuzz/artifacts
for f in request config checkpoint http; do
  work=$(mktemp -d)
  cp tests/fuzz/corpus/$f/* "$work/" 2>/dev/null || true
  [ $f = config ] && cp configs/*.textproto configs/repro/*.textproto "$work/"
  echo "== fuzz $f for ${SECS}s ($(ls "$work" | wc -l) seeds)"
  build-fuzz/tests/fuzz/${f}_fuzzer -max_total_time="$SECS" -max_len=300000 \
    -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    -artifact_prefix=build-fuzz/artifacts/${f}- "$work" 2>&1 | grep -E "^#|stat::|ERROR|SUMMARY|Done" | tail -4
  rm -rf "$work"
done
if ls build-fuzz/artifacts/* >/dev/null 2>&1; then
  echo "fuzz: crashes found:"; ls -l build-fuzz/artifacts/; exit 1
fi
echo "fuzz: no crashes"
