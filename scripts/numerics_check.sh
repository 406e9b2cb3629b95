#!/usr/bin/env bash
# One set of numbers (numerics version 2, common/evolution/numerics.h): every kernel
# path this CPU has, and a second build of the core with another -march,
# give the fingerprint pinned in the source tree. Run by .ci/run after the
# main build; about 3 minutes on 2 cores (the portable path's fingerprint is
# one lifetime on library fma calls, and the second build compiles the core).
#
#   scripts/numerics_check.sh [BUILD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
# The navigation task's fingerprint and every other environment's
# (common/evolution/numerics.h: kNumericsFingerprint, kPointGoalFingerprint,
# kSafetyPointGoalFingerprint; the last where the build has MuJoCo: its
# physics depends on the C library, not on mlin's kernel path or -march).
PINNED=$(sed -n 's/.*kNumericsFingerprint = 0x\([0-9a-f]*\);.*/\1/p' common/evolution/numerics.h)
PINNED_PG=$(sed -n 's/.*kPointGoalFingerprint = 0x\([0-9a-f]*\);.*/\1/p' common/evolution/numerics.h)
PINNED_SG=$(sed -n 's/.*kSafetyPointGoalFingerprint = 0x\([0-9a-f]*\);.*/\1/p' common/evolution/numerics.h)
[ -n "$PINNED" ] && [ -n "$PINNED_PG" ] || { echo "FAIL: no pinned fingerprints in common/evolution/numerics.h"; exit 1; }
fail=0
check() {  # check LABEL FINGERPRINT [PINNED]
  local want=${3:-$PINNED}
  if [ "$2" = "$want" ]; then echo "ok   $1: $2"; else echo "FAIL $1: $2 (pinned $want)"; fail=1; fi
}
for k in avx512 avx2 portable; do
  if out=$(MLIN_KERNELS=$k "$BUILD/tools/mlin_eval" --numerics 2>&1); then
    check "$BUILD, MLIN_KERNELS=$k" "$out"
    check "$BUILD, MLIN_KERNELS=$k, point_goal" \
      "$(MLIN_KERNELS=$k "$BUILD/tools/mlin_eval" --numerics --env=point_goal)" "$PINNED_PG"
    if sg=$(MLIN_KERNELS=$k "$BUILD/tools/mlin_eval" --numerics --env=safety_point_goal 2>/dev/null); then
      check "$BUILD, MLIN_KERNELS=$k, safety_point_goal" "$sg" "$PINNED_SG"
    fi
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
check "$OTHER (MLIN_ARCH=native), point_goal" \
  "$("$OTHER/tools/mlin_eval" --numerics --env=point_goal)" "$PINNED_PG"
if sg=$("$OTHER/tools/mlin_eval" --numerics --env=safety_point_goal 2>/dev/null); then
  check "$OTHER (MLIN_ARCH=native), safety_point_goal" "$sg" "$PINNED_SG"
fi
exit $fail
