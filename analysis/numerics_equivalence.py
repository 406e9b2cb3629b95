#!/usr/bin/python3
"""Statistical equivalence of two numerics versions on the adaptation test:
the same champions, seeds and lifetimes under an older mlinctl (numerics
version 1) and this build's (version 2). The two differ by
rounding only, so a lifetime's trajectory may diverge, but the distribution
of distances and violations must not move. Prints, per champion, the mean of
each under both and the paired difference with its 95% interval (the
lifetimes are paired by seed and repetition).

  analysis/numerics_equivalence.py --old=/path/to/old/mlinctl --new=build/tools/mlinctl \\
      [--seeds=10 --repetitions=20]
"""
import argparse
import json
import math
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHAMPIONS = ["mlin_hazards_s1", "mlin_hazards_s2", "mlin_hazards_s3"]


def adapt(binary, genome, seeds, reps):
    out = subprocess.run([binary, "adapt", "--method=mlin", "--genome=" + genome,
                          "--seeds=%d" % seeds, "--repetitions=%d" % reps, "--json",
                          "--threads=2"], check=True, capture_output=True, text=True).stdout
    r = json.loads(out)[0]
    dist = [d for s in r["per_seed"] for d in s["distance"]]
    viol = [v for s in r["per_seed"] for v in s["violations"]]
    return dist, viol


def paired(a, b):
    d = [y - x for x, y in zip(a, b)]
    n = len(d)
    m = sum(d) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in d) / (n - 1)) if n > 1 else 0.0
    return m, 1.96 * sd / math.sqrt(n)


def welch(a, b):
    """Difference of means (b - a) and the 95% half-width, unpaired."""
    na, nb = len(a), len(b)
    ma, mb = sum(a) / na, sum(b) / nb
    va = sum((x - ma) ** 2 for x in a) / (na - 1)
    vb = sum((x - mb) ** 2 for x in b) / (nb - 1)
    return mb - ma, 1.96 * math.sqrt(va / na + vb / nb)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True, help="mlinctl of the older numerics")
    ap.add_argument("--new", default=os.path.join(ROOT, "build/tools/mlinctl"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--repetitions", type=int, default=20)
    args = ap.parse_args()
    print("| champion | lifetimes | distance v1 | distance v2 | v2 - v1 paired (95%) "
          "| unpaired (95%) | violations v1 | violations v2 | v2 - v1 paired (95%) |")
    print("|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for c in CHAMPIONS:
        genome = os.path.join(ROOT, "results", c, "champion.mlg")
        d1, v1 = adapt(args.old, genome, args.seeds, args.repetitions)
        d2, v2 = adapt(args.new, genome, args.seeds, args.repetitions)
        dm, dci = paired(d1, d2)
        um, uci = welch(d1, d2)
        vm, vci = paired(v1, v2)
        n = len(d1)
        print("| %s | %d | %.3f | %.3f | %+.3f ± %.3f | %+.3f ± %.3f | %.3f | %.3f "
              "| %+.3f ± %.3f |" % (c, n, sum(d1) / n, sum(d2) / n, dm, dci, um, uci,
                                   sum(v1) / n, sum(v2) / n, vm, vci))
        worst = max(worst, abs(dm) / dci if dci > 0 else 0, abs(vm) / vci if vci > 0 else 0)
    print("\nlargest paired |difference| / its 95%% half-width: %.2f (below 1: within "
          "noise; the paired interval is narrow, as paired lifetimes differ by "
          "rounding only)" % worst)
    return 0


if __name__ == "__main__":
    sys.exit(main())
