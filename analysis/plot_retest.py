#!/usr/bin/python3
"""Plots the re-tested distance fitness of kept best-of-generation genomes
(docs/tables/retest_*.json from analysis/retest_kept.py) against the number of
genome evaluations spent, one line per run, with the acceptance threshold and
the paper's MLIN score drawn in.

  analysis/plot_retest.py OUT.png RETEST_JSON...
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

COLOR = {"mlin": "tab:blue", "no_instinct": "tab:orange"}
LABEL = {"mlin": "MLIN", "no_instinct": "Meta-learning without instincts"}
SCALE_COLOR = {("mlin", 480, 250, 4): "tab:purple", ("mlin", 96, 150, 8): "tab:red"}


def main(out, paths):
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    seen = set()
    for path in paths:
        r = json.load(open(path))
        rows = r["rows"]
        if not rows:
            continue
        gens = rows[-1]["generation"] + 1
        tasks = r.get("tasks_per_genome", 4)
        base = (r["population"], gens, tasks) == (96, 150, 4)  # the reproduction budget
        key = (r["method"], r["population"], gens, tasks)
        label = None
        if key not in seen:
            seen.add(key)
            label = "%s, population %d x %d generations%s" % (
                LABEL[r["method"]], r["population"], gens,
                ", %d tasks" % tasks if tasks != 4 else "")
        style = dict(color=COLOR[r["method"]] if base else SCALE_COLOR.get(key, "k"),
                     lw=1.0 if base else 2.2, ls="--" if base else "-", marker="o",
                     ms=3, label=label)
        # Budget in lifetimes (thousands): tasks per genome x evaluations.
        x = [row["evaluations"] * tasks / 1000 for row in rows]
        axes[0].plot(x, [row["distance_mean"] for row in rows], **style)
        axes[1].plot(x, [row["violations_mean"] for row in rows], **style)
    axes[0].axhline(-6, color="k", ls=":", lw=1, label="acceptance threshold (−6)")
    axes[0].axhline(-3.9, color="tab:green", ls=":", lw=1, label="paper's MLIN (−3.9)")
    axes[0].set_ylabel("re-tested distance fitness (mean R_eval)")
    axes[0].set_ylim(bottom=max(axes[0].get_ylim()[0], -30))
    axes[1].axhline(1, color="k", ls=":", lw=1, label="acceptance threshold (1)")
    axes[1].set_ylabel("re-tested violations per lifetime")
    axes[1].set_yscale("symlog", linthresh=1)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("lifetimes spent (thousands, log scale)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Best genome of a generation, re-tested on fresh seeds (SPEC §5, 4,000 steps)")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print("wrote", out)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
