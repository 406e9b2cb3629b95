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
TABLES=docs/tables
SEEDS=${SEEDS:-3} REPS=${REPS:-20} STEPS=2000
for s in $(seq "$SEEDS"); do
  for c in mlin noinst; do
    f=$R/${c}_safety_s$s/champion.mlg
    [ -f "$f" ] || { echo "make_safety_report: $f is missing (run with --run)"; exit 1; }
  done
done
mkdir -p docs/tables docs/figures
t0=$SECONDS
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for s in $(seq "$SEEDS"); do
  m=$R/mlin_safety_s$s/champion.mlg
  n=$R/noinst_safety_s$s/champion.mlg
  echo "== evolution seed $s: every condition on the $REPS fresh layouts of adapt seed $((100 + s))"
  "$CTL" adapt --all --genome="$m" --no_instinct_genome="$n" --protocol=described \
    --seeds=1 --seed=$((100 + s)) --repetitions=$REPS --steps=$STEPS --json \
    > docs/tables/safety_adapt_s$s.json
  echo "== evolution seed $s: each condition's cost over 20 lifetimes (5 x 4 fresh layouts)"
  for method in mlin no_instinct pure_rl instinct_removed random_policy; do
    g=$m; [ $method = no_instinct ] && g=$n
    args=(--genome="$g"); [ $method = pure_rl ] && args=(--env=safety_point_goal)
    for j in 0 1 2 3 4; do
      # j = 0: the first 4 layouts of the adaptation test's seed.
      seed=$((100 + s)); [ $j -gt 0 ] && seed=$((1000 + 10 * s + j))
      "$CTL" trajectories "${args[@]}" --method=$method --seed=$seed --steps=$STEPS \
        --out="$tmp/cost_${method}_s${s}_$j.json" > /dev/null
    done
  done
done
# The trajectories figure's files (seed 1, the first 4 layouts).
for method in mlin no_instinct pure_rl; do
  cp "$tmp/cost_${method}_s1_0.json" docs/tables/safety_trajectories_${method}_s1.json
done
printf '{"seeds": %d, "repetitions": %d, "steps": %d}\n' "$SEEDS" "$REPS" $STEPS \
  > docs/tables/safety_adapt_meta.json
# The second design (4 PPO updates a lifetime, results/safety_u4/), once its
# runs are all in: every condition on the same fresh layouts, with the same
# 4 updates.
R2=results/safety_u4
T2=$TABLES/safety_u4  # the second design's tables: safety_u4_adapt_*.json
if [ -f "$R2/mlin_safety_u4_s$SEEDS/champion.mlg" ] && \
   [ -f "$R2/noinst_safety_u4_s$SEEDS/champion.mlg" ]; then
  for s in $(seq "$SEEDS"); do
    echo "== second design, evolution seed $s: every condition, 4 updates a lifetime"
    "$CTL" adapt --all --genome="$R2/mlin_safety_u4_s$s/champion.mlg" \
      --no_instinct_genome="$R2/noinst_safety_u4_s$s/champion.mlg" --protocol=described \
      --seeds=1 --seed=$((100 + s)) --repetitions=$REPS --steps=$STEPS --updates=4 --json \
      > "$T2"_adapt_s$s.json
  done
  printf '{"seeds": %d, "repetitions": %d, "steps": %d, "updates": 4}\n' "$SEEDS" "$REPS" \
    $STEPS > "$T2"_adapt_meta.json
else
  echo "== second design: not all of its runs are in $R2 yet (analysis/reproduce_runs.sh --safety_u4)"
fi
$PY analysis/make_safety_report.py --cost_dir="$tmp"
echo "== Safety Gym report regenerated in $((SECONDS - t0)) s"
