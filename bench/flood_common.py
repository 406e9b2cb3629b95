"""What the flood benchmarks share: the mlin.v1 stubs (python/mlin/stubs.py),
a process's /proc status, a server started on a free port, and the largest
request (64 genomes as parameters, 8.8 MB)."""
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "python"))
from mlin.testing import flood_request, proc_status  # noqa: E402,F401
from mlin import stubs  # noqa: E402

TMP = tempfile.mkdtemp(prefix="mlin_flood_")


def import_stubs():
    """(service_pb2, config_pb2)."""
    s = stubs.load()
    return s.service_pb2, s.config_pb2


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
    return flood_request(pb, config_pb2, 64, steps)
