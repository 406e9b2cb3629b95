"""The run dir across coordinator lives: killed (SIGKILL, or its crash
hook at ten named moments) and resumed to the local-threads run; a finished
run needs --resume and stays as it was; a resume with another config is
refused by field (but for more generations, which extend the run); one run
dir, one coordinator.

  tests/integration/resume_test.py --build_dir=build [unittest args]
"""
import os
import signal
import subprocess

import cluster
from cluster import CRASH_EXIT, TIMEOUT, ClusterTest, binary, generations_done, metrics, \
    read_port, record_case, wait_for


class ResumeTest(ClusterTest):
    def test_coordinator_killed_and_resumed(self):
        run_dir = os.path.join(self.tmp, "run_resume")
        p, _ = self.cluster.coordinator(self.config("slow"), run_dir)
        wait_for(lambda: generations_done(run_dir) >= 3, "generation 2's metrics")
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=TIMEOUT)
        self.assertLess(generations_done(run_dir), 8, "run ended before the kill")
        # A run dir restored from its checkpoint and metrics alone: the
        # resume writes the checkpoint's config back.
        os.remove(os.path.join(run_dir, "config.textproto"))
        p2, _ = self.cluster.coordinator(self.config("slow"), run_dir,
                                         extra=["--resume"])
        self.assertEqual(p2.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        self.assertIn("resuming after generation", self.coordinator_log())
        self.assert_same_run("slow", run_dir)
        with open(os.path.join(run_dir, "config.textproto")) as f:
            self.assertIn("generations: 8", f.read())

    def test_point_goal_killed_and_resumed_on_workers(self):
        # A PointGoal run on two workers, killed after generation 2 and
        # resumed from its checkpoint (lineages of the 42,109-parameter
        # layout): the same metrics and champion as local threads.
        ports = [self.cluster.worker()[1] for _ in range(2)]
        run_dir = os.path.join(self.tmp, "run_resume_pg")
        p, _ = self.cluster.coordinator(self.config("slow_point_goal"), run_dir, ports)
        wait_for(lambda: generations_done(run_dir) >= 3, "generation 2's metrics")
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=TIMEOUT)
        self.assertLess(generations_done(run_dir), 8, "run ended before the kill")
        p2, _ = self.cluster.coordinator(self.config("slow_point_goal"), run_dir, ports,
                                         extra=["--resume"], name="coordinator_resumed")
        self.assertEqual(p2.wait(timeout=TIMEOUT), 0, self.coordinator_log("coordinator_resumed"))
        self.assertIn("resuming after generation", self.coordinator_log("coordinator_resumed"))
        self.assert_same_run("slow_point_goal", run_dir)

    def test_coordinator_killed_at_ten_moments(self):
        # The coordinator's own crash hook stops it at ten named moments of
        # the tiny run (8 genomes x generations 0..4), each followed by
        # --resume: no sleeps, no racing. Every kind of moment: a
        # generation's start (0 evaluations in), mid-generation, all
        # evaluations in, right after the metrics line, between the
        # checkpoint's two renames, after the checkpoint; generation 0 and
        # the last among them.
        moments = [(0, "0"), (0, "3"), (0, "metrics"), (0, "checkpointed"),
                   (1, "8"), (2, "between_renames"), (3, "0"), (3, "metrics"),
                   (4, "between_renames"), (4, "checkpointed")]
        run_dir = os.path.join(self.tmp, "run_ten_crashes")
        for i, (g, moment) in enumerate(moments):
            extra = ["--testonly_crash_at=%d:%s" % (g, moment)]
            if i > 0:
                extra.append("--resume")
            name = "coordinator%d" % i
            p, _ = self.cluster.coordinator(self.config("tiny"), run_dir, extra=extra,
                                            name=name)
            what = "crash %d at %d:%s" % (i, g, moment)
            self.assertEqual(p.wait(timeout=TIMEOUT), CRASH_EXIT,
                             what + "\n" + self.coordinator_log(name))
            # The metrics lines of generations before g (earlier ones a
            # resume truncated and rewrote), plus g's own once it is in.
            want = g if moment.isdigit() else g + 1
            self.assertEqual(generations_done(run_dir), want, what)
            self.assertEqual([m["generation"] for m in metrics(run_dir)], list(range(want)),
                             what)
            if moment == "between_renames" and g > 0:
                self.assertFalse(os.path.exists(os.path.join(run_dir, "checkpoint.pb")), what)
                self.assertTrue(os.path.exists(os.path.join(run_dir, "checkpoint.prev.pb")),
                                what)
        p, _ = self.cluster.coordinator(self.config("tiny"), run_dir, extra=["--resume"],
                                        name="coordinator_final")
        self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log("coordinator_final"))
        self.assert_same_run("tiny", run_dir)

    def test_existing_run_needs_resume(self):
        run_dir = self.run_to_end("tiny")
        r = subprocess.run([binary("mlin_coordinator"), "--config=" + self.config("tiny"),
                            "--run_dir=" + run_dir, "--listen=127.0.0.1:0"],
                           capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("--resume", r.stderr)
        before = metrics(run_dir)
        r = subprocess.run([binary("mlin_coordinator"), "--config=" + self.config("tiny"),
                            "--run_dir=" + run_dir, "--listen=127.0.0.1:0", "--resume",
                            "--linger_s=0"], capture_output=True, text=True, timeout=TIMEOUT)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(metrics(run_dir), before)  # a finished run stays as it was

    def test_resume_with_different_config(self):
        run_dir = self.run_to_end("tiny")
        before = metrics(run_dir)
        for case, old, new, field in (
                ("population", "population: 8", "population: 16", "evolution.population"),
                ("seed", "seed: 7", "seed: 8", "seed"),
                ("steps", "exploration_steps: 200", "exploration_steps: 100",
                 "lifetime.exploration_steps")):
            with self.subTest(field=field):
                cfg = self.tiny_variant("tiny_" + case, old, new)
                self.start_fails(["--config=" + cfg, "--run_dir=" + run_dir, "--resume",
                                  "--listen=127.0.0.1:0", "--linger_s=0"],
                                 needles=[field], where="mlin_coordinator --resume",
                                 case="--config differs from the checkpoint's in " + field)
                self.assertEqual(metrics(run_dir), before)
        # Only evolution.generations differs: the run is extended, exactly as
        # if it had been started with the new count.
        longer = self.tiny_variant("tiny7", "generations: 5", "generations: 7")
        p, _ = self.cluster.coordinator(longer, run_dir, extra=["--resume"], name="extend")
        self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log("extend"))
        self.assertEqual(metrics(run_dir)[:5], before)
        self.assert_same_run("tiny7", run_dir)

    def test_two_coordinators_one_run_dir(self):
        run_dir = os.path.join(self.tmp, "run_locked")
        # It holds the run dir until ended here, however long the refusals
        # below take to start.
        first, pf = self.cluster.coordinator(self.config("tiny"), run_dir,
                                             extra=["--linger_s=3600"], name="first")
        cport = read_port(pf, first)  # serving: it holds the run dir
        for extra in ([], ["--resume"]):
            with self.subTest(extra=extra):
                r = subprocess.run(
                    [binary("mlin_coordinator"), "--config=" + self.config("tiny"),
                     "--run_dir=" + run_dir, "--listen=127.0.0.1:0", "--linger_s=0",
                     "--threads=2"] + extra,
                    capture_output=True, text=True, timeout=TIMEOUT)
                self.assertEqual(r.returncode, 1, r.stderr)
                self.assertIn("is in use by", r.stderr)
                self.assertIn("pid %d" % first.pid, r.stderr)
                if not extra:
                    record_case("mlin_coordinator startup",
                                "a second coordinator on a run dir in use", r.returncode,
                                r.stderr, "is in use by", self.tmp)
        # Undisturbed by them: its run finishes.
        self.wait_finished(cport)
        self.terminate_lingering(first)
        self.assertEqual([m["generation"] for m in metrics(run_dir)], [0, 1, 2, 3, 4])
        self.assert_same_run("tiny", run_dir)


if __name__ == "__main__":
    cluster.main()
