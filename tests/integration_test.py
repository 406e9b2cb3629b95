#!/usr/bin/python3
"""Integration tests with real processes on 127.0.0.1.

Every run is compared with a local-threads run of the same config: the
metrics (all but wall time, worker count, retries and verification counts)
and the champion must be identical, whichever workers compute, whatever fails
(killed, hung, partitioned or lying workers: tests/fake_worker.py).

  tests/integration_test.py --build_dir=build [unittest args]

Exits 77 (ctest's SKIP_RETURN_CODE) when every selected test was skipped.
With MLIN_ROBUSTNESS_LOG set, the startup-failure tests append one line per
case (where, case, exit code, message; tab-separated) for
tools/make_robustness.sh.
"""
import argparse
import atexit
import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import unittest

BUILD = "build"
SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NONDETERMINISTIC = {"seconds", "workers", "retries", "verifications", "mismatches"}
TIMEOUT = 120  # seconds: every wait in this file is bounded
CRASH_EXIT = 86  # --testonly_crash_at's exit code

# worker_bounded_under_flood: --threads=2, 50 concurrent Evaluate calls of 64
# full-size genomes each (docs/DEPLOY.md states the worker's bound).
FLOOD_STEPS = 1000
FLOOD_MAX_RSS_MIB = 256  # docs/DEPLOY.md states this bound
FLOOD_MAX_THREADS = 20
FLOOD_CALLS = 50
FLOOD_JOBS = 64

GENOME_SIZE = 34309  # common/nn/genome.h layout::kGenomeSize
LAYOUT_VERSION = 1   # common/nn/genome.h layout::kLayoutVersion
INT_MAX = 2**31 - 1

FAKE_WORKER = os.path.join(SRC, "tests", "fake_worker.py")
# The brief's seven, plus two that only a range check catches (absurd: a
# consistent 1e300; evalviol: eval_violations beyond the episode length).
FAULT_MODES = ("nan", "inf", "huge", "absurd", "badsum", "negative", "evalviol", "lie",
               "hashlie", "invalid")

# The modes test_fake_worker_modes_beside_honest runs on a stream.
STREAMED_FAULT_MODES = ("nan", "huge", "badsum", "evalviol", "lie", "invalid")

_stub_dir = None


def flood_request(pb, config_pb2, jobs, steps):
    """`jobs` genomes as parameters, one task each (64: the largest valid
    request, 8.8 MB)."""
    params = struct.pack("<%df" % GENOME_SIZE,
                         *[((i * 7919) % 201 - 100) * 1e-4 for i in range(GENOME_SIZE)])
    req = pb.EvaluateRequest(lifetime=config_pb2.LifetimeConfig(exploration_steps=steps))
    for j in range(jobs):
        job = req.jobs.add(id=j + 1)
        job.genome.layout_version = LAYOUT_VERSION
        job.genome.param_count = GENOME_SIZE
        job.genome.params = params
        job.genome.learning_rate = 0.01
        job.tasks.add(goal_index=j % 4, seed=1000 + j)
    return req.SerializeToString()


def proc_status(pid):
    """/proc/PID/status as a dict of strings."""
    out = {}
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            k, _, v = line.partition(":")
            out[k] = v.strip()
    return out


def stubs():
    """The mlin.v1 Python stubs (generated once per process)."""
    global _stub_dir
    if os.path.join(SRC, "tests") not in sys.path:
        sys.path.insert(0, os.path.join(SRC, "tests"))
    sys.dont_write_bytecode = True  # no tests/__pycache__ in the source tree
    import fake_worker
    if _stub_dir is None:
        _stub_dir = tempfile.mkdtemp(prefix="mlin_stubs_")
        atexit.register(shutil.rmtree, _stub_dir, True)
    _, service_pb2, service_pb2_grpc, checkpoint_pb2, config_pb2 = \
        fake_worker.generate_stubs(_stub_dir)
    return _stub_dir, service_pb2, service_pb2_grpc, checkpoint_pb2, config_pb2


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


def raw_metrics(run_dir):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


def metrics(run_dir):
    """The deterministic part of each metrics line ([] before the first)."""
    out = []
    if not os.path.exists(os.path.join(run_dir, "metrics.jsonl")):
        return out
    for d in raw_metrics(run_dir):
        for k in NONDETERMINISTIC:
            d.pop(k, None)
        out.append(d)
    return out


