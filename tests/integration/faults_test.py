"""Faults during a run: workers killed, restarted empty, hung, partitioned,
or lying (tests/fake_worker.py); the run is the local-threads run whatever
fails, a lying worker is quarantined, and a run left without honest
workers stops or waits and says why.

  tests/integration/faults_test.py --build_dir=build [unittest args]
"""
import os
import shutil
import signal
import subprocess
import unittest

import cluster
from cluster import TIMEOUT, ClusterTest, binary, generations_done, raw_metrics, read_port, \
    wait_for

# What a broken or lying worker can answer (NaN, Inf and 1e300 fitness, a
# sum that does not add up, negative counts, a believable lie, a wrong hash,
# INVALID_ARGUMENT for everything), plus two that only a range check catches
# (absurd: a consistent 1e300; evalviol: eval_violations beyond the episode
# length).
FAULT_MODES = ("nan", "inf", "huge", "absurd", "badsum", "negative", "evalviol", "lie",
               "hashlie", "invalid")

# The modes test_fake_worker_modes_beside_honest runs on a stream.
STREAMED_FAULT_MODES = ("nan", "huge", "badsum", "evalviol", "lie", "invalid")


class FaultsTest(ClusterTest):
    def test_worker_restarted_with_an_empty_cache(self):
        procs = [self.cluster.worker() for _ in range(2)]
        run_dir = os.path.join(self.tmp, "run_restart_worker")
        p, _ = self.cluster.coordinator(self.config("slow"), run_dir,
                                        [port for _, port in procs])
        wait_for(lambda: generations_done(run_dir) >= 3, "generation 2's metrics")
        procs[1][0].send_signal(signal.SIGKILL)
        procs[1][0].wait(timeout=TIMEOUT)
        # A new process at the same address: its cache is empty, and the
        # coordinator must not route children to it on the old one's behalf.
        self.cluster.worker(extra=["--listen=127.0.0.1:%d" % procs[1][1]])
        self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log())
        self.assert_same_run("slow", run_dir)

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

    def test_hung_worker_times_out_and_work_moves(self):
        # On streams (the coordinator's own deadline breaks the stream) and
        # on unary calls (gRPC's deadline ends the call).
        for case, extra in (("streams", []), ("unary", ["--worker_streams=false"])):
            procs = [self.cluster.worker() for _ in range(2)]
            run_dir = os.path.join(self.tmp, "run_hung_" + case)
            log = "hung_" + case
            p, _ = self.cluster.coordinator(self.config("slow"), run_dir,
                                            [port for _, port in procs],
                                            extra=["--min_deadline_s=1"] + extra, name=log)
            wait_for(lambda: generations_done(run_dir) >= 2, "generation 1's metrics")
            procs[0][0].send_signal(signal.SIGSTOP)  # hung, not dead
            try:
                self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log(log))
            finally:
                procs[0][0].send_signal(signal.SIGCONT)
            self.assertIn("DEADLINE", self.coordinator_log(log).upper(), case)
            self.assert_same_run("slow", run_dir)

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

    def test_fake_worker_modes_beside_honest(self):
        # One honest worker and one fake (tests/fake_worker.py, its backend a
        # second real worker) per mode, every genome verified: the run is the
        # local-threads run whatever the fake does, and a faulty fake is
        # quarantined. "honest" checks the proxy itself (and that
        # verification quarantines nobody who tells the truth). Half the
        # modes lie on an EvaluateStream (the coordinator's default
        # transport), half on unary calls.
        for mode in ("honest",) + FAULT_MODES:
            with self.subTest(mode=mode):
                procs = []
                try:
                    honest_p, honest = self.cluster.worker()
                    backend_p, backend = self.cluster.worker()
                    fake_p, fake = self.cluster.fake(backend, mode,
                                                     streams=mode in STREAMED_FAULT_MODES)
                    procs += [honest_p, backend_p, fake_p]
                    log = "coordinator_" + mode
                    run_dir = os.path.join(self.tmp, "run_beside_" + mode)
                    # It lingers until ended here, so what mlinctl workers
                    # says of the fake is read on every machine.
                    p, pf = self.cluster.coordinator(
                        self.config("tiny"), run_dir, [honest, fake],
                        extra=["--verify_fraction=1", "--linger_s=3600"], name=log)
                    procs.append(p)
                    cport = read_port(pf, p)
                    state, line = self.wait_over(cport)
                    self.assertEqual(state, "finished", line + self.coordinator_log(log))
                    w = self.ctl(cport, "workers")
                    self.assertEqual(w.returncode, 0, w.stderr)
                    self.terminate_lingering(p)
                    self.assert_same_run("tiny", run_dir)
                    full_log = self.cluster.read_log(log)
                    # The honest worker always streams; so does the fake in
                    # its streamed modes.
                    self.assertRegex(full_log, r"on streams: [1-9]")
                    if mode in STREAMED_FAULT_MODES:
                        self.assertRegex(w.stdout, r"127\.0\.0\.1:%d .* stream " % fake)
                    rows = [l for l in w.stdout.splitlines()
                            if l.startswith("127.0.0.1:%d " % fake)]
                    self.assertEqual(len(rows), 1, w.stdout)
                    last = raw_metrics(run_dir)[-1]
                    self.assertIn("verifications", last)
                    self.assertIn("mismatches", last)
                    if mode == "honest":
                        self.assertNotIn("quarantined", full_log)
                        self.assertGreaterEqual(last["verifications"], 5 * 8)
                        self.assertEqual(last["mismatches"], 0)
                        for r in rows:
                            self.assertNotIn("quarantined", r)
                    elif mode != "nan":
                        self.assertIn("quarantined", full_log, mode)
                        self.assertIn("127.0.0.1:%d" % fake, full_log)
                        for r in rows:
                            self.assertIn("quarantined", r, w.stdout)
                    if mode in ("lie", "hashlie"):
                        # Generation 0 has no elite whose hash is known:
                        # replication against the honest worker catches it.
                        self.assertGreaterEqual(last["mismatches"], 1)
                finally:
                    self.cluster.kill(procs)

    def run_fakes_only(self, mode, copies, extra, name):
        """A tiny run on `copies` fakes of `mode` (each before its own real
        worker) and nothing else; it must stop with an error (TIMEOUT: a hang
        guard) and never finish. Returns the coordinator's whole log."""
        procs = []
        try:
            ports = []
            for _ in range(copies):
                backend_p, backend = self.cluster.worker()
                fake_p, fake = self.cluster.fake(backend, mode)
                procs += [backend_p, fake_p]
                ports.append(fake)
            run_dir = os.path.join(self.tmp, "run_" + name)
            p, _ = self.cluster.coordinator(self.config("tiny"), run_dir, ports,
                                            extra=extra, name=name)
            procs.append(p)
            try:
                code = p.wait(timeout=TIMEOUT)
            except subprocess.TimeoutExpired:
                self.fail("%d %s fake(s) alone: the coordinator still runs after %d s\n%s"
                          % (copies, mode, TIMEOUT, self.coordinator_log(name)))
            full_log = self.cluster.read_log(name)
            self.assertNotEqual(code, 0, full_log[-3000:])
            self.assertNotIn("run finished", full_log)
            self.assertIn("quarantined", full_log, mode)
            self.assertLess(generations_done(run_dir), 5)
            return full_log
        finally:
            self.cluster.kill(procs)

    def test_fake_worker_alone_fails(self):
        # The fake alone (its backend a real worker): once it is quarantined
        # no worker is left, and the run stops with an error; it never
        # finishes on wrong numbers. NaN and the believable lie are caught by
        # re-evaluation (on the coordinator itself: no other worker is up).
        for mode in FAULT_MODES:
            with self.subTest(mode=mode):
                extra = ["--verify_fraction=1"] if mode in ("nan", "lie") else []
                self.run_fakes_only(mode, 1, extra, "coordinator_" + mode)

    def test_colluding_fakes_alone_fail(self):
        # Two fakes that tell the same lie (one buggy build on two machines)
        # agree with each other bit for bit; the coordinator's audit of one
        # replicated genome per generation (and of every NaN) catches them:
        # both are quarantined and the run stops.
        for mode, extra in (("lie", ["--verify_fraction=1"]), ("nan", [])):
            with self.subTest(mode=mode):
                full_log = self.run_fakes_only(mode, 2, extra, "coordinator_pair_" + mode)
                self.assertIn("audit", full_log)
                self.assertIn("every worker is quarantined", full_log)

    def test_waiting_run_says_why(self):
        # The only other worker is dead (it served once at that port, then was
        # killed before the run: no race with the run's speed) and the fake is
        # quarantined at its first answer: the run waits (workers may come
        # back) and its status says why, not just "running".
        backend_p, backend = self.cluster.worker()
        fake_p, fake = self.cluster.fake(backend, "badsum")
        dead_p, dead = self.cluster.worker()
        dead_p.kill()
        dead_p.wait(timeout=TIMEOUT)
        run_dir = os.path.join(self.tmp, "run_waiting")
        p, pf = self.cluster.coordinator(self.config("slow"), run_dir, [dead, fake],
                                         name="coordinator_waiting")
        cport = read_port(pf, p)
        wait_for(lambda: "quarantined" in self.cluster.read_log("coordinator_waiting"),
                 "the fake's quarantine")

        def says_waiting():
            r = self.ctl(cport, "status")
            return "waiting for a worker" in r.stdout and r.stdout
        line = wait_for(says_waiting, "a status that says the run waits", interval=0.5)
        self.assertIn("none up", line)
        self.assertIsNone(p.poll())


if __name__ == "__main__":
    cluster.main()
