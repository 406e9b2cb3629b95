"""Mutual TLS: a run's CA admits its own nodes and clients only, and the
TLS flags come together.

  tests/integration/tls_test.py --build_dir=build [unittest args]
"""
import os
import subprocess

import cluster
from cluster import TIMEOUT, ClusterTest, binary, read_port


class TlsTest(ClusterTest):
    def test_mutual_tls_admits_only_the_runs_ca(self):
        tls = self.make_certs("ca1")
        foreign = self.make_certs("ca2")
        ports = [self.cluster.worker(extra=tls)[1] for _ in range(2)]
        run_dir = os.path.join(self.tmp, "run_tls")
        # It lingers until ended here: the checks below never race its exit.
        p, pf = self.cluster.coordinator(self.config("tiny"), run_dir, ports,
                                         extra=tls + ["--linger_s=3600"])
        cport = read_port(pf, p)
        # Refusals need no long deadline: a refused handshake fails at once.
        ctl = [binary("mlinctl"), "--coordinator=127.0.0.1:%d" % cport, "--timeout_s=2"]
        # Finished, not just its last metrics line: the champion is written
        # after that line.
        self.wait_finished(cport, tls=tls)
        self.assert_same_run("tiny", run_dir)
        ok = self.ctl(cport, "status", tls=tls)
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
        good_w = self.ctl(ports[0], "health", tls=tls)
        self.assertEqual(good_w.returncode, 0, good_w.stderr)
        self.terminate_lingering(p)

    def test_tls_flags_must_come_together(self):
        r = subprocess.run([binary("mlin_worker"), "--listen=127.0.0.1:0",
                            "--tls_cert=/nonexistent"], capture_output=True, text=True,
                           timeout=TIMEOUT)
        self.assertEqual(r.returncode, 2)
        self.assertIn("--tls_key", r.stderr)


if __name__ == "__main__":
    cluster.main()
