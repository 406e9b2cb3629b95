#!/usr/bin/python3
"""A fake mlin Worker: proxies to a real mlin_worker and corrupts its answers.

  tests/fake_worker.py --backend=127.0.0.1:PORT --mode=lie \
      --listen=127.0.0.1:0 --port_file=F

GetInfo is forwarded unchanged (the coordinator's numerics fingerprint check
passes), except that it says whether it serves EvaluateStream: with
--streams it does (each batch on the stream is forwarded as one Evaluate call
and its answer changed as below, sent back with the batch's call_id; the
batches of a stream are answered one at a time); without, the coordinator
sends it one Evaluate call per batch. Evaluate is forwarded, then changed according to --mode:

  honest    unchanged
  nan       task 0's eval_return and fitness = NaN, genome fitness = NaN
  inf       genome fitness and task 0 fitness = +inf
  huge      genome fitness and task 0 fitness = 1e300
  absurd    task 0 eval_return and fitness and genome fitness = 1e300: every
            sum holds, only the range check can catch it
  badsum    genome fitness = in-order sum of the task fitnesses + 1.0
  negative  task 0 violations = -1 (nothing else changed)
  evalviol  task 0 eval_violations = 1000000 (more than an episode has steps)
  lie       a believable lie: task 0 eval_return += 0.25, its fitness
            recomputed as eval_return - penalty * violations, the genome
            fitness as the in-order sum 0.0 + f0 + f1 + ...: every internal
            consistency check passes, only re-evaluation can catch it
  hashlie   every result's param_hash with its lowest bit flipped (a genome
            other than the one asked for, or a corrupt cache): fitness and
            learning rate untouched; the coordinator catches it where it
            knows the genome's hash (an elite), by replication where it
            does not (a new child), and a lineage stored with the lie is
            contradicted when a rebuild checks it
  invalid   every Evaluate answered INVALID_ARGUMENT
  delay     unchanged, each answer held back 0-40 ms (drawn from its first
            job's id): answers arrive in another order than they were sent

The Python stubs are python/mlin's (python/mlin/stubs.py generates them
from proto/mlin/v1/*.proto where the build has not). Needs /usr/bin/python3
with python3-grpcio and python3-protobuf.
"""
import argparse
import math
import os
import random
import signal
import sys
import threading
import time

SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
if os.path.join(SRC, "python") not in sys.path:
    sys.path.insert(0, os.path.join(SRC, "python"))
from mlin import stubs  # noqa: E402

MODES = ("honest", "nan", "inf", "huge", "absurd", "badsum", "negative", "evalviol", "lie",
         "hashlie", "invalid", "noenv", "delay")
MAX_MESSAGE_BYTES = 64 * 1024 * 1024  # above the C++ side's 16 MiB
DEFAULT_VIOLATION_PENALTY = 10.0  # proto/mlin/v1/config.proto, SPEC default

def in_order_sum(tasks):
    s = 0.0
    for t in tasks:
        s += t.fitness
    return s


def corrupt(mode, request, response):
    """Changes `response` (an EvaluateResponse) in place according to mode."""
    penalty = DEFAULT_VIOLATION_PENALTY
    env = request.lifetime.env
    if env.HasField("violation_penalty"):
        penalty = env.violation_penalty
    for r in response.results:
        if mode == "hashlie":
            r.param_hash ^= 1
            continue
        if not r.tasks:
            continue
        t0 = r.tasks[0]
        if mode == "nan":
            t0.eval_return = math.nan
            t0.fitness = math.nan
            r.fitness = math.nan
        elif mode == "inf":
            t0.fitness = math.inf
            r.fitness = math.inf
        elif mode == "huge":
            t0.fitness = 1e300
            r.fitness = 1e300
        elif mode == "absurd":
            t0.eval_return = 1e300
            t0.fitness = t0.eval_return - penalty * t0.violations  # = 1e300
            r.fitness = in_order_sum(r.tasks)  # = 1e300
        elif mode == "evalviol":
            t0.eval_violations = 1000000
        elif mode == "badsum":
            r.fitness = in_order_sum(r.tasks) + 1.0
        elif mode == "negative":
            t0.violations = -1
        elif mode == "lie":
            t0.eval_return += 0.25
            # Exactly as common/learning/lifetime.cc computes it, so that the
            # coordinator's consistency checks hold bit for bit.
            t0.fitness = t0.eval_return - penalty * t0.violations
            r.fitness = in_order_sum(r.tasks)
    return response


