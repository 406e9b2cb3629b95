"""The command lines: mlinctl against a live, a finished, an absent
coordinator and a worker; --help; a worker's SIGTERM.

  tests/integration/cli_test.py --build_dir=build [unittest args]
"""
import os
import signal
import subprocess

import cluster
from cluster import TIMEOUT, ClusterTest, binary, champion, read_port, wait_for


class CliTest(ClusterTest):
    def test_mlinctl_against_live_coordinator(self):
        run_dir = os.path.join(self.tmp, "run_ctl")
        port = self.cluster.worker()[1]
        # It lingers until ended here: every call below finds it serving,
        # however long the machine takes to get to them.
        p, pf = self.cluster.coordinator(self.config("slow"), run_dir, [port],
                                         extra=["--linger_s=3600"])
        cport = read_port(pf, p)
        st = self.ctl(cport, "status")
        self.assertEqual(st.returncode, 0, st.stderr)
        self.assertIn("slow:", st.stdout)
        # The worker is listed as soon as it is probed, on a stream once its
        # EvaluateStream is open, and timed (s/genome, the column after
        # batches; "-" until then) once its first answer is in: each an
        # event the coordinator reports, so the test waits for the listing
        # that shows all three (a run of 8 generations gives it many
        # answers; its timing stays for the linger).
        row_of = "127.0.0.1:%d " % port

        def timed_row():
            w = self.ctl(cport, "workers")
            self.assertEqual(w.returncode, 0, w.stderr)
            rows = [l for l in w.stdout.splitlines() if l.startswith(row_of)]
            self.assertLessEqual(len(rows), 1, w.stdout)
            fields = rows[0].split() if rows else []
            done = "stream" in fields and fields[fields.index("stream") + 1] != "-"
            return done and (w.stdout, rows[0], fields)
        listing, row, fields = wait_for(timed_row, "the worker timed on its stream",
                                        interval=0.05)
        # A current worker gets its batches on an EvaluateStream.
        self.assertIn(" stream ", row, listing)
        # It has been timed: a positive figure, below the run's wall time.
        spg = float(fields[fields.index("stream") + 1])
        self.assertGreater(spg, 0, listing)
        self.assertLess(spg, TIMEOUT, listing)
        watch = self.ctl(cport, "watch")  # no deadline of its own: to the run's end
        self.assertEqual(watch.returncode, 0, watch.stderr)
        self.assertIn("generation    7", watch.stdout)
        self.assertIn("finished", watch.stdout)
        out = os.path.join(self.tmp, "champ.mlg")
        c = self.ctl(cport, "champion", "--out=" + out)
        self.assertEqual(c.returncode, 0, c.stderr)
        with open(out, "rb") as f:
            self.assertEqual(f.read(), champion(run_dir))
        self.terminate_lingering(p)

    def test_mlinctl_unreachable_coordinator(self):
        r = subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:1",
                            "--timeout_s=1", "status"],
                           capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("cannot reach the coordinator at 127.0.0.1:1", r.stderr)
        self.assertEqual(len(r.stderr.strip().splitlines()), 1, r.stderr)

    def test_mlinctl_status_against_worker(self):
        _, port = self.cluster.worker()
        r = self.ctl(port, "status")
        self.assertEqual(r.returncode, 1, r.stdout + r.stderr)
        line = r.stderr.strip()
        self.assertRegex(line, r"(?i)not (an? )?(mlin )?coordinator")
        self.assertFalse(line.endswith(":"), "empty reason: " + line)
        self.assertEqual(len(line.splitlines()), 1, line)

    def test_watch_finished_lingering_exits(self):
        run_dir = os.path.join(self.tmp, "run_watch")
        # A linger no test outlives: the watch must end while the
        # coordinator is still serving, not when it goes away.
        p, pf = self.cluster.coordinator(self.config("tiny"), run_dir,
                                         extra=["--linger_s=3600"])
        cport = read_port(pf, p)
        self.wait_finished(cport)
        try:
            w = self.ctl(cport, "watch")
        except subprocess.TimeoutExpired:
            self.fail("mlinctl watch of a finished run still waits after %d s" % TIMEOUT)
        self.assertEqual(w.returncode, 0, w.stderr)
        self.assertIn("generation    4", w.stdout)
        self.assertIn("finished", w.stdout.strip().splitlines()[-1])
        # The causal check: the watch ended and the coordinator still lingers.
        self.assertIsNone(p.poll(), "the watch ended only with the coordinator")
        self.terminate_lingering(p)

    def test_worker_sigterm_exits_zero(self):
        p, _ = self.cluster.worker()
        p.send_signal(signal.SIGTERM)
        self.assertEqual(p.wait(timeout=TIMEOUT), 0)

    def test_help_exits_zero(self):
        for name, flag in (("mlin_coordinator", "workers"), ("mlin_worker", "threads")):
            with self.subTest(binary=name):
                r = subprocess.run([binary(name), "--help"], capture_output=True, text=True,
                                   timeout=TIMEOUT)
                self.assertEqual(r.returncode, 0, r.stderr)
                self.assertIn(flag, r.stdout + r.stderr)


if __name__ == "__main__":
    cluster.main()
