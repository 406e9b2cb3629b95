#!/usr/bin/env python3
"""A worker under EvaluateStream calls that each send one 64-genome batch
(8.8 MB) and never read: prints its peak RSS (VmHWM) while N such streams are
open, and its RSS once they are cancelled, for each of R rounds.

  bench/worker_stream_flood.py build/worker/mlin_worker N R

The waits are fixed (8 s for the streams to arrive, 4 s after the cancel):
this prints figures, it asserts nothing. docs/DEPLOY.md quotes them;
tests/integration/admission_test.py (worker_bounded_under_unread_streams) asserts the
bound."""
import os
import sys
import time

from flood_common import TMP, import_stubs, largest_request, proc_status, start

pb, config_pb2 = import_stubs()
import grpc  # noqa: E402


def main():
    binary, n, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    w, port = start([binary, "--threads=2", "--listen=127.0.0.1:0"],
                    os.path.join(TMP, "worker.log"))
    big = largest_request(pb, config_pb2, steps=1000)
    opts = [("grpc.max_send_message_length", 64 << 20),
            ("grpc.max_receive_message_length", 64 << 20),
            ("grpc.use_local_subchannel_pool", 1)]
    print("baseline RSS", proc_status(w.pid)["VmRSS"])
    for r in range(rounds):
        chans = [grpc.insecure_channel("127.0.0.1:%d" % port, options=opts)
                 for _ in range(max(1, n // 50))]
        calls = [chans[i % len(chans)].stream_stream("/mlin.v1.Worker/EvaluateStream")(
                     iter([big]), timeout=60) for i in range(n)]  # never read
        time.sleep(8)
        st = proc_status(w.pid)
        print("round", r, "streams", n, "HWM", st["VmHWM"], "RSS", st["VmRSS"],
              "threads", st["Threads"], flush=True)
        for c in calls:
            c.cancel()
        for c in chans:
            c.close()
        time.sleep(4)
        print("  after close RSS", proc_status(w.pid)["VmRSS"], flush=True)
    w.terminate()
    w.wait()


main()
