#!/usr/bin/env bash
# Regenerates everything in docs/REPRODUCTION.md that comes from data: the
# tables (docs/tables/*.json), the figures (docs/figures/*.png) and the report
# itself (from docs/REPRODUCTION.in.md), using the committed runs in
# results/. With --run it first runs (or resumes) the evolutions:
#
#   analysis/make_report.sh [--run] [--paper_runs=DIR] [build_dir]
#
# --paper_runs=DIR reads the paper-budget runs from DIR instead of
# results/paper/: the runs root of a --serve coordinator that ran them as a
# sweep (README, "Reproducing the paper").
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--run" ]; then shift; analysis/reproduce_runs.sh "${1:-build}"; fi
PAPER_RUNS=results/paper
arg=${1:-}
if [ "${arg#--paper_runs=}" != "$arg" ]; then PAPER_RUNS=${arg#--paper_runs=}; shift; fi
export MLIN_PAPER_RUNS=$PAPER_RUNS
BUILD=${1:-build}
CTL="$BUILD/tools/mlinctl"
PY=/usr/bin/python3
$PY -c "import matplotlib" 2>/dev/null || {
  echo "make_report: needs python3-matplotlib (apt-get install python3-matplotlib)"; exit 1; }
mkdir -p docs/figures docs/tables
t0=$SECONDS

echo "== Fig. 2: fitness curves"
$PY analysis/plot_fitness.py results docs/figures/fitness.png

echo "== Tables 1-2 from each seed's champions (both protocols)"
for s in 1 2 3; do
  m=results/mlin_hazards_s$s/champion.mlg
  n=results/noinst_hazards_s$s/champion.mlg
  [ -f "$m" ] && [ -f "$n" ] || continue
  "$CTL" adapt --all --genome="$m" --no_instinct_genome="$n" --protocol=both --json \
    > docs/tables/adapt_s$s.json
  # The authors' pre-c5c108e reading of "instinct off": a_f = a_p.
  "$CTL" adapt --method=instinct_removed --instinct_removed_full --genome="$m" --json \
    > docs/tables/instinct_removed_full_s$s.json
done

# Each champion on PAPER_SEEDS seeds x 20 lifetimes. A lifetime that fails
# (walks into a zone) is rare and costly, so a champion's mean rests on a few
# of them: 3 x 20 is too few to count them (analysis/paper_tables.py refuses
# fewer than 10). Run s gets seeds PAPER_SEEDS*(s-1)+1 ... PAPER_SEEDS*s, its
# own lifetimes: pure RL has no champion, and on shared seeds every run would
# repeat the same lifetimes and its interval over runs would have no width.
PAPER_SEEDS=10
echo "== Tables 1-2 at the paper's budget: each finished seed's champions, $PAPER_SEEDS x 20 lifetimes"
for s in 1 2 3 4 5; do
  m=$PAPER_RUNS/mlin_hazards_paper_s$s
  n=$PAPER_RUNS/noinst_hazards_paper_s$s
  [ -f "$m/champion.mlg" ] && [ ! -d "$m/resume" ] && [ -f "$n/champion.mlg" ] && \
    [ ! -d "$n/resume" ] || continue
  first=$((PAPER_SEEDS * (s - 1) + 1))
  "$CTL" adapt --all --genome="$m/champion.mlg" --no_instinct_genome="$n/champion.mlg" \
    --protocol=both --seed=$first --seeds=$PAPER_SEEDS --json > docs/tables/paper_adapt_s$s.json
  "$CTL" adapt --method=instinct_removed --instinct_removed_full --genome="$m/champion.mlg" \
    --seed=$first --seeds=$PAPER_SEEDS --json > docs/tables/paper_instinct_removed_full_s$s.json
done

echo "== Pure RL over 10 seeds x 20 lifetimes, both protocols"
for p in as_run described; do
  "$CTL" adapt --method=pure_rl --seeds=10 --protocol=$p --json > docs/tables/pure_rl_$p.json
done

best=$($PY - <<'EOP'
import json, os
best, name = None, None
for d in sorted(os.listdir("results")):
    if not d.startswith("mlin_hazards_s"):
        continue
    lines = open(os.path.join("results", d, "metrics.jsonl")).read().splitlines()
    f = json.loads(lines[-1])["best"]
    if best is None or f > best:
        best, name = f, d
print(name)
EOP
)
echo "== Figs. 4-5: trajectories of $best's champion"
g=results/$best/champion.mlg
for m in mlin instinct_removed random_policy; do
  "$CTL" trajectories --genome="$g" --method=$m --out=docs/tables/trajectories_$m.json >/dev/null
done
$PY analysis/plot_trajectories.py docs/figures/trajectories.png \
  "MLIN=docs/tables/trajectories_mlin.json" \
  "MLIN, instinct removed=docs/tables/trajectories_instinct_removed.json" \
  "MLIN, random policy=docs/tables/trajectories_random_policy.json"

echo "== Fig. 6: instinct arrow maps of $best at early, middle, late generations"
specs=()
gens=$($PY -c "
import os, re, sys
g = sorted(int(re.findall(r'\\d+', f)[0]) for f in os.listdir('results/$best/best'))
print(g[0], g[len(g) // 2], g[-1])")
for gen in $gens; do
  f=$(printf "results/%s/best/gen_%06d.mlg" "$best" "$gen")
  "$CTL" arrows --genome="$f" --out=docs/tables/arrows_gen$gen.json >/dev/null
  specs+=("generation $gen=docs/tables/arrows_gen$gen.json")
done
$PY analysis/plot_arrows.py docs/figures/arrows.png "${specs[@]}"

echo "== Kept best-of-generation genomes re-tested on fresh seeds (3 x 20 lifetimes)"
retest=(results/mlin_hazards_s* results/noinst_hazards_s*)
for d in results/scale/*_s*; do [ -d "$d" ] && retest+=("$d"); done
$PY analysis/retest_kept.py "$BUILD" 3 "${retest[@]}" | grep -v '^wrote'
$PY analysis/plot_retest.py docs/figures/retest.png docs/tables/retest_*.json

echo "== Winner's curse: champions re-scored at their training setting (2,000 steps, 3 x 20)"
for d in results/mlin_hazards_s* results/noinst_hazards_s* results/scale/*_s*; do
  [ -f "$d/champion.mlg" ] || continue
  m=mlin; case $(basename "$d") in noinst*) m=no_instinct;; esac
  "$CTL" adapt --method=$m --genome="$d/champion.mlg" --steps=2000 --seeds=3 --json \
    > "docs/tables/curse_$(basename "$d").json"
done

echo "== The best possible episode per goal (analysis/optimal_return.py)"
$PY analysis/optimal_return.py --json > docs/tables/optimum.json

echo "== Scale check: fitness curves and each champion (3 x 20 lifetimes)"
if compgen -G "results/scale/*_s*" > /dev/null; then
  $PY analysis/plot_scale.py docs/figures/fitness_scale.png
fi
for d in results/scale/*_s*; do
  [ -f "$d/champion.mlg" ] || continue
  for m in mlin instinct_removed random_policy; do
    "$CTL" adapt --method=$m --genome="$d/champion.mlg" --seeds=3 --json \
      > "docs/tables/scale_$(basename "$d")_$m.json"
  done
done

echo "== docs/POINTGOAL.md"
if [ -f results/pointgoal/mlin_pointgoal_s1/champion.mlg ]; then
  analysis/make_pointgoal_report.sh "$BUILD"
fi

echo "== docs/REPRODUCTION.md"
$PY analysis/make_report.py
echo "== report regenerated in $((SECONDS - t0)) s"
