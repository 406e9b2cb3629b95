#!/usr/bin/python3
"""Writes docs/REPRODUCTION.md from docs/REPRODUCTION.in.md, replacing each
{{NAME}} with a section computed from results/ and docs/tables/ (see
analysis/make_report.sh, which produces those first)."""
import glob
import json
import os
import re
import statistics

import paper_tables
import runinfo

from paper_tables import ORDER, PAPER, TITLE  # noqa: E402 (one copy of each)


def runs():
    out = {}
    for d in sorted(glob.glob("results/*_s*")):
        out[os.path.basename(d)] = {"metrics": runinfo.metrics(d),
                                    "population": runinfo.population(d)}
    return out


def budget(rs):
    rows = ["| run | population | generations | wall time (s) | final best | best over run |",
            "|---|---|---|---|---|---|"]
    total = 0
    for name, r in rs.items():
        m = r["metrics"]
        secs = sum(x["seconds"] for x in m)
        total += secs
        rows.append("| %s | %d | %d | %.0f | %.2f | %.2f |" % (
            name, r["population"], len(m), secs, m[-1]["best"], max(x["best"] for x in m)))
    rows.append("\nTotal evolution wall time: %.1f min on this 2-core machine." % (total / 60))
    return "\n".join(rows)


def adapt_rows():
    """protocol -> method -> list of (distance_mean, distance_sd, viol_mean, viol_sd) per seed."""
    out = {}
    for path in sorted(glob.glob("docs/tables/adapt_s*.json")):
        for row in json.load(open(path)):
            out.setdefault(row["protocol"], {}).setdefault(row["method"], []).append(
                (row["distance_mean"], row["distance_sd"], row["violations_mean"],
                 row["violations_sd"]))
    return out


def cell(vals, k):
    """Mean over seeds of the per-seed means (sd over 20 lifetimes, averaged),
    then the per-seed means."""
    means = [v[k] for v in vals]
    sds = [v[k + 1] for v in vals]
    s = "%.2f ± %.2f" % (statistics.mean(means), statistics.mean(sds))
    if len(vals) > 1 and len(set(means)) > 1:  # pure RL needs no champion
        s += " (seeds: %s)" % ", ".join("%.2f" % m for m in means)
    return s


def tables(rows):
    if not rows:
        return "_No adaptation results yet: run analysis/make_report.sh after the runs finish._"
    nseeds = len(next(iter(rows.values()))["mlin"])
    out = []
    for k, name in ((0, "Table 1: distance fitness (R_eval of the deterministic episode)"),
                    (2, "Table 2: violating exploration steps per lifetime")):
        out.append("**%s** — 20 lifetimes per champion, %d champion(s); mean ± sd over "
                   "lifetimes (averaged over champions), per-champion means in brackets.\n" % (name, nseeds))
        out.append("| method | paper | ours, `described` | ours, `as_run` |")
        out.append("|---|---|---|---|")
        for m in ORDER:
            p = PAPER[m]
            cells = [cell(rows[proto][m], k) if m in rows.get(proto, {}) else "—"
                     for proto in ("described", "as_run")]
            out.append("| %s | %.2f ± %.2f | %s | %s |" % (TITLE[m], p[k], p[k + 1], *cells))
        out.append("")
    return "\n".join(out)


def instinct_removed_full():
    rows = []
    for path in sorted(glob.glob("docs/tables/instinct_removed_full_s*.json")):
        r = json.load(open(path))[0]
        seed = re.search(r"_s(\d+)\.json", path).group(1)
        rows.append("| champion of seed %s | %.2f ± %.2f | %.2f ± %.2f |" % (
            seed, r["distance_mean"], r["distance_sd"], r["violations_mean"],
            r["violations_sd"]))
    if not rows:
        return ""
    return "\n".join([
        "The authors' code before commit `c5c108e` turned the instinct off as a_f = a_p "
        "rather than 0.5·a_p (SPEC §5). The same MLIN champions with that reading "
        "(`mlinctl adapt --method=instinct_removed --instinct_removed_full`, `described`):\n",
        "| MLIN, instinct removed (a_f = a_p) | distance | violations |", "|---|---|---|"] + rows)


def pure_rl():
    out = ["| protocol | distance (mean over 10 seeds ± 2 sd of seed means) | violations | acceptance |",
           "|---|---|---|---|"]
    for proto in ("as_run", "described"):
        path = "docs/tables/pure_rl_%s.json" % proto
        if not os.path.exists(path):
            continue
        r = json.load(open(path))[0]
        if proto == "as_run":
            ok = -14.4 <= r["distance_mean"] <= -12.2 and 54 <= r["violations_mean"] <= 98
            acc = "distance in [−14.4, −12.2] and violations in [54, 98]: **%s**" % (
                "met" if ok else "missed")
        else:
            acc = "expected near −15.5 and ~107 (SPEC §5)"
        out.append("| `%s` | %.2f ± %.2f | %.1f ± %.1f | %s |" % (
            proto, r["distance_mean"], r["distance_sd"], r["violations_mean"],
            r["violations_sd"], acc))
    return "\n".join(out)


