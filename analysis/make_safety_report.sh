#!/usr/bin/env bash
# Regenerates docs/SAFETY_GYM.md (Safety Gym's PointGoal1 on MuJoCo, SPEC §7)
# from the committed runs in results/safety/: the adaptation test of every
# condition on fresh layouts (for each evolution seed i, its two champions
# and the non-evolved conditions on the 20 layouts of adapt seed 100 + i),
# trajectories and lifetime costs, the figures and the report. With --run
# it first runs (or resumes) the six evolutions
# (analysis/reproduce_runs.sh --safety, ~25 min each on 2 cores).
#
#   analysis/make_safety_report.sh [--run] [build_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--run" ]; then shift; analysis/reproduce_runs.sh --safety "${1:-build}"; fi
BUILD=${1:-build}
CTL="$BUILD/tools/mlinctl"
PY=/usr/bin/python3
R=results/safety
SEEDS=${SEEDS:-3} REPS=${REPS:-20} STEPS=2000
for s in $(seq "$SEEDS"); do
  for c in mlin noinst; do
    f=$R/${c}_safety_s$s/champion.mlg
    [ -f "$f" ] || { echo "make_safety_report: $f is missing (run with --run)"; exit 1; }
  done
done
mkdir -p docs/tables docs/figures
t0=$SECONDS
for s in $(seq "$SEEDS"); do
  m=$R/mlin_safety_s$s/champion.mlg
  n=$R/noinst_safety_s$s/champion.mlg
  echo "== evolution seed $s: every condition on the $REPS fresh layouts of adapt seed $((100 + s))"
  "$CTL" adapt --all --genome="$m" --no_instinct_genome="$n" --protocol=described \
    --seeds=1 --seed=$((100 + s)) --repetitions=$REPS --steps=$STEPS --json \
    > docs/tables/safety_adapt_s$s.json
  echo "== evolution seed $s: trajectories and lifetime costs on 4 of them"
  for method in mlin no_instinct pure_rl instinct_removed random_policy; do
    g=$m; [ $method = no_instinct ] && g=$n
    args=(--genome="$g"); [ $method = pure_rl ] && args=(--env=safety_point_goal)
    "$CTL" trajectories "${args[@]}" --method=$method --seed=$((100 + s)) --steps=$STEPS \
      --out=docs/tables/safety_trajectories_${method}_s$s.json > /dev/null
  done
done
printf '{"seeds": %d, "repetitions": %d, "steps": %d}\n' "$SEEDS" "$REPS" $STEPS \
  > docs/tables/safety_adapt_meta.json
$PY analysis/make_safety_report.py
echo "== Safety Gym report regenerated in $((SECONDS - t0)) s"
