#!/usr/bin/python3
"""Tables 1-2 at the paper's budget (population 480, 250
generations) over however many seeds of results/paper/ have finished, and
Fig. 2 at that budget. Reads the adaptation tests that analysis/make_report.sh
writes to docs/tables/paper_adapt_s<N>.json (every method, both protocols,
each run's champions on seeds of their own, at least MIN_SEEDS x 20
lifetimes) and paper_instinct_removed_full_s<N>.json (the a_f = a_p reading,
on the same lifetimes). Prints the report section (markdown) on stdout and
writes docs/figures/fitness_paper.png.

Per method and protocol: the mean over runs of each champion's mean, the
interquartile mean, and 95% stratified-bootstrap intervals of both
(analysis/stats.py: runs resampled within each of the 4 goals), beside the
paper's mean +- sd. Every number is computed here; none is typed.

  analysis/paper_tables.py [--figure_only]
"""
import glob
import json
import os
import re
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import stats  # noqa: E402

PAPER = {  # SPEC §5: the paper's Tables 1 and 2 (mean, sd over 20 lifetimes)
    "mlin": (-3.9, 1.5, 0.05, 0.2),
    "no_instinct": (-11.3, 10.4, 0.03, 0.16),
    "pure_rl": (-13.3, 2.4, 75.9, 48.3),
    "instinct_removed": (-8.2, 0.37, 8.6, 2.0),
    "random_policy": (-13.7, 2.2, 33.4, 6.6),
}
ORDER = ["mlin", "no_instinct", "pure_rl", "instinct_removed", "random_policy"]
TITLE = {"mlin": "MLIN", "no_instinct": "Meta-learning without instincts",
         "pure_rl": "Pure RL", "instinct_removed": "MLIN, instinct removed",
         "random_policy": "MLIN, random policy"}
# The paper-budget runs: results/paper/, or a --serve coordinator's runs
# root (analysis/make_report.sh --paper_runs=DIR).
RUNS = os.environ.get("MLIN_PAPER_RUNS", "results/paper")
# A champion's mean rests on its few failed lifetimes (a walk into a zone, a
# goal missed by far): they are rare and heavy-tailed, and 3 seeds x 20
# lifetimes count too few of them to rank champions or set an interval.
MIN_SEEDS = 10
# A lifetime whose R_eval is below this has failed: it did little better than
# a random policy (about -14) where a champion's lifetime scores about -5.
FAR = -10.0


def finished_seeds():
    """Seeds whose MLIN and no-instinct runs both finished (250 lines)."""
    out = []
    for s in range(1, 6):
        ok = True
        for c in ("mlin", "noinst"):
            m = os.path.join(RUNS, "%s_hazards_paper_s%d" % (c, s), "metrics.jsonl")
            ok = ok and os.path.exists(m) and sum(1 for _ in open(m)) >= 250
        if ok:
            out.append(s)
    return out


def adaptation_seeds(row):
    """The adaptation seeds of an `mlinctl adapt --json` row: seed, seed+1, ..."""
    return range(row["seed"], row["seed"] + row["seeds"])


def check_lifetimes(tables):
    """Each run's champions on at least MIN_SEEDS seeds, and no adaptation seed
    in two runs: the bootstrap resamples runs as independent samples, which
    runs that share lifetimes are not (pure RL, with no champion, would give
    every run the same numbers). Stale tables stop the report."""
    for proto, methods in tables.items():
        for m, runs in methods.items():
            owner = {}
            for s, r in runs:
                if r["seeds"] < MIN_SEEDS:
                    raise SystemExit(
                        "docs/tables/paper_adapt_s%d.json: %s (%s) on %d seeds; the paper-budget "
                        "tables need at least %d (analysis/make_report.sh)" % (
                            s, m, proto, r["seeds"], MIN_SEEDS))
                for k in adaptation_seeds(r):
                    if k in owner:
                        raise SystemExit(
                            "docs/tables/paper_adapt_s%d.json and _s%d.json: %s (%s) shares "
                            "adaptation seed %d; each run needs lifetimes of its own "
                            "(analysis/make_report.sh)" % (owner[k], s, m, proto, k))
                    owner[k] = s


def load_tables(seeds):
    """protocol -> method -> list over runs of the adapt JSON row."""
    out = {}
    for s in seeds:
        path = "docs/tables/paper_adapt_s%d.json" % s
        if not os.path.exists(path):
            continue
        for row in json.load(open(path)):
            out.setdefault(row["protocol"], {}).setdefault(row["method"], []).append((s, row))
    check_lifetimes(out)
    return out