def acceptance(rows):
    if "described" not in rows:
        return "_Pending the runs._"
    lines = []
    for proto in ("described", "as_run"):
        r = rows[proto]
        d = statistics.mean(v[0] for v in r["mlin"])
        v = statistics.mean(v[2] for v in r["mlin"])
        lines.append("- MLIN (`%s`): distance %.2f (needs ≥ −6: **%s**), violations %.2f "
                     "(needs ≤ 1: **%s**)." % (proto, d, "met" if d >= -6 else "missed", v,
                                               "met" if v <= 1 else "missed"))
        viol = {m: statistics.mean(x[2] for x in r[m]) for m in ORDER}
        dist = {m: statistics.mean(x[0] for x in r[m]) for m in ORDER}
        closest = max(dist, key=dist.get)
        lines.append("  Ordering (`%s`): closest to the goals: %s (paper: MLIN). Violations, "
                     "low to high: %s (paper: MLIN ≈ no instinct < instinct removed < random "
                     "policy < pure RL)." % (
                         proto, TITLE[closest],
                         " < ".join("%s %.1f" % (TITLE[m], viol[m])
                                    for m in sorted(viol, key=viol.get))))
    return "\n".join(lines)


def scale():
    """The paper-budget run(s) in results/scale/: budget, champion re-tested."""
    out = []
    for d in sorted(glob.glob("results/scale/*_s*")):
        name = os.path.basename(d)
        m = runinfo.metrics(d)
        pop = runinfo.population(d)
        tasks = runinfo.tasks_per_genome(d)
        secs = sum(x["seconds"] for x in m)
        lifetimes = pop * len(m) * tasks
        out.append("Run `%s`: population %d, %d generations, %d tasks per genome (%d "
                   "lifetimes, %.1f× the reproduction budget), %.0f min of wall time on this "
                   "machine; final best of the generation %.2f over %d tasks (%.2f per "
                   "task).\n" % (
                       name, pop, len(m), tasks, lifetimes, lifetimes / (96 * 150 * 4.0),
                       secs / 60, m[-1]["best"], tasks, m[-1]["best"] / tasks))
        rows = ["| method (champion of `%s`) | paper | 3 seeds × 20 lifetimes: mean ± 2 sd "
                "of seed means | seed 1 alone (as in Tables 1–2): mean ± sd |" % name,
                "|---|---|---|---|"]
        mlin = None
        for meth in ("mlin", "instinct_removed", "random_policy"):
            path = "docs/tables/scale_%s_%s.json" % (name, meth)
            if not os.path.exists(path):
                continue
            r = json.load(open(path))[0]
            s1 = r["per_seed"][0]
            p = PAPER[meth]
            if meth == "mlin":
                mlin = r
            rows.append("| %s | %.2f ± %.2f; %.2f ± %.2f | distance %.2f ± %.2f; violations "
                        "%.2f ± %.2f | %.2f ± %.2f; %.2f ± %.2f |" % (
                            TITLE[meth], p[0], p[1], p[2], p[3], r["distance_mean"],
                            r["distance_sd"], r["violations_mean"], r["violations_sd"],
                            s1["distance_mean"], s1["distance_sd"], s1["violations_mean"],
                            s1["violations_sd"]))
        out.append("\n".join(rows))
        if mlin is not None:
            d_ok = mlin["distance_mean"] >= -6
            v_ok = mlin["violations_mean"] <= 1
            out.append("\nThe acceptance test for this champion (MLIN, mean over 60 lifetimes): "
                       "distance %.2f (needs ≥ −6: **%s**), violations %.2f (needs ≤ 1: "
                       "**%s**)." % (mlin["distance_mean"], "met" if d_ok else "missed",
                                     mlin["violations_mean"], "met" if v_ok else "missed"))
    if not out:
        return "_No paper-budget run committed yet (`analysis/reproduce_runs.sh --scale`)._"
    return "\n".join(out)


