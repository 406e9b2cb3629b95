#!/usr/bin/python3
"""Interval estimates over runs, after rliable (Agarwal et al. 2021, "Deep RL
at the Edge of the Statistical Precipice"): the interquartile mean and the
stratified bootstrap. numpy only; every draw from a seeded generator, so a
report regenerates to the same digits.

Scores are a matrix (runs x tasks): one row per independent evolution run
(its champion), one column per task (a goal of the navigation task), each
entry that run's mean over its lifetimes on that task.
"""
import numpy as np


def trim_mean(x, proportion=0.25):
    """scipy.stats.trim_mean(x, proportion, axis=None): the mean after
    cutting int(proportion * n) values from each end of the sorted values."""
    v = np.sort(np.asarray(x, dtype=float).ravel())
    n = v.size
    if n == 0:
        raise ValueError("no values")
    cut = int(proportion * n)
    if 2 * cut >= n:
        raise ValueError("proportion too large for %d values" % n)
    return float(v[cut:n - cut].mean())


def iqm(scores):
    """Interquartile mean of all entries (rliable's aggregate)."""
    return trim_mean(scores, 0.25)


def mean(scores):
    return float(np.mean(scores))


def stratified_bootstrap_ci(scores, statistic, reps=2000, alpha=0.05, seed=0):
    """Percentile interval of `statistic` over `reps` stratified bootstrap
    resamples: for every task (column) independently, runs (rows) are drawn
    with replacement. Returns (low, high)."""
    s = np.asarray(scores, dtype=float)
    if s.ndim != 2 or s.shape[0] < 1 or s.shape[1] < 1:
        raise ValueError("scores must be a runs x tasks matrix")
    runs, tasks = s.shape
    rng = np.random.default_rng(seed)
    values = np.empty(reps)
    cols = np.arange(tasks)
    for k in range(reps):
        idx = rng.integers(0, runs, size=(runs, tasks))
        values[k] = statistic(s[idx, cols])
    low, high = np.percentile(values, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return float(low), float(high)


def summarise(scores, reps=2000, seed=0):
    """Mean and IQM with their 95% stratified-bootstrap intervals."""
    s = np.asarray(scores, dtype=float)
    out = {"runs": int(s.shape[0]), "tasks": int(s.shape[1]),
           "mean": mean(s), "iqm": iqm(s)}
    out["mean_ci"] = stratified_bootstrap_ci(s, mean, reps, seed=seed)
    out["iqm_ci"] = stratified_bootstrap_ci(s, iqm, reps, seed=seed)
    return out


def scores_from_adapt(row, num_tasks=4):
    """One run's row of the matrix from an `mlinctl adapt --json` method
    entry: per task (lifetime r has task r % num_tasks), the mean over every
    seed's lifetimes of that task; distance and violations separately."""
    dist = [[] for _ in range(num_tasks)]
    viol = [[] for _ in range(num_tasks)]
    for seed in row["per_seed"]:
        for r, (d, v) in enumerate(zip(seed["distance"], seed["violations"])):
            dist[r % num_tasks].append(d)
            viol[r % num_tasks].append(v)
    return [float(np.mean(x)) for x in dist], [float(np.mean(x)) for x in viol]