def champion(run_dir):
    with open(os.path.join(run_dir, "champion.mlg"), "rb") as f:
        return f.read()


def generations_done(run_dir):
    p = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(p):
        return 0
    with open(p) as f:
        return sum(1 for line in f if line.endswith("\n"))


# ------------------------------------------------------------ checkpoints
# The format of coordinator/run_store.cc EncodeCheckpoint: "MLCK", the body's
# length and its FNV-1a 64 checksum (both little-endian uint64), the body (a
# serialized mlin.v1.Checkpoint).

def fnv1a64(data):
    h = 0xcbf29ce484222325
    for b in data:
        h = ((h ^ b) * 0x100000001b3) & 0xffffffffffffffff
    return h


def encode_checkpoint(ckpt):
    body = ckpt.SerializeToString()
    return b"MLCK" + struct.pack("<QQ", len(body), fnv1a64(body)) + body


def decode_checkpoint(data):
    checkpoint_pb2 = stubs()[3]
    assert data[:4] == b"MLCK", "not an mlin checkpoint"
    n, _ = struct.unpack("<QQ", data[4:20])
    return checkpoint_pb2.Checkpoint.FromString(data[20:20 + n])


# -------------------------------------------------------- robustness log

GLOG_PREFIX = re.compile(r"^[IWEF]\d{8} [\d:.]+\s+\d+ [^\]]+\] ")


def printable(s):
    """As common/testing/robustness_log.h Printable: ASCII, pipes escaped."""
    out = []
    for c in s:
        if c == "|":
            out.append("\\|")
        elif ord(c) < 0x20 or ord(c) >= 0x7f:
            out.append("\\x%02x" % (ord(c) & 0xff))
        else:
            out.append(c)
    return "".join(out)


def error_line(stderr, needle=None):
    """The first line of stderr that carries the error (the first
    "mlin_coordinator: ..." line or glog ERROR/FATAL line), trimmed; where
    that line does not hold `needle` but a later one does (a message over
    several lines), also that later line: returns (first, later or None)."""
    raw = [l.strip() for l in stderr.splitlines() if l.strip()]
    def bare(l):
        return GLOG_PREFIX.sub("", l).strip()
    def holds(l):
        return needle and needle.lower() in l.lower()
    first = None
    for l in raw:
        if l.startswith("mlin_coordinator:") or (l[:1] in "EF" and GLOG_PREFIX.match(l)):
            first = l
            break
    if first is None:
        first = next((l for l in raw if holds(bare(l))), raw[0] if raw else "")
    msg = bare(first)
    if needle and not holds(msg):
        later = next((bare(l) for l in raw[raw.index(first) + 1:] if holds(bare(l))), None)
        if later:
            return msg, later
    return msg, None


def record_case(where, case, code, stderr, needle=None, tmp=None):
    path = os.environ.get("MLIN_ROBUSTNESS_LOG")
    if not path:
        return
    def clean(m):
        if tmp:
            m = m.replace(tmp, "$TMP")
        return printable(re.sub(r"\bpid \d+", "pid N", m))
    first, later = error_line(stderr, needle)
    msg = clean(first)
    if later:  # keep the line that names the field whole
        later = " / " + clean(later)
        if len(msg) + len(later) > 160:
            msg = msg[:max(0, 157 - len(later))] + "..."
        msg += later
    if len(msg) > 160:
        msg = msg[:157] + "..."
    with open(path, "a") as f:
        f.write("%s\t%s\texit %d\t%s\n" % (where, printable(case), code, msg))


def crc32c(data):
    c = 0xFFFFFFFF
    for b in data:
        c ^= b
        for _ in range(8):
            c = (c >> 1) ^ (0x82F63B78 if c & 1 else 0)
    return c ^ 0xFFFFFFFF


def masked_crc(data):
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xa282ead8) & 0xFFFFFFFF


def read_tfrecords(path):
    """The records of a TFRecord file, both checksums verified."""
    with open(path, "rb") as f:
        data = f.read()
    out, i = [], 0
    while i < len(data):
        header = data[i:i + 8]
        (n,) = struct.unpack("<Q", header)
        (len_crc,) = struct.unpack("<I", data[i + 8:i + 12])
        assert len_crc == masked_crc(header), "length checksum at %d" % i
        rec = data[i + 12:i + 12 + n]
        (crc,) = struct.unpack("<I", data[i + 12 + n:i + 16 + n])
        assert crc == masked_crc(rec), "record checksum at %d" % i
        out.append(rec)
        i += 16 + n
    return out


