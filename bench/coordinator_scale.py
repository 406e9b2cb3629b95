#!/usr/bin/env python3
"""The coordinator's ceiling: the real mlin_coordinator against N simulated
workers (bench/stub_workers, another process), on 127.0.0.1 only.

  bench/coordinator_scale.py [--build_dir=build] [--workers=32,256,1024,2048]
      [--populations=480,10000] [--capacity=4] [--out=FILE.jsonl]

Each row: bench/deep_checkpoint writes generation 249 of a run at population
P (lineages of depth ~249, as a real run's), stub_workers serves N workers of
`capacity` slots that answer each job after a delay, and the coordinator
resumes it for generations 250-252 (--verify_fraction=0: the stub's answers
are not real lifetimes; --testonly_unchecked_champion: its hashes are not
real either, the champion is still rebuilt every generation). The stub's
fitness is heritable (a child is its parent plus a step's draw), so the
champion moves as in a real run; --random_fitness makes every genome an
independent draw (every champion a new lineage: the worst case for the
champion's rebuild). Generation 250
warms the routing; 251-252 are measured:

  cpu/genome   the coordinator's own CPU per genome (its per-generation
               getrusage delta in the log: breeding, dispatch, checks,
               metrics, champion, checkpoint), and of it the dispatch
               thread's (the rest is gRPC's own threads: polling, socket
               reads and sends)
  bytes/job    request bytes per genome sent (the coordinator's counter)
  jobs/call    genomes per Evaluate call (the population over the calls
               the log counts)
  achieved     genomes/s over the measured generations, and its ratio to
               the ideal P / (ceil(P / (N c)) * delay)
  overhead     mean generation time minus ceil(P / (N c)) * delay

The coordinator runs on CPU 0 and the stub on CPU 1 (taskset). The delay
is chosen per row so the ideal rate stays within what the stub can serve
(--stub_rate genomes/s); a row where the stub used more than 85% of its
core is dropped and says so. Every process is bounded by a timeout.
"""
import argparse
import json
import math
import os
import platform
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def proc_cpu_seconds(pid):
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_for_file(path, proc, timeout):
    end = time.time() + timeout
    while time.time() < end:
        if os.path.exists(path):
            return
        if proc.poll() is not None:
            raise RuntimeError("process exited before writing %s" % path)
        time.sleep(0.05)
    raise RuntimeError("timed out waiting for %s" % path)


# The coordinator and the stub on cores of their own (both on core 0 where
# there is only one: the figures then mean little, the harness still runs).
STUB_CPU = "1" if (os.cpu_count() or 1) > 1 else "0"


