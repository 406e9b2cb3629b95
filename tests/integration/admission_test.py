"""A worker's admission under floods: 50 concurrent 8.8 MB calls (unary and
as stream batches), and rounds of 150 streams that are never read; memory
and threads stay bounded, the surplus is refused RESOURCE_EXHAUSTED, and it
keeps serving (docs/DEPLOY.md states the bounds).

  tests/integration/admission_test.py --build_dir=build [unittest args]
"""
import os
import re
import sys
import threading
import time
import urllib.request

import cluster
from cluster import TIMEOUT, ClusterTest, stubs
from mlin.testing import flood_request, proc_status

# worker_bounded_under_flood: --threads=2, 50 concurrent Evaluate calls of 64
# full-size genomes each (docs/DEPLOY.md states the worker's bound).
FLOOD_STEPS = 1000
FLOOD_MAX_RSS_MIB = 256  # docs/DEPLOY.md states this bound
FLOOD_MAX_THREADS = 20
FLOOD_CALLS = 50
FLOOD_JOBS = 64


class AdmissionTest(ClusterTest):
    def test_worker_bounded_under_flood(self):
        import grpc
        pb, _, _, config_pb2 = stubs()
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
        pb, _, _, config_pb2 = stubs()
        # Its /metrics says how many streams it has refused: the event the
        # flood is judged at.
        hpf = os.path.join(self.tmp, "worker_http.port")
        wp, port = self.cluster.worker(threads=2, extra=["--http_listen=127.0.0.1:0",
                                                         "--http_port_file=" + hpf])
        hport = cluster.read_port(hpf, wp)

        def streams_refused():
            with urllib.request.urlopen("http://127.0.0.1:%d/metrics" % hport,
                                        timeout=TIMEOUT) as r:
                page = r.read().decode()
            return int(float(re.search(r"^mlin_worker_streams_refused_total (\S+)$", page,
                                       re.M).group(1)))
        big = flood_request(pb, config_pb2, FLOOD_JOBS, 20)
        opts = [("grpc.max_send_message_length", 64 << 20),
                ("grpc.max_receive_message_length", 64 << 20),
                ("grpc.use_local_subchannel_pool", 1)]
        def vm(key):  # MiB
            return int(proc_status(wp.pid)[key].split()[0]) / 1024.0
        floors, codes = [], []
        for _ in range(2):
            refused_before = streams_refused()
            # A connection each: a refused stream's unread bytes stall only
            # its own connection's window.
            channels = [grpc.insecure_channel("127.0.0.1:%d" % port, options=opts)
                        for _ in range(150)]
            lock = threading.Lock()
            ended = [0]

            def one_ended(_):
                with lock:
                    ended[0] += 1
            calls = []
            for i in range(150):
                c = channels[i].stream_stream("/mlin.v1.Worker/EvaluateStream")(
                    iter([big]), timeout=TIMEOUT)
                c.add_done_callback(one_ended)
                calls.append(c)
            # How many of the streams reach the worker is up to the flooding
            # client (its own sends stall on its unread streams): judged once
            # the worker has refused some (the cap was passed) and every
            # refusal it made has reached its client (the streams inside the
            # cap wait for a reader that never comes). TIMEOUT: a hang guard.
            def refusals_delivered():
                n = streams_refused() - refused_before
                with lock:
                    return n >= 1 and ended[0] >= n
            cluster.wait_for(refusals_delivered, "the worker's refusals to reach their clients",
                             interval=0.1)
            for c in calls:
                c.cancel()
            codes += [c.code() for c in calls]
            for c in channels:
                c.close()
            self.assertIsNone(wp.poll())
            # The heap is trimmed once the last stream has closed: wait for
            # that event (the floor coming down), TIMEOUT a hang guard.
            deadline = time.monotonic() + TIMEOUT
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


if __name__ == "__main__":
    cluster.main()