def proto_fields(data):
    """(field, wire type, value) of a protobuf message's top level."""
    i = 0

    def varint():
        nonlocal i
        v, shift = 0, 0
        while True:
            b = data[i]
            i += 1
            v |= (b & 0x7f) << shift
            shift += 7
            if b < 0x80:
                return v
    while i < len(data):
        key = varint()
        field, wt = key >> 3, key & 7
        if wt == 0:
            yield field, wt, varint()
        elif wt == 1:
            yield field, wt, data[i:i + 8]
            i += 8
        elif wt == 5:
            yield field, wt, data[i:i + 4]
            i += 4
        elif wt == 2:
            n = varint()
            yield field, wt, data[i:i + n]
            i += n
        else:
            raise AssertionError("wire type %d" % wt)


def decode_event(data):
    """tensorflow.Event: {1: wall_time, 2: step, 3: file_version,
    5: {tag: simple_value}}."""
    out = {}
    for field, _, v in proto_fields(data):
        if field == 1:
            out[1] = struct.unpack("<d", v)[0]
        elif field == 2:
            out[2] = v
        elif field == 3:
            out[3] = v.decode()
        elif field == 5:
            values = {}
            for f2, _, val in proto_fields(v):
                assert f2 == 1
                tag, x = None, None
                for f3, _, y in proto_fields(val):
                    if f3 == 1:
                        tag = y.decode()
                    elif f3 == 2:
                        x = struct.unpack("<f", y)[0]
                values[tag] = x
            out[5] = values
    return out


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

    def read_log(self, name):
        with open(os.path.join(self.tmp, name + ".log"), errors="replace") as f:
            return f.read()

    def worker(self, threads=1, extra=(), kernels=None):
        """A worker; `kernels` forces its kernel path (MLIN_KERNELS)."""
        self.n += 1
        pf = os.path.join(self.tmp, "worker%d.port" % self.n)
        env = dict(os.environ)
        if kernels:
            env["MLIN_KERNELS"] = kernels
        p = subprocess.Popen(
            [binary("mlin_worker"), "--listen=127.0.0.1:0", "--port_file=" + pf,
             "--threads=%d" % threads] + list(extra),
            stdout=subprocess.DEVNULL, stderr=self.log("worker%d" % self.n), env=env)
        self.procs.append(p)
        return p, read_port(pf, p)

    def fake(self, backend_port, mode, streams=False):
        """tests/fake_worker.py in front of the real worker at backend_port
        (serving EvaluateStream too with `streams`)."""
        self.n += 1
        pf = os.path.join(self.tmp, "fake%d.port" % self.n)
        p = subprocess.Popen(
            ["/usr/bin/python3", FAKE_WORKER, "--backend=127.0.0.1:%d" % backend_port,
             "--mode=" + mode, "--listen=127.0.0.1:0", "--port_file=" + pf,
             "--stub_dir=" + stubs()[0]] + (["--streams"] if streams else []),
            stdout=subprocess.DEVNULL, stderr=self.log("fake%d_%s" % (self.n, mode)))
        self.procs.append(p)
        return p, read_port(pf, p)

    def coordinator(self, config, run_dir, workers=(), extra=(), name="coordinator"):
        pf = os.path.join(self.tmp, name + ".port")
        if os.path.exists(pf):
            os.remove(pf)
        args = [binary("mlin_coordinator"), "--config=" + config,
                "--run_dir=" + run_dir, "--listen=127.0.0.1:0",
                "--port_file=" + pf, "--linger_s=0", "--threads=2",
                "--http_listen=127.0.0.1:0"] + list(extra)
        if workers:
            args.append("--workers=" + ",".join("127.0.0.1:%d" % w for w in workers))
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self.log(name))
        self.procs.append(p)
        return p, pf

    def kill(self, procs):
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=TIMEOUT)

    def stop(self):
        self.kill(self.procs)
        for f in self.logs:
            f.close()


