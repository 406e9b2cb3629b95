#!/usr/bin/env bash
# The speed of Safety Gym's PointGoal1 on MuJoCo (SPEC §7), in one run on
# this machine: MuJoCo's own speed loop (mujoco-testspeed, Debian's
# libmujoco-samples) on the environment's MJCF, and bench/safety_bench's
# rows, interleaved for ROUNDS rounds (3); prints each row's median, the
# environment's own share over its 10 physics steps, and what a generation
# of the experiment costs.
#
#   bench/safety_speed.sh [build_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-build}
ROUNDS=${ROUNDS:-3}
command -v mujoco-testspeed >/dev/null || {
  echo "safety_speed: mujoco-testspeed is missing (apt-get install libmujoco-samples)"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$BUILD/tools/safety_states" --mjcf=1 > "$tmp/point_goal1.xml"
echo "cpu: $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores"
for r in $(seq "$ROUNDS"); do
  mujoco-testspeed "$tmp/point_goal1.xml" 20000 1 0.01 \
    | sed -n 's/^ *Steps per second *: *//p' >> "$tmp/testspeed"
  "$BUILD/bench/safety_bench" --benchmark_format=json \
    --benchmark_min_time=0.5 > "$tmp/bench_$r.json"
done
/usr/bin/python3 - "$tmp" "$ROUNDS" <<'PY'
import json, statistics, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
rows = {}
for r in range(1, rounds + 1):
    for b in json.load(open("%s/bench_%d.json" % (tmp, r)))["benchmarks"]:
        ns = b["real_time"] * {"ns": 1, "us": 1e3, "ms": 1e6}[b["time_unit"]]
        rows.setdefault(b["name"], []).append(ns)
med = {k: statistics.median(v) for k, v in rows.items()}
ts = [float(x) for x in open(tmp + "/testspeed").read().split()]
ts_ns = 1e9 / statistics.median(ts)
print("%-34s %12s   (median of %d rounds)" % ("row", "time", rounds))
print("%-34s %9.2f us   (%.0f steps/s)" % ("mujoco-testspeed mj_step", ts_ns / 1e3,
                                           statistics.median(ts)))
for k in ("BM_SafetyPhysicsStep", "BM_SafetyEnvStep", "BM_SafetyStepExtras",
          "BM_SafetyLayout"):
    print("%-34s %9.2f us" % (k, med[k] / 1e3))
g = med["BM_GenomeEvaluationSafety/2"]
print("%-34s %9.1f ms" % ("BM_GenomeEvaluationSafety/2", g / 1e6))
phys = med["BM_SafetyPhysicsStep"]
print("physics step: mlin's loop / mujoco-testspeed = %.2f" % (phys / ts_ns))
print("environment step beyond its 10 physics steps: %.1f%% of them "
      "(step - 10 x physics), %.1f%% (the extras row)" % (
          100 * (med["BM_SafetyEnvStep"] - 10 * phys) / (10 * phys),
          100 * med["BM_SafetyStepExtras"] / (10 * phys)))
steps = 2 * (2000 + 1000)
print("genome: %.0f environment steps; physics alone %.1f ms, so the networks "
      "and PPO add %.0f%%" % (steps, steps * 10 * phys / 1e6,
                             100 * (g - steps * med["BM_SafetyEnvStep"]) / g))
print("a generation of configs/safety (32 genomes): %.1f s on 1 core, %.1f s on 2; "
      "at the issue's size (64 genomes x 100 generations) %.1f core-hours" % (
          32 * g / 1e9, 16 * g / 1e9, 64 * 100 * g / 1e9 / 3600))
PY
