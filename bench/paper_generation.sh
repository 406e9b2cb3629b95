#!/usr/bin/env bash
# Paper-scale generation (480 genomes, SPEC defaults) with local threads,
# against the machine's ceiling: two single-thread BM_GenomeEvaluation
# processes side by side (the two vCPUs may share a physical core).
#
#   bench/paper_generation.sh [build_dir] [generations]
set -euo pipefail
BUILD=${1:-build}
GENS=${2:-2}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# The best kernel path this CPU has (rows are registered best first; the
# portable path is left out: it is the fallback, ~100x slower without FMA).
bench="$BUILD/bench/lifetime_bench --benchmark_filter=BM_GenomeEvaluation/avx --benchmark_repetitions=5 --benchmark_report_aggregates_only=true --benchmark_format=json"
$bench > "$tmp/a.json" & $bench > "$tmp/b.json" & wait
median() { /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print([b['real_time'] for b in d['benchmarks'] if b['name'].endswith('_median')][0])" "$1"; }
ma=$(median "$tmp/a.json"); mb=$(median "$tmp/b.json")
cat > "$tmp/paper.textproto" <<EOC
name: "paper_bench"
seed: 1
evolution { population: 480 generations: $GENS }
EOC
"$BUILD/coordinator/mlin_coordinator" --config="$tmp/paper.textproto" --run_dir="$tmp/run" \
  --listen=127.0.0.1:0 --linger_s=0 --threads=2 2> "$tmp/coord.log"
/usr/bin/python3 - "$ma" "$mb" "$tmp/run/metrics.jsonl" <<'EOP'
import json, sys, statistics
ma, mb = float(sys.argv[1]), float(sys.argv[2])
ceiling = 1000.0 / ma + 1000.0 / mb  # genomes/s of two single-thread processes
secs = [json.loads(l)["seconds"] for l in open(sys.argv[3])]
gen = statistics.median(secs)
print("two single-thread processes side by side: %.1f ms and %.1f ms per genome "
      "(median) -> ceiling %.2f genomes/s" % (ma, mb, ceiling))
print("paper-scale generation, 2 local threads: %s s per generation (median %.2f s)"
      " -> %.2f genomes/s = %.1f%% of the ceiling"
      % (", ".join("%.2f" % s for s in secs), gen, 480 / gen, 100 * 480 / gen / ceiling))
EOP