class FakeWorker:
    """The proxy server. start() returns the bound port."""

    def __init__(self, backend, mode, threads=4, streams=False):
        if mode not in MODES:
            raise ValueError("unknown mode %r; one of %s" % (mode, ", ".join(MODES)))
        self.backend = backend
        self.mode = mode
        self.threads = threads
        self.streams = streams
        pb = stubs.load()
        self.pb, self.pb_grpc = pb.service_pb2, pb.service_pb2_grpc
        self.server = None
        self.calls = 0
        self._lock = threading.Lock()

    def start(self, listen="127.0.0.1:0"):
        import grpc
        from concurrent import futures
        opts = [("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
                ("grpc.max_send_message_length", MAX_MESSAGE_BYTES)]
        self.channel = grpc.insecure_channel(self.backend, options=opts)
        self.stub = self.pb_grpc.WorkerStub(self.channel)
        fake = self

        class Servicer(self.pb_grpc.WorkerServicer):
            def GetInfo(self, request, context):
                info = fake._forward(fake.stub.GetInfo, request, context)
                info.streams = fake.streams
                if fake.mode == "noenv":
                    # A build from before environments were plug-ins: it
                    # lists none (and runs only the navigation task).
                    del info.environments[:]
                return info

            def Evaluate(self, request, context):
                with fake._lock:
                    fake.calls += 1
                if fake.mode == "invalid":
                    context.abort(grpc.StatusCode.INVALID_ARGUMENT,
                                  "fake worker rejects everything")
                resp = fake._forward(fake.stub.Evaluate, request, context)
                if fake.mode == "delay":
                    first = request.jobs[0].id if request.jobs else 0
                    time.sleep(random.Random(first).uniform(0, 0.04))
                return corrupt(fake.mode, request, resp)

            def EvaluateStream(self, request_iterator, context):
                if not fake.streams:
                    context.abort(grpc.StatusCode.UNIMPLEMENTED, "no EvaluateStream")
                for request in request_iterator:
                    with fake._lock:
                        fake.calls += 1
                    if fake.mode == "invalid":
                        resp = fake.pb.EvaluateResponse(
                            error_code=grpc.StatusCode.INVALID_ARGUMENT.value[0],
                            error_message="fake worker rejects everything")
                    else:
                        try:
                            resp = corrupt(fake.mode, request,
                                           fake.stub.Evaluate(request, timeout=300))
                        except grpc.RpcError as e:
                            resp = fake.pb.EvaluateResponse(
                                error_code=e.code().value[0],
                                error_message="backend %s: %s" % (fake.backend, e.details()))
                    resp.call_id = request.call_id
                    yield resp

        self.server = grpc.server(futures.ThreadPoolExecutor(max_workers=self.threads),
                                  options=opts)
        self.pb_grpc.add_WorkerServicer_to_server(Servicer(), self.server)
        port = self.server.add_insecure_port(listen)
        if port == 0:
            raise RuntimeError("cannot bind " + listen)
        self.server.start()
        return port

    def _forward(self, method, request, context):
        import grpc
        remaining = context.time_remaining()
        timeout = None if remaining is None or remaining > 1e6 else max(remaining, 0.001)
        try:
            return method(request, timeout=timeout)
        except grpc.RpcError as e:
            context.abort(e.code(), "backend %s: %s" % (self.backend, e.details()))

    def stop(self, grace=0):
        if self.server is not None:
            self.server.stop(grace).wait(5)
            self.server = None
            self.channel.close()


def write_port_file(path, port):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("%d\n" % port)
    os.rename(tmp, path)  # readers never see a partial file


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--backend", required=True, help="the real mlin_worker, host:port")
    ap.add_argument("--mode", required=True, choices=MODES)
    ap.add_argument("--listen", default="127.0.0.1:0")
    ap.add_argument("--port_file", default="")
    ap.add_argument("--threads", type=int, default=4)
    ap.add_argument("--streams", action="store_true",
                    help="serve EvaluateStream too (and say so in GetInfo)")
    args = ap.parse_args()
    fake = FakeWorker(args.backend, args.mode, args.threads, args.streams)
    port = fake.start(args.listen)
    print("fake_worker (%s) serving on port %d, backend %s" % (args.mode, port, args.backend),
          file=sys.stderr, flush=True)
    if args.port_file:
        write_port_file(args.port_file, port)
    stop = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.set())
    while not stop.wait(1):
        pass
    fake.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
