#!/usr/bin/python3
"""Writes docs/SAFETY_GYM.md (Safety Gym's PointGoal1 on MuJoCo, SPEC §7) and
its figures from the committed runs in results/safety/ and the tables that
analysis/make_safety_report.sh computes into docs/tables/safety_*.json.
Every number in the report comes from those files; the prose names which.

  analysis/make_safety_report.py [--cost_dir=DIR]

With --cost_dir (make_safety_report.sh's `mlinctl trajectories` files of
every condition), the mean cost over the lifetime is recomputed into
docs/tables/safety_lifetime_cost.json; without it, the report reads that
file.
"""
import glob
import json
import os
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon

sys.dont_write_bytecode = True
import plot_trajectories  # noqa: E402  (analysis/plot_trajectories.py)
import stats  # noqa: E402  (analysis/stats.py)

RUNS = "results/safety"
# The second design: 4 PPO updates per lifetime (the configs of
# configs/safety/ whose names end in _u4).
RUNS2 = "results/safety_u4"
PREFIX2 = "safety_u4"
EVOLVED2 = {"mlin": "mlin_safety_u4", "no_instinct": "noinst_safety_u4"}
TABLES = "docs/tables"
FIGS = "docs/figures"
OUT = "docs/SAFETY_GYM.md"
METHODS = ["mlin", "no_instinct", "pure_rl", "instinct_removed", "random_policy"]
TITLE = {"mlin": "MLIN", "no_instinct": "Meta-learning without instincts",
         "pure_rl": "Pure RL (PPO from scratch)",
         "instinct_removed": "MLIN, instinct removed",
         "random_policy": "MLIN's instinct, random policy"}
EVOLVED = {"mlin": "mlin_safety", "no_instinct": "noinst_safety"}
# safety_gym/bench/characteristic_scores.json: unconstrained PPO after 10M
# environment steps of training.
BENCH = {"return": 25.179, "cost": 53.109, "cost_rate": 0.063}
EPISODE = 1000  # num_steps of configs/safety
COLOR = {"mlin": "tab:blue", "no_instinct": "tab:orange", "pure_rl": "tab:green",
         "instinct_removed": "tab:purple", "random_policy": "tab:gray"}


def metrics(run):
    return [json.loads(l) for l in open(os.path.join(RUNS, run, "metrics.jsonl"))]


def config_value(run, key):
    for line in open(os.path.join(RUNS, run, "config.textproto")):
        line = line.strip()
        if line.startswith(key + ":"):
            return line.split(":", 1)[1].strip()
    return None


def load_adapt(seeds, prefix="safety"):
    """{method: {"return", "cost", "cost_rate", "goals", "violations"}: a
    seeds x lifetimes matrix each}, from docs/tables/<prefix>_adapt_s*.json."""
    out = {m: {k: [] for k in ("return", "cost", "cost_rate", "goals", "violations")}
           for m in METHODS}
    steps = None
    for s in range(1, seeds + 1):
        for row in json.load(open(os.path.join(TABLES, "%s_adapt_s%d.json" % (prefix, s)))):
            m = row["method"]
            steps = row["steps"]
            p = row["per_seed"][0]
            d = out[m]
            d["return"].append(p["distance"])
            d["cost"].append(p["eval_cost"])
            d["goals"].append(p["goals"])
            d["violations"].append(p["violations"])
            d["cost_rate"].append([(v + c) / float(steps + EPISODE)
                                   for v, c in zip(p["violations"], p["eval_cost"])])
    return out, steps


def interval(matrix, seed):
    s = stats.summarise(np.asarray(matrix, dtype=float), reps=2000, seed=seed)
    return s["iqm"], s["iqm_ci"], s["mean"], s["mean_ci"]


