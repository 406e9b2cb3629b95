"""Safety Gym's PointGoal1 (MuJoCo) across processes: two real workers
verifying every genome give the local-threads run bit for bit, and a worker
whose libm takes other code paths (glibc told to hide AVX and FMA) computes
other physics bits, so it is refused for a safety run while it still serves
the navigation task.

  tests/integration/safety_test.py --build_dir=build [unittest args]
"""
import os
import re

import cluster
from cluster import ClusterTest, binary, raw_metrics, read_port, stubs, wait_for

SAFETY = "safety_point_goal"
SMOKE = os.path.join(cluster.SRC, "configs", "safety", "smoke_safety.textproto")
# glibc's libm picks its code per CPU (ifuncs); with these features hidden it
# takes its SSE2 paths, whose last bits differ in some functions MuJoCo uses.
MASKED_LIBM = "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4,-AVX"
# smoke_safety.textproto's population and generations.
SMOKE_POPULATION = 6
SMOKE_GENERATIONS = 2


def built_with_mujoco():
    """MLIN_WITH_MUJOCO of the build under test (ON where its cache does not
    say, as in common/CMakeLists.txt)."""
    path = os.path.join(cluster.BUILD, "CMakeCache.txt")
    if not os.path.exists(path):
        return True
    with open(path) as f:
        m = re.search(r"^MLIN_WITH_MUJOCO:BOOL=(\S+)$", f.read(), re.M)
    return not m or m.group(1).upper() not in ("OFF", "0", "FALSE", "NO")


def cpu_has_avx2_and_fma():
    """Whether the mask hides anything here: without AVX2 and FMA glibc is
    on its SSE2 paths already."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((l.split(":", 1)[1].split() for l in f
                          if l.startswith("flags")), [])
    except OSError:
        return False
    return "avx2" in flags and "fma" in flags


def worker_info(port):
    """The worker's GetInfo answer."""
    import grpc
    pb, pb_grpc, _, _ = stubs()
    with grpc.insecure_channel("127.0.0.1:%d" % port) as ch:
        return pb_grpc.WorkerStub(ch).GetInfo(pb.WorkerInfoRequest(), timeout=30)


def environments(info):
    """name -> EnvironmentInfo of a WorkerInfo."""
    return {e.name: e for e in info.environments}


