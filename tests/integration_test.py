#!/usr/bin/python3
"""Integration tests with real processes on 127.0.0.1.

Every run is compared with a local-threads run of the same config: the
metrics (all but wall time, worker count and retries) and the champion must be
identical, whichever workers compute, whatever fails.

  tests/integration_test.py --build_dir=build [unittest args]
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest

BUILD = "build"
SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NONDETERMINISTIC = {"seconds", "workers", "retries"}
TIMEOUT = 120  # seconds: every wait in this file is bounded


def binary(name):
    for sub in ("coordinator", "worker", "tools"):
        p = os.path.join(BUILD, sub, name)
        if os.path.exists(p):
            return p
    raise FileNotFoundError(name)


def wait_for(pred, what, timeout=TIMEOUT, interval=0.005):
    end = time.time() + timeout
    while time.time() < end:
        v = pred()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError("timed out waiting for " + what)


def read_port(path, proc):
    def ready():
        if proc.poll() is not None:
            raise AssertionError("%s exited with %s" % (proc.args[0], proc.returncode))
        if os.path.exists(path):
            with open(path) as f:
                t = f.read().strip()
            return int(t) if t else None
        return None
    return wait_for(ready, "port file " + path)


def metrics(run_dir):
    out = []
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        for line in f:
            d = json.loads(line)
            for k in NONDETERMINISTIC:
                d.pop(k, None)
            out.append(d)
    return out


def champion(run_dir):
    with open(os.path.join(run_dir, "champion.mlg"), "rb") as f:
        return f.read()


def re_evaluated(status_line):
    import re
    m = re.search(r", (\d+)/\d+ evaluated", status_line)
    return int(m.group(1)) if m else None


def generations_done(run_dir):
    p = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(p):
        return 0
    with open(p) as f:
        return sum(1 for line in f if line.endswith("\n"))


class Cluster:
    """Processes started by one test; all killed at the end."""

    def __init__(self, tmp):
        self.tmp = tmp
        self.procs = []
        self.logs = []
        self.n = 0

    def log(self, name):
        f = open(os.path.join(self.tmp, name + ".log"), "w")
        self.logs.append(f)
        return f

    def worker(self, threads=1, extra=()):
        self.n += 1
        pf = os.path.join(self.tmp, "worker%d.port" % self.n)
        p = subprocess.Popen(
            [binary("mlin_worker"), "--listen=127.0.0.1:0", "--port_file=" + pf,
             "--threads=%d" % threads] + list(extra),
            stdout=subprocess.DEVNULL, stderr=self.log("worker%d" % self.n))
        self.procs.append(p)
        return p, read_port(pf, p)

    def coordinator(self, config, run_dir, workers=(), extra=()):
        pf = os.path.join(self.tmp, "coord.port")
        if os.path.exists(pf):
            os.remove(pf)
        args = [binary("mlin_coordinator"), "--config=" + config,
                "--run_dir=" + run_dir, "--listen=127.0.0.1:0",
                "--port_file=" + pf, "--linger_s=0", "--threads=2"] + list(extra)
        if workers:
            args.append("--workers=" + ",".join("127.0.0.1:%d" % w for w in workers))
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL,
                             stderr=self.log("coordinator"))
        self.procs.append(p)
        return p, pf

    def stop(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=TIMEOUT)
        for f in self.logs:
            f.close()


class IntegrationTest(unittest.TestCase):
    reference = {}

    def setUp(self):
        self.tmp = tempfile.mkdtemp(prefix="mlin_it_")
        self.cluster = Cluster(self.tmp)

    def tearDown(self):
        self.cluster.stop()
        if not os.environ.get("MLIN_KEEP_TMP"):
            shutil.rmtree(self.tmp, ignore_errors=True)

    def config(self, name):
        if name == "tiny":
            return os.path.join(SRC, "configs", "tiny.textproto")
        return os.path.join(SRC, "tests", "data", name + ".textproto")

    def run_to_end(self, name, workers=(), extra=()):
        run_dir = os.path.join(self.tmp, "run_%s_%d" % (name, len(workers)))
        p, _ = self.cluster.coordinator(self.config(name), run_dir, workers, extra)
        self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        return run_dir

    def coordinator_log(self):
        with open(os.path.join(self.tmp, "coordinator.log")) as f:
            return f.read()[-3000:]

    def local_reference(self, name):
        if name not in IntegrationTest.reference:
            run_dir = self.run_to_end(name)
            IntegrationTest.reference[name] = (metrics(run_dir), champion(run_dir))
        return IntegrationTest.reference[name]

    def assert_same_run(self, name, run_dir):
        want_metrics, want_champion = self.local_reference(name)
        got = metrics(run_dir)
        self.assertEqual(len(got), len(want_metrics))
        for g, (a, b) in enumerate(zip(got, want_metrics)):
            self.assertEqual(a, b, "generation %d differs" % g)
        self.assertEqual(champion(run_dir), want_champion)

    # ---------------------------------------------------------------- tests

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

    def test_worker_killed_mid_run(self):
        procs = [self.cluster.worker() for _ in range(3)]
        run_dir = os.path.join(self.tmp, "run_kill_worker")
        p, _ = self.cluster.coordinator(self.config("slow"), run_dir,
                                        [port for _, port in procs])
        wait_for(lambda: generations_done(run_dir) >= 2, "generation 1's metrics")
        procs[1][0].send_signal(signal.SIGKILL)
        self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        # The coordinator saw the failure and carried on with the others.
        self.assertIn("127.0.0.1:%d failed" % procs[1][1], self.coordinator_log())
        self.assert_same_run("slow", run_dir)

    def test_coordinator_killed_and_resumed(self):
        run_dir = os.path.join(self.tmp, "run_resume")
        p, _ = self.cluster.coordinator(self.config("slow"), run_dir)
        wait_for(lambda: generations_done(run_dir) >= 3, "generation 2's metrics")
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=TIMEOUT)
        self.assertLess(generations_done(run_dir), 8, "run ended before the kill")
        p2, _ = self.cluster.coordinator(self.config("slow"), run_dir,
                                         extra=["--resume"])
        self.assertEqual(p2.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        self.assertIn("resuming after generation", self.coordinator_log())
        self.assert_same_run("slow", run_dir)

    def test_hung_worker_times_out_and_work_moves(self):
        procs = [self.cluster.worker() for _ in range(2)]
        run_dir = os.path.join(self.tmp, "run_hung")
        p, _ = self.cluster.coordinator(self.config("slow"), run_dir,
                                        [port for _, port in procs],
                                        extra=["--min_deadline_s=1"])
        wait_for(lambda: generations_done(run_dir) >= 2, "generation 1's metrics")
        procs[0][0].send_signal(signal.SIGSTOP)  # hung, not dead
        try:
            self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        finally:
            procs[0][0].send_signal(signal.SIGCONT)
        self.assertIn("DEADLINE", self.coordinator_log().upper())
        self.assert_same_run("slow", run_dir)

    def test_coordinator_killed_at_ten_moments(self):
        # Ten kills, each triggered by observed progress (a generation's
        # metrics line, or evaluations done within a generation as reported
        # by the status API), each followed by --resume.
        import random
        rng = random.Random(2026)
        run_dir = os.path.join(self.tmp, "run_ten_kills")
        moments = sorted(rng.sample(range(1, 8), 5))  # after these generations
        kills = 0
        extra = []
        while generations_done(run_dir) < 8 and kills < 10:
            p, pf = self.cluster.coordinator(self.config("slow"), run_dir, extra=extra)
            extra = ["--resume"]
            start = generations_done(run_dir)
            if kills % 2 == 0 and moments:
                target = max(moments.pop(0), start + 1)
                wait_for(lambda: generations_done(run_dir) >= target or p.poll() is not None,
                         "generation %d's metrics" % target)
            else:
                # Mid-generation: once the status API reports some evaluations
                # of the generation in flight.
                port = read_port(pf, p)
                want = rng.randint(1, 6)
                def progressed():
                    if p.poll() is not None:
                        return True
                    r = subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:%d" % port,
                                        "--timeout_s=2", "status"],
                                       capture_output=True, text=True, timeout=30)
                    m = re_evaluated(r.stdout)
                    return m is not None and m >= want
                wait_for(progressed, "%d evaluations in flight" % want, interval=0.02)
            if p.poll() is None:
                p.send_signal(signal.SIGKILL)
                kills += 1
            p.wait(timeout=TIMEOUT)
        if generations_done(run_dir) < 8:
            p, _ = self.cluster.coordinator(self.config("slow"), run_dir, extra=["--resume"])
            self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        self.assertEqual(kills, 10)
        self.assert_same_run("slow", run_dir)

    def make_certs(self, name):
        d = os.path.join(self.tmp, name)
        subprocess.run([os.path.join(SRC, "deploy", "make_certs.sh"), d], check=True,
                       capture_output=True, timeout=TIMEOUT)
        return ["--tls_cert=" + os.path.join(d, "node.crt"),
                "--tls_key=" + os.path.join(d, "node.key"),
                "--tls_ca=" + os.path.join(d, "ca.crt")]

    def test_mutual_tls_admits_only_the_runs_ca(self):
        tls = self.make_certs("ca1")
        foreign = self.make_certs("ca2")
        ports = [self.cluster.worker(extra=tls)[1] for _ in range(2)]
        run_dir = os.path.join(self.tmp, "run_tls")
        p, pf = self.cluster.coordinator(self.config("tiny"), run_dir, ports,
                                         extra=tls + ["--linger_s=30"])
        cport = read_port(pf, p)
        wait_for(lambda: generations_done(run_dir) >= 5, "the TLS run to finish")
        self.assert_same_run("tiny", run_dir)
        ctl = [binary("mlinctl"), "--coordinator=127.0.0.1:%d" % cport, "--timeout_s=2"]
        ok = subprocess.run(ctl + tls + ["status"], capture_output=True, text=True,
                            timeout=TIMEOUT)
        self.assertEqual(ok.returncode, 0, ok.stderr)
        self.assertIn("tiny:", ok.stdout)
        plain = subprocess.run(ctl + ["status"], capture_output=True, text=True,
                               timeout=TIMEOUT)
        self.assertNotEqual(plain.returncode, 0, "a plaintext client was let in")
        self.assertIn("cannot reach", plain.stderr)
        alien = subprocess.run(ctl + foreign + ["status"], capture_output=True, text=True,
                               timeout=TIMEOUT)
        self.assertNotEqual(alien.returncode, 0, "a foreign certificate was let in")
        # Workers refuse a foreign client too (a worker is a server as well).
        alien_w = subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:%d" % ports[0],
                                  "--timeout_s=2"] + foreign + ["health"],
                                 capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(alien_w.returncode, 0)
        good_w = subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:%d" % ports[0],
                                 "--timeout_s=2"] + tls + ["health"],
                                capture_output=True, text=True, timeout=TIMEOUT)
        self.assertEqual(good_w.returncode, 0, good_w.stderr)

    def test_tls_flags_must_come_together(self):
        r = subprocess.run([binary("mlin_worker"), "--listen=127.0.0.1:0",
                            "--tls_cert=/nonexistent"], capture_output=True, text=True,
                           timeout=TIMEOUT)
        self.assertEqual(r.returncode, 2)
        self.assertIn("--tls_key", r.stderr)

    @unittest.skipUnless(os.geteuid() == 0 and shutil.which("ip") and shutil.which("iptables"),
                         "needs root, ip and iptables")
    def test_partitioned_worker(self):
        # Two network namespaces of our own joined by a veth pair: the
        # coordinator (and a helper worker on its loopback) in one, a worker in
        # the other. All traffic stays inside them (PLATFORM.md).
        tag = "%d" % (os.getpid() % 100000)
        nc, nw = "mlinc" + tag, "mlinw" + tag
        va, vb = "mlva" + tag, "mlvb" + tag
        def sh(*cmd):
            subprocess.run(cmd, check=True, capture_output=True, timeout=30)
        def cleanup():
            for n in (nc, nw):
                subprocess.run(["ip", "netns", "del", n], capture_output=True, timeout=30)
        self.addCleanup(cleanup)
        sh("ip", "netns", "add", nc)
        sh("ip", "netns", "add", nw)
        sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        sh("ip", "link", "set", va, "netns", nc)
        sh("ip", "link", "set", vb, "netns", nw)
        sh("ip", "netns", "exec", nc, "ip", "addr", "add", "10.251.0.1/30", "dev", va)
        sh("ip", "netns", "exec", nw, "ip", "addr", "add", "10.251.0.2/30", "dev", vb)
        for n, v in ((nc, va), (nw, vb)):
            sh("ip", "netns", "exec", n, "ip", "link", "set", v, "up")
            sh("ip", "netns", "exec", n, "ip", "link", "set", "lo", "up")
        def spawn(ns, args, name):
            p = subprocess.Popen(["ip", "netns", "exec", ns] + args,
                                 stdout=subprocess.DEVNULL, stderr=self.cluster.log(name))
            self.cluster.procs.append(p)
            return p
        pf_remote = os.path.join(self.tmp, "remote.port")
        remote = spawn(nw, [binary("mlin_worker"), "--listen=0.0.0.0:0",
                            "--port_file=" + pf_remote, "--threads=1"], "remote_worker")
        rport = read_port(pf_remote, remote)
        pf_local = os.path.join(self.tmp, "local.port")
        local = spawn(nc, [binary("mlin_worker"), "--listen=127.0.0.1:0",
                           "--port_file=" + pf_local, "--threads=1"], "local_worker")
        lport = read_port(pf_local, local)
        run_dir = os.path.join(self.tmp, "run_partition")
        coord = spawn(nc, [binary("mlin_coordinator"), "--config=" + self.config("slow"),
                           "--run_dir=" + run_dir, "--listen=127.0.0.1:0", "--linger_s=0",
                           "--min_deadline_s=1",
                           "--workers=10.251.0.2:%d,127.0.0.1:%d" % (rport, lport)],
                      "coordinator")
        wait_for(lambda: generations_done(run_dir) >= 2, "generation 1's metrics")
        sh("ip", "netns", "exec", nw, "iptables", "-A", "INPUT", "-p", "tcp", "-j", "DROP")
        wait_for(lambda: generations_done(run_dir) >= 4, "generation 3's metrics (partitioned)")
        sh("ip", "netns", "exec", nw, "iptables", "-F", "INPUT")  # heal
        self.assertEqual(coord.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        self.assertIn("10.251.0.2:%d failed" % rport, self.coordinator_log())
        self.assert_same_run("slow", run_dir)

    def test_mismatched_worker_is_refused(self):
        _, good = self.cluster.worker()
        _, bad = self.cluster.worker(extra=["--testonly_numerics_hash=12345"])
        run_dir = self.run_to_end("tiny", [good, bad])
        self.assertIn("numerics fingerprint differs", self.coordinator_log())
        self.assert_same_run("tiny", run_dir)

    def test_mlinctl_against_live_coordinator(self):
        run_dir = os.path.join(self.tmp, "run_ctl")
        port = self.cluster.worker()[1]
        p, pf = self.cluster.coordinator(self.config("slow"), run_dir, [port],
                                         extra=["--linger_s=30"])
        cport = read_port(pf, p)
        ctl = [binary("mlinctl"), "--coordinator=127.0.0.1:%d" % cport]
        st = subprocess.run(ctl + ["status"], capture_output=True, text=True,
                            timeout=TIMEOUT)
        self.assertEqual(st.returncode, 0, st.stderr)
        self.assertIn("slow:", st.stdout)
        w = subprocess.run(ctl + ["workers"], capture_output=True, text=True,
                           timeout=TIMEOUT)
        self.assertEqual(w.returncode, 0, w.stderr)
        self.assertIn("127.0.0.1:%d" % port, w.stdout)
        watch = subprocess.run(ctl + ["watch"], capture_output=True, text=True,
                               timeout=TIMEOUT)
        self.assertEqual(watch.returncode, 0, watch.stderr)
        self.assertIn("generation    7", watch.stdout)
        self.assertIn("finished", watch.stdout)
        out = os.path.join(self.tmp, "champ.mlg")
        c = subprocess.run(ctl + ["champion", "--out=" + out], capture_output=True,
                           text=True, timeout=TIMEOUT)
        self.assertEqual(c.returncode, 0, c.stderr)
        with open(out, "rb") as f:
            self.assertEqual(f.read(), champion(run_dir))
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=TIMEOUT)

    def test_mlinctl_unreachable_coordinator(self):
        r = subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:1",
                            "--timeout_s=1", "status"],
                           capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("cannot reach the coordinator at 127.0.0.1:1", r.stderr)
        self.assertEqual(len(r.stderr.strip().splitlines()), 1, r.stderr)

    def test_worker_sigterm_exits_zero(self):
        p, _ = self.cluster.worker()
        p.send_signal(signal.SIGTERM)
        self.assertEqual(p.wait(timeout=TIMEOUT), 0)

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

    def test_bad_config_names_field(self):
        bad = os.path.join(self.tmp, "bad.textproto")
        with open(bad, "w") as f:
            f.write("evolution { population: 1 }\n")
        r = subprocess.run([binary("mlin_coordinator"), "--config=" + bad,
                            "--run_dir=" + os.path.join(self.tmp, "x"),
                            "--listen=127.0.0.1:0"],
                           capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("evolution.population", r.stderr)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    args, rest = ap.parse_known_args()
    BUILD = os.path.abspath(args.build_dir)
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)
