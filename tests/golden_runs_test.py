#!/usr/bin/python3
"""The committed runs (docs/runs/) are reproducible: the first generations of
some of them, replayed by this build's coordinator, give the committed
metrics lines exactly, every field but wall time, throughput, worker counts
and retries (SPEC §4). Runs only when this build's numerics fingerprint is
the one in docs/runs/NUMERICS (another ISA or compiler gives different, equally
valid bits); exits 77 (ctest: skipped) otherwise.

  tests/golden_runs_test.py --build_dir=build
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VOLATILE = ("seconds", "workers", "retries", "verifications", "mismatches")
# (committed run, generations to replay): one MLIN and one no-instinct run
# with hazards under `described`, a no-hazard run, and the `as_run` pilot
# (orthogonal init, the authors' learning-rate rule).
CASES = [("mlin_hazards_s1", 2), ("noinst_hazards_s2", 1), ("mlin_nohazards_s1", 1),
         ("pilots/pilot_mlin_hazards_asrun_s1", 1)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", required=True)
    args = ap.parse_args()
    build = os.path.abspath(args.build_dir)
    recorded = [l.strip() for l in open(os.path.join(ROOT, "docs/runs/NUMERICS"))
                if l.strip() and not l.startswith("#")][0]
    mine = subprocess.run([os.path.join(build, "tools/mlin_eval"), "--numerics"],
                          check=True, capture_output=True, text=True).stdout.strip()
    if mine != recorded:
        print("SKIP: this build's numerics fingerprint %s is not the committed runs' %s"
              % (mine, recorded))
        return 77
    failures = 0
    for run, gens in CASES:
        d = os.path.join(ROOT, "docs/runs", run)
        cfg = open(os.path.join(d, "config.textproto")).read()
        cfg, n = re.subn(r"generations: \d+", "generations: %d" % gens, cfg)
        assert n == 1, run
        with tempfile.TemporaryDirectory(prefix="mlin_golden_") as tmp:
            path = os.path.join(tmp, "config.textproto")
            with open(path, "w") as f:
                f.write(cfg)
            subprocess.run(
                [os.path.join(build, "coordinator/mlin_coordinator"), "--config=" + path,
                 "--run_dir=" + os.path.join(tmp, "run"), "--listen=127.0.0.1:0",
                 "--linger_s=0"], check=True, capture_output=True, timeout=240)
            got = [json.loads(l) for l in open(os.path.join(tmp, "run/metrics.jsonl"))]
        want = [json.loads(l) for l in open(os.path.join(d, "metrics.jsonl"))][:gens]
        for g, (a, b) in enumerate(zip(got, want)):
            for k in VOLATILE:
                a.pop(k, None)
                b.pop(k, None)
            if a != b:
                failures += 1
                diff = {k: (a.get(k), b.get(k)) for k in set(a) | set(b) if a.get(k) != b.get(k)}
                print("FAIL %s generation %d: (replayed, committed) %s" % (run, g, diff))
        if len(got) != gens:
            failures += 1
            print("FAIL %s: %d metrics lines, expected %d" % (run, len(got), gens))
        else:
            print("ok   %s: %d generation(s) bit-identical" % (run, gens))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
