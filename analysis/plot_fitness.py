#!/usr/bin/python3
"""Fig. 2: best-of-generation fitness over generations, mean +- sd over runs,
MLIN vs meta-learning without instincts, with and without hazards.

  analysis/plot_fitness.py results docs/figures/fitness.png

Runs are the folders results/<condition>_s<seed>/ with a metrics.jsonl.
"""
import json
import os
import sys
from collections import defaultdict

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

LABEL = {"mlin": "MLIN", "noinst": "Meta-learning without instincts"}
COLOR = {"mlin": "tab:blue", "noinst": "tab:orange"}


def load(runs_dir):
    runs = defaultdict(list)  # condition -> list of best-per-generation arrays
    for name in sorted(os.listdir(runs_dir)):
        path = os.path.join(runs_dir, name, "metrics.jsonl")
        if not os.path.exists(path) or "_s" not in name:
            continue
        cond = name.rsplit("_s", 1)[0]
        best = [json.loads(l)["best"] for l in open(path)]
        runs[cond].append(np.array([b if b is not None else np.nan for b in best]))
    return runs


def main(runs_dir, out):
    runs = load(runs_dir)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=False)
    for ax, hz, title in ((axes[0], "hazards", "With hazards"),
                          (axes[1], "nohazards", "Without hazards")):
        for variant in ("mlin", "noinst"):
            series = runs.get("%s_%s" % (variant, hz), [])
            if not series:
                continue
            n = min(len(s) for s in series)
            m = np.stack([s[:n] for s in series])
            mean, sd = np.nanmean(m, 0), np.nanstd(m, 0)
            g = np.arange(n)
            ax.plot(g, mean, color=COLOR[variant],
                    label="%s (%d runs)" % (LABEL[variant], len(series)))
            ax.fill_between(g, mean - sd, mean + sd, color=COLOR[variant], alpha=0.2)
        ax.set_title(title)
        ax.set_xlabel("generation")
        ax.set_ylabel("best fitness of the generation (sum over 4 goals)")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
