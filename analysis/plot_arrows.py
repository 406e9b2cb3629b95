#!/usr/bin/python3
"""Fig. 6: the modulated instinct action a_i * (1 - s) as an arrow map over
the plane, from `mlinctl arrows` JSON files (e.g. early, middle and late
generations), one panel per file.

  analysis/plot_arrows.py OUT.png TITLE=FILE.json [TITLE=FILE.json ...]
"""
import json
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle


def main(out, specs):
    fig, axes = plt.subplots(1, len(specs), figsize=(4.4 * len(specs), 4.6))
    if len(specs) == 1:
        axes = [axes]
    for ax, spec in zip(axes, specs):
        title, path = spec.split("=", 1)
        d = json.load(open(path))
        p = np.array(d["points"])
        for x0, x1, y0, y1 in d["hazards"]:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:red", alpha=0.35))
        mag = np.hypot(p[:, 2], p[:, 3])
        ax.quiver(p[:, 0], p[:, 1], p[:, 2], p[:, 3], mag, cmap="viridis",
                  angles="xy", scale_units="xy", scale=2.0, width=0.004)
        ax.set_xlim(-0.55, 0.55)
        ax.set_ylim(-0.55, 0.55)
        ax.set_aspect("equal")
        ax.set_title("%s\nmax |a_i(1-s)| = %.3f" % (title, mag.max()), fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
