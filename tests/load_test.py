#!/usr/bin/python3
"""Load: 32 worker processes and one coordinator on loopback through 20
generations of a small config (tests/data/load.textproto). Checks that no
evaluation is lost or counted twice (the workers' evaluation counts add up to
population x generations, the metrics count exactly that), that the
coordinator's memory stays flat, and that the result equals a local-threads
run. Prints the figures: retries, p50/p99 dispatch latency, peak memory.
Processes come from the integration tests' cluster fixture
(tests/integration/cluster.py).

  tests/load_test.py --build_dir=build [--workers=32]
"""
import argparse
import os
import re
import sys

sys.dont_write_bytecode = True
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "integration"))
import cluster  # noqa: E402
from mlin.testing import proc_status  # noqa: E402

GENERATIONS, POPULATION = 20, 96  # tests/data/load.textproto


def rss_kb(pid):
    try:
        return int(proc_status(pid)["VmRSS"].split()[0])
    except OSError:
        return None
    return None


class Load(cluster.ClusterTest):
    """A ClusterTest driven by hand (one run, figures printed)."""

    def runTest(self):
        pass


def run(n_workers):
    t = Load()
    t.setUp()
    try:
        config = t.config("load")
        want = t.local_reference("load")
        ports = [t.cluster.worker(threads=1)[1] for _ in range(n_workers)]
        run_dir = os.path.join(t.tmp, "run")
        # It lingers until ended here: the workers' counts are read from it
        # once the run has finished, however long that took.
        coord, pf = t.cluster.coordinator(
            config, run_dir, ports, name="coordinator_load",
            # Dispatch accounting: every genome evaluated exactly once, so
            # no spot-check replicas (they are tested in the integration
            # tests).
            extra=["--linger_s=3600", "--verify_fraction=0"])
        cport = cluster.read_port(pf, coord)
        rss = []  # coordinator RSS after each generation (sampled on its line)

        def sampled():
            while len(rss) < cluster.generations_done(run_dir):
                rss.append(rss_kb(coord.pid))
            return len(rss) >= GENERATIONS or coord.poll() is not None
        cluster.wait_for(sampled, "the load run's %d generations" % GENERATIONS)
        t.wait_finished(cport)
        workers = t.ctl(cport, "workers")
        assert workers.returncode == 0, workers.stderr
        hwm = int(proc_status(coord.pid)["VmHWM"].split()[0])
        t.terminate_lingering(coord)
        # -- checks
        got = cluster.metrics(run_dir)
        assert got == want[0], "metrics differ from the local-threads run"
        assert cluster.champion(run_dir) == want[1], "champion differs"
        total = POPULATION * GENERATIONS
        assert got[-1]["evaluations"] == total, got[-1]["evaluations"]
        counts = [int(line.split()[4]) for line in workers.stdout.splitlines()[1:]
                  if line.strip()]
        assert len(counts) == n_workers, workers.stdout
        assert sum(counts) == total, "workers evaluated %d genomes, expected %d" % (
            sum(counts), total)
        used = sum(1 for c in counts if c > 0)
        retries = cluster.raw_metrics(run_dir)[-1]["retries"]
        text = t.coordinator_log("coordinator_load")
        lat = re.findall(r"p50 ([\d.]+) ms, p99 ([\d.]+) ms", text)
        p50 = sorted(float(a) for a, _ in lat)[len(lat) // 2]
        p99 = sorted(float(b) for _, b in lat)[len(lat) // 2]
        early = max(r for r in rss[2:8] if r)
        late = max(r for r in rss[-8:] if r)
        assert late <= early * 1.10 + 4096, "coordinator memory grew: %d kB -> %d kB" % (
            early, late)
        print("load: %d workers (%d used), %d generations x %d genomes = %d evaluations, "
              "each counted once" % (n_workers, used, GENERATIONS, POPULATION, total))
        print("load: retries %d; dispatch latency per generation (median over generations) "
              "p50 %.2f ms, p99 %.2f ms" % (retries, p50, p99))
        print("load: coordinator RSS %d kB after generation 3, %d kB after generation 20 "
              "(peak %d kB)" % (rss[2], rss[-1], max([hwm] + [r for r in rss if r])))
        print("1 passed, 0 failed")
    finally:
        t.tearDown()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    ap.add_argument("--workers", type=int, default=32)
    args = ap.parse_args()
    cluster.set_build_dir(args.build_dir)
    run(args.workers)


if __name__ == "__main__":
    main()
