#!/usr/bin/python3
"""Golden replay (numerics version 2): the short runs under tests/golden/,
replayed by this build's coordinator, give the committed metrics lines
exactly, every field but wall time, throughput, worker counts and retries
(SPEC §3 "Numerics", §4). Since version 2 this holds on every machine, CPU
and kernel path, so the test never skips: a difference means the numerics
changed. tiny_all_paths is replayed under each path this CPU has
(MLIN_KERNELS=avx512, avx2, portable).

  tests/golden_runs_test.py --build_dir=build          # check
  tests/golden_runs_test.py --build_dir=build --repin  # after a deliberate
      numerics change (bump kNumericsVersion in common/evolution/numerics.h too)

The runs under results/ were made with numerics version 1
(results/NUMERICS) and are kept as the record of the reproduction; they no
longer replay bit for bit.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.dont_write_bytecode = True
sys.path.insert(0, os.path.join(ROOT, "python"))
from mlin.run import deterministic  # noqa: E402  (the fields a replay must equal)

GOLDEN = os.path.join(ROOT, "tests/golden")
ALL_PATHS_CASE = "tiny_all_paths"


def paths(build):
    """The kernel paths this CPU runs (mlin_eval fails on a path it lacks)."""
    out = []
    for k in ("avx512", "avx2", "portable"):
        r = subprocess.run([os.path.join(build, "tools/mlin_eval"), "--steps=2", "--tasks=1"],
                           env=dict(os.environ, MLIN_KERNELS=k), capture_output=True)
        if r.returncode == 0:
            out.append(k)
    return out


def replay(build, case, kernels):
    d = os.path.join(GOLDEN, case)
    with tempfile.TemporaryDirectory(prefix="mlin_golden_") as tmp:
        env = dict(os.environ)
        if kernels:
            env["MLIN_KERNELS"] = kernels
        subprocess.run(
            [os.path.join(build, "coordinator/mlin_coordinator"),
             "--config=" + os.path.join(d, "config.textproto"),
             "--run_dir=" + os.path.join(tmp, "run"), "--listen=127.0.0.1:0",
             "--linger_s=0", "--threads=2"],
            check=True, capture_output=True, timeout=300, env=env)
        return [json.loads(l) for l in open(os.path.join(tmp, "run/metrics.jsonl"))]


def strip(line):
    return deterministic(line)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", required=True)
    ap.add_argument("--repin", action="store_true",
                    help="rewrite tests/golden/*/metrics.jsonl from this build")
    args = ap.parse_args()
    build = os.path.abspath(args.build_dir)
    cases = sorted(c for c in os.listdir(GOLDEN)
                   if os.path.exists(os.path.join(GOLDEN, c, "config.textproto")))
    if args.repin:
        for case in cases:
            got = replay(build, case, None)
            with open(os.path.join(GOLDEN, case, "metrics.jsonl"), "w") as f:
                for line in got:
                    f.write(json.dumps(strip(line), sort_keys=True) + "\n")
            print("pinned %s: %d generations" % (case, len(got)))
        return 0
    failures = 0
    available = paths(build)
    for case in cases:
        want = [json.loads(l) for l in open(os.path.join(GOLDEN, case, "metrics.jsonl"))]
        for kernels in (available if case == ALL_PATHS_CASE else [None]):
            got = replay(build, case, kernels)
            label = "%s (%s)" % (case, kernels or "auto")
            bad = len(got) != len(want)
            for g, (a, b) in enumerate(zip(got, want)):
                a, b = strip(a), strip(b)
                if a != b:
                    bad = True
                    diff = {k: (a.get(k), b.get(k)) for k in set(a) | set(b)
                            if a.get(k) != b.get(k)}
                    print("FAIL %s generation %d: (replayed, pinned) %s" % (label, g, diff))
            if len(got) != len(want):
                print("FAIL %s: %d metrics lines, pinned %d" % (label, len(got), len(want)))
            if bad:
                failures += 1
            else:
                print("ok   %s: %d generation(s) bit-identical" % (label, len(got)))
    if failures:
        print("The numerics changed. If on purpose: bump kNumericsVersion and pin the "
              "fingerprint in common/evolution/numerics.h, then --repin (SPEC §3).")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
