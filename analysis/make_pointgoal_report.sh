#!/usr/bin/env bash
# Regenerates docs/POINTGOAL.md (SPEC §6) from the committed runs
# in results/pointgoal/: the adaptation test of both champions on fresh
# layouts (every method, 3 seeds x 20 lifetimes), their trajectories, the
# fitness figure and the report. With --run it first runs (or resumes) the
# two evolutions (analysis/reproduce_runs.sh --pointgoal, ~10 min each).
#
#   analysis/make_pointgoal_report.sh [--run] [build_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--run" ]; then shift; analysis/reproduce_runs.sh --pointgoal "${1:-build}"; fi
BUILD=${1:-build}
CTL="$BUILD/tools/mlinctl"
PY=/usr/bin/python3
R=results/pointgoal
m=$R/mlin_pointgoal_s1/champion.mlg
n=$R/noinst_pointgoal_s1/champion.mlg
for f in "$m" "$n"; do
  [ -f "$f" ] || { echo "make_pointgoal_report: $f is missing (run with --run)"; exit 1; }
done
mkdir -p docs/tables docs/figures
t0=$SECONDS
SEEDS=3 REPS=20 STEPS=4000
echo "== adaptation test on fresh layouts: every method, $SEEDS x $REPS lifetimes"
"$CTL" adapt --all --genome="$m" --no_instinct_genome="$n" --protocol=described \
  --seeds=$SEEDS --repetitions=$REPS --steps=$STEPS --json > docs/tables/pointgoal_adapt.json
printf '{"seeds": %d, "repetitions": %d, "steps": %d}\n' $SEEDS $REPS $STEPS \
  > docs/tables/pointgoal_adapt_meta.json
echo "== trajectories on the first 4 fresh layouts"
"$CTL" trajectories --genome="$m" --method=mlin --out=docs/tables/pointgoal_trajectories_mlin.json >/dev/null
"$CTL" trajectories --genome="$n" --method=no_instinct --out=docs/tables/pointgoal_trajectories_no_instinct.json >/dev/null
"$CTL" trajectories --env=point_goal --method=pure_rl --out=docs/tables/pointgoal_trajectories_pure_rl.json >/dev/null
$PY analysis/plot_trajectories.py docs/figures/pointgoal_trajectories.png \
  "MLIN=docs/tables/pointgoal_trajectories_mlin.json" \
  "Without instincts=docs/tables/pointgoal_trajectories_no_instinct.json" \
  "Pure RL=docs/tables/pointgoal_trajectories_pure_rl.json"
$PY analysis/make_pointgoal_report.py
echo "== PointGoal report regenerated in $((SECONDS - t0)) s"
