#!/usr/bin/python3
"""The HTTP endpoints of a live coordinator and its workers (127.0.0.1).

  tests/integration/http_test.py --build_dir=build [unittest args]

- /metrics of the coordinator and the workers, parsed with
  python3-prometheus-client's parser, checked against the run's
  metrics.jsonl;
- the JSON API (/api/status, /api/generations, /api/workers, /api/config);
- bad HTTP input (unknown paths, other methods, oversized headers, a
  request that never completes): a 4xx or a closed connection, and both
  servers keep serving;
- the dashboard in headless Chromium: the generation count and a drawn
  fitness curve that grows between two snapshots. Skipped without
  /usr/bin/chromium unless MLIN_REQUIRE_BROWSER=1 (CI sets it).

Every wait waits for its event (tests/integration/cluster.py); its bound
is a hang guard.
"""
import http.client
import json
import os
import re
import socket
import subprocess
import time

import cluster as it  # the cluster fixture

try:
    from prometheus_client.parser import text_string_to_metric_families
except ImportError:  # python3-prometheus-client
    text_string_to_metric_families = None

CHROMIUM = "/usr/bin/chromium"


def get(port, path, timeout=30):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        c.request("GET", path)
        r = c.getresponse()
        return r.status, r.getheader("Content-Type"), r.read()
    finally:
        c.close()


def samples(text):
    """{(name, frozenset(labels)): value} of a Prometheus text page."""
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, frozenset(s.labels.items()))] = s.value
    return out


def value(page, name, **labels):
    return page[(name, frozenset(labels.items()))]