class IntegrationTest(unittest.TestCase):
    reference = {}

    def setUp(self):
        self.tmp = tempfile.mkdtemp(prefix="mlin_it_")
        self.cluster = Cluster(self.tmp)
        self.configs = {}

    def tearDown(self):
        self.cluster.stop()
        if not os.environ.get("MLIN_KEEP_TMP"):
            shutil.rmtree(self.tmp, ignore_errors=True)

    def config(self, name):
        if name in self.configs:
            return self.configs[name]
        if name == "tiny":
            return os.path.join(SRC, "configs", "tiny.textproto")
        return os.path.join(SRC, "tests", "data", name + ".textproto")

    def tiny_variant(self, name, old, new):
        """configs/tiny.textproto with `old` replaced by `new`, as `name`."""
        with open(self.config("tiny")) as f:
            text = f.read()
        self.assertIn(old, text)
        path = os.path.join(self.tmp, name + ".textproto")
        with open(path, "w") as f:
            f.write(text.replace(old, new, 1))
        self.configs[name] = path
        return path

    def run_to_end(self, name, workers=(), extra=(), log="coordinator"):
        run_dir = os.path.join(self.tmp, "run_%s_%d_%s" % (name, len(workers), log))
        p, _ = self.cluster.coordinator(self.config(name), run_dir, workers, extra, name=log)
        self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log(log))
        return run_dir

    def coordinator_log(self, name="coordinator"):
        # The whole log: tests search it (two log lines a generation push
        # an early refusal out of any fixed tail).
        return self.cluster.read_log(name)

    def local_reference(self, name):
        if name not in IntegrationTest.reference:
            run_dir = self.run_to_end(name, log="reference")
            IntegrationTest.reference[name] = (metrics(run_dir), champion(run_dir))
        return IntegrationTest.reference[name]

    def assert_same_run(self, name, run_dir):
        want_metrics, want_champion = self.local_reference(name)
        got = metrics(run_dir)
        self.assertEqual(len(got), len(want_metrics))
        for g, (a, b) in enumerate(zip(got, want_metrics)):
            self.assertEqual(a, b, "generation %d differs" % g)
        self.assertEqual(champion(run_dir), want_champion)

    def ctl(self, port, *args, timeout_s=2):
        return subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:%d" % port,
                               "--timeout_s=%d" % timeout_s] + list(args),
                              capture_output=True, text=True, timeout=TIMEOUT)

    def start_fails(self, args, codes=(1,), needles=(), where="mlin_coordinator startup",
                    case=None, netns=None, timeout=60):
        """Runs mlin_coordinator ARGS, which must fail at startup with an exit
        code in `codes` and every needle in its stderr; returns the result."""
        cmd = [binary("mlin_coordinator")] + list(args)
        if netns:
            cmd = ["ip", "netns", "exec", netns] + cmd
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        self.assertIn(r.returncode, codes, "%s: exit %d\n%s" % (case, r.returncode, r.stderr))
        masked = r.stderr.replace(self.tmp, "$TMP")  # paths hold no needle
        for n in needles:
            self.assertIn(n, masked, case)
        record_case(where, case or " ".join(args), r.returncode, r.stderr,
                    needles[0] if needles else None, self.tmp)
        return r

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
        # exactly).
        self.assertLessEqual(max(calls["batched"]), 20, calls)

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
        ctl = [binary("mlinctl"), "--coordinator=127.0.0.1:%d" % cport, "--timeout_s=2"]
        # Finished, not just its last metrics line: the champion is written
        # after that line.
        wait_for(lambda: "finished" in subprocess.run(
            ctl + tls + ["status"], capture_output=True, text=True, timeout=TIMEOUT).stdout,
            "the TLS run to finish", interval=0.05)
        self.assert_same_run("tiny", run_dir)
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
        # The worker is listed as soon as it is probed, and timed (s/genome,
        # the column after batches; "-" until then) once its first answer is
        # in: wait for that event, bounded, not for a guessed delay.
        deadline = time.monotonic() + TIMEOUT
        while True:
            w = subprocess.run(ctl + ["workers"], capture_output=True, text=True,
                               timeout=TIMEOUT)
            self.assertEqual(w.returncode, 0, w.stderr)
            row = [l for l in w.stdout.splitlines()
                   if l.startswith("127.0.0.1:%d " % port)]
            fields = row[0].split() if len(row) == 1 else []
            timed = "stream" in fields and fields[fields.index("stream") + 1] != "-"
            if timed or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        self.assertIn("127.0.0.1:%d" % port, w.stdout)
        # A current worker gets its batches on an EvaluateStream.
        self.assertEqual(len(row), 1, w.stdout)
        self.assertIn(" stream ", row[0], w.stdout)
        # It has been timed: a positive figure, below the run's wall time.
        spg = float(fields[fields.index("stream") + 1])
        self.assertGreater(spg, 0, w.stdout)
        self.assertLess(spg, TIMEOUT, w.stdout)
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

    # ------------------------------------------------- faulty workers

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
                    p, pf = self.cluster.coordinator(
                        self.config("tiny"), run_dir, [honest, fake],
                        extra=["--verify_fraction=1", "--linger_s=3"], name=log)
                    procs.append(p)
                    cport = read_port(pf, p)
                    wait_for(lambda: generations_done(run_dir) >= 5 or p.poll() is not None,
                             "the run with a %s fake to finish" % mode)
                    # While it lingers: what mlinctl workers says (where the
                    # run was slow enough to observe; the log is the check).
                    w = self.ctl(cport, "workers")
                    self.assertEqual(p.wait(timeout=TIMEOUT), 0, self.coordinator_log(log))
                    self.assert_same_run("tiny", run_dir)
                    full_log = self.cluster.read_log(log)
                    # The honest worker always streams; so does the fake in
                    # its streamed modes.
                    self.assertRegex(full_log, r"on streams: [1-9]")
                    if mode in STREAMED_FAULT_MODES and w.returncode == 0:
                        self.assertRegex(w.stdout, r"127\.0\.0\.1:%d .* stream " % fake)
                    rows = [l for l in w.stdout.splitlines()
                            if l.startswith("127.0.0.1:%d " % fake)]
                    if w.returncode == 0:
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
        worker) and nothing else; it must stop with an error within 60 s and
        never finish. Returns the coordinator's whole log."""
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
                code = p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.fail("%d %s fake(s) alone: the coordinator still runs after 60 s\n%s"
                          % (copies, mode, self.coordinator_log(name)))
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
                 "the fake's quarantine", timeout=60)
        ctl = [binary("mlinctl"), "--coordinator=127.0.0.1:%d" % cport, "--timeout_s=5"]

        def says_waiting():
            r = subprocess.run(ctl + ["status"], capture_output=True, text=True,
                               timeout=30)
            return "waiting for a worker" in r.stdout and r.stdout
        line = wait_for(says_waiting, "a status that says the run waits", timeout=60,
                        interval=0.5)
        self.assertIn("none up", line)
        self.assertIsNone(p.poll())

    # ------------------------------------------------------ run dir lock

    def test_two_coordinators_one_run_dir(self):
        run_dir = os.path.join(self.tmp, "run_locked")
        first, pf = self.cluster.coordinator(self.config("tiny"), run_dir,
                                             extra=["--linger_s=10"], name="first")
        read_port(pf, first)  # serving: it holds the run dir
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
        self.assertEqual(first.wait(timeout=TIMEOUT), 0, self.coordinator_log("first"))
        self.assertEqual([m["generation"] for m in metrics(run_dir)], [0, 1, 2, 3, 4])
        self.assert_same_run("tiny", run_dir)

    # ------------------------------------------------- worker admission

    def test_worker_bounded_under_flood(self):
        import grpc
        _, pb, _, _, config_pb2 = stubs()
        # Ten streams below: over the default cap of open streams (8 at two
        # threads), which test_worker_bounded_under_unread_streams tries.
        wp, port = self.cluster.worker(threads=2, extra=["--max_streams=10"])
        def request(jobs):
            # 1,000 steps: each call computes for about a second, far longer
            # than all 50 take to arrive, so admission is tested, not speed.
            return flood_request(pb, config_pb2, jobs, FLOOD_STEPS)
        big = request(FLOOD_JOBS)
        opts = [("grpc.max_send_message_length", 64 << 20),
                ("grpc.max_receive_message_length", 64 << 20),
                ("grpc.use_local_subchannel_pool", 1)]
        # Ten connections, five calls each, all in flight at once.
        channels = [grpc.insecure_channel("127.0.0.1:%d" % port, options=opts)
                    for _ in range(10)]
        self.addCleanup(lambda: [c.close() for c in channels])
        for c in channels:
            grpc.channel_ready_future(c).result(timeout=30)
        calls = [c.unary_unary("/mlin.v1.Worker/Evaluate") for c in channels]

        peak_threads = [0]
        done = threading.Event()
        def sample():
            while not done.is_set():
                try:
                    peak_threads[0] = max(peak_threads[0], int(proc_status(wp.pid)["Threads"]))
                except (OSError, KeyError, ValueError):
                    pass
                time.sleep(0.002)
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        try:
            futures = [calls[i % len(calls)].future(big, timeout=TIMEOUT)
                       for i in range(FLOOD_CALLS)]
            codes = []
            for f in futures:
                try:
                    f.result(timeout=TIMEOUT + 10)
                    codes.append(grpc.StatusCode.OK)
                except grpc.RpcError as e:
                    codes.append(e.code())
        finally:
            done.set()
            sampler.join(timeout=10)
        st = proc_status(wp.pid)
        hwm_mib = int(st["VmHWM"].split()[0]) / 1024.0
        ok = codes.count(grpc.StatusCode.OK)
        exhausted = codes.count(grpc.StatusCode.RESOURCE_EXHAUSTED)
        summary = "%d OK, %d RESOURCE_EXHAUSTED, others %s; peak RSS %.0f MiB, %d threads" % (
            ok, exhausted, sorted(set(str(c) for c in codes) - {
                str(grpc.StatusCode.OK), str(grpc.StatusCode.RESOURCE_EXHAUSTED)}),
            hwm_mib, peak_threads[0])
        print("\nflood:", summary, file=sys.stderr)
        self.assertEqual(ok + exhausted, FLOOD_CALLS, summary)
        self.assertGreaterEqual(ok, 1, summary)
        self.assertGreaterEqual(exhausted, 1, summary)
        self.assertLess(hwm_mib, FLOOD_MAX_RSS_MIB, summary)
        self.assertLess(peak_threads[0], FLOOD_MAX_THREADS, summary)
        # The same flood as batches on streams (ten streams, five batches
        # each, all sent at once): every batch is answered once, with its
        # call_id, computed or refused busy; memory and threads stay bounded.
        streams = [c.stream_stream("/mlin.v1.Worker/EvaluateStream") for c in channels]
        per_stream = FLOOD_CALLS // len(streams)
        def batches(k):
            for b in range(per_stream):
                req = pb.EvaluateRequest.FromString(big)
                req.call_id = 1000 * (k + 1) + b
                yield req.SerializeToString()
        answers = {}
        done.clear()
        # Each phase is judged on its own peak: reset the kernel's high-water
        # mark (clear_refs 5) and the sampled thread count.
        with open("/proc/%d/clear_refs" % wp.pid, "w") as f:
            f.write("5")
        peak_threads[0] = 0
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        def drain(k):
            ids = []
            for raw in streams[k](batches(k), timeout=TIMEOUT):
                r = pb.EvaluateResponse.FromString(raw)
                ids.append((r.call_id, r.error_code))
            answers[k] = ids
        try:
            threads = [threading.Thread(target=drain, args=(k,)) for k in range(len(streams))]
            for t in threads:
                t.start()
            for t in threads:
                t.join(timeout=TIMEOUT + 10)
        finally:
            done.set()
            sampler.join(timeout=10)
        st = proc_status(wp.pid)
        hwm_mib = int(st["VmHWM"].split()[0]) / 1024.0
        codes = [c for k in answers for _, c in answers[k]]
        summary = "streams: %s; peak RSS %.0f MiB, %d threads" % (
            sorted(set(codes)), hwm_mib, peak_threads[0])
        print("flood on streams:", summary, file=sys.stderr)
        self.assertEqual(len(answers), len(streams), summary)
        for k, ids in answers.items():
            self.assertEqual(sorted(i for i, _ in ids),
                             [1000 * (k + 1) + b for b in range(per_stream)], summary)
        ok_code, busy_code = 0, grpc.StatusCode.RESOURCE_EXHAUSTED.value[0]
        self.assertTrue(set(codes) <= {ok_code, busy_code}, summary)
        self.assertIn(ok_code, codes, summary)
        self.assertIn(busy_code, codes, summary)
        self.assertLess(hwm_mib, FLOOD_MAX_RSS_MIB, summary)
        self.assertLess(peak_threads[0], FLOOD_MAX_THREADS, summary)
        # It keeps serving.
        self.assertIsNone(wp.poll())
        resp = pb.EvaluateResponse.FromString(calls[0](request(1), timeout=TIMEOUT))
        self.assertEqual(len(resp.results), 1)
        self.assertEqual(len(resp.results[0].tasks), 1)

    def test_worker_bounded_under_unread_streams(self):
        # Rounds of 150 EvaluateStream calls, each sending one 64-genome batch
        # (8.8 MB) and never reading: the worker opens at most --max_streams
        # (twice its admitted calls), refuses the rest before reading them,
        # keeps gRPC's read-ahead small, and trims its heap once idle, so the
        # peak stays under the documented bound and the floor once every
        # stream ended does not climb from round to round.
        import grpc
        _, pb, _, _, config_pb2 = stubs()
        wp, port = self.cluster.worker(threads=2)
        big = flood_request(pb, config_pb2, FLOOD_JOBS, 20)
        opts = [("grpc.max_send_message_length", 64 << 20),
                ("grpc.max_receive_message_length", 64 << 20),
                ("grpc.use_local_subchannel_pool", 1)]
        def vm(key):  # MiB
            return int(proc_status(wp.pid)[key].split()[0]) / 1024.0
        max_streams = 2 * (2 + 2)  # twice --threads + --max_queue
        floors, codes = [], []
        for _ in range(2):
            # A connection each: a refused stream's unread bytes stall only
            # its own connection's window.
            channels = [grpc.insecure_channel("127.0.0.1:%d" % port, options=opts)
                        for _ in range(150)]
            ended = threading.Semaphore(0)
            calls = []
            for i in range(150):
                c = channels[i].stream_stream("/mlin.v1.Worker/EvaluateStream")(
                    iter([big]), timeout=TIMEOUT)
                c.add_done_callback(lambda _: ended.release())
                calls.append(c)
            # Until the streams past the cap have been refused (the ones
            # inside it wait for a reader that never comes), bounded: the
            # flooding client's own sends stall on its unread streams.
            deadline = time.monotonic() + 30
            refused = 0
            while refused < 150 - max_streams and ended.acquire(
                    timeout=max(0.01, deadline - time.monotonic())):
                refused += 1
            for c in calls:
                c.cancel()
            codes += [c.code() for c in calls]
            for c in channels:
                c.close()
            self.assertIsNone(wp.poll())
            # The heap is trimmed once the last stream has closed: wait for
            # the floor to come down, bounded.
            deadline = time.monotonic() + 30
            while vm("VmRSS") >= FLOOD_MAX_RSS_MIB / 2 and time.monotonic() < deadline:
                time.sleep(0.1)
            floors.append(vm("VmRSS"))
        hwm = vm("VmHWM")
        summary = "peak %.0f MiB, floors %s MiB, codes %s" % (
            hwm, ["%.0f" % f for f in floors], sorted(set(str(c) for c in codes)))
        print("\nunread streams:", summary, file=sys.stderr)
        self.assertIn(grpc.StatusCode.RESOURCE_EXHAUSTED, codes, summary)
        self.assertLess(hwm, FLOOD_MAX_RSS_MIB, summary)
        # Before the trim and the small read-ahead the floor climbed past
        # 300 MiB; it now stays near the idle worker's.
        self.assertLess(max(floors), FLOOD_MAX_RSS_MIB / 2, summary)
        # And it keeps serving.
        ch = grpc.insecure_channel("127.0.0.1:%d" % port, options=opts)
        self.addCleanup(ch.close)
        resp = pb.EvaluateResponse.FromString(ch.unary_unary("/mlin.v1.Worker/Evaluate")(
            flood_request(pb, config_pb2, 1, 20), timeout=TIMEOUT))
        self.assertEqual(len(resp.results), 1)

    # ---------------------------------------------------------- mlinctl

    def test_watch_finished_lingering_exits(self):
        run_dir = os.path.join(self.tmp, "run_watch")
        p, pf = self.cluster.coordinator(self.config("tiny"), run_dir,
                                         extra=["--linger_s=60"])
        cport = read_port(pf, p)
        wait_for(lambda: "finished" in self.ctl(cport, "status").stdout,
                 "the run to finish", interval=0.05)
        # Bounded well below the 60 s linger: a watch of an ended run must
        # not wait for the coordinator to go away.
        try:
            w = subprocess.run(
                [binary("mlinctl"), "--coordinator=127.0.0.1:%d" % cport, "watch"],
                capture_output=True, text=True, timeout=20)
        except subprocess.TimeoutExpired:
            self.fail("mlinctl watch of a finished run still waits after 20 s")
        self.assertEqual(w.returncode, 0, w.stderr)
        self.assertIn("generation    4", w.stdout)
        self.assertIn("finished", w.stdout.strip().splitlines()[-1])
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=TIMEOUT)

    def test_mlinctl_status_against_worker(self):
        _, port = self.cluster.worker()
        r = self.ctl(port, "status")
        self.assertEqual(r.returncode, 1, r.stdout + r.stderr)
        line = r.stderr.strip()
        self.assertRegex(line, r"(?i)not (an? )?(mlin )?coordinator")
        self.assertFalse(line.endswith(":"), "empty reason: " + line)
        self.assertEqual(len(line.splitlines()), 1, line)

    def test_help_exits_zero(self):
        for name, flag in (("mlin_coordinator", "workers"), ("mlin_worker", "threads")):
            with self.subTest(binary=name):
                r = subprocess.run([binary(name), "--help"], capture_output=True, text=True,
                                   timeout=TIMEOUT)
                self.assertEqual(r.returncode, 0, r.stderr)
                self.assertIn(flag, r.stdout + r.stderr)

    # ------------------------------------------------- startup failures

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
                        f.write(encode_checkpoint(ck))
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

    def test_tensorboard_events_match_metrics(self):
        # --tensorboard_dir: TFRecord framing with both CRC-32Cs checked by
        # an independent reader here, the Event/Summary fields decoded, and
        # every scalar equal to metrics.jsonl's value rounded to float32.
        tb = os.path.join(self.tmp, "tb")
        run_dir = self.run_to_end("tiny", extra=["--tensorboard_dir=" + tb])
        self.assert_same_run("tiny", run_dir)
        files = os.listdir(tb)
        self.assertEqual(len(files), 1, files)
        self.assertTrue(files[0].startswith("events.out.tfevents."), files)
        events = [decode_event(r) for r in read_tfrecords(os.path.join(tb, files[0]))]
        self.assertEqual(events[0].get(3), "brain.Event:2")
        scalars = events[1:]
        rows = raw_metrics(run_dir)
        self.assertEqual([e.get(2, 0) for e in scalars], [r["generation"] for r in rows])
        f32 = lambda x: struct.unpack("<f", struct.pack("<f", x))[0]
        for e, r in zip(scalars, rows):
            v = e[5]
            for tag, key in (("fitness/best", "best"), ("fitness/mean", "mean"),
                             ("fitness/median", "median"), ("fitness/sd", "sd"),
                             ("best/violations", "best_violations"),
                             ("best/distance_fitness", "best_eval_return"),
                             ("ga/sigma_m", "sigma_m"), ("ga/lr_best", "lr_best"),
                             ("run/evaluations", "evaluations")):
                self.assertEqual(v[tag], f32(r[key]), (tag, r["generation"]))
        # A bad directory is refused by name.
        blocker = os.path.join(self.tmp, "file")
        open(blocker, "w").close()
        r = subprocess.run([binary("mlin_coordinator"), "--config=" + self.config("tiny"),
                            "--run_dir=" + os.path.join(self.tmp, "run_tb_bad"),
                            "--listen=127.0.0.1:0", "--http_listen=", "--linger_s=0",
                            "--tensorboard_dir=" + blocker + "/x"],
                           capture_output=True, text=True, timeout=TIMEOUT)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("--tensorboard_dir=" + blocker + "/x", r.stderr)

    def test_no_false_no_worker_warning(self):
        ports = [self.cluster.worker()[1] for _ in range(2)]
        run_dir = self.run_to_end("tiny", ports)
        self.assertNotIn("no worker is alive", self.cluster.read_log("coordinator"))
        self.assert_same_run("tiny", run_dir)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    args, rest = ap.parse_known_args()
    BUILD = os.path.abspath(args.build_dir)
    prog = unittest.main(argv=[sys.argv[0]] + rest, verbosity=2, exit=False)
    result = prog.result
    if result.wasSuccessful() and result.testsRun > 0 and \
            len(result.skipped) == result.testsRun:
        sys.exit(77)  # ctest SKIP_RETURN_CODE: the selected test did not run
    sys.exit(0 if result.wasSuccessful() else 1)
