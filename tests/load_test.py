#!/usr/bin/python3
"""Load: 32 worker processes and one coordinator on loopback through 20
generations of a small config (tests/data/load.textproto). Checks that no
evaluation is lost or counted twice (the workers' evaluation counts add up to
population x generations, the metrics count exactly that), that the
coordinator's memory stays flat, and that the result equals a local-threads
run. Prints the figures: retries, p50/p99 dispatch latency, peak memory.

  tests/load_test.py --build_dir=build [--workers=32]
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

TIMEOUT = 300


def rss_kb(pid):
    try:
        with open("/proc/%d/status" % pid) as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def wait_port(path, proc, deadline):
    while time.time() < deadline:
        if proc.poll() is not None:
            raise SystemExit("process exited early: %s" % proc.args)
        if os.path.exists(path):
            t = open(path).read().strip()
            if t:
                return int(t)
        time.sleep(0.01)
    raise SystemExit("timed out waiting for %s" % path)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build_dir", default="build")
    ap.add_argument("--workers", type=int, default=32)
    args = ap.parse_args()
    build = os.path.abspath(args.build_dir)
    src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    config = os.path.join(src, "tests", "data", "load.textproto")
    tmp = tempfile.mkdtemp(prefix="mlin_load_")
    procs = []
    deadline = time.time() + TIMEOUT
    try:
        ref = os.path.join(tmp, "ref")
        subprocess.run([os.path.join(build, "coordinator", "mlin_coordinator"),
                        "--config=" + config, "--run_dir=" + ref, "--listen=127.0.0.1:0",
                        "--linger_s=0", "--threads=2"], check=True, timeout=TIMEOUT,
                       stderr=subprocess.DEVNULL)
        ports = []
        for i in range(args.workers):
            pf = os.path.join(tmp, "w%d.port" % i)
            p = subprocess.Popen([os.path.join(build, "worker", "mlin_worker"),
                                  "--listen=127.0.0.1:0", "--port_file=" + pf, "--threads=1"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            procs.append(p)
            ports.append(wait_port(pf, p, deadline))
        run = os.path.join(tmp, "run")
        cpf = os.path.join(tmp, "c.port")
        log = open(os.path.join(tmp, "coordinator.log"), "w")
        coord = subprocess.Popen(
            [os.path.join(build, "coordinator", "mlin_coordinator"), "--config=" + config,
             "--run_dir=" + run, "--listen=127.0.0.1:0", "--port_file=" + cpf,
             "--linger_s=20", "--workers=" + ",".join("127.0.0.1:%d" % p for p in ports),
             # Dispatch accounting: every genome evaluated exactly once, so
             # no spot-check replicas (they are tested in integration_test).
             "--verify_fraction=0"],
            stdout=subprocess.DEVNULL, stderr=log)
        procs.append(coord)
        cport = wait_port(cpf, coord, deadline)
        metrics = os.path.join(run, "metrics.jsonl")
        rss = []  # coordinator RSS after each generation
        seen = 0
        while seen < 20:
            if time.time() > deadline or coord.poll() is not None and seen < 20:
                if coord.poll() is not None and os.path.exists(metrics) and \
                        sum(1 for _ in open(metrics)) >= 20:
                    break
                raise SystemExit("load run did not finish")
            n = sum(1 for _ in open(metrics)) if os.path.exists(metrics) else 0
            while seen < n:
                rss.append(rss_kb(coord.pid))
                seen += 1
            time.sleep(0.005)
        workers = subprocess.run([os.path.join(build, "tools", "mlinctl"),
                                  "--coordinator=127.0.0.1:%d" % cport, "workers"],
                                 capture_output=True, text=True, timeout=60).stdout
        peak = rss_kb(coord.pid)
        status = open("/proc/%d/status" % coord.pid).read()
        hwm = int(re.search(r"VmHWM:\s+(\d+)", status).group(1))
        coord.terminate()
        coord.wait(timeout=60)
        log.close()
        # -- checks
        drop = {"seconds", "workers", "retries", "verifications", "mismatches"}
        load = lambda p: [{k: v for k, v in json.loads(l).items() if k not in drop}
                          for l in open(p)]
        got, want = load(metrics), load(os.path.join(ref, "metrics.jsonl"))
        assert got == want, "metrics differ from the local-threads run"
        assert open(os.path.join(run, "champion.mlg"), "rb").read() == \
            open(os.path.join(ref, "champion.mlg"), "rb").read(), "champion differs"
        total = 96 * 20
        assert got[-1]["evaluations"] == total, got[-1]["evaluations"]
        counts = [int(line.split()[4]) for line in workers.splitlines()[1:] if line.strip()]
        assert len(counts) == args.workers, workers
        assert sum(counts) == total, "workers evaluated %d genomes, expected %d" % (
            sum(counts), total)
        used = sum(1 for c in counts if c > 0)
        raw = [json.loads(l) for l in open(metrics)]
        retries = raw[-1]["retries"]
        text = open(os.path.join(tmp, "coordinator.log")).read()
        lat = re.findall(r"p50 ([\d.]+) ms, p99 ([\d.]+) ms", text)
        p50 = sorted(float(a) for a, _ in lat)[len(lat) // 2]
        p99 = sorted(float(b) for _, b in lat)[len(lat) // 2]
        early = max(r for r in rss[2:8] if r)
        late = max(r for r in rss[-8:] if r)
        assert late <= early * 1.10 + 4096, "coordinator memory grew: %d kB -> %d kB" % (
            early, late)
        print("load: %d workers (%d used), %d generations x 96 genomes = %d evaluations, "
              "each counted once" % (args.workers, used, 20, total))
        print("load: retries %d; dispatch latency per generation (median over generations) "
              "p50 %.2f ms, p99 %.2f ms" % (retries, p50, p99))
        print("load: coordinator RSS %d kB after generation 3, %d kB after generation 20 "
              "(peak %d kB)" % (rss[2], rss[-1], max([hwm] + [r for r in rss if r])))
        print("1 passed, 0 failed")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=60)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
