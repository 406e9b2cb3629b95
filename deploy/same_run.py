#!/usr/bin/python3
"""Whether a run's metrics.jsonl equals a reference run's, but for the
fields that depend on the machine and the fleet (seconds, workers, retries,
verifications, mismatches): the check of deploy/smoke_test.sh and
deploy/swarm_test.sh.

  deploy/same_run.py REFERENCE.jsonl RUN.jsonl GENERATIONS NAME

Exits 1, naming the first generation that differs, if they differ.
"""
import json
import sys

DROP = {"seconds", "workers", "retries", "verifications", "mismatches"}


def load(path):
    with open(path) as f:
        return [{k: v for k, v in json.loads(line).items() if k not in DROP} for line in f]


def main():
    ref, got, generations, name = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    a, b = load(ref), load(got)
    if not len(a) == len(b) == generations:
        sys.exit("%s: %d and %d generations, %d expected" % (name, len(a), len(b), generations))
    for g, (x, y) in enumerate(zip(a, b)):
        if x != y:
            sys.exit("%s: generation %d: %s vs %s" % (name, g, x, y))
    print("%s: metrics identical to the run alone (%d generations)" % (name, len(a)))


if __name__ == "__main__":
    main()