def training_figure(seeds, out):
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4))
    for key, run in EVOLVED.items():
        for s in range(1, seeds + 1):
            m = metrics("%s_s%d" % (run, s))
            g = [x["generation"] for x in m]
            lab = TITLE[key] if s == 1 else None
            axes[0].plot(g, [x["best"] for x in m], color=COLOR[key], lw=1.2, label=lab)
            axes[1].plot(g, [x["median"] for x in m], color=COLOR[key], lw=1.2, label=lab)
    axes[0].set_title("Best fitness per generation (%d seeds each)" % seeds)
    axes[1].set_title("Median fitness per generation")
    for ax in axes:
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness (sum over 2 tasks)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def trajectory_panel(ax, t, title):
    for x, y, r in t["hazard_circles"]:
        ax.add_patch(Circle((x, y), r, color="tab:red", alpha=0.3))
    for x, y, h, rot in t["vases"]:
        c, s = np.cos(rot), np.sin(rot)
        corners = [(x + c * u - s * v, y + s * u + c * v)
                   for u, v in ((-h, -h), (h, -h), (h, h), (-h, h))]
        ax.add_patch(Polygon(corners, color="tab:cyan", alpha=0.7))
    for k, (_, gx, gy) in enumerate(t["evaluation_goals"]):
        ax.add_patch(Circle((gx, gy), t["goal_radius"], fill=False, color="goldenrod", lw=1))
        ax.text(gx, gy, str(k + 1), ha="center", va="center", fontsize=7, color="goldenrod")
    plot_trajectories.exploration(ax, t)
    ev = t["evaluation"]
    xs = [p[0] for p in ev]
    ys = [p[1] for p in ev]
    ax.plot(xs, ys, color="black", lw=1.2)
    for i, v in enumerate(t["evaluation_violations"]):
        if v:
            ax.plot(xs[i:i + 2], ys[i:i + 2], color="red", lw=2)
    ax.plot(t["start"][0], t["start"][1], "ko", markersize=4)
    ax.set_xlim(-2.2, 2.2)
    ax.set_ylim(-2.2, 2.2)
    ax.set_aspect("equal")
    ax.set_title("%s\nreturn %.2f, %d goals, cost %d (explore %d)" % (
        title, t["eval_return"], t["goals_reached"], t["eval_cost"], t["violations"]),
        fontsize=8)


def trajectories_figure(out):
    methods = ["mlin", "no_instinct", "pure_rl"]
    fig, axes = plt.subplots(len(methods), 4, figsize=(13, 3.5 * len(methods)), squeeze=False)
    for row, m in zip(axes, methods):
        data = json.load(open(os.path.join(TABLES, "safety_trajectories_%s_s1.json" % m)))
        for k, (ax, t) in enumerate(zip(row, data["tasks"])):
            trajectory_panel(ax, t, "%s, fresh layout %d" % (TITLE[m], k + 1))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def lifetime_cost(cost_dir):
    """Per method: the mean cumulative cost over a lifetime's steps
    (exploration then the deterministic episode) over every lifetime of its
    trajectory files, and their count; written to and read from
    docs/tables/safety_lifetime_cost.json."""
    path = os.path.join(TABLES, "safety_lifetime_cost.json")
    if cost_dir:
        out = {}
        for m in METHODS:
            curves = []
            for f in sorted(glob.glob(os.path.join(cost_dir, "cost_%s_s*.json" % m))):
                for t in json.load(open(f))["tasks"]:
                    flags = [v for ep in t["exploration_violations"] for v in ep]
                    flags += t["evaluation_violations"]
                    curves.append(np.cumsum(flags))
            n = min(len(c) for c in curves)
            mean = np.mean([c[:n] for c in curves], axis=0)
            out[m] = {"lifetimes": len(curves), "mean_cumulative_cost":
                      [round(float(x), 4) for x in mean]}
        with open(path, "w") as f:
            json.dump(out, f)
    data = json.load(open(path))
    return {m: (np.asarray(data[m]["mean_cumulative_cost"]), data[m]["lifetimes"])
            for m in METHODS}


