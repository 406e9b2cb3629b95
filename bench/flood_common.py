"""What the flood benchmarks share: Python stubs generated from proto/, a
process's /proc status, a server started on a free port, and the largest
request (64 genomes as parameters, 8.8 MB)."""
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GENOME_SIZE = 34309  # common/nn/genome.h layout::kGenomeSize
TMP = tempfile.mkdtemp(prefix="mlin_flood_")


def import_stubs():
    """(service_pb2, config_pb2), generated into a temporary folder."""
    subprocess.run(["protoc", "--python_out=" + TMP, "--grpc_out=" + TMP,
                    "--plugin=protoc-gen-grpc=" + shutil.which("grpc_python_plugin"),
                    "-I", os.path.join(ROOT, "proto")] +
                   [os.path.join(ROOT, "proto/mlin/v1", f) for f in
                    ("config.proto", "service.proto", "checkpoint.proto")], check=True)
    sys.path.insert(0, TMP)
    from mlin.v1 import config_pb2, service_pb2
    return service_pb2, config_pb2


def proc_status(pid):
    out = {}
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            k, _, v = line.partition(":")
            out[k] = v.strip()
    return out


def start(cmd, log):
    """Starts `cmd` plus --port_file; returns (process, port)."""
    pf = os.path.join(TMP, os.path.basename(cmd[0]) + ".port")
    p = subprocess.Popen(cmd + ["--port_file=" + pf], stderr=open(log, "w"))
    for _ in range(1200):
        if os.path.exists(pf) and open(pf).read().strip():
            return p, int(open(pf).read())
        if p.poll() is not None:
            break
        time.sleep(0.05)
    p.kill()
    sys.exit("%s did not start (see %s)" % (cmd[0], log))


def largest_request(pb, config_pb2, steps):
    """64 genomes as parameters, one task each: the largest valid request."""
    params = struct.pack("<%df" % GENOME_SIZE,
                         *[((i * 7919) % 201 - 100) * 1e-4 for i in range(GENOME_SIZE)])
    req = pb.EvaluateRequest(lifetime=config_pb2.LifetimeConfig(exploration_steps=steps))
    for j in range(64):
        job = req.jobs.add(id=j + 1)
        job.genome.layout_version = 1
        job.genome.param_count = GENOME_SIZE
        job.genome.params = params
        job.genome.learning_rate = 0.01
        job.tasks.add(goal_index=j % 4, seed=1000 + j)
    return req.SerializeToString()
