#!/usr/bin/env bash
# One set of numbers (numerics version 2, common/numerics.h): every kernel
# path this CPU has, and a second build of the core with another -march,
# give the fingerprint pinned in the source tree. Run by .ci/run after the
# main build; about 3 minutes on 2 cores (the portable path's fingerprint is
# one lifetime on library fma calls, and the second build compiles the core).
#
#   scripts/numerics_check.sh [BUILD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
PINNED=$(sed -n 's/.*kNumericsFingerprint = 0x\([0-9a-f]*\);.*/\1/p' common/numerics.h)
[ -n "$PINNED" ] || { echo "FAIL: no kNumericsFingerprint in common/numerics.h"; exit 1; }
fail=0
check() {  # check LABEL FINGERPRINT
  if [ "$2" = "$PINNED" ]; then echo "ok   $1: $2"; else echo "FAIL $1: $2 (pinned $PINNED)"; fail=1; fi
}
for k in avx512 avx2 portable; do
  if out=$(MLIN_KERNELS=$k "$BUILD/tools/mlin_eval" --numerics 2>&1); then
    check "$BUILD, MLIN_KERNELS=$k" "$out"
  else
    echo "skip $BUILD, MLIN_KERNELS=$k: $out"
  fi
done
# The second configuration: the core and mlin_eval only, -march=native
# (the first is the default portable level).
OTHER=${BUILD}-native
cmake -S . -B "$OTHER" -DCMAKE_BUILD_TYPE=Release -DMLIN_ARCH=native \
  -DMLIN_BUILD_SERVICE=OFF -DMLIN_BUILD_TESTS=OFF -DMLIN_BUILD_BENCH=OFF >/dev/null
cmake --build "$OTHER" -j"$(nproc)" --target mlin_eval >/dev/null
check "$OTHER (MLIN_ARCH=native)" "$("$OTHER/tools/mlin_eval" --numerics)"
exit $fail
