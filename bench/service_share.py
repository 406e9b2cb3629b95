#!/usr/bin/env python3
"""How a coordinator that hosts many runs (mlin_coordinator --serve) shares
one fleet: the real coordinator against simulated workers (bench/stub_workers,
another process), on 127.0.0.1 only.

  bench/service_share.py [--build_dir=build] [--workers=64] [--capacity=16]
      [--delay_ms=200] [--generations=20] [--out=FILE.json]

Two measurements, each on a fresh service and runs root:

  together   two runs of population 480 on workers x capacity slots (1,024 by
             default) submitted at once, against the same two one after the
             other: `share` = (one after the other / 2) / together, the time
             of one run over the time the pair took (1.0: together they
             take the time of one), from submission to both runs' end; and
             `steady_share`, the same over the generations after the first
             (metrics.jsonl "seconds": the first generation of runs that
             start together is dealt while their workers' probes come in,
             each run's slots first packed on the few workers up).
  fairness   two runs of population 3,072 (three times the slots: whole
             rounds of both shares, 4 of 768 slots and 12 of 256) with
             weights 1 and 3 at once: the genomes each evaluated (RunStatus
             evaluations_done) over the window from both runs' first
             completed generation to the first run's end, and the first's
             share of them against the ideal 0.25; and the share of the
             slots the broker granted it (ListRuns), sampled over the same
             window. A population that is not whole rounds of a share
             leaves part of its last round idle every generation (the run
             holds its claim through it), which the evaluated share shows
             and the granted share does not.

The coordinator runs on CPU 0 and the stub on CPU 1 (taskset). Every wait is
bounded by --timeout_s. The stub's answers are not lifetimes
(--verify_fraction=0, --testonly_unchecked_champion).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.dont_write_bytecode = True
sys.path.insert(0, os.path.join(SRC, "python"))
sys.path.insert(0, os.path.join(SRC, "bench"))
import mlin  # noqa: E402
from coordinator_scale import cpu_model  # noqa: E402

CONFIG = """name: "%(name)s"
seed: %(seed)d
lifetime { exploration_steps: 200 }
evolution {
  population: %(population)d
  parent_fraction: 0.1
  generations: %(generations)d
  tasks_per_genome: 2
}
"""


def wait_for(pred, what, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise TimeoutError("timed out waiting for " + what)


def read_port(path, proc, timeout):
    def ready():
        if proc.poll() is not None:
            raise RuntimeError("%s exited with %s" % (proc.args, proc.returncode))
        if os.path.exists(path):
            t = open(path).read().strip()
            return t or None
        return None
    return wait_for(ready, path, timeout)


class Service:
    """A --serve coordinator over the stub's workers, on CPU 0."""

    def __init__(self, args, tmp, workers, name):
        self.root = os.path.join(tmp, name)
        pf = os.path.join(tmp, name + ".port")
        self.log = open(os.path.join(tmp, name + ".log"), "w")
        self.proc = subprocess.Popen(
            ["taskset", "-c", "0", os.path.join(args.build_dir, "coordinator", "mlin_coordinator"),
             "--serve", "--runs_root=" + self.root, "--workers=" + workers,
             "--listen=127.0.0.1:0", "--port_file=" + pf, "--http_listen=",
             "--verify_fraction=0", "--testonly_unchecked_champion",
             "--min_deadline_s=120", "--startup_resolve_s=60"],
            stdout=subprocess.DEVNULL, stderr=self.log)
        self.client = mlin.Client("127.0.0.1:" + read_port(pf, self.proc, args.timeout_s),
                                  timeout=60)

    def submit(self, name, population, generations, weight=0.0, seed=1):
        text = CONFIG % {"name": name, "seed": seed, "population": population,
                         "generations": generations}
        return self.client.submit(text, name=name, weight=weight)

    def ended(self, names):
        states = {r.name: r.state for r in self.client.runs()}
        return all(states.get(n) in mlin.client.DONE for n in names)

    def wait(self, names, timeout):
        wait_for(lambda: self.ended(names), "runs " + ",".join(names), timeout)
        for r in self.client.runs():
            if r.name in names and r.state != mlin.client.service_pb2.RUN_STATE_FINISHED:
                raise RuntimeError("run %s: %s" % (r.name, r.message))

    def stop(self):
        self.client.close()
        self.proc.kill()
        self.proc.wait(timeout=30)
        self.log.close()