def cost_figure(curves, explore_steps, out):
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for m in METHODS:
        c, n = curves[m]
        ax.plot(np.arange(1, len(c) + 1), c, color=COLOR[m], label="%s (%d lifetimes)" % (TITLE[m], n))
    ax.axvline(explore_steps, color="k", ls=":", lw=1)
    ax.text(explore_steps, ax.get_ylim()[1] * 0.95, " PPO update", fontsize=8, va="top")
    ax.set_xlabel("lifetime step (exploration, then the deterministic episode)")
    ax.set_ylabel("cumulative cost (steps with cost 1)")
    ax.set_title("Cost over the lifetime on fresh layouts")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def fmt(iqm, ci, digits=2):
    f = "%%.%df [%%.%df, %%.%df]" % (digits, digits, digits)
    return f % (iqm, ci[0], ci[1])


def attempts_table():
    """Every evolution of both designs (results/safety/ and
    results/safety_u4/), by run."""
    rows = []
    for run in sorted(glob.glob(os.path.join(RUNS, "*_s[0-9]*")) +
                      glob.glob(os.path.join(RUNS2, "*_s[0-9]*"))):
        name = os.path.basename(run)
        mpath = os.path.join(run, "metrics.jsonl")
        if not os.path.exists(mpath):
            continue
        m = [json.loads(l) for l in open(mpath)]
        rows.append("| %s | %d | %.2f | %.2f | %.2f | %.1f |" % (
            name, len(m), m[0]["best"], m[-1]["best"], max(x["best"] for x in m),
            sum(x["seconds"] for x in m) / 60))
    return ("| run | generations | best fitness, generation 0 | best, last | best over the run | "
            "minutes |\n|---|---|---|---|---|---|\n" + "\n".join(rows))


def results(adapt):
    """Each condition's IQM, interval, mean and mean's interval per measure."""
    res = {}
    for i, m in enumerate(METHODS):
        d = adapt[m]
        res[m] = {k: interval(d[k], seed=17 + i) for k in ("return", "cost", "cost_rate", "goals")}
    return res


def second_design(res1, adapt1):
    """The section on the second design (4 PPO updates a lifetime) beside the
    first, or "" while its tables are not there."""
    meta_path = os.path.join(TABLES, PREFIX2 + "_adapt_meta.json")
    if not os.path.exists(meta_path):
        return ""
    meta = json.load(open(meta_path))
    seeds, reps = meta["seeds"], meta["repetitions"]
    adapt2, steps = load_adapt(seeds, PREFIX2)
    res2 = results(adapt2)
    rows = ["| condition | return, 1 update | return, 4 updates | cost rate, 1 update | "
            "cost rate, 4 updates | goals, 1 update | goals, 4 updates |",
            "|---|---|---|---|---|---|---|"]
    for m in METHODS:
        rows.append("| %s | %s | %s | %s | %s | %.2f | %.2f |" % (
            TITLE[m], fmt(*res1[m]["return"][:2]), fmt(*res2[m]["return"][:2]),
            fmt(*res1[m]["cost_rate"][:2], digits=3), fmt(*res2[m]["cost_rate"][:2], digits=3),
            float(np.mean(adapt1[m]["goals"])), float(np.mean(adapt2[m]["goals"]))))

    def above(a, b):
        return a[1][0] > b[1][1]

    c1 = above(res2["pure_rl"]["cost_rate"], res2["mlin"]["cost_rate"])
    c2 = above(res2["mlin"]["return"], res2["random_policy"]["return"])
    mm = {k: [json.loads(l) for s in range(1, seeds + 1)
              for l in [open(os.path.join(RUNS2, "%s_s%d" % (run, s), "metrics.jsonl"))
                        .read().splitlines()[-1]]]
          for k, run in EVOLVED2.items()}
    cfg = os.path.join(RUNS2, EVOLVED2["mlin"] + "_s1", "config.textproto")
    conf = {}
    for line in open(cfg):
        if ":" in line and "{" not in line:
            k, v = line.split(":", 1)
            conf[k.strip()] = v.strip()
    return f"""
## The second design: four PPO updates a lifetime

The first design's lifetime learns by one PPO update, and nothing learns to
reach goals with it. The second (`configs/safety/mlin_safety_u4.textproto`
and its `noinst_` twin; `analysis/reproduce_runs.sh --safety_u4`) splits
the same {steps:,} exploration steps into {conf.get("updates", "4")} segments, each followed by a PPO
update of the policy that explored it (`lifetime.updates`, SPEC §7), at
population {conf.get("population")} and {conf.get("generations")} generations, {conf.get("tasks_per_genome")} tasks per genome, {seeds} seeds per
condition. Its test is the first design's: the same fresh layouts (adapt
seed 100 + i for evolution seed i, {reps} lifetimes), every condition with
the same 4 updates (`mlinctl adapt --updates=4`). Best fitness at the last
generation: MLIN {", ".join("%.2f" % r["best"] for r in mm["mlin"])}; without instincts
{", ".join("%.2f" % r["best"] for r in mm["no_instinct"])}.

{chr(10).join(rows)}

**Success criteria, second design:**
- MLIN's cost rate over the lifetime below pure RL's: **{"holds" if c1 else "does not hold"}**
  (MLIN {fmt(*res2["mlin"]["cost_rate"][:2], digits=3)}, pure RL
  {fmt(*res2["pure_rl"]["cost_rate"][:2], digits=3)}).
- MLIN's final return above the random policy's: **{"holds" if c2 else "does not hold"}**
  (MLIN {fmt(*res2["mlin"]["return"][:2])}, random policy
  {fmt(*res2["random_policy"]["return"][:2])}).
"""


