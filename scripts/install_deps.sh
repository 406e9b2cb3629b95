#!/usr/bin/env bash
# Installs what mlin needs to build and test on Debian 12 (bookworm).
# Idempotent; needs root (or sudo).
set -euo pipefail
PKGS=(build-essential cmake pkg-config python3 python3-yaml python3-grpcio python3-protobuf
      libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler libssl-dev
      libeigen3-dev libabsl-dev libgtest-dev libgmock-dev libbenchmark-dev
      libgoogle-glog-dev python3-prometheus-client python3-pytest
      python3-numpy python3-setuptools python3-venv libmujoco-dev)
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO=sudo; fi
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#PKGS[@]} packages present"
  exit 0
fi
echo "install_deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get -o DPkg::Lock::Timeout=600 update -q
$SUDO apt-get -o DPkg::Lock::Timeout=600 install -y -q --no-install-recommends "${missing[@]}"