class HttpTest(it.ClusterTest):
    def worker_with_http(self):
        pf = os.path.join(self.tmp, "worker_http%d.port" % (self.cluster.n + 1))
        p, port = self.cluster.worker(extra=["--http_listen=127.0.0.1:0",
                                             "--http_port_file=" + pf])
        return p, port, it.read_port(pf, p)

    def coordinator(self, config, workers, linger_s, name="coordinator"):
        run_dir = os.path.join(self.tmp, "run_" + name)
        pf = os.path.join(self.tmp, name + ".http")
        p, _ = self.cluster.coordinator(
            config, run_dir, workers, name=name,
            extra=["--linger_s=%d" % linger_s, "--http_port_file=" + pf])
        return p, run_dir, it.read_port(pf, p)

    def test_metrics_and_api_match_the_run(self):
        if text_string_to_metric_families is None:
            self.skipTest("python3-prometheus-client is not installed")
        workers = [self.worker_with_http() for _ in range(2)]
        p, run_dir, hport = self.coordinator(
            os.path.join(it.SRC, "configs", "tiny.textproto"),
            [w[1] for w in workers], linger_s=3600)  # until ended here
        it.wait_for(lambda: it.generations_done(run_dir) >= 5 or p.poll() is not None,
                    "the tiny run's 5 generations")
        # The last generation's status lands just after its metrics line.
        def finished():
            _, _, body = get(hport, "/api/status")
            return json.loads(body)["state"] == "RUN_STATE_FINISHED"
        it.wait_for(finished, "the run to finish", interval=0.05)
        rows = it.raw_metrics(run_dir)
        last = rows[-1]

        status, ctype, body = get(hport, "/metrics")
        self.assertEqual(status, 200)
        self.assertTrue(ctype.startswith("text/plain; version=0.0.4"), ctype)
        page = samples(body.decode())
        self.assertEqual(value(page, "mlin_generations_completed_total"), len(rows))
        self.assertEqual(value(page, "mlin_evaluations_total"), last["evaluations"])
        self.assertEqual(value(page, "mlin_best_fitness"), last["best"])
        self.assertEqual(value(page, "mlin_mean_fitness"), last["mean"])
        self.assertEqual(value(page, "mlin_median_fitness"), last["median"])
        self.assertEqual(value(page, "mlin_best_violations"), last["best_violations"])
        self.assertEqual(value(page, "mlin_retries_total"), last["retries"])
        self.assertEqual(value(page, "mlin_verifications_total"), last["verifications"])
        self.assertEqual(value(page, "mlin_mismatches_total"), last["mismatches"])
        self.assertEqual(value(page, "mlin_run_state", state="finished"), 1)
        self.assertEqual(value(page, "mlin_run_state", state="running"), 0)
        self.assertEqual(value(page, "mlin_workers", state="up"), 2)
        self.assertEqual(value(page, "mlin_checkpoints_written_total"), len(rows))
        self.assertGreater(value(page, "mlin_checkpoint_bytes"), 0)
        build = [k for k in page if k[0] == "mlin_build_info"]
        self.assertEqual(len(build), 1)
        self.assertIn(("numerics_version", "2"), build[0][1])
        # The latency histogram: cumulative, one observation per answered
        # call, at least one call per generation.
        calls = value(page, "mlin_evaluation_latency_seconds_count")
        self.assertGreaterEqual(calls, len(rows))
        self.assertEqual(value(page, "mlin_evaluation_latency_seconds_bucket", le="+Inf"),
                         calls)
        buckets = sorted((float(dict(k[1])["le"]), v) for k, v in page.items()
                         if k[0] == "mlin_evaluation_latency_seconds_bucket")
        self.assertEqual([v for _, v in buckets], sorted(v for _, v in buckets))
        # Per worker: every evaluation (and replica) answered by one of them.
        per_worker = {dict(k[1])["worker"]: v for k, v in page.items()
                      if k[0] == "mlin_dispatch_worker_evaluations_total"}
        self.assertEqual(set(per_worker),
                         {"127.0.0.1:%d" % w[1] for w in workers})
        # The workers' own counts agree with the coordinator's view of them.
        for _, gport, wport in workers:
            s, _, b = get(wport, "/metrics")
            self.assertEqual(s, 200)
            wpage = samples(b.decode())
            self.assertEqual(value(wpage, "mlin_worker_evaluations_total"),
                             per_worker["127.0.0.1:%d" % gport])
            self.assertEqual(value(wpage, "mlin_worker_slots"), 1)
            self.assertEqual(value(wpage, "mlin_worker_busy_slots"), 0)
            self.assertEqual(value(wpage, "mlin_worker_request_rejections_total",
                                   reason="invalid"), 0)
        # Replicas (--verify_fraction) come on top of the evaluations.
        self.assertGreaterEqual(sum(per_worker.values()), last["evaluations"])
        self.assertLessEqual(sum(per_worker.values()),
                             last["evaluations"] + last["verifications"])

        # The JSON API.
        _, ctype, body = get(hport, "/api/status")
        self.assertEqual(ctype, "application/json")
        st = json.loads(body)
        self.assertEqual(st["runName"], "tiny")
        self.assertEqual(st["last"]["generation"], len(rows) - 1)
        self.assertEqual(st["last"]["best"], last["best"])
        self.assertEqual(int(st["evaluationsDone"]), last["evaluations"])
        _, _, body = get(hport, "/api/generations")
        self.assertEqual(json.loads(body), rows)
        _, _, body = get(hport, "/api/generations?since=3")
        self.assertEqual(json.loads(body), rows[3:])
        _, _, body = get(hport, "/api/workers")
        self.assertEqual(len(json.loads(body)["workers"]), 2)
        _, _, body = get(hport, "/api/config")
        with open(os.path.join(run_dir, "config.textproto"), "rb") as f:
            self.assertEqual(body, f.read())
        status, ctype, body = get(hport, "/")
        self.assertEqual(status, 200)
        self.assertTrue(ctype.startswith("text/html"))
        self.assertIn(b'id="fitness-chart"', body)
        self.terminate_lingering(p)

    def bad_input(self, port, what):
        # Unknown path, other methods, bad query values: 4xx.
        self.assertEqual(get(port, "/no/such/path")[0], 404, what)
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        c.request("POST", "/metrics", body=b"x")
        self.assertEqual(c.getresponse().status, 405, what)
        c.close()
        # Oversized headers: a 4xx or a closed connection, never a hang.
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            try:
                s.sendall(b"GET /metrics HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 65536 +
                          b"\r\n\r\n")
                reply = s.recv(4096)
            except (ConnectionResetError, BrokenPipeError):
                reply = b""
            if reply:
                self.assertRegex(reply.split(b"\r\n")[0], rb"^HTTP/1\.[01] 4\d\d", what)
        # Requests that never complete (slowloris), more of them than the
        # server's threads and queue: the surplus is refused at once (503),
        # the rest get 408 when their whole-request deadline (5 s) passes,
        # and a real request gets through (retried where the per-address cap
        # closed it before its head was read: it comes from the slow
        # clients' address). That it gets through before the deadlines pass,
        # not only after, is http/http_test.cc's
        # UnfinishedRequestsHoldNoHandlerThread, where no deadline can pass.
        slow = []
        for _ in range(40):
            s = socket.create_connection(("127.0.0.1", port), timeout=it.TIMEOUT)
            s.sendall(b"GET /metrics HTTP/1.1\r\nHost: x\r\n")  # no blank line
            slow.append(s)
        end = time.monotonic() + it.TIMEOUT  # a hang guard
        status = 0
        while status != 200 and time.monotonic() < end:
            try:
                status = get(port, "/metrics")[0]
            except (ConnectionError, socket.timeout, http.client.HTTPException):
                status = 0
            if status != 200:
                time.sleep(0.2)
        self.assertEqual(status, 200, what)
        codes = []
        for s in slow:
            try:
                data = s.recv(4096)
            except (ConnectionResetError, socket.timeout):
                data = b""
            m = re.match(rb"^HTTP/1\.1 (\d\d\d)", data)
            codes.append(int(m.group(1)) if m else None)
            s.close()
        self.assertTrue(all(c in (408, 503) for c in codes), (what, codes))
        self.assertGreaterEqual(codes.count(503), 40 - 8 - 16, (what, codes))
        self.assertEqual(get(port, "/metrics")[0], 200, what)

    def test_bad_http_input_leaves_both_servers_serving(self):
        w, wport, whttp = self.worker_with_http()
        p, run_dir, hport = self.coordinator(
            os.path.join(it.SRC, "configs", "tiny.textproto"), [wport],
            linger_s=3600)  # serving until ended here, however long the checks take
        it.wait_for(lambda: it.generations_done(run_dir) >= 1, "a generation")
        self.bad_input(hport, "coordinator")
        self.bad_input(whttp, "worker")
        self.assertEqual(get(hport, "/api/generations?since=-1")[0], 400)
        self.assertEqual(get(hport, "/api/generations?since=abc")[0], 400)
        self.assertIsNone(p.poll())
        self.assertIsNone(w.poll())
        self.terminate_lingering(p)

    def test_explicit_http_port_in_use_is_refused_by_name(self):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            s.listen(1)
            taken = s.getsockname()[1]
            r = subprocess.run(
                [it.binary("mlin_coordinator"), "--config=" + os.path.join(
                    it.SRC, "configs", "tiny.textproto"),
                 "--run_dir=" + os.path.join(self.tmp, "run_taken"), "--listen=127.0.0.1:0",
                 "--http_listen=127.0.0.1:%d" % taken, "--linger_s=0"],
                capture_output=True, text=True, timeout=60)
        self.assertNotEqual(r.returncode, 0)
        self.assertIn("--http_listen=127.0.0.1:%d" % taken, r.stderr)

    def dump_dom(self, port, page="/"):
        r = subprocess.run(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-dev-shm-usage", "--no-first-run", "--user-data-dir=" +
             os.path.join(self.tmp, "chromium"), "--virtual-time-budget=4000",
             "--dump-dom", "http://127.0.0.1:%d%s" % (port, page)],
            capture_output=True, text=True, timeout=90)
        self.assertEqual(r.returncode, 0, r.stderr[-2000:])
        return r.stdout

    def test_dashboard_in_a_real_browser(self):
        if not os.path.exists(CHROMIUM):
            if os.environ.get("MLIN_REQUIRE_BROWSER"):
                self.fail(CHROMIUM + " is missing (apt-get install chromium)")
            self.skipTest("no " + CHROMIUM + " (apt-get install chromium)")
        # tests/data/slow.textproto made 150 generations long (a few hundred
        # ms each here), so the first snapshot sees a run in progress even on
        # a much faster machine.
        with open(os.path.join(it.SRC, "tests", "data", "slow.textproto")) as f:
            text = f.read()
        self.assertIn("generations: 8", text)
        config = os.path.join(self.tmp, "slow150.textproto")
        with open(config, "w") as f:
            f.write(text.replace("generations: 8", "generations: 150"))
        p, run_dir, hport = self.coordinator(config, [], linger_s=3600)
        it.wait_for(lambda: it.generations_done(run_dir) >= 2, "two generations")

        def drawn(dom):
            done = re.search(r'id="generation"[^>]*>generation (\d+) of (\d+) done<', dom)
            self.assertIsNotNone(done, dom[:3000])
            curve = re.search(r'<path id="curve-best" d="([^"]*)"[^>]*data-points="(\d+)"', dom)
            self.assertIsNotNone(curve, dom[:3000])
            self.assertEqual(curve.group(1).count("L") + 1, int(curve.group(2)))
            self.assertRegex(dom, r'<path id="band-sd" d="M[^"]+Z"')
            return int(done.group(1)), int(done.group(2)), int(curve.group(2))

        g1, total, points1 = drawn(self.dump_dom(hport))
        self.assertEqual(total, 150)
        self.assertGreaterEqual(g1, 2)
        self.assertLess(g1, 150, "the run ended before the first snapshot")
        # The curve's rows come a moment after the count: one more at most.
        self.assertIn(points1, (g1, g1 + 1))
        it.wait_for(lambda: it.generations_done(run_dir) >= 150, "the run's end")
        g2, _, points2 = drawn(self.dump_dom(hport))
        self.assertEqual(g2, 150)
        self.assertEqual(points2, 150)
        self.assertGreater(points2, points1)
        if os.environ.get("MLIN_SCREENSHOT"):
            subprocess.run(
                [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                 "--hide-scrollbars", "--window-size=1280,1200",
                 "--user-data-dir=" + os.path.join(self.tmp, "chromium"),
                 "--virtual-time-budget=4000",
                 "--screenshot=" + os.environ["MLIN_SCREENSHOT"],
                 "http://127.0.0.1:%d/" % hport], capture_output=True, timeout=90)

    def test_a_service_lists_its_runs_and_labels_their_metrics(self):
        _, w = self.cluster.worker(threads=1)
        root = os.path.join(self.tmp, "root")
        pf = os.path.join(self.tmp, "service.port")
        hpf = os.path.join(self.tmp, "service.http")
        p = self.cluster.spawn(
            [it.binary("mlin_coordinator"), "--serve", "--runs_root=" + root,
             "--workers=127.0.0.1:%d" % w, "--listen=127.0.0.1:0", "--port_file=" + pf,
             "--http_listen=127.0.0.1:0", "--http_port_file=" + hpf], "service")
        port, hport = it.read_port(pf, p), it.read_port(hpf, p)
        r = self.ctl(port, "sweep", "--config=" + self.config("tiny"), "--seeds=1-2", "--wait",
                     timeout_s=60)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        code, ctype, body = get(hport, "/api/runs")
        self.assertEqual(code, 200)
        runs = {x["name"]: x for x in json.loads(body)["runs"]}
        self.assertEqual(set(runs), {"tiny_s1", "tiny_s2"})
        self.assertEqual(runs["tiny_s2"]["state"], "RUN_STATE_FINISHED")
        code, _, body = get(hport, "/api/status")
        self.assertEqual(code, 400)
        self.assertIn(b"run:", body)
        self.assertEqual(get(hport, "/api/status?run=nope")[0], 404)
        code, _, body = get(hport, "/api/status?run=tiny_s1")
        self.assertEqual(code, 200)
        self.assertEqual(json.loads(body)["runName"], "tiny_s1")
        code, _, body = get(hport, "/api/generations?run=tiny_s2&since=1")
        self.assertEqual(len(json.loads(body)), 4)
        code, _, body = get(hport, "/api/config?run=tiny_s2")
        self.assertIn(b"seed: 2", body)
        code, ctype, body = get(hport, "/metrics")
        self.assertEqual(code, 200)
        if text_string_to_metric_families is not None:
            page = samples(body.decode())
            for name in ("tiny_s1", "tiny_s2"):
                self.assertEqual(value(page, "mlin_generations_completed_total", run=name), 5)
            self.assertEqual(value(page, "mlin_service_runs", state="finished"), 2)
        if not os.path.exists(CHROMIUM):
            if os.environ.get("MLIN_REQUIRE_BROWSER"):
                self.fail(CHROMIUM + " is missing (apt-get install chromium)")
            return
        dom = self.dump_dom(hport)
        self.assertIn('href="?run=tiny_s1"', dom)
        self.assertIn('href="?run=tiny_s2"', dom)
        for i in (0, 1):
            curve = re.search(r'<path id="run-curve-%d" d="([^"]*)"[^>]*data-points="(\d+)"' % i,
                              dom)
            self.assertIsNotNone(curve, dom[:3000])
            self.assertEqual(curve.group(2), "5")
        one = self.dump_dom(hport, "/?run=tiny_s2")
        self.assertRegex(one, r'id="generation"[^>]*>generation 5 of 5 done<')
        self.assertRegex(one, r'<path id="curve-best" d="[^"]+"')


if __name__ == "__main__":
    it.main()
