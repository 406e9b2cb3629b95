#!/usr/bin/env bash
# One command from a fresh Debian 12 machine: install, build, run the main
# job. Extra arguments go to the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
scripts/build.sh
exec build/tools/mlin_eval "$@"
