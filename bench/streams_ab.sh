#!/usr/bin/env bash
# Streams against unary calls, interleaved (same binaries, alternating per
# row), ROUNDS times over populations x workers; writes one JSON line per row
# (with "arm" and "rep") to OUT and prints the harness's table rows.
#
#   bench/streams_ab.sh [build_dir] [rounds] [out.jsonl]
#
# Pause anything else using the cores first (each row pins the coordinator
# to CPU 0 and the stub workers to CPU 1). About 8 minutes for 3 rounds.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
ROUNDS=${2:-3}
OUT=${3:-streams_ab.jsonl}
POPULATIONS=${POPULATIONS:-"480 10000"}
WORKERS=${WORKERS:-"32 256 1024 2048"}
: > "$OUT"
one=$(mktemp)
trap 'rm -f "$one"' EXIT
for rep in $(seq 1 "$ROUNDS"); do
  for p in $POPULATIONS; do
    for n in $WORKERS; do
      for arm in stream unary; do
        flags=""
        [ "$arm" = unary ] && flags="--worker_streams=false"
        /usr/bin/python3 bench/coordinator_scale.py --build_dir="$BUILD" --capacity=8 \
          --workers="$n" --populations="$p" --coordinator_flags="$flags" --out="$one" |
          tail -1 | sed "s/^/$arm $rep /"
        sed "s/^{/{\"arm\": \"$arm\", \"rep\": $rep, /" "$one" >> "$OUT"
      done
    done
  done
done
echo "wrote $OUT"
