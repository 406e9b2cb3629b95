"""The one cluster fixture of the tests that cross processes: workers, fake
workers and coordinators started on 127.0.0.1 ports (port files, never a
guessed port), readiness awaited, everything killed at the end; the run-dir
readers and the comparison with a local-threads run.

Every wait here waits for an event (a port file written, a metrics line, a
status that says so, a process that exits); TIMEOUT only bounds how long a
broken build can hang a test, and is far beyond what any machine needs.

A test module:

    import cluster
    class FooTest(cluster.ClusterTest):
        def test_bar(self): ...
    if __name__ == "__main__":
        cluster.main()

run as `tests/integration/<name>_test.py --build_dir=build [unittest args]`,
which exits 77 (ctest's SKIP_RETURN_CODE) when every selected test skipped.
With MLIN_ROBUSTNESS_LOG set, the startup-failure tests append one line per
case (where, case, exit code, message; tab-separated) for
analysis/make_robustness.sh.
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import unittest

SRC = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
for _p in (os.path.join(SRC, "python"), os.path.join(SRC, "tests")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import mlin  # noqa: E402  (python/mlin: formats, checksums, layout constants)
from mlin import stubs as mlin_stubs  # noqa: E402
from mlin import testing  # noqa: E402

BUILD = os.path.join(SRC, "build")  # main() sets it from --build_dir
# A hang guard, not a speed bound: every wait ends at its event long before.
TIMEOUT = 240
CRASH_EXIT = 86  # --testonly_crash_at's exit code
SIGTERM_EXIT = 128 + 15  # the coordinator's exit on SIGTERM (any moment)
FAKE_WORKER = os.path.join(SRC, "tests", "fake_worker.py")


def stubs():
    """(service_pb2, service_pb2_grpc, checkpoint_pb2, config_pb2), from the
    one generator (python/mlin/stubs.py)."""
    s = mlin_stubs.load()
    return s.service_pb2, s.service_pb2_grpc, s.checkpoint_pb2, s.config_pb2


def binary(name):
    for sub in ("coordinator", "worker", "tools"):
        p = os.path.join(BUILD, sub, name)
        if os.path.exists(p):
            return p
    raise FileNotFoundError(os.path.join(BUILD, "*", name))


def wait_for(pred, what, timeout=TIMEOUT, interval=0.005):
    """pred()'s first true value (mlin.testing.wait_for, with the suite's
    hang guard as the default timeout)."""
    return testing.wait_for(pred, what, timeout, interval)


def read_port(path, proc):
    """The port `proc` wrote to its --port_file (renamed into place whole)."""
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
    """metrics.jsonl's whole lines as dicts ([] before the first)."""
    if not os.path.exists(os.path.join(run_dir, "metrics.jsonl")):
        return []
    return mlin.read_run(run_dir)


def metrics(run_dir):
    """The deterministic part of each metrics line ([] before the first)."""
    return [mlin.deterministic(d) for d in raw_metrics(run_dir)]


def champion(run_dir):
    with open(os.path.join(run_dir, "champion.mlg"), "rb") as f:
        return f.read()


def generations_done(run_dir):
    return len(raw_metrics(run_dir))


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


# ------------------------------------------------------------- processes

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

    def spawn(self, args, name, env=None):
        """A process of this cluster, its stderr in NAME.log."""
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self.log(name), env=env)
        self.procs.append(p)
        return p

    def worker(self, threads=1, extra=(), kernels=None):
        """A worker and its port; `kernels` forces its kernel path
        (MLIN_KERNELS)."""
        self.n += 1
        pf = os.path.join(self.tmp, "worker%d.port" % self.n)
        env = dict(os.environ)
        if kernels:
            env["MLIN_KERNELS"] = kernels
        p = self.spawn([binary("mlin_worker"), "--listen=127.0.0.1:0", "--port_file=" + pf,
                        "--threads=%d" % threads] + list(extra), "worker%d" % self.n, env)
        return p, read_port(pf, p)

    def fake(self, backend_port, mode, streams=False):
        """tests/fake_worker.py in front of the real worker at backend_port
        (serving EvaluateStream too with `streams`), and its port."""
        self.n += 1
        pf = os.path.join(self.tmp, "fake%d.port" % self.n)
        p = self.spawn(["/usr/bin/python3", FAKE_WORKER, "--backend=127.0.0.1:%d" % backend_port,
                        "--mode=" + mode, "--listen=127.0.0.1:0", "--port_file=" + pf] +
                       (["--streams"] if streams else []), "fake%d_%s" % (self.n, mode))
        return p, read_port(pf, p)

    def coordinator(self, config, run_dir, workers=(), extra=(), name="coordinator"):
        """A coordinator (not awaited) and its port file."""
        pf = os.path.join(self.tmp, name + ".port")
        if os.path.exists(pf):
            os.remove(pf)
        args = [binary("mlin_coordinator"), "--config=" + config,
                "--run_dir=" + run_dir, "--listen=127.0.0.1:0",
                "--port_file=" + pf, "--linger_s=0", "--threads=2",
                "--http_listen=127.0.0.1:0"] + list(extra)
        if workers:
            args.append("--workers=" + ",".join("127.0.0.1:%d" % w for w in workers))
        return self.spawn(args, name), pf

    def kill(self, procs):
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=TIMEOUT)

    def stop(self):
        self.kill(self.procs)
        for f in self.logs:
            f.close()


