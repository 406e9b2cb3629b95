#!/usr/bin/python3
"""Re-tests every kept best-of-generation genome of the given runs with the
adaptation test (SPEC §5: 20 lifetimes x --seeds, 4,000 steps, `described`)
and writes one JSON file per run: docs/tables/retest_<run>.json.

This separates what a genome scored inside evolution (one noisy lifetime per
goal, 2,000 steps, the best of a whole population) from what it scores on
fresh seeds, generation by generation, and shows how that grows with the
budget (analysis/plot_retest.py draws it).

  analysis/retest_kept.py BUILD_DIR SEEDS RUN_DIR...
"""
import json
import os
import re
import subprocess
import sys

import runinfo


def method_of(run_name):
    return "no_instinct" if run_name.startswith("noinst") else "mlin"


def main(build, seeds, run_dirs):
    ctl = os.path.join(build, "tools", "mlinctl")
    for d in run_dirs:
        name = os.path.basename(d.rstrip("/"))
        best = os.path.join(d, "best")
        if not os.path.isdir(best):
            continue
        pop = runinfo.population(d)
        tasks = runinfo.tasks_per_genome(d)
        metrics = runinfo.metrics(d)
        rows = []
        for f in sorted(os.listdir(best)):
            m = re.fullmatch(r"gen_(\d+)\.mlg", f)
            if not m:
                continue
            gen = int(m.group(1))
            out = subprocess.run(
                [ctl, "adapt", "--method=" + method_of(name),
                 "--genome=" + os.path.join(best, f), "--seeds=%d" % seeds, "--json"],
                check=True, capture_output=True, text=True).stdout
            r = json.loads(out)[0]
            rows.append({
                "generation": gen,
                "evaluations": pop * (gen + 1),
                "in_evolution_best": metrics[gen]["best"],
                "in_evolution_per_task": metrics[gen]["best"] / tasks,
                "distance_mean": r["distance_mean"],
                "violations_mean": r["violations_mean"],
                "lifetimes": r["lifetimes"] * r["seeds"],
            })
            print("%s gen %d: in evolution %.2f per task, re-tested distance %.2f, "
                  "violations %.2f" % (name, gen, metrics[gen]["best"] / tasks,
                                       r["distance_mean"], r["violations_mean"]))
        path = "docs/tables/retest_%s.json" % name
        with open(path, "w") as fh:
            json.dump({"run": name, "method": method_of(name), "population": pop,
                       "tasks_per_genome": tasks,
                       "seeds": seeds, "rows": rows}, fh, indent=1)
        print("wrote", path)


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])
