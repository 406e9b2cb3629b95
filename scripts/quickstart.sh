#!/usr/bin/env bash
# One command from a fresh Debian 12 machine: install, build, run the main
# job (a small MLIN evolution on local threads: about a minute on 2 cores,
# plus ~5 minutes of install and build the first time).
# Extra arguments go to mlin_coordinator.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
MLIN_TARGETS=mlin_coordinator scripts/build.sh
exec build/coordinator/mlin_coordinator --config=configs/quick.textproto \
  --run_dir=runs/quick --resume "$@"