class ClusterTest(unittest.TestCase):
    """A temp dir and a Cluster per test; the local-threads reference runs
    computed once per process."""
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
        if name not in ClusterTest.reference:
            run_dir = self.run_to_end(name, log="reference")
            ClusterTest.reference[name] = (metrics(run_dir), champion(run_dir))
        return ClusterTest.reference[name]

    def assert_same_run(self, name, run_dir):
        want_metrics, want_champion = self.local_reference(name)
        got = metrics(run_dir)
        self.assertEqual(len(got), len(want_metrics))
        for g, (a, b) in enumerate(zip(got, want_metrics)):
            self.assertEqual(a, b, "generation %d differs" % g)
        self.assertEqual(champion(run_dir), want_champion)

    def ctl(self, port, *args, timeout_s=30, tls=()):
        """mlinctl against 127.0.0.1:port. The RPC deadline is generous: a
        call that must succeed must not fail on a loaded machine."""
        return subprocess.run([binary("mlinctl"), "--coordinator=127.0.0.1:%d" % port,
                               "--timeout_s=%d" % timeout_s] + list(tls) + list(args),
                              capture_output=True, text=True, timeout=TIMEOUT)

    def wait_over(self, port, tls=()):
        """Until the coordinator at `port` says its run is over (finished or
        failed); returns (state, status line)."""
        def over():
            r = self.ctl(port, "status", tls=tls)
            m = re.match(r"\S+: (finished|failed),", r.stdout)
            return m and (m.group(1), r.stdout)
        return wait_for(over, "the run to end", interval=0.05)

    def wait_finished(self, port, tls=()):
        """Until the coordinator at `port` says the run finished (the
        champion is written after the last metrics line); the status line."""
        state, line = self.wait_over(port, tls)
        self.assertEqual(state, "finished", line)
        return line

    def terminate_lingering(self, p):
        """Ends a coordinator that lingers (its run over, checked by the
        caller): a test never waits for a linger to run out."""
        p.terminate()
        self.assertEqual(p.wait(timeout=TIMEOUT), SIGTERM_EXIT)

    def start_fails(self, args, codes=(1,), needles=(), where="mlin_coordinator startup",
                    case=None, netns=None, timeout=TIMEOUT):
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

    def make_certs(self, name):
        d = os.path.join(self.tmp, name)
        subprocess.run([os.path.join(SRC, "deploy", "make_certs.sh"), d], check=True,
                       capture_output=True, timeout=TIMEOUT)
        return ["--tls_cert=" + os.path.join(d, "node.crt"),
                "--tls_key=" + os.path.join(d, "node.key"),
                "--tls_ca=" + os.path.join(d, "ca.crt")]


def set_build_dir(path):
    global BUILD
    BUILD = os.path.abspath(path)


def main(module="__main__"):
    """Runs the tests of `module` (unittest arguments after --build_dir);
    exits 77 when every selected test was skipped."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    args, rest = ap.parse_known_args()
    set_build_dir(args.build_dir)
    prog = unittest.main(module=module, argv=[sys.argv[0]] + rest, verbosity=2, exit=False)
    result = prog.result
    if result.wasSuccessful() and result.testsRun > 0 and \
            len(result.skipped) == result.testsRun:
        sys.exit(77)  # ctest SKIP_RETURN_CODE: the selected test did not run
    sys.exit(0 if result.wasSuccessful() else 1)