# One row of the table end to end (write the checkpoint, start the stub and
# the coordinator, parse the log, stop both): longer than most functions,
# kept in one piece because each step uses the files the one before wrote.
def row(args, n, population, tmp):
    c = args.capacity
    rounds = math.ceil(population / (n * c))
    delay = min(1.0, max(args.min_delay, population / (rounds * args.stub_rate)))
    ideal_gen = rounds * delay
    d = os.path.join(tmp, "n%d_p%d" % (n, population))
    os.makedirs(d)
    config = os.path.join(d, "scale.textproto")
    with open(config, "w") as f:
        f.write('name: "scale"\nseed: 1\nevolution { population: %d generations: %d }\n'
                % (population, 253 + args.extra_generations))
    run_dir = os.path.join(d, "run")
    subprocess.run([os.path.join(args.build_dir, "bench", "deep_checkpoint"),
                    "--config=" + config, "--run_dir=" + run_dir, "--generation=249"],
                   check=True, capture_output=True, timeout=600)
    port_file = os.path.join(d, "ports")
    stub_log = open(os.path.join(d, "stub.log"), "w")
    stub = subprocess.Popen(
        ["taskset", "-c", STUB_CPU, os.path.join(args.build_dir, "bench", "stub_workers"),
         "--workers=%d" % n, "--capacity=%d" % c, "--delay_ms=%g" % (1000 * delay),
         "--port_file=" + port_file] + (["--random_fitness"] if args.random_fitness else [])
        + (["--call_trace=" + os.path.join(d, "stub.trace")] if args.trace else []),
        stdout=stub_log, stderr=stub_log)
    try:
        wait_for_file(port_file, stub, 60)
        with open(port_file) as f:
            ports = [line.strip() for line in f if line.strip()]
        workers = ",".join("127.0.0.1:" + p for p in ports)
        workers_file = os.path.join(d, "workers")
        with open(workers_file, "w") as f:
            f.write(workers)
        stub_cpu0 = proc_cpu_seconds(stub.pid)
        t0 = time.time()
        coord_log = os.path.join(d, "coordinator.log")
        with open(coord_log, "w") as log:
            r = subprocess.run(
                args.coordinator_prefix.split() +
                ["taskset", "-c", "0", os.path.join(args.build_dir, "coordinator",
                                                    "mlin_coordinator"),
                 "--run_dir=" + run_dir, "--resume", "--workers=" + workers,
                 "--listen=127.0.0.1:0", "--linger_s=0", "--verify_fraction=0",
                 "--testonly_unchecked_champion", "--startup_resolve_s=60"]
                + (["--testonly_call_trace=" + os.path.join(d, "coordinator.trace")]
                   if args.trace else [])
                + args.coordinator_flags.split(),
                stdout=log, stderr=log, timeout=args.timeout_s)
        wall = time.time() - t0
        stub_cpu = proc_cpu_seconds(stub.pid) - stub_cpu0
    finally:
        stub.send_signal(signal.SIGTERM)
        try:
            stub.wait(timeout=30)
        except subprocess.TimeoutExpired:
            stub.kill()
        stub_log.close()
    text = open(coord_log).read()
    if r.returncode != 0:
        raise RuntimeError("coordinator failed (%d): %s" % (r.returncode, text[-2000:]))
    gens = {int(m.group(1)): (float(m.group(2)), float(m.group(3))) for m in re.finditer(
        r"generation (\d+): .*, ([0-9.]+) s, coordinator cpu ([0-9.]+) s", text)}
    # The dispatch thread's share (breed + evaluate + other); the rest of the
    # process CPU is gRPC's own threads (polling, reads, sends).
    thread = {int(m.group(1)): sum(float(m.group(k)) for k in (2, 3, 4)) for m in re.finditer(
        r"generation (\d+): .*dispatch thread: breed ([0-9.]+), evaluate ([0-9.]+), "
        r"other ([0-9.]+)\)", text)}
    # Wall seconds at full precision from metrics.jsonl (the log rounds).
    seconds = {}
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        for line in f:
            m = json.loads(line)
            seconds[m["generation"]] = m["seconds"]
    measured = [(seconds[g], gens[g][1]) for g in (251, 252)
                if g in gens and g in seconds]
    if len(measured) != 2:
        raise RuntimeError("generation lines missing: %s" % sorted(gens))
    wire = [float(x) for x in re.findall(r"wire ([0-9.]+) bytes per job", text)]
    # "dispatch latency over N calls" ends each generation's dispatch: the
    # last two are the measured generations.
    calls = [int(x) for x in re.findall(r"dispatch latency over (\d+) calls", text)]
    # One line of each per generation, in order: drop the extra generations'.
    if args.extra_generations:
        wire = wire[:-args.extra_generations]
        calls = calls[:-args.extra_generations]
    gen_seconds = sum(s for s, _ in measured) / len(measured)
    cpu = sum(c for _, c in measured)
    out = {
        "workers": n, "capacity": c, "population": population, "delay_s": delay,
        "rounds": rounds, "cpu_us_per_genome": 1e6 * cpu / (2 * population),
        "dispatch_thread_us_per_genome":
            1e6 * sum(thread.get(g, 0) for g in (251, 252)) / (2 * population),
        "bytes_per_job": wire[-1] if wire else None,
        "achieved_per_s": population / gen_seconds,
        "ideal_per_s": population / ideal_gen,
        "overhead_s": gen_seconds - ideal_gen,
        "jobs_per_call": (2 * population / sum(calls[-2:])) if len(calls) >= 2 else None,
        "stub_core_use": stub_cpu / wall,
        "saturated": stub_cpu / wall > 0.85,
        "wall_s": wall,
    }
    out["ratio"] = out["achieved_per_s"] / out["ideal_per_s"]
    if args.trace:
        out["trace"] = call_trace(d)
    return out


