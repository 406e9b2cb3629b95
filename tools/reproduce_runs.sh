#!/usr/bin/env bash
# Runs the evolutions behind docs/REPRODUCTION.md, one after another, each on
# all local cores, resuming any that was interrupted. Finished runs are copied
# (metrics, config, champion, kept genomes) to docs/runs/<condition>_s<seed>/.
#
#   tools/reproduce_runs.sh [build_dir]
# Order: the hazard conditions first (3 seeds each), then no hazards (2 each).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
RUNS=(mlin_hazards:1 noinst_hazards:1 mlin_hazards:2 noinst_hazards:2
      mlin_hazards:3 noinst_hazards:3 mlin_nohazards:1 noinst_nohazards:1
      mlin_nohazards:2 noinst_nohazards:2)
for spec in "${RUNS[@]}"; do
  cond=${spec%%:*}; seed=${spec##*:}
  name=${cond}_s${seed}
  out=docs/runs/$name
  gens=$(grep -oP 'generations: \K[0-9]+' configs/repro/$cond.textproto)
  if [ -f "$out/metrics.jsonl" ] && [ "$(wc -l < "$out/metrics.jsonl")" -ge "$gens" ]; then
    echo "== $name: done"; continue
  fi
  run=runs/repro/$name
  mkdir -p "$run"
  sed -e "s/^seed: .*/seed: $seed/" -e "s/^name: .*/name: \"$name\"/" \
    configs/repro/$cond.textproto > "$run/input.textproto"
  echo "== $name: running ($(date -u +%H:%M:%S))"
  t0=$SECONDS
  "$BUILD/coordinator/mlin_coordinator" --config="$run/input.textproto" --run_dir="$run" \
    --resume --listen=127.0.0.1:0 --linger_s=0 2> "$run/coordinator.log"
  mkdir -p "$out/best"
  cp "$run/metrics.jsonl" "$run/config.textproto" "$run/champion.mlg" "$out/"
  cp "$run"/best/*.mlg "$out/best/"
  echo "== $name: finished in $((SECONDS - t0)) s"
done
