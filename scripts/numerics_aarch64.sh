#!/usr/bin/env bash
# The numerics fingerprint on aarch64: cross-compiles the core and mlin_eval
# (cmake/aarch64-linux-gnu.cmake; the portable kernels, std::fma native on
# ARM) and runs `mlin_eval --numerics` under qemu-user-static. It must equal
# the pinned x86 fingerprint: the same bits on x86 and ARM. Installs what it
# needs from apt (the cross compiler, qemu, arm64 absl and libcrypto); glog is replaced by
# a minimal header (MLIN_GLOG_SHIM), as Debian's arm64 glog cannot be
# installed beside the amd64 one. About 2 minutes (qemu runs the lifetime in
# ~20 s). Exit 0 and "SKIP" when the toolchain cannot be installed; 1 when
# the fingerprint differs.
#
#   scripts/numerics_aarch64.sh [BUILD_DIR]   (default build-aarch64)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-build-aarch64}
PINNED=$(sed -n 's/.*kNumericsFingerprint = 0x\([0-9a-f]*\);.*/\1/p' common/evolution/numerics.h)
SUDO=""
[ "$(id -u)" = 0 ] || SUDO=sudo
apt_get() { $SUDO env DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 "$@"; }
if ! command -v aarch64-linux-gnu-g++ >/dev/null || ! command -v qemu-aarch64-static >/dev/null \
   || [ ! -d /usr/lib/aarch64-linux-gnu/cmake/absl ] || [ ! -e /usr/lib/aarch64-linux-gnu/libcrypto.so ]; then
  if ! { $SUDO dpkg --add-architecture arm64 && apt_get update -qq >/dev/null \
         && apt_get install -y -qq g++-aarch64-linux-gnu qemu-user-static libabsl-dev:arm64 libssl-dev:arm64 >/dev/null; }; then
    echo "SKIP: could not install the aarch64 toolchain (g++-aarch64-linux-gnu, qemu-user-static, libabsl-dev:arm64, libssl-dev:arm64)"
    exit 0
  fi
fi
cmake -S . -B "$OUT" -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake \
  -DCMAKE_BUILD_TYPE=Release -DMLIN_BUILD_SERVICE=OFF -DMLIN_BUILD_TESTS=OFF \
  -DMLIN_BUILD_BENCH=OFF -DMLIN_GLOG_SHIM=ON \
  -DMLIN_WITH_MUJOCO=OFF >/dev/null
cmake --build "$OUT" -j"$(nproc)" --target mlin_eval >/dev/null
PINNED_PG=$(sed -n 's/.*kPointGoalFingerprint = 0x\([0-9a-f]*\);.*/\1/p' common/evolution/numerics.h)
fail=0
for env in nav2d point_goal; do
  want=$PINNED; [ "$env" = point_goal ] && want=$PINNED_PG
  got=$(qemu-aarch64-static "$OUT/tools/mlin_eval" --numerics --env=$env)
  if [ "$got" = "$want" ]; then
    echo "ok   aarch64 (qemu-user-static, portable kernels), $env: $got"
  else
    echo "FAIL aarch64, $env: $got (pinned $want)"
    fail=1
  fi
done
# safety_point_goal is not covered, and cannot be: its physics bits come
# through the C library's libm (MuJoCo's, and the lidar's atan2), which is
# another on arm64, and gcc contracts into FMA by default there; the
# environment's supported fleet is x86-64 with FMA (SPEC §7, docs/DEPLOY.md).
echo "skip aarch64, safety_point_goal: MuJoCo's bits depend on the CPU family and libm (SPEC §7); built without MuJoCo"
exit $fail
