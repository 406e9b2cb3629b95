"""The coordinator as a service (mlin_coordinator --serve): runs submitted
over gRPC share one fleet, and each run's results are those of the same
config run alone on local threads (the champion byte for byte, the metrics'
deterministic fields), whatever order the answers arrive in, after a kill -9
of the service and its restart, and beside a run that is cancelled.

    tests/integration/service_test.py --build_dir=build [Class.test_name]
"""
import os
import re
import signal

import cluster
from cluster import wait_for


class ServiceTest(cluster.ClusterTest):

    def seed_config(self, name, seed, old=None, new=None):
        """configs/tiny.textproto as a sweep names and seeds it (its `name`
        and `seed`), with `old` replaced by `new`: the single run that a
        sweep's run must equal."""
        with open(self.config("tiny")) as f:
            text = f.read()
        text = text.replace('name: "tiny"', 'name: "%s"' % name, 1)
        text = re.sub(r"^seed: \d+", "seed: %d" % seed, text, count=1, flags=re.M)
        if old is not None:
            self.assertIn(old, text)
            text = text.replace(old, new, 1)
        path = os.path.join(self.tmp, name + ".textproto")
        with open(path, "w") as f:
            f.write(text)
        self.configs[name] = path
        return path

    def serve(self, root, workers, extra=(), name="service"):
        """A --serve coordinator over `workers` (ports); (process, port)."""
        pf = os.path.join(self.tmp, name + ".port")
        if os.path.exists(pf):
            os.remove(pf)
        args = [cluster.binary("mlin_coordinator"), "--serve", "--runs_root=" + root,
                "--listen=127.0.0.1:0", "--port_file=" + pf, "--http_listen=",
                "--workers=" + ",".join("127.0.0.1:%d" % w for w in workers)] + list(extra)
        p = self.cluster.spawn(args, name)
        return p, cluster.read_port(pf, p)

    def workers(self, n=2, fronted_by=None):
        """n real workers (one thread each), or fake workers of mode
        `fronted_by` in front of them; their ports."""
        ports = []
        for _ in range(n):
            _, port = self.cluster.worker(threads=1)
            if fronted_by:
                _, port = self.cluster.fake(port, fronted_by)
            ports.append(port)
        return ports

    def runs(self, port):
        """`mlinctl runs` as {name: state}."""
        r = self.ctl(port, "runs")
        self.assertEqual(r.returncode, 0, r.stderr)
        out = {}
        for line in r.stdout.splitlines()[1:]:
            parts = line.split()
            out[parts[0]] = parts[1]
        return out

    def assert_like_alone(self, root, name, seed, old=None, new=None):
        self.seed_config(name, seed, old, new)
        self.assert_same_run(name, os.path.join(root, name))

    def test_sweep_equals_single_runs_whatever_the_arrival_order(self):
        # Two workers behind fakes that hold each answer back 0-40 ms, so
        # answers arrive out of order; two weights.
        ports = self.workers(2, fronted_by="delay")
        root = os.path.join(self.tmp, "root")
        _, port = self.serve(root, ports)
        r = self.ctl(port, "sweep", "--config=" + self.config("tiny"), "--seeds=1-3",
                     "--wait", timeout_s=60)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertIn("3 of 3 runs ended (3 finished)", r.stdout)
        self.assertEqual(self.runs(port), {"tiny_s%d" % s: "finished" for s in (1, 2, 3)})
        for s in (1, 2, 3):
            self.assert_like_alone(root, "tiny_s%d" % s, s)
        # Status, watch and champion take the run's name.
        st = self.ctl(port, "status", "--run=tiny_s2")
        self.assertEqual(st.returncode, 0, st.stderr)
        self.assertTrue(st.stdout.startswith("tiny_s2: finished"), st.stdout)
        out = os.path.join(self.tmp, "champion.mlg")
        ch = self.ctl(port, "champion", "--run=tiny_s3", "--out=" + out)
        self.assertEqual(ch.returncode, 0, ch.stderr)
        with open(out, "rb") as f:
            self.assertEqual(f.read(), cluster.champion(os.path.join(root, "tiny_s3")))
        # Without a run, a service of several runs says which field is missing.
        bare = self.ctl(port, "status")
        self.assertEqual(bare.returncode, 1)
        self.assertIn("run:", bare.stderr)
        self.assertIn("name one", bare.stderr)
        unknown = self.ctl(port, "status", "--run=nope")
        self.assertEqual(unknown.returncode, 1)
        self.assertIn("no run named 'nope'", unknown.stderr)

    def test_sweep_survives_kill_9_and_restart(self):
        ports = self.workers(2)
        root = os.path.join(self.tmp, "root")
        p, port = self.serve(root, ports)
        longer = ("generations: 5", "generations: 14")
        base = self.seed_config("long", 7, *longer)
        r = self.ctl(port, "sweep", "--config=" + base, "--seeds=1-3")
        self.assertEqual(r.returncode, 0, r.stderr)
        # Mid-sweep: some run has checkpointed a generation, none has ended.
        wait_for(lambda: any(cluster.generations_done(os.path.join(root, "long_s%d" % s)) >= 2
                             for s in (1, 2, 3)), "a checkpointed generation")
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=cluster.TIMEOUT)
        self.assertFalse(all(os.path.exists(os.path.join(root, "long_s%d" % s, "state"))
                             for s in (1, 2, 3)), "the sweep ended before the kill")
        _, port = self.serve(root, ports, name="service2")
        wait_for(lambda: set(self.runs(port).values()) == {"finished"}, "the resumed sweep",
                 interval=0.2)
        self.assertIn("resumed", self.cluster.read_log("service2"))
        for s in (1, 2, 3):
            self.assert_like_alone(root, "long_s%d" % s, s, *longer)

    def test_cancel_leaves_the_other_runs_and_survives_a_restart(self):
        ports = self.workers(2)
        root = os.path.join(self.tmp, "root")
        p, port = self.serve(root, ports)
        slow = self.seed_config("slow", 3, "generations: 5", "generations: 60")
        r = self.ctl(port, "submit", "--config=" + slow, "--weight=3")
        self.assertEqual(r.returncode, 0, r.stderr)
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"), "--name=other")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(self.ctl(port, "cancel", "--run=slow").returncode, 0)
        wait_for(lambda: self.runs(port) == {"slow": "cancelled", "other": "finished"},
                 "the cancel and the other run's end", interval=0.1)
        with open(os.path.join(root, "slow", "state")) as f:
            self.assertEqual(f.read().strip(), "cancelled")
        # The run beside it is what it would be alone.
        self.seed_config("other", 7)
        self.assert_same_run("other", os.path.join(root, "other"))
        again = self.ctl(port, "cancel", "--run=slow")
        self.assertEqual(again.returncode, 1)
        self.assertIn("has ended (cancelled)", again.stderr)
        # A restart resumes neither: one ended by hand, one finished.
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=cluster.TIMEOUT)
        _, port = self.serve(root, ports, name="service2")
        self.assertEqual(self.runs(port), {"slow": "cancelled", "other": "finished"})
        self.assertNotIn("resumed", self.cluster.read_log("service2"))

    def test_a_paused_run_holds_and_the_pause_survives_a_restart(self):
        ports = self.workers(2)
        root = os.path.join(self.tmp, "root")
        p, port = self.serve(root, ports)
        held = self.seed_config("held", 4, "generations: 5", "generations: 12")
        self.assertEqual(self.ctl(port, "submit", "--config=" + held).returncode, 0)
        wait_for(lambda: cluster.generations_done(os.path.join(root, "held")) >= 2,
                 "two generations")
        self.assertEqual(self.ctl(port, "pause", "--run=held").returncode, 0)
        wait_for(lambda: self.runs(port).get("held") == "paused", "the pause", interval=0.05)
        # Paused: no generation completes while a run beside it finishes.
        done = cluster.generations_done(os.path.join(root, "held"))
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"), "--wait")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(cluster.generations_done(os.path.join(root, "held")), done)
        self.assertEqual(self.runs(port)["held"], "paused")
        st = self.ctl(port, "status", "--run=held")
        self.assertIn("mlinctl resume --run=held", st.stdout)
        # A restart keeps it paused; resumed, it ends as it would alone.
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=cluster.TIMEOUT)
        _, port = self.serve(root, ports, name="service2")
        wait_for(lambda: self.runs(port).get("held") == "paused", "the pause after the restart",
                 interval=0.05)
        self.assertEqual(cluster.generations_done(os.path.join(root, "held")), done)
        self.assertEqual(self.ctl(port, "resume", "--run=held").returncode, 0)
        wait_for(lambda: self.runs(port).get("held") == "finished", "the resumed run's end",
                 interval=0.1)
        self.assert_like_alone(root, "held", 4, "generations: 5", "generations: 12")

    def test_bad_requests_are_refused_before_anything_is_written(self):
        ports = self.workers(1)
        root = os.path.join(self.tmp, "root")
        _, port = self.serve(root, ports, ["--max_active_runs=1"])
        bad = self.seed_config("bad", 1, "population: 8", "population: 1")
        r = self.ctl(port, "submit", "--config=" + bad)
        self.assertEqual(r.returncode, 1)
        self.assertIn("config_text:", r.stderr)
        self.assertIn("population", r.stderr)
        self.assertFalse(os.path.exists(os.path.join(root, "bad")))
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"), "--name=../escape")
        self.assertEqual(r.returncode, 1)
        self.assertIn("name: '../escape' is not a run name", r.stderr)
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"), "--weight=-1")
        self.assertEqual(r.returncode, 1)
        self.assertIn("weight:", r.stderr)
        # Admission: one active run at most.
        slow = self.seed_config("slow", 3, "generations: 5", "generations: 60")
        self.assertEqual(self.ctl(port, "submit", "--config=" + slow).returncode, 0)
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"))
        self.assertEqual(r.returncode, 1)
        self.assertIn("--max_active_runs=1", r.stderr)
        self.assertFalse(os.path.exists(os.path.join(root, "tiny")))
        # A name taken.
        r = self.ctl(port, "submit", "--config=" + slow)
        self.assertEqual(r.returncode, 1)
        self.assertIn("a run named 'slow' exists", r.stderr)

    def test_only_a_clients_certificate_submits_or_cancels_under_tls(self):
        node = self.make_certs("ca")
        d = os.path.join(self.tmp, "ca")
        client = ["--tls_cert=" + os.path.join(d, "client.crt"),
                  "--tls_key=" + os.path.join(d, "client.key"),
                  "--tls_ca=" + os.path.join(d, "ca.crt")]
        _, w = self.cluster.worker(threads=1, extra=node)
        root = os.path.join(self.tmp, "root")
        _, port = self.serve(root, [w], node)
        # A node's (a worker's) certificate reads, but may not submit.
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"), tls=node)
        self.assertEqual(r.returncode, 1)
        self.assertIn('SubmitRun needs a client\'s certificate (common name "mlin client"',
                      r.stderr)
        self.assertIn('this peer\'s is "mlin node"', r.stderr)
        self.assertFalse(os.path.exists(os.path.join(root, "tiny")))
        r = self.ctl(port, "submit", "--config=" + self.config("tiny"), "--wait", tls=client)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(self.ctl(port, "runs", tls=node).returncode, 0)
        r = self.ctl(port, "cancel", "--run=tiny", tls=node)
        self.assertEqual(r.returncode, 1)
        self.assertIn("CancelRun needs a client's certificate", r.stderr)
        self.assert_like_alone(root, "tiny", 7)

    def test_a_liar_caught_by_one_run_is_quarantined_for_every_run(self):
        # Two honest workers and a liar; every genome is replicated, so the
        # first run hears the liar contradicted and quarantines it. The
        # second run, submitted after, drops it before its first call.
        _, w1 = self.cluster.worker(threads=1)
        _, w2 = self.cluster.worker(threads=1)
        _, w3 = self.cluster.worker(threads=1)
        _, liar = self.cluster.fake(w3, "lie")
        root = os.path.join(self.tmp, "root")
        _, port = self.serve(root, [w1, w2, liar], ["--verify_fraction=1"])
        for s in (1, 2):
            r = self.ctl(port, "sweep", "--config=" + self.config("tiny"), "--seeds=%d" % s,
                         "--wait", timeout_s=60)
            self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        log = self.cluster.read_log("service")
        self.assertIn("127.0.0.1:%d quarantined for the run: " % liar, log)
        self.assertIn("127.0.0.1:%d quarantined for the run: by another run:" % liar, log)
        for s in (1, 2):
            self.assert_like_alone(root, "tiny_s%d" % s, s)


if __name__ == "__main__":
    cluster.main()