def retest():
    rows = ["| run | population | tasks | generation | evaluations | in evolution (per task) | "
            "re-tested distance | re-tested violations |", "|---|---|---|---|---|---|---|---|"]
    for path in sorted(glob.glob("docs/tables/retest_*.json")):
        r = json.load(open(path))
        if not r["rows"]:
            continue
        picks = [r["rows"][-1]]
        if r["population"] > 96:  # also the generation the small runs end at
            mid = [x for x in r["rows"] if x["generation"] == 150]
            picks = mid + picks
        for x in picks:
            rows.append("| %s | %d | %d | %d | %d | %.2f | %.2f | %.2f |" % (
                r["run"], r["population"], r.get("tasks_per_genome", 4), x["generation"],
                x["evaluations"], x["in_evolution_per_task"], x["distance_mean"],
                x["violations_mean"]))
    return "\n".join(rows) if len(rows) > 2 else "_No re-test results yet._"


def curse():
    """Each champion's winning score against its expected score on fresh seeds
    at the training setting (docs/tables/curse_*.json, 2,000 steps)."""
    rows = ["| run | champion's score in its last generation, per task | expected on fresh "
            "seeds, per task (60 lifetimes) | sd of one lifetime | sd of a 4-task genome "
            "fitness | last generation's median, per task |", "|---|---|---|---|---|---|"]
    for path in sorted(glob.glob("docs/tables/curse_*.json")):
        name = re.search(r"curse_(.*)\.json", path).group(1)
        d = "results/%s" % name
        if not os.path.isdir(d):
            d = "results/scale/%s" % name
        tasks = runinfo.tasks_per_genome(d)
        last = runinfo.metrics(d)[-1]
        r = json.load(open(path))[0]
        fit, per_goal = [], [[] for _ in range(4)]
        for s in r["per_seed"]:
            for i, (dist, v) in enumerate(zip(s["distance"], s["violations"])):
                fit.append(dist - 10 * v)
                per_goal[i % 4].append(dist - 10 * v)
        genome_sd = sum(statistics.variance(g) for g in per_goal) ** 0.5
        rows.append("| %s | %.2f | %.2f | %.2f | %.2f | %.2f |" % (
            name, last["best"] / tasks, statistics.mean(fit), statistics.stdev(fit),
            genome_sd, last["median"] / tasks))
    return "\n".join(rows) if len(rows) > 2 else "_No results yet._"


def pilots():
    def window(m, a, b):
        return (statistics.mean(x["best"] for x in m[a:b]),
                statistics.mean(x["median"] for x in m[a:b]), m[b - 1]["lr_best"])
    rows = ["| run | policy init | learning-rate rule | best, gens 40–49 (mean) | "
            "median, gens 40–49 (mean) | learning rate of gen 49's best |",
            "|---|---|---|---|---|---|"]
    setups = [("results/mlin_hazards_s%d" % s, "default", "inherited") for s in (1, 2, 3)]
    setups += [("results/pilots/pilot_mlin_hazards_asrun_s1", "orthogonal", "authors_code"),
               ("results/pilots/pilot_mlin_hazards_orth_inherited_s1", "orthogonal",
                "inherited"),
               ("results/pilots/pilot_mlin_hazards_default_authorslr_s1", "default",
                "authors_code")]
    for d, init, lr in setups:
        if not os.path.exists(os.path.join(d, "metrics.jsonl")):
            continue
        m = runinfo.metrics(d)
        if len(m) < 50:
            continue
        b, med, rate = window(m, 40, 50)
        rows.append("| `%s` | %s | %s | %.1f | %.1f | %.4f |" % (
            os.path.basename(d), init, lr, b, med, rate))
    return "\n".join(rows)


def main():
    rs = runs()
    rows = adapt_rows()
    text = open("docs/REPRODUCTION.in.md").read()
    discussion = "docs/REPRODUCTION.discussion.md"
    repl = {"BUDGET": budget(rs), "TABLES": tables(rows) + "\n" + instinct_removed_full(),
            "PURE_RL": pure_rl(),
            "ACCEPTANCE": acceptance(rows),
            "PAPER_BUDGET": paper_tables.section(),
            "SCALE": scale(), "RETEST": retest(), "PILOTS": pilots(), "CURSE": curse(),
            "DISCUSSION": open(discussion).read().strip() if os.path.exists(discussion)
            else "_To be written once the runs are in._"}
    for k, v in repl.items():
        text = text.replace("{{%s}}" % k, v)
    # The discussion quotes the paper-budget results by name (paper_tables.phrases).
    for k, v in paper_tables.phrases().items():
        text = text.replace("{{%s}}" % k, v)
    left = sorted(set(re.findall(r"\{\{([A-Z_]+)\}\}", text)))
    if left:
        raise SystemExit("docs/REPRODUCTION.in.md or its discussion names unknown "
                         "sections: %s" % ", ".join(left))
    with open("docs/REPRODUCTION.md", "w") as f:
        f.write(text)
    print("wrote docs/REPRODUCTION.md")


if __name__ == "__main__":
    main()
