"""What the integration tests, the client's tests and the flood benchmarks
share: waiting for an event, a process's /proc status and the largest valid
EvaluateRequest."""
import struct
import time

from mlin.genome import GENOME_SIZE, LAYOUT_VERSION


def wait_for(pred, what, timeout, interval=0.005):
    """pred()'s first true value; AssertionError after `timeout` seconds (a
    hang guard: pred names the event waited for)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError("timed out waiting for " + what)


def proc_status(pid):
    """/proc/PID/status as a dict of strings."""
    out = {}
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            k, _, v = line.partition(":")
            out[k] = v.strip()
    return out


def flood_request(pb, config_pb2, jobs=64, steps=1000):
    """`jobs` navigation genomes as parameters, one task each, serialized
    (64 jobs: the largest valid request, 8.8 MB). `pb` and `config_pb2` are
    the service and config stub modules (mlin.stubs.load())."""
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