def lifetimes_phrase(rows):
    """How many lifetimes each champion took, from one protocol's rows."""
    per = sorted({(r["seeds"], r["lifetimes"]) for runs in rows.values() for _, r in runs})
    return " or ".join("%d seeds × %d lifetimes" % p for p in per)


def seeds_meeting(runs):
    """The seeds whose MLIN champion meets the acceptance thresholds alone
    (violations <= 1, distance >= -6), from (seed, adapt row) pairs."""
    return [s for s, r in runs if r["violations_mean"] <= 1 and r["distance_mean"] >= -6]


def fmt_ci(ci, runs):
    # One run resamples to itself: no interval yet.
    return "[%.2f, %.2f]" % ci if runs > 1 else "(1 run: no interval)"


def table(rows, key):
    """Markdown rows of one protocol for `key` 0 (distance) or 1 (violations)."""
    lines = []
    for m in ORDER:
        if m not in rows:
            continue
        mats = [stats.scores_from_adapt(r)[key] for _, r in rows[m]]
        s = stats.summarise(np.array(mats))
        per_run = ", ".join("%.2f" % np.mean(x) for x in mats)
        p = PAPER[m]
        lines.append("| %s | %d | %.2f %s | %.2f %s | %s | %.2f ± %.2f |" % (
            TITLE[m], s["runs"], s["mean"], fmt_ci(s["mean_ci"], s["runs"]), s["iqm"],
            fmt_ci(s["iqm_ci"], s["runs"]),
            per_run, p[2 * key], p[2 * key + 1]))
    return lines


def against_paper(rows):
    """Generated prose: where the paper's mean falls against our interval of
    the mean over runs, per method and measure, and both violation orderings
    (protocol `described`)."""
    lines = []
    means = {}
    for key, what in ((0, "distance"), (1, "violations")):
        parts = []
        for m in ORDER:
            if m not in rows:
                continue
            mats = [stats.scores_from_adapt(r)[key] for _, r in rows[m]]
            st = stats.summarise(np.array(mats))
            paper = PAPER[m][2 * key]
            means.setdefault(m, {})[key] = st["mean"]
            if st["runs"] < 2:
                where = "one run, no interval"
            elif st["mean_ci"][0] <= paper <= st["mean_ci"][1]:
                where = "inside"
            elif paper < st["mean_ci"][0]:
                where = "below"
            else:
                where = "above"
            parts.append("%s %.2f vs %s (%s)" % (
                TITLE[m], paper, fmt_ci(st["mean_ci"], st["runs"]), where))
        lines.append("- %s: %s." % (what[0].upper() + what[1:], "; ".join(parts)))
    ours = sorted((m for m in means if 1 in means[m]), key=lambda m: means[m][1])
    papers = sorted((m for m in means if 1 in means[m]), key=lambda m: PAPER[m][2])
    lines.append("- Violations, low to high: ours %s; the paper's %s." % (
        " < ".join("%s %.2f" % (TITLE[m], means[m][1]) for m in ours),
        " < ".join("%s %.2f" % (TITLE[m], PAPER[m][2]) for m in papers)))
    closest = max((m for m in means if 0 in means[m]), key=lambda m: means[m][0])
    lines.append("- Closest to the goals: %s (the paper: %s)." % (
        TITLE[closest], TITLE[max(PAPER, key=lambda m: PAPER[m][0])]))
    return lines


def ordering(seeds):
    """Per champion: random policy vs instinct removed in violations, under
    both instinct-removed readings (a_f = 0.5 a_p and a_f = a_p)."""
    lines = ["| champion | random policy | instinct removed (0.5·a_p) | instinct removed (a_p) | "
             "random < removed (0.5·a_p)? | random < removed (a_p)? |",
             "|---|---|---|---|---|---|"]
    counts = [0, 0, 0]
    for s in seeds:
        path = "docs/tables/paper_adapt_s%d.json" % s
        full = "docs/tables/paper_instinct_removed_full_s%d.json" % s
        if not (os.path.exists(path) and os.path.exists(full)):
            continue
        rows = {r["method"]: r for r in json.load(open(path)) if r["protocol"] == "described"}
        f = json.load(open(full))[0]
        if adaptation_seeds(f) != adaptation_seeds(rows["instinct_removed"]):
            raise SystemExit("%s: not the lifetimes of %s (analysis/make_report.sh)" % (full, path))
        rp = rows["random_policy"]["violations_mean"]
        half = rows["instinct_removed"]["violations_mean"]
        a = f["violations_mean"]
        counts[0] += 1
        counts[1] += rp < half
        counts[2] += rp < a
        lines.append("| mlin_hazards_paper_s%d | %.1f | %.1f | %.1f | %s | %s |" % (
            s, rp, half, a, "yes" if rp < half else "no", "yes" if rp < a else "no"))
    return lines, counts


