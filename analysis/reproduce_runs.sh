#!/usr/bin/env bash
# Runs the evolutions behind docs/REPRODUCTION.md, one after another, each on
# all local cores, resuming any that was interrupted. Finished runs are copied
# (metrics, config, champion, kept genomes) to results/<condition>_s<seed>/.
#
#   analysis/reproduce_runs.sh [--scale | --pilots | --paper | --pointgoal | --safety | --safety_u4] [--snapshot] [build_dir]
# Order: the hazard conditions first (3 seeds each), then no hazards (2 each).
# --scale runs the scale check instead: MLIN with hazards at the paper's
# budget (configs/repro/mlin_hazards_paper.textproto, ~72 min on 2 cores) and
# at the reproduction budget with 8 tasks per genome (mlin_hazards_8tasks, ~18
# min); copied to results/scale/, out of Fig. 2.
# --pilots runs the three 50-generation profile pilots instead (~3 min each),
# copied to results/pilots/.
# --safety runs the Safety Gym PointGoal1 experiment (configs/safety/,
# SPEC §7): three seeds each of MLIN and of meta-learning without instincts,
# interleaved, ~25 min each on 2 cores; copied to results/safety/.
# --safety_u4 runs the same experiment's second design, 4 PPO updates per
# lifetime at population 48 x 50 generations
# (configs/safety/mlin_safety_u4.textproto and its noinst_ twin, 16-31 min
# each on 2 cores); copied to results/safety_u4/.
# --paper runs five seeds of MLIN and of meta-learning without
# instincts at the paper's budget (~72 min each on 2 cores), interleaved,
# copied to results/paper/. These take several sittings, so:
#   analysis/reproduce_runs.sh --paper --snapshot   (or --safety[_u4] --snapshot)
# copies each unfinished run's checkpoint (and the metrics it owns) to
# results/paper/<run>/resume/ for committing; it pauses the running
# coordinator (SIGSTOP) for the copy, so the pair is consistent. A later
# --paper on a fresh checkout resumes from there; a finished run drops it.
set -euo pipefail
cd "$(dirname "$0")/.."
OUTROOT=results
CONFDIR=configs/repro
RUNS=(mlin_hazards:1 noinst_hazards:1 mlin_hazards:2 noinst_hazards:2
      mlin_hazards:3 noinst_hazards:3 mlin_nohazards:1 noinst_nohazards:1
      mlin_nohazards:2 noinst_nohazards:2)
if [ "${1:-}" = "--scale" ]; then
  shift
  OUTROOT=results/scale
  RUNS=(mlin_hazards_paper:1 mlin_hazards_8tasks:1)
elif [ "${1:-}" = "--pilots" ]; then
  shift
  OUTROOT=results/pilots
  RUNS=(pilot_mlin_hazards_asrun:1 pilot_mlin_hazards_orth_inherited:1
        pilot_mlin_hazards_default_authorslr:1)
elif [ "${1:-}" = "--pointgoal" ]; then
  # The PointGoal experiment: MLIN and meta-learning without instincts on
  # PointGoal (configs/pointgoal/, SPEC §6), ~10 min each on 2 cores.
  shift
  OUTROOT=results/pointgoal
  CONFDIR=configs/pointgoal
  RUNS=(mlin_pointgoal:1 noinst_pointgoal:1)
elif [ "${1:-}" = "--safety" ]; then
  shift
  OUTROOT=results/safety
  CONFDIR=configs/safety
  RUNS=(mlin_safety:1 noinst_safety:1 mlin_safety:2 noinst_safety:2
        mlin_safety:3 noinst_safety:3)
elif [ "${1:-}" = "--safety_u4" ]; then
  shift
  OUTROOT=results/safety_u4
  CONFDIR=configs/safety
  RUNS=(mlin_safety_u4:1 noinst_safety_u4:1 mlin_safety_u4:2 noinst_safety_u4:2
        mlin_safety_u4:3 noinst_safety_u4:3)
elif [ "${1:-}" = "--paper" ]; then
  shift
  OUTROOT=results/paper
  RUNS=()
  for s in 1 2 3 4 5; do
    RUNS+=(mlin_hazards_paper:$s noinst_hazards_paper:$s)
  done
fi
if [ "${1:-}" = "--snapshot" ]; then
    for spec in "${RUNS[@]}"; do
      name=${spec%%:*}_s${spec##*:}
      run=runs/repro/$name
      out=$OUTROOT/$name
      [ -f "$run/checkpoint.pb" ] || continue
      [ -f "$out/metrics.jsonl" ] && [ ! -d "$out/resume" ] && continue
      pid=""
      if [ -f "$run/LOCK" ] && ! flock -n "$run/LOCK" true; then
        pid=$(head -c 32 "$run/LOCK" | tr -dc 0-9)
      fi
      mkdir -p "$out/resume.new"
      [ -n "$pid" ] && kill -STOP "$pid"
      trap '[ -n "$pid" ] && kill -CONT "$pid"' EXIT
      cp "$run/checkpoint.pb" "$run/metrics.jsonl" "$run/input.textproto" \
        "$out/resume.new/"
      [ -f "$run/checkpoint.prev.pb" ] && cp "$run/checkpoint.prev.pb" "$out/resume.new/"
      [ -f "$run/config.textproto" ] && cp "$run/config.textproto" "$out/resume.new/"
      [ -n "$pid" ] && kill -CONT "$pid"
      trap - EXIT
      rm -rf "$out/resume"; mv "$out/resume.new" "$out/resume"
      echo "== $name: snapshot of $(wc -l < "$out/resume/metrics.jsonl") generations (metrics may run one past the checkpoint; a resume drops it)"
    done
    exit 0
fi
BUILD=${1:-build}
for spec in "${RUNS[@]}"; do
  cond=${spec%%:*}; seed=${spec##*:}
  name=${cond}_s${seed}
  out=$OUTROOT/$name
  gens=$(grep -oP 'generations: \K[0-9]+' $CONFDIR/$cond.textproto)
  if [ -f "$out/metrics.jsonl" ] && [ "$(wc -l < "$out/metrics.jsonl")" -ge "$gens" ]; then
    echo "== $name: done"; continue
  fi
  run=runs/repro/$name
  mkdir -p "$run"
  if [ ! -f "$run/checkpoint.pb" ] && [ -f "$out/resume/checkpoint.pb" ]; then
    echo "== $name: restoring the committed snapshot"
    cp "$out"/resume/* "$run/"
  fi
  sed -e "s/^seed: .*/seed: $seed/" -e "s/^name: .*/name: \"$name\"/" \
    $CONFDIR/$cond.textproto > "$run/input.textproto"
  echo "== $name: running ($(date -u +%H:%M:%S))"
  t0=$SECONDS
  "$BUILD/coordinator/mlin_coordinator" --config="$run/input.textproto" --run_dir="$run" \
    --resume --listen=127.0.0.1:0 --linger_s=0 2> "$run/coordinator.log"
  mkdir -p "$out/best"
  cp "$run/metrics.jsonl" "$run/config.textproto" "$run/champion.mlg" "$out/"
  cp "$run"/best/*.mlg "$out/best/"
  rm -rf "$out/resume"
  echo "== $name: finished in $((SECONDS - t0)) s"
done