def call_trace(d):
    """Where each measured generation's time goes, call by call: the
    coordinator's trace (EvaluateAll number, call id, sent, answered) joined
    with the stub's (call id, received, planned, due, sent) on stream call
    ids; both clocks are CLOCK_MONOTONIC on this host. Milliseconds from the
    generation's first send."""
    coord = {}
    with open(os.path.join(d, "coordinator.trace")) as f:
        for line in f:
            epoch, call, sent, answered = map(int, line.split())
            if call:
                coord[call] = (epoch, sent, answered)
    stub = {}
    with open(os.path.join(d, "stub.trace")) as f:
        for line in f:
            call, received, planned, due, sent = map(int, line.split())
            stub[call] = (received, planned, due, sent)
    epochs = sorted({e for e, _, _ in coord.values()})
    out = []
    # The first EvaluateAll is generation 250 (it warms the routing); the
    # next two are the measured 251-252.
    for g, epoch in zip((251, 252), epochs[1:3]):
        calls = [c for c, v in coord.items() if v[0] == epoch and c in stub]
        if not calls:
            continue
        t0 = min(coord[c][1] for c in calls)
        ms = lambda ns: ns / 1e6
        recv_lag = sorted(ms(stub[c][0] - coord[c][1]) for c in calls)
        back_lag = sorted(ms(coord[c][2] - stub[c][3]) for c in calls)
        pct = lambda v, q: v[min(len(v) - 1, int(q * len(v)))]
        out.append({
            "generation": g, "calls": len(calls),
            "last_send_ms": ms(max(coord[c][1] for c in calls) - t0),
            "last_received_ms": ms(max(stub[c][0] for c in calls) - t0),
            "receive_lag_p50_ms": pct(recv_lag, 0.5),
            "receive_lag_max_ms": recv_lag[-1],
            "stub_plan_total_ms": ms(sum(stub[c][1] - stub[c][0] for c in calls)),
            "stub_late_max_ms": ms(max(stub[c][3] - stub[c][2] for c in calls)),
            "answer_lag_p90_ms": pct(back_lag, 0.9),
            "last_answer_ms": ms(max(coord[c][2] for c in calls) - t0),
        })
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build_dir", default="build")
    ap.add_argument("--workers", default="32,256,1024,2048")
    ap.add_argument("--populations", default="480,10000")
    ap.add_argument("--capacity", type=int, default=4)
    ap.add_argument("--stub_rate", type=float, default=6000,
                    help="genomes/s the stub is asked to serve at most")
    ap.add_argument("--min_delay", type=float, default=0.1)
    ap.add_argument("--timeout_s", type=float, default=300)
    ap.add_argument("--out", default="")
    ap.add_argument("--coordinator_flags", default="",
                    help="extra mlin_coordinator flags, space-separated "
                         "(e.g. --max_jobs_per_call=0)")
    ap.add_argument("--coordinator_prefix", default="",
                    help="a command the coordinator runs under, e.g. "
                    "'env LD_PRELOAD=libtcmalloc_minimal.so.4' (A/B of an allocator)")
    ap.add_argument("--extra_generations", type=int, default=0,
                    help="run this many generations past the measured 251-252 "
                    "(a longer steady state for a profiler in --coordinator_prefix; "
                    "the figures still come from 251-252)")
    ap.add_argument("--trace", action="store_true",
                    help="trace every stream call on both sides and print, per "
                    "measured generation, when the last call was sent, when the "
                    "stub received it, and when the last answer came back")
    ap.add_argument("--keep", action="store_true",
                    help="keep the rows' run dirs and logs (the path is printed)")
    ap.add_argument("--random_fitness", action="store_true",
                    help="the stub draws each genome's fitness independently "
                         "(every champion a new lineage) instead of a heritable one")
    args = ap.parse_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))  # thousands of channels
    print("CPU: %s, %d cores; RLIMIT_NOFILE %d" % (cpu_model(), os.cpu_count(), hard))
    print("| workers × slots | population | delay | cpu µs/genome | of it, dispatch thread "
          "| bytes/job | jobs/call | achieved/s | ideal/s | ratio | overhead s/gen | stub core |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    tmp = tempfile.mkdtemp(prefix="mlin_scale_")
    rows = []
    try:
        for p in [int(x) for x in args.populations.split(",")]:
            for n in [int(x) for x in args.workers.split(",")]:
                r = row(args, n, p, tmp)
                rows.append(r)
                note = " (stub saturated: dropped)" if r["saturated"] else ""
                print("| %d × %d | %d | %.3f s | %s | %s | %.0f | %.1f | %.0f | %.0f | %s | %.3f | "
                      "%.0f%%%s |" % (
                    n, r["capacity"], p, r["delay_s"],
                    "—" if r["saturated"] else "%.1f" % r["cpu_us_per_genome"],
                    "—" if r["saturated"] else "%.1f" % r["dispatch_thread_us_per_genome"],
                    r["bytes_per_job"] or 0, r["jobs_per_call"] or 0,
                    r["achieved_per_s"], r["ideal_per_s"],
                    "—" if r["saturated"] else "%.1f%%" % (100 * r["ratio"]),
                    r["overhead_s"], 100 * r["stub_core_use"], note), flush=True)
                for t in r.get("trace", []):
                    print("  trace, generation %d (%d stream calls, ms from its first "
                          "send): last sent %.1f, last received by the stub %.1f "
                          "(lag p50 %.1f, max %.1f; the stub's planning %.1f in all), "
                          "answers sent up to %.1f late, back in p90 %.1f, last "
                          "answer %.1f" % (
                              t["generation"], t["calls"], t["last_send_ms"],
                              t["last_received_ms"], t["receive_lag_p50_ms"],
                              t["receive_lag_max_ms"], t["stub_plan_total_ms"],
                              t["stub_late_max_ms"], t["answer_lag_p90_ms"],
                              t["last_answer_ms"]), flush=True)
    finally:
        if args.keep:
            print("kept " + tmp)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    if args.out:
        with open(args.out, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
