#!/usr/bin/python3
"""Best-of-generation fitness of the scale-check runs (results/scale/)
beside the MLIN-with-hazards runs at the reproduction budget (mean ± sd over
seeds), against generations, with the best possible episode
(docs/tables/optimum.json) drawn in.

  analysis/plot_scale.py OUT.png
"""
import glob
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import runinfo


def best(d):
    """Best fitness of each generation, per task (runs differ in tasks per genome)."""
    return np.array([m["best"] / runinfo.tasks_per_genome(d) for m in runinfo.metrics(d)])


def main(out):
    fig, ax = plt.subplots(figsize=(7, 4.2))
    base = [best(d) for d in sorted(glob.glob("results/mlin_hazards_s*"))]
    if base:
        n = min(len(b) for b in base)
        m = np.stack([b[:n] for b in base])
        g = np.arange(n)
        ax.plot(g, m.mean(0), color="tab:blue",
                label="MLIN, population 96 (%d seeds, mean ± sd)" % len(base))
        ax.fill_between(g, m.mean(0) - m.std(0), m.mean(0) + m.std(0), color="tab:blue",
                        alpha=0.2)
    colors = iter(["tab:purple", "tab:cyan", "tab:red", "tab:green"])
    for d in sorted(glob.glob("results/scale/*_s*")):
        b = best(d)
        ax.plot(np.arange(len(b)), b, color=next(colors), lw=1.2,
                label="%s (population %d, %d tasks)" % (
                    os.path.basename(d), runinfo.population(d), runinfo.tasks_per_genome(d)))
    optimum = "docs/tables/optimum.json"  # from analysis/optimal_return.py --json
    if os.path.exists(optimum):
        ax.axhline(json.load(open(optimum))["hazards"], color="k", ls=":", lw=1,
                   label="best possible episode (analysis/optimal_return.py)")
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness of the generation, per task")
    ax.set_title("MLIN with hazards: more budget")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print("wrote", out)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