def together(args, tmp, workers):
    pop, gens = 480, args.generations
    s = Service(args, tmp, workers, "together")
    try:
        t0 = time.monotonic()
        s.submit("a", pop, gens, seed=1)
        s.submit("b", pop, gens, seed=2)
        s.wait(["a", "b"], args.timeout_s)
        t_together = time.monotonic() - t0
        t0 = time.monotonic()
        s.submit("c", pop, gens, seed=1)
        s.wait(["c"], args.timeout_s)
        s.submit("d", pop, gens, seed=2)
        s.wait(["d"], args.timeout_s)
        t_sequential = time.monotonic() - t0
        def gen_seconds(names):
            total = 0.0
            for n in names:
                with open(os.path.join(s.root, n, "metrics.jsonl")) as f:
                    total += sum(json.loads(l)["seconds"] for l in f.read().splitlines()[1:])
            return total
        # Together: the two runs' generations overlap, so the pair's steady
        # time is one run's (their mean); one after the other, the sum.
        steady_together = gen_seconds(["a", "b"]) / 2
        steady_sequential = gen_seconds(["c", "d"])
    finally:
        s.stop()
    slots = args.workers * args.capacity
    return {"measure": "together", "population": pop, "generations": gens, "slots": slots,
            "together_s": t_together, "one_after_the_other_s": t_sequential,
            "ideal_one_s": gens * args.delay_ms / 1000.0,
            "share": (t_sequential / 2) / t_together,
            "steady_share": (steady_sequential / 2) / steady_together}


def fairness(args, tmp, workers):
    pop, gens = 3072, 2 * args.generations
    s = Service(args, tmp, workers, "fairness")
    try:
        s.submit("w1", pop, gens, weight=1, seed=1)
        s.submit("w3", pop, gens, weight=3, seed=2)
        samples = []
        deadline = time.monotonic() + args.timeout_s
        while time.monotonic() < deadline:
            a = s.client.status(run="w1")
            b = s.client.status(run="w3")
            granted = {r.name: r.slots for r in s.client.runs()}
            samples.append((time.monotonic(), a.evaluations_done, b.evaluations_done,
                            a.state, b.state, a.generation, b.generation,
                            granted.get("w1", 0), granted.get("w3", 0)))
            if a.state in mlin.client.DONE or b.state in mlin.client.DONE:
                break
            time.sleep(0.1)
        s.wait(["w1", "w3"], args.timeout_s)
    finally:
        s.stop()
    # The window: from both runs' first completed generation to the last
    # sample before either ended.
    both = [x for x in samples if x[5] >= 1 and x[6] >= 1 and
            x[3] not in mlin.client.DONE and x[4] not in mlin.client.DONE]
    if len(both) < 2:
        raise RuntimeError("no window in which both runs evaluated")
    if os.environ.get("MLIN_SHARE_SAMPLES"):
        for x in both:
            print("%.2f %d %d" % (x[0] - both[0][0], x[1], x[2]), file=sys.stderr)
    first, last = both[0], both[-1]
    d1, d3 = last[1] - first[1], last[2] - first[2]
    return {"measure": "fairness", "population": pop, "weights": [1, 3],
            "slots": args.workers * args.capacity, "window_s": last[0] - first[0],
            "evaluated": [d1, d3], "share_of_weight_1": d1 / float(d1 + d3),
            "ideal_share": 0.25,
            "granted_share_of_weight_1": sum(x[7] for x in both) /
            float(max(1, sum(x[7] + x[8] for x in both)))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build_dir", default="build")
    ap.add_argument("--workers", type=int, default=64)
    ap.add_argument("--capacity", type=int, default=16)
    ap.add_argument("--delay_ms", type=float, default=200)
    ap.add_argument("--generations", type=int, default=20)
    ap.add_argument("--timeout_s", type=float, default=600)
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="mlin_service_share_")
    pf = os.path.join(tmp, "stub.ports")
    stub = subprocess.Popen(
        ["taskset", "-c", "1", os.path.join(args.build_dir, "bench", "stub_workers"),
         "--workers=%d" % args.workers, "--capacity=%d" % args.capacity,
         "--delay_ms=%g" % args.delay_ms, "--port_file=" + pf],
        stdout=subprocess.DEVNULL, stderr=open(os.path.join(tmp, "stub.log"), "w"))
    try:
        wait_for(lambda: os.path.exists(pf) and
                 len(open(pf).read().split()) == args.workers, "the stub's ports",
                 args.timeout_s)
        workers = ",".join("127.0.0.1:" + p for p in open(pf).read().split())
        rows = [together(args, tmp, workers), fairness(args, tmp, workers)]
    finally:
        stub.kill()
        stub.wait(timeout=30)
    out = {"cpu": cpu_model(), "workers": args.workers, "capacity": args.capacity,
           "delay_ms": args.delay_ms, "rows": rows}
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    if not os.environ.get("MLIN_KEEP_TMP"):
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
