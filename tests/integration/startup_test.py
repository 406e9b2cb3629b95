"""The coordinator's startup refusals: bad configs, impossible
checkpoints with valid checksums, bad ports and addresses, mismatched TLS
files, an unresolvable worker name; each names what is wrong and leaves the
run dir as it was (or unmade).

  tests/integration/startup_test.py --build_dir=build [unittest args]
"""
import os
import shutil
import subprocess
import unittest

import cluster
from cluster import TIMEOUT, ClusterTest, binary, metrics, stubs
from mlin import checkpoint

INT_MAX = 2**31 - 1


def decode_checkpoint(data):
    """A checkpoint file's mlin.v1.Checkpoint (checksum verified)."""
    return stubs()[2].Checkpoint.FromString(checkpoint.decode(data))


class StartupTest(ClusterTest):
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

    def test_startup_errors_are_clear(self):
        tiny = "--config=" + self.config("tiny")
        dirs = []
        def run_dir(case):
            dirs.append(case)
            return os.path.join(self.tmp, "run%d" % len(dirs))
        common = ["--listen=127.0.0.1:0", "--linger_s=0"]

        # A config that cannot fit in memory; a large but possible one passes.
        huge = os.path.join(self.tmp, "huge.textproto")
        with open(huge, "w") as f:
            f.write("name: \"huge\"\nevolution { population: 100000 }\n")
        with self.subTest(case="population 100000"):
            d = run_dir("population 100000")
            r = self.start_fails(["--config=" + huge, "--run_dir=" + d] + common,
                                 needles=["evolution.population"],
                                 case="config: evolution { population: 100000 }")
            self.assertIn("memory", r.stderr)
            self.assertFalse(os.path.exists(d), "a rejected config created its run dir")
        with self.subTest(case="population 10000 --check"):
            big = os.path.join(self.tmp, "big.textproto")
            with open(big, "w") as f:
                f.write("name: \"big\"\nevolution { population: 10000 }\n")
            r = subprocess.run([binary("mlin_coordinator"), "--config=" + big, "--check"],
                               capture_output=True, text=True, timeout=TIMEOUT)
            self.assertEqual(r.returncode, 0, r.stderr)
        with self.subTest(case="generations too deep for remote workers"):
            deep = os.path.join(self.tmp, "deep.textproto")
            with open(deep, "w") as f:
                f.write("name: \"deep\"\nevolution { generations: 100000 }\n")
            d = run_dir("generations 100000, remote")
            self.start_fails(["--config=" + deep, "--run_dir=" + d,
                              "--workers=127.0.0.1:1"] + common,
                             needles=["evolution.generations = 100000",
                                      "62592 steps"],
                             case="config: evolution { generations: 100000 } with --workers")
            self.assertFalse(os.path.exists(d), "a rejected config created its run dir")
        with self.subTest(case="bad config leaves no run dir"):
            bad = os.path.join(self.tmp, "bad.textproto")
            with open(bad, "w") as f:
                f.write("evolution { population: 1 }\n")
            d = run_dir("population 1")
            self.start_fails(["--config=" + bad, "--run_dir=" + d] + common,
                             needles=["evolution.population"],
                             case="config: evolution { population: 1 }")
            self.assertFalse(os.path.exists(d), "a rejected config created its run dir")

        # Checkpoints with a valid checksum and impossible contents.
        done_dir = self.run_to_end("tiny")
        with open(os.path.join(done_dir, "checkpoint.pb"), "rb") as f:
            good = decode_checkpoint(f.read())
        def crafted(case, change, field):
            with self.subTest(case=case):
                d = run_dir(case)
                shutil.copytree(done_dir, d)
                ck = type(good)()
                ck.CopyFrom(good)
                change(ck)
                for name in ("checkpoint.pb", "checkpoint.prev.pb"):
                    with open(os.path.join(d, name), "wb") as f:
                        f.write(checkpoint.encode(ck))
                before = metrics(d)
                self.start_fails([tiny, "--run_dir=" + d, "--resume"] + common,
                                 needles=[field], where="mlin_coordinator --resume",
                                 case=case)
                self.assertEqual(metrics(d), before, "a refused resume changed the run")
        crafted("checkpoint generation %d (valid checksum)" % INT_MAX,
                lambda c: setattr(c, "generation", INT_MAX), "generation")
        crafted("checkpoint generation -1 (valid checksum)",
                lambda c: setattr(c, "generation", -1), "generation")
        def more_parents(c):
            while len(c.parents) <= 8:  # population 8
                c.parents.add().CopyFrom(c.parents[0])
        crafted("checkpoint with 9 parents, population 8 (valid checksum)", more_parents,
                "parents")

        # Ports and addresses.
        for case, flag, needle in (
                ("--workers=127.0.0.1:99999", "--workers=127.0.0.1:99999",
                 "out of range [1, 65535]"),
                ("--listen=127.0.0.1:65537", "--listen=127.0.0.1:65537",
                 "out of range [0, 65535]"),
                ("--workers=127.0.0.1 (no port)", "--workers=127.0.0.1", "--workers"),
                ("--workers=:abc", "--workers=:abc", "--workers"),
                ("--workers=,,,", "--workers=,,,", "--workers")):
            with self.subTest(case=case):
                args = [tiny, "--run_dir=" + run_dir(case), "--linger_s=0"]
                if not flag.startswith("--listen"):
                    args.append("--listen=127.0.0.1:0")
                self.start_fails(args + [flag], codes=(1, 2), needles=[needle], case=case)

        # TLS: a certificate with another certificate's key.
        with self.subTest(case="mismatched TLS cert and key"):
            a, b = self.make_certs("tls_a"), self.make_certs("tls_b")
            args = [tiny, "--run_dir=" + run_dir("tls"), a[0], b[1], a[2]] + common
            self.start_fails(args, codes=(1, 2), needles=["do not match"],
                             case="--tls_cert of one pair, --tls_key of another")

    @unittest.skipUnless(os.geteuid() == 0 and shutil.which("ip"), "needs root and ip")
    def test_startup_unresolvable_worker_name(self):
        # In a network namespace of our own with only lo: no DNS query can
        # leave the machine (PLATFORM.md).
        ns = "mlinr%d" % (os.getpid() % 100000)
        subprocess.run(["ip", "netns", "add", ns], check=True, capture_output=True,
                       timeout=30)
        self.addCleanup(lambda: subprocess.run(["ip", "netns", "del", ns],
                                               capture_output=True, timeout=30))
        subprocess.run(["ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"],
                       check=True, capture_output=True, timeout=30)
        self.start_fails(["--config=" + self.config("tiny"),
                          "--run_dir=" + os.path.join(self.tmp, "run_unresolvable"),
                          "--listen=127.0.0.1:0", "--linger_s=0", "--startup_resolve_s=1",
                          "--workers=mlin-no-such-host.invalid:50051"],
                         needles=["cannot resolve"], netns=ns,
                         case="--workers=mlin-no-such-host.invalid:50051 "
                              "(unresolvable, --startup_resolve_s=1)")
        # Refused before anything is written.
        self.assertFalse(os.path.exists(os.path.join(self.tmp, "run_unresolvable")))


if __name__ == "__main__":
    cluster.main()