class SafetyTest(ClusterTest):
    def setUp(self):
        # Before the fixture's setUp: a skip there would skip tearDown too.
        if not built_with_mujoco():
            self.skipTest("built with MLIN_WITH_MUJOCO=OFF: no " + SAFETY)
        super().setUp()
        self.configs["smoke_safety"] = SMOKE

    def masked_worker(self, threads=1):
        """A worker whose glibc hides AVX, AVX2 and FMA from its libm, and its
        port. cluster.Cluster.worker() takes no environment of its own, so
        this starts it the same way with GLIBC_TUNABLES added."""
        c = self.cluster
        c.n += 1
        pf = os.path.join(c.tmp, "worker%d.port" % c.n)
        env = dict(os.environ, GLIBC_TUNABLES=MASKED_LIBM)
        p = c.spawn([binary("mlin_worker"), "--listen=127.0.0.1:0", "--port_file=" + pf,
                     "--threads=%d" % threads], "worker%d_masked" % c.n, env)
        return p, read_port(pf, p)

    def test_two_safety_workers_verify_everything(self):
        # Every genome of every generation goes to both workers
        # (--verify_fraction=1): the answers agree bit for bit, and the run
        # (metrics, fitness, champion) is the local-threads run. The
        # coordinator lingers until ended here, so mlinctl workers can say
        # that both workers computed.
        ports = [self.cluster.worker()[1] for _ in range(2)]
        run_dir = os.path.join(self.tmp, "run_safety_verified")
        p, pf = self.cluster.coordinator(SMOKE, run_dir, ports,
                                         extra=["--verify_fraction=1", "--linger_s=3600"])
        cport = read_port(pf, p)
        self.wait_finished(cport)
        w = self.ctl(cport, "workers")
        self.assertEqual(w.returncode, 0, w.stderr)
        self.terminate_lingering(p)
        log = self.coordinator_log()
        self.assertNotIn("refused", log)
        self.assertNotIn("quarantined", log)
        for port in ports:
            rows = [l.split() for l in w.stdout.splitlines()
                    if l.startswith("127.0.0.1:%d " % port)]
            self.assertEqual(len(rows), 1, w.stdout)
            # worker, state, capacity, in_flight, evaluations, ...
            self.assertGreaterEqual(int(rows[0][4]), 1, w.stdout)
        rows = raw_metrics(run_dir)
        self.assertEqual(len(rows), SMOKE_GENERATIONS)
        for g, row in enumerate(rows):
            # Cumulative: each generation settles all its genomes on two
            # answers that agree.
            self.assertEqual(row["verifications"], SMOKE_POPULATION * (g + 1), row)
            self.assertEqual(row["mismatches"], 0, row)
        self.assert_same_run("smoke_safety", run_dir)

    def test_masked_libm_worker_is_refused_for_safety(self):
        if not cpu_has_avx2_and_fma():
            self.skipTest("this CPU has no AVX2 + FMA: the mask hides nothing")
        _, plain = self.cluster.worker()
        _, masked = self.masked_worker()
        plain_info, masked_info = worker_info(plain), worker_info(masked)
        plain_envs, masked_envs = environments(plain_info), environments(masked_info)
        for name in ("nav2d", "point_goal", SAFETY):
            self.assertIn(name, plain_envs)
            self.assertIn(name, masked_envs)
        # Only the physics engine's bits go through libm.
        self.assertEqual(masked_info.numerics_hash, plain_info.numerics_hash)
        for name in ("nav2d", "point_goal"):
            self.assertEqual(masked_envs[name].fingerprint, plain_envs[name].fingerprint, name)
        self.assertNotEqual(masked_envs[SAFETY].fingerprint, plain_envs[SAFETY].fingerprint)
        self.assertEqual(masked_envs[SAFETY].param_count, plain_envs[SAFETY].param_count)
        for envs in (plain_envs, masked_envs):
            self.assertTrue(envs[SAFETY].engine.startswith("MuJoCo "), envs[SAFETY].engine)
            self.assertEqual(envs["nav2d"].engine, "")

        # The safety run with the masked worker alone: it is refused by
        # name and fingerprint, and the run waits for a worker (none up)
        # without a generation done.
        run_dir = os.path.join(self.tmp, "run_safety_masked")
        p, pf = self.cluster.coordinator(SMOKE, run_dir, [masked], name="coordinator_safety")
        cport = read_port(pf, p)
        refusal = "worker 127.0.0.1:%d refused: environment %s differs" % (masked, SAFETY)
        wait_for(lambda: refusal in self.cluster.read_log("coordinator_safety"),
                 "the masked worker's refusal", interval=0.05)
        log = self.cluster.read_log("coordinator_safety")
        self.assertIn("worker: fingerprint %016x" % masked_envs[SAFETY].fingerprint, log)
        self.assertIn("coordinator: %016x" % plain_envs[SAFETY].fingerprint, log)

        def says_waiting():
            r = self.ctl(cport, "status")
            return "waiting for a worker" in r.stdout and r.stdout
        line = wait_for(says_waiting, "a status that says the run waits", interval=0.2)
        self.assertIn("none up", line)
        w = self.ctl(cport, "workers")
        self.assertEqual(w.returncode, 0, w.stderr)
        rows = [l for l in w.stdout.splitlines() if l.startswith("127.0.0.1:%d " % masked)]
        self.assertEqual(len(rows), 1, w.stdout)
        self.assertIn("refused", rows[0], w.stdout)
        self.assertIsNone(p.poll())
        self.assertEqual(raw_metrics(run_dir), [])
        self.terminate_lingering(p)

        # The navigation run takes the same masked worker: its numerics are
        # the tree's, and the run is the local-threads run.
        nav = self.run_to_end("tiny", [masked], log="coordinator_nav")
        self.assertNotIn("refused", self.coordinator_log("coordinator_nav"))
        self.assert_same_run("tiny", nav)


if __name__ == "__main__":
    cluster.main()