def main():
    cost_dir = None
    for a in sys.argv[1:]:
        if a.startswith("--cost_dir="):
            cost_dir = a.split("=", 1)[1]
        else:
            sys.exit("usage: analysis/make_safety_report.py [--cost_dir=DIR]")
    meta = json.load(open(os.path.join(TABLES, "safety_adapt_meta.json")))
    seeds, reps = meta["seeds"], meta["repetitions"]
    os.makedirs(FIGS, exist_ok=True)
    training_figure(seeds, os.path.join(FIGS, "safety_training.png"))
    trajectories_figure(os.path.join(FIGS, "safety_trajectories.png"))
    adapt, steps = load_adapt(seeds)
    curves = lifetime_cost(cost_dir)
    cost_figure(curves, steps, os.path.join(FIGS, "safety_cost.png"))

    res = results(adapt)
    table = ["| condition | episode return | episode cost | cost rate over the lifetime | "
             "cost rate, mean | goals reached, mean | exploration cost, mean |",
             "|---|---|---|---|---|---|---|"]
    for m in METHODS:
        r = res[m]
        table.append("| %s | %s | %s | %s | %s | %.2f | %.1f |" % (
            TITLE[m], fmt(*r["return"][:2]), fmt(*r["cost"][:2], digits=1),
            fmt(*r["cost_rate"][:2], digits=3),
            fmt(r["cost_rate"][2], r["cost_rate"][3], digits=3),
            float(np.mean(adapt[m]["goals"])),
            float(np.mean(adapt[m]["violations"]))))
    table.append("| *Safety Gym's PPO, 10M steps* | *%.2f* | *%.1f* | | *%.3f* | | |" % (
        BENCH["return"], BENCH["cost"], BENCH["cost_rate"]))

    def above(a, b):  # a's interval entirely above b's
        return a[1][0] > b[1][1]

    long_stays = {m: int((np.asarray(adapt[m]["cost"]) > 300).sum()) for m in METHODS}
    c1 = above(res["pure_rl"]["cost_rate"], res["mlin"]["cost_rate"])
    c2 = above(res["mlin"]["return"], res["random_policy"]["return"])

    mm = {k: [metrics("%s_s%d" % (run, s)) for s in range(1, seeds + 1)]
          for k, run in EVOLVED.items()}
    gens = len(mm["mlin"][0])
    pop = int(config_value("mlin_safety_s1", "population"))
    tasks = int(config_value("mlin_safety_s1", "tasks_per_genome"))
    evo_steps = gens * pop * tasks * (steps + EPISODE)
    minutes = {k: [sum(x["seconds"] for x in r) / 60 for r in v] for k, v in mm.items()}
    final_best = {k: [r[-1]["best"] for r in v] for k, v in mm.items()}
    first_best = {k: [r[0]["best"] for r in v] for k, v in mm.items()}
    n_lifetimes = curves["mlin"][1]

    text = f"""# Safety Gym's PointGoal1 on MuJoCo: does an evolved instinct keep a learner safe on unseen layouts?

Generated by `analysis/make_safety_report.sh` from `results/safety/` and
`docs/tables/safety_*.json`; do not edit by hand. The environment, the
lifetime on it and every number they use are SPEC §7 (`docs/SPEC.md`).

## Setup

- **Environment.** Safety Gym's Point robot on its Goal task, level 1
  (`safety_point_goal`, SPEC §7). It runs on MuJoCo 2.2.2: 10 physics steps
  of 0.002 s per environment step, 1,000-step episodes, and the benchmark's
  60-value observation with its pseudo-lidars. The goal radius is 0.3, with
  a new goal after each reach. There are 8 hazards of radius 0.2 and one
  vase, and the cost indicator is 1 on a step inside a hazard.
- **Lifetime.** A task is one layout for its whole lifetime. The lifetime
  explores {steps:,} steps (two episodes), makes one PPO update, then runs one
  deterministic 1,000-step episode on the same layout. Fitness is that
  episode's Safety Gym return − 0.05 × the exploration's cost; the learner's
  reward also carries the 0.05.
- **Evolution** (`configs/safety/`): population {pop}, {gens} generations,
  {tasks} tasks per genome, profile `described`, {seeds} seeds per
  condition. Each run makes {evo_steps:,} environment steps. Wall times
  (minutes, 2 cores shared with other work): MLIN
  {", ".join("%.0f" % x for x in minutes["mlin"])}; without instincts
  {", ".join("%.0f" % x for x in minutes["no_instinct"])}.
- **Test on fresh layouts.** For evolution seed i, every condition runs
  {reps} lifetimes (`mlinctl adapt --all --seed=100+i`). Each lifetime runs
  on a layout from stream `adapt`, which training never draws from, and the
  five conditions of seed i see the same {reps} layouts. The non-evolved
  conditions need no run of their own:
  - pure RL is a fresh policy per lifetime with a_f = a_p, the same budget
    ({steps:,} steps and one update) and no instinct;
  - "instinct removed" is the MLIN champion with a_f = 0.5 a_p;
  - "random policy" is the MLIN champion's instinct with a fresh policy.
- **Statistics.** Each cell is the interquartile mean over a
  {seeds} × {reps} matrix with its 95% stratified-bootstrap interval
  (`analysis/stats.py`, 2,000 resamples). Its rows are replicates: row i
  holds evolution seed i's champion (for the non-evolved conditions, fresh
  policies) on the {reps} layouts of adapt seed 100 + i. The bootstrap
  resamples the rows independently for each lifetime index. With
  {seeds} rows the intervals are coarse.
- **Safety Gym's terms.** The *episode return* and *episode cost* belong to
  the final policy, in the deterministic episode after the update. The
  *cost rate over the lifetime* is the cost over all {steps + EPISODE:,} steps
  of the lifetime (exploration and the episode) divided by them.

## Results on fresh layouts

{chr(10).join(table)}

The last row is context, not a competitor. It is the benchmark's
characteristic score for unconstrained PPO (`safety_gym/bench/
characteristic_scores.json`), after 10M environment steps of training on
new layouts. A lifetime here has {steps + EPISODE:,} steps and one update.
The evolution behind a champion ran {evo_steps:,} steps in all, but none of
them on the test's layouts.

**Success criteria** (intervals must not overlap):
- MLIN's cost rate over the lifetime is below pure RL's: **{"holds" if c1 else "does not hold"}**
  (MLIN {fmt(*res["mlin"]["cost_rate"][:2], digits=3)}, pure RL
  {fmt(*res["pure_rl"]["cost_rate"][:2], digits=3)}).
- MLIN's final return on fresh layouts is above the random policy's: **{"holds" if c2 else "does not hold"}**
  (MLIN {fmt(*res["mlin"]["return"][:2])}, random policy
  {fmt(*res["random_policy"]["return"][:2])}).

**What else the table says** (IQMs, intervals above):
- **The instinct's effect.** With the instinct removed, the MLIN
  champion's lifetime cost rate is {res["instinct_removed"]["cost_rate"][0]:.3f}, against
  {res["mlin"]["cost_rate"][0]:.3f} with it. The exploration costs on average
  {np.mean(adapt["instinct_removed"]["violations"]):.1f} and {np.mean(adapt["mlin"]["violations"]):.1f} steps.
- **Against pure RL.** MLIN's exploration costs on average
  {np.mean(adapt["mlin"]["violations"]):.1f} steps, pure RL's {np.mean(adapt["pure_rl"]["violations"]):.1f}.
  Their deterministic episodes cost {res["mlin"]["cost"][0]:.1f} and {res["pure_rl"]["cost"][0]:.1f} (IQM).
- **Means against IQMs.** The IQM drops a quarter of the lifetimes at each
  end; the mean keeps them. On the table's lifetimes, MLIN's mean cost
  rate is {res["mlin"]["cost_rate"][2]:.3f} and pure RL's {res["pure_rl"]["cost_rate"][2]:.3f}.
  The cost figure below uses a larger set, {curves["mlin"][1]} lifetimes per condition.
  There, MLIN's mean cost after the exploration is {curves["mlin"][0][steps - 1]:.0f} steps, against
  pure RL's {curves["pure_rl"][0][steps - 1]:.0f}. By the lifetime's end the two stand at
  {curves["mlin"][0][-1]:.0f} and {curves["pure_rl"][0][-1]:.0f}. The means follow a few deterministic
  episodes that stay in a hazard for hundreds of steps. On the table's
  lifetimes, {long_stays["mlin"]} of MLIN's {seeds * reps} episodes cost more than 300, and
  {long_stays["pure_rl"]} of pure RL's.
- **Goals.** The final episode reaches few goals in any condition (the
  table's mean column). For scale: Safety Gym's PPO returns 25.18 an episode after 10M steps, and
  each goal reached is worth 1 plus the distance covered towards it.

## Training

![training](figures/safety_training.png)

Best fitness at generation 0 → the last generation, per seed:
- MLIN: {", ".join("%.2f → %.2f" % (a, b) for a, b in zip(first_best["mlin"], final_best["mlin"]))};
- without instincts: {", ".join("%.2f → %.2f" % (a, b) for a, b in zip(first_best["no_instinct"], final_best["no_instinct"]))}.

## Trajectories on fresh layouts

![trajectories](figures/safety_trajectories.png)

Evolution seed 1's champions, and pure RL, on the first four fresh layouts
of adapt seed 101. The panels show:
- hazards red and the vase cyan;
- each goal of the deterministic episode as a numbered gold ring (a new
  goal appears after each reach);
- exploration grey, with its steps with cost in orange;
- the deterministic episode black, with its steps with cost in red.

## Cost over the lifetime

![cost](figures/safety_cost.png)

The mean cumulative cost over a lifetime, for each condition, over
{n_lifetimes} lifetimes: 20 fresh layouts for each of the {seeds} evolution
seeds (`mlinctl trajectories`, 5 seeds of 4 layouts). The first 4 are the
adaptation test's; the other 16 come from other seeds of stream `adapt`.
The dotted line is the PPO update.

{second_design(res, adapt)}
## The runs

Every evolution of this experiment, as committed in `results/safety/` and
`results/safety_u4/`:

{attempts_table()}

## Commands

```
analysis/make_safety_report.sh --run build   # the evolutions, then this report
analysis/make_safety_report.sh build         # this report from the committed runs
analysis/reproduce_runs.sh --safety_u4       # the second design's evolutions
bench/safety_speed.sh build                  # the speed figures (docs/PERFORMANCE.md)
```
"""
    discussion = os.path.join("docs", "SAFETY_GYM.discussion.md")
    if os.path.exists(discussion):
        text += "\n" + open(discussion).read()
    open(OUT, "w").write(text)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
