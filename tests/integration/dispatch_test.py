"""Dispatch to remote workers: whichever workers compute (one, two, three;
streams or unary calls; warm, cold or evicting lineage caches; calls sized
to the workers' shares; other kernel paths; another environment), the run
is the local-threads run bit for bit, and a worker that cannot compute it
(another numerics fingerprint, no such environment) is refused.

  tests/integration/dispatch_test.py --build_dir=build [unittest args]
"""
import os
import re
import struct
import subprocess
import sys

import cluster
from cluster import ClusterTest, binary, raw_metrics


class DispatchTest(ClusterTest):
    def test_two_workers_finish_tiny_config(self):
        ports = [self.cluster.worker()[1] for _ in range(2)]
        run_dir = self.run_to_end("tiny", ports)
        self.assert_same_run("tiny", run_dir)

    def test_one_worker_matches_local_threads(self):
        port = self.cluster.worker(threads=2)[1]
        self.assert_same_run("tiny", self.run_to_end("tiny", [port]))

    def test_three_workers_match_local_threads(self):
        ports = [self.cluster.worker()[1] for _ in range(3)]
        self.assert_same_run("tiny", self.run_to_end("tiny", ports))

    def test_streams_and_unary_calls_match(self):
        # Batches over one EvaluateStream per worker (the default) and over
        # one Evaluate call each (--worker_streams=false, as with an older
        # worker) give the run of local threads, bit for bit; the log says
        # which was used.
        ports = [self.cluster.worker()[1] for _ in range(2)]
        streamed = self.run_to_end("tiny", ports, log="streamed")
        self.assert_same_run("tiny", streamed)
        self.assertRegex(self.coordinator_log("streamed"), r"on streams: [1-9]")
        unary = self.run_to_end("tiny", ports, ["--worker_streams=false"], log="unary")
        self.assert_same_run("tiny", unary)
        self.assertRegex(self.coordinator_log("unary"), r"on streams: 0\b")

    def test_point_goal_two_workers_match_local_threads(self):
        # Environments as plug-ins: the tiny run on PointGoal (its own genome
        # layout, lifetimes and result checks) gives the same metrics and
        # champion on two workers (lineage jobs) as on local threads.
        self.tiny_variant("tiny_pg", "lifetime { exploration_steps: 200 }",
                          "lifetime { exploration_steps: 200 env { point_goal { } } }")
        ports = [self.cluster.worker()[1] for _ in range(2)]
        run_dir = self.run_to_end("tiny_pg", ports)
        self.assert_same_run("tiny_pg", run_dir)
        with open(os.path.join(run_dir, "champion.mlg"), "rb") as f:
            head = f.read(12)
        # Layout version 2, 42,109 parameters (SPEC §6).
        self.assertEqual(struct.unpack("<4sII", head), (b"MLG1", 2, 42109))

    def test_point_goal_refuses_a_worker_without_it(self):
        # A worker that lists no point_goal (an older build, as the fake's
        # noenv mode answers GetInfo) is refused for a PointGoal run and
        # still serves the navigation task.
        self.tiny_variant("tiny_pg", "lifetime { exploration_steps: 200 }",
                          "lifetime { exploration_steps: 200 env { point_goal { } } }")
        _, good = self.cluster.worker()
        _, old = self.cluster.fake(good, "noenv")
        run_dir = self.run_to_end("tiny_pg", [good, old])
        self.assertIn("has no environment point_goal", self.coordinator_log())
        self.assert_same_run("tiny_pg", run_dir)
        nav = self.run_to_end("tiny", [old], log="coordinator_nav")
        self.assertNotIn("refused", self.coordinator_log("coordinator_nav"))
        self.assert_same_run("tiny", nav)

    def replays_per_job(self, log):
        """Mutations replayed per lineage job in each generation's log line."""
        return [int(m.group(2)) / int(m.group(1)) for m in re.finditer(
            r"lineage jobs: (\d+), mutations replayed (\d+)", log)]

    def based_per_generation(self, log):
        """(jobs sent from a genome the worker holds, of them answered
        base_missing) in each generation's log line."""
        return [(int(m.group(1)), int(m.group(2))) for m in re.finditer(
            r"sent from a genome the worker holds (\d+) \(its base missing "
            r"(\d+)\)", log)]

    def test_lineage_caches_warm_cold_and_evicting(self):
        # Warm: one worker with the default cache holds every parent, so
        # after the first generation a job replays at most its own mutation
        # (one worker: which worker built a parent is not up to timing). No
        # cache: every job replays its whole lineage. A 1 MiB cache (7
        # genomes) on two workers evicts all the time. The run is the same in
        # every case. Where the worker holds a job's parent the job goes as
        # one step from it (protocol 4): never to a worker without a cache,
        # and never missing on one whose cache holds every parent; a miss
        # (evicted) goes again whole.
        for case, cache_mb, n in (("warm", None, 1), ("cold", "0", 2),
                                  ("evicting", "1", 2)):
            with self.subTest(case=case):
                extra = [] if cache_mb is None else ["--lineage_cache_mb=" + cache_mb]
                ports = [self.cluster.worker(threads=2 if n == 1 else 1,
                                             extra=extra)[1] for _ in range(n)]
                log = "coordinator_" + case
                run_dir = self.run_to_end("slow", ports, log=log)
                self.assert_same_run("slow", run_dir)
                per_job = self.replays_per_job(self.coordinator_log(log))
                print("mutations replayed per job, %s: %s" % (
                    case, " ".join("%.2f" % x for x in per_job)), file=sys.stderr)
                self.assertEqual(len(per_job), 8, per_job)
                if case == "warm":
                    self.assertLessEqual(max(per_job[1:]), 1.0, per_job)
                if case == "cold":
                    # Generation g's children have lineages of up to g steps.
                    self.assertGreater(per_job[-1], 3.0, per_job)
                based = self.based_per_generation(self.coordinator_log(log))
                print("sent from a held genome (base missing), %s: %s" % (
                    case, " ".join("%d (%d)" % b for b in based)), file=sys.stderr)
                self.assertEqual(len(based), 8, based)
                if case == "warm":
                    self.assertGreater(min(b for b, _ in based[1:]), 0, based)
                    self.assertEqual(sum(m for _, m in based), 0, based)
                if case == "cold":
                    self.assertEqual(sum(b for b, _ in based), 0, based)
                if case == "evicting":
                    self.assertGreater(sum(b for b, _ in based), 0, based)

    def test_calls_carry_more_than_capacity_while_shares_are_large(self):
        # Population 48 on one 1-thread worker: its share starts at 48, so a
        # call carries a quarter of what is left (12, 9, ...) rather than
        # one genome; --max_jobs_per_call=0 keeps calls at the capacity. The
        # run is the same either way.
        self.tiny_variant("tiny48", "population: 8", "population: 48")
        calls = {}
        for case, extra in (("batched", []), ("capacity", ["--max_jobs_per_call=0"])):
            with self.subTest(case=case):
                port = self.cluster.worker(threads=1)[1]
                log = "coordinator_" + case
                run_dir = self.run_to_end("tiny48", [port], extra=extra, log=log)
                self.assert_same_run("tiny48", run_dir)
                per_gen = [int(m.group(1)) for m in re.finditer(
                    r"dispatch latency over (\d+) calls", self.coordinator_log(log))]
                self.assertEqual(len(per_gen), 5, per_gen)
                calls[case] = per_gen
        print("calls per generation: %s" % calls, file=sys.stderr)
        self.assertEqual(calls["capacity"], [48] * 5)
        # 5-10 calls a generation when quiet since timed calls carry half
        # of a large share (12-15 with a quarter). On one 1-slot worker the
        # split follows when answers come back: under two cores of load it
        # took 14-18 with quarters by time and 14-15 with sizing by count
        # (the simulated fleets of call_sizing_test compare the two
        # exactly). Two loaded cores give 14-18 calls a generation; 20 is
        # what capacity-sized calls (48 at most) never come near.
        self.assertLessEqual(max(calls["batched"]), 20, calls)

    def test_mismatched_worker_is_refused(self):
        _, good = self.cluster.worker()
        _, bad = self.cluster.worker(extra=["--testonly_numerics_hash=12345"])
        run_dir = self.run_to_end("tiny", [good, bad])
        self.assertIn("numerics fingerprint differs", self.coordinator_log())
        self.assert_same_run("tiny", run_dir)

    def test_workers_on_other_kernel_paths_match(self):
        # Numerics version 2: a worker forced onto the AVX2 path (and, where
        # the CPU has it, one on AVX-512) serves a coordinator on the best
        # path; every genome is replicated between them (--verify_fraction=1)
        # and the run is bit-identical to local threads.
        paths = subprocess.run([binary("mlin_eval"), "--steps=2", "--tasks=1"],
                               env=dict(os.environ, MLIN_KERNELS="avx2"),
                               capture_output=True)
        if paths.returncode != 0:
            self.skipTest("this CPU has no AVX2 + FMA path")
        _, a = self.cluster.worker(threads=2, kernels="avx2")
        _, b = self.cluster.worker(threads=2)
        run_dir = self.run_to_end("tiny", [a, b], extra=["--verify_fraction=1"])
        last = raw_metrics(run_dir)[-1]
        self.assertGreaterEqual(last["verifications"], 8 * 4)
        self.assertEqual(last["mismatches"], 0)
        self.assertIn("kernels avx2", self.cluster.read_log("worker1"))
        self.assertIn("numerics v2", self.coordinator_log())
        self.assert_same_run("tiny", run_dir)

    def test_no_false_no_worker_warning(self):
        ports = [self.cluster.worker()[1] for _ in range(2)]
        run_dir = self.run_to_end("tiny", ports)
        self.assertNotIn("no worker is alive", self.cluster.read_log("coordinator"))
        self.assert_same_run("tiny", run_dir)


if __name__ == "__main__":
    cluster.main()