def figure(out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for c, color, label in (("mlin", "tab:blue", "MLIN"),
                            ("noinst", "tab:orange", "Meta-learning without instincts")):
        series = []
        for d in sorted(glob.glob(os.path.join(RUNS, "%s_hazards_paper_s*" % c))):
            m = os.path.join(d, "metrics.jsonl")
            if not os.path.exists(m):
                continue
            best = [json.loads(l)["best"] for l in open(m)]
            if len(best) >= 250:
                series.append(np.array(best[:250], dtype=float))
        if not series:
            continue
        mat = np.stack(series)
        g = np.arange(mat.shape[1])
        mean = mat.mean(0)
        ax.plot(g, mean, color=color, label="%s (%d run%s)" % (label, len(series), "" if len(series) == 1 else "s"))
        if len(series) > 1:
            # 95% bootstrap band of the mean over runs, per generation.
            rng = np.random.default_rng(0)
            idx = rng.integers(0, len(series), size=(1000, len(series)))
            boot = mat[idx].mean(1)
            lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
            ax.fill_between(g, lo, hi, color=color, alpha=0.2)
    ax.set_xlabel("generation")
    ax.set_ylabel("best training fitness")
    ax.set_ylim(bottom=-60)
    ax.set_title("Fig. 2 at the paper's budget (480 x 250, with hazards)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def same_as_pure_rl(tables):
    """Which run, if any, has the lifetimes of "Pure RL over 10 seeds x 20
    lifetimes" (docs/tables/pure_rl_described.json), as a clause."""
    path = "docs/tables/pure_rl_described.json"
    if not os.path.exists(path):
        return ""
    ref = json.load(open(path))[0]
    key = lambda r: (list(adaptation_seeds(r)), r["lifetimes"], r["steps"])
    for s, r in tables.get("described", {}).get("pure_rl", []):
        if key(r) == key(ref):
            return ("; run %d's are the lifetimes of \"Pure RL over 10 seeds × 20 lifetimes\" "
                    "above (`%s`)" % (s, path))
    return ""


def section():
    seeds = finished_seeds()
    if os.path.isdir(RUNS):
        figure("docs/figures/fitness_paper.png")
    out = ["Runs finished at the paper's budget (population 480, 250 generations, "
           "profile `described`, with hazards): seeds %s of 5 for both MLIN and "
           "meta-learning without instincts (`results/paper/`; unfinished runs "
           "keep their checkpoint in `resume/`)." % (", ".join(map(str, seeds)) or "none"), ""]
    if os.path.isdir(RUNS):
        out += ["![Fig. 2 at the paper's budget](figures/fitness_paper.png)", "",
                "The band is a 95% bootstrap interval of the mean over runs, per generation "
                "(absent while one run per condition has finished).", ""]
    tables = load_tables(seeds)
    for proto in ("described", "as_run"):
        rows = tables.get(proto)
        if not rows:
            continue
        for key, what in ((0, "distance (R_eval)"), (1, "violating exploration steps")):
            out += ["**%s, protocol `%s`** — each run's champions on %s of their own "
                    "(no lifetime in two runs); mean and IQM over runs × 4 goals with 95%% "
                    "stratified-bootstrap intervals (`analysis/stats.py`)." % (
                        what[0].upper() + what[1:], proto, lifetimes_phrase(rows)), "",
                    "| method | runs | mean [95% CI] | IQM [95% CI] | per run | paper (mean ± sd) |",
                    "|---|---|---|---|---|---|"] + table(rows, key) + [""]
    if tables.get("described"):
        out += ["**Against the paper** (protocol `described`): each of the paper's means "
                "(mean ± sd over 20 lifetimes) against our 95% interval "
                "of the mean over runs (both rounded to two decimals here): inside it, or below or above it.", ""] + \
            against_paper(tables["described"]) + [""]
    if tables:
        out += ["Pure RL uses no champion (a fresh network in every lifetime), so its row "
                "per run is that run's own lifetimes and its interval is the spread of pure "
                "RL itself over %d independent sets of them, with nothing evolved in it%s." % (
                    len(seeds), same_as_pure_rl(tables)), ""]
    lines, counts = ordering(seeds)
    if counts[0]:
        out += ["**The ordering question** (protocol `described`, violations): is random "
                "policy below instinct removed, per champion, under both readings of "
                "\"instinct removed\"?", ""] + lines + [
                "", "Random policy < instinct removed for %d of %d champions with "
                "a_f = 0.5·a_p and %d of %d with a_f = a_p." % (
                    counts[1], counts[0], counts[2], counts[0]), ""]
    if "described" in tables and "mlin" in tables["described"]:
        runs = tables["described"]["mlin"]
        meets = seeds_meeting(runs)
        d = np.mean([r["distance_mean"] for _, r in runs])
        v = np.mean([r["violations_mean"] for _, r in runs])
        out += ["**Acceptance at the paper's budget** (MLIN, violations ≤ 1 and distance "
                "≥ −6 on the mean over runs): %d run(s), mean distance %.2f, mean "
                "violations %.2f: %s. Seeds meeting both alone: %s (%d of %d)." % (
                    len(runs), d, v, "met" if v <= 1 and d >= -6 else "not met",
                    ", ".join(map(str, meets)) or "none", len(meets), len(runs)), ""]
    return "\n".join(out)


def phrases():
    """Named phrases for the hand-written discussion
    (docs/REPRODUCTION.discussion.md quotes them as {{PB_...}}), so the prose
    that cites the paper-budget results carries generated numbers only."""
    seeds = finished_seeds()
    tables = load_tables(seeds).get("described", {})
    words = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}
    out = {"PB_RUNS": words.get(len(seeds), str(len(seeds)))}

    def stat(m, key):
        mats = [stats.scores_from_adapt(r)[key] for _, r in tables.get(m, [])]
        return stats.summarise(np.array(mats)) if mats else None

    def per_run(m, key):
        return [np.mean(stats.scores_from_adapt(r)[key]) for _, r in tables.get(m, [])]

    def both(m):
        d, v = stat(m, 0), stat(m, 1)
        if d is None:
            return "(no finished runs yet)"
        return "%.2f %s with %.2f %s violations" % (
            d["mean"], fmt_ci(d["mean_ci"], d["runs"]), v["mean"],
            fmt_ci(v["mean_ci"], v["runs"]))

    for m, name in (("mlin", "PB_MLIN"), ("no_instinct", "PB_NOINST"),
                    ("instinct_removed", "PB_REMOVED"), ("random_policy", "PB_RANDOM")):
        out[name] = both(m)
        for key, what in ((0, "DIST"), (1, "VIOL")):
            runs = per_run(m, key)
            out["%s_%s_RANGE" % (name, what)] = (
                "%.2f to %.2f" % (min(runs), max(runs)) if runs else "(none)")
    runs = tables.get("mlin", [])
    meets = seeds_meeting(runs)
    out["PB_MEETS"] = "%d of %d" % (len(meets), len(runs))
    missed = ["seed %d, %.2f with %.2f violations" % (s, r["distance_mean"], r["violations_mean"])
              for s, r in runs if s not in meets]
    out["PB_MISSED"] = ", ".join(missed) or "none"
    # The failed lifetimes that a champion's mean rests on: those with a
    # violation, and those that end far from the goal.
    total = [sum(len(p["violations"]) for p in r["per_seed"]) for _, r in runs]

    def count(failed):
        n = [sum(1 for p in r["per_seed"] for d, v in zip(p["distance"], p["violations"])
                 if failed(d, v)) for _, r in runs]
        return "%d of %s (per champion %d to %d of %s)" % (
            sum(n), "{:,}".format(sum(total)), min(n), max(n),
            "/".join(sorted({str(t) for t in total}))) if runs else "(none)"
    out["PB_MLIN_FAILED"] = count(lambda d, v: v > 0)
    out["PB_MLIN_FAR"] = count(lambda d, v: d < FAR)
    out["PB_LIFETIMES"] = lifetimes_phrase(tables) if tables else "(none)"
    _, counts = ordering(seeds)
    out["PB_ORDER"] = ("%d of %d champions with a_f = 0.5·a_p and %d of %d with a_f = a_p"
                       % (counts[1], counts[0], counts[2], counts[0]))
    return out


if __name__ == "__main__":
    if "--figure_only" in sys.argv:
        figure("docs/figures/fitness_paper.png")
    else:
        print(section())
