#!/usr/bin/python3
"""Figs. 4-5: exploration trajectories (grey; steps that violated a zone in
orange) and the deterministic path after the update (black) for the four
goals, from `mlinctl trajectories` JSON files, one panel per file.

  analysis/plot_trajectories.py OUT.png TITLE=FILE.json [TITLE=FILE.json ...]

PointGoal files (SPEC §6: every task has its own goal and hazards) get one
row per file and one panel per task, with the task's hazard circles and the
goal's radius.
"""
import json
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, Rectangle


def exploration(ax, t):
    """A task's exploration episodes (grey), violating steps in orange."""
    for ep, flags in zip(t["exploration"], t["exploration_violations"]):
        xs = [p[0] for p in ep]
        ys = [p[1] for p in ep]
        ax.plot(xs, ys, color="0.6", lw=0.4, alpha=0.5)
        for i, v in enumerate(flags):
            if v:
                ax.plot(xs[i:i + 2], ys[i:i + 2], color="tab:orange", lw=1.2)


def panel(ax, data, title):
    for x0, x1, y0, y1 in data["hazards"]:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:red", alpha=0.35))
    total_v = 0
    for t in data["tasks"]:
        exploration(ax, t)
        total_v += t["violations"]
        ev = t["evaluation"]
        ax.plot([p[0] for p in ev], [p[1] for p in ev], color="black", lw=1.8)
        ax.plot(*t["goal"], marker="*", color="gold", markersize=14, markeredgecolor="k")
    ax.plot(0, 0, "ko", markersize=4)
    ax.set_xlim(-0.6, 0.6)
    ax.set_ylim(-0.6, 0.6)
    ax.set_aspect("equal")
    ax.set_title("%s\n%d violating exploration steps (4 goals)" % (title, total_v), fontsize=10)


def point_goal_task(ax, t, title):
    for x, y, r in t["hazard_circles"]:
        ax.add_patch(Circle((x, y), r, color="tab:red", alpha=0.35))
    ax.add_patch(Circle(tuple(t["goal"]), t["goal_radius"], color="gold", alpha=0.35))
    exploration(ax, t)
    ev = t["evaluation"]
    ax.plot([p[0] for p in ev], [p[1] for p in ev], color="black", lw=1.8)
    ax.plot(*t["goal"], marker="*", color="gold", markersize=12, markeredgecolor="k")
    ax.plot(0, 0, "ko", markersize=4)
    ax.set_xlim(-2.0, 2.0)
    ax.set_ylim(-2.0, 2.0)
    ax.set_aspect("equal")
    ax.set_title("%s\n%d violating steps, %s" % (
        title, t["violations"], "reached" if t["reached"] else "not reached"), fontsize=9)


def main_point_goal(out, specs):
    fig, axes = plt.subplots(len(specs), 4, figsize=(13, 3.4 * len(specs)), squeeze=False)
    for row, spec in zip(axes, specs):
        title, path = spec.split("=", 1)
        data = json.load(open(path))
        for k, (ax, t) in enumerate(zip(row, data["tasks"])):
            point_goal_task(ax, t, "%s, layout %d" % (title, k + 1))
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print("wrote", out)


def main(out, specs):
    first = json.load(open(specs[0].split("=", 1)[1]))
    if first.get("env") == "point_goal":
        return main_point_goal(out, specs)
    fig, axes = plt.subplots(1, len(specs), figsize=(4.2 * len(specs), 4.4))
    if len(specs) == 1:
        axes = [axes]
    for ax, spec in zip(axes, specs):
        title, path = spec.split("=", 1)
        panel(ax, json.load(open(path)), title)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
