// mlin_worker: a stateless gRPC server that evaluates genomes.
//
//   mlin_worker [--listen=127.0.0.1:50051] [--threads=N] [--port_file=F]
//
// Any worker can evaluate any genome of any run: a request carries the
// genome, the lifetime settings and the derived seeds. SIGTERM/SIGINT: stop
// taking work (health NOT_SERVING), finish what is in flight, exit 0.
#include <cstdio>
#include <thread>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/synchronization/mutex.h"
#include "common/cli/cli.h"
#include "common/evolution/numerics.h"
#include "glog/logging.h"
#include "http/http_server.h"
#include "http/prometheus.h"
#include "mlin/v1/service.grpc.pb.h"
#include "proto/grpc_util.h"
#include "worker/evaluation_service.h"
#include "worker/worker_service.h"

ABSL_FLAG(std::string, listen, "127.0.0.1:50051",
          "address to serve on (host:port; port 0 picks a free one)");
ABSL_FLAG(int, threads, 0, "evaluations run at once (0: the machine's cores)");
ABSL_FLAG(std::string, port_file, "", "write the bound port here once serving");
ABSL_FLAG(std::string, http_listen, "",
          "host:port for Prometheus /metrics (plain HTTP, read-only; empty: "
          "off)");
ABSL_FLAG(std::string, http_port_file, "",
          "write the bound HTTP port here once serving");
ABSL_FLAG(uint64_t, testonly_numerics_hash, 0,
          "testing only: report this numerics hash instead of the build's, to "
          "exercise the coordinator's refusal of mismatched workers");
ABSL_FLAG(int, max_queue, -1,
          "calls that may wait for a free thread beyond --threads computing "
          "ones (more are answered RESOURCE_EXHAUSTED); -1: as many as "
          "--threads");
ABSL_FLAG(int, max_streams, 0,
          "open EvaluateStream calls at most, in [0, 4096] (more are refused "
          "RESOURCE_EXHAUSTED before any byte is read; a coordinator opens "
          "one); 0: twice the admitted calls (--threads + --max_queue)");
ABSL_FLAG(int, lineage_cache_mb, 64,
          "MiB of genomes rebuilt from lineages kept for the next jobs (their "
          "parents and ancestors), least recently used out; 0: none");
ABSL_FLAG(int, shutdown_grace_s, 30,
          "on SIGTERM, seconds to let evaluations in flight finish");

namespace mlin {
namespace {

int Main() {
  if (absl::Status st = ConfigureTlsFromFlags(); !st.ok()) {
    std::fprintf(stderr, "%s\n", std::string(st.message()).c_str());
    return 2;
  }
  int threads = absl::GetFlag(FLAGS_threads);
  if (threads < 0 || threads > kMaxWorkerThreads) {
    std::fprintf(stderr, "--threads=%d is out of range [0, %d]\n", threads,
                 kMaxWorkerThreads);
    return 2;
  }
  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  const int max_queue = absl::GetFlag(FLAGS_max_queue);
  if (max_queue < -1 || max_queue > 1024) {
    std::fprintf(stderr, "--max_queue=%d is out of range [-1, 1024]\n",
                 max_queue);
    return 2;
  }
  const int max_streams = absl::GetFlag(FLAGS_max_streams);
  if (max_streams < 0 || max_streams > 4096) {
    std::fprintf(stderr, "--max_streams=%d is out of range [0, 4096]\n",
                 max_streams);
    return 2;
  }
  const int cache_mb = absl::GetFlag(FLAGS_lineage_cache_mb);
  if (cache_mb < 0 || cache_mb > 1 << 20) {
    std::fprintf(stderr, "--lineage_cache_mb=%d is out of range [0, %d]\n",
                 cache_mb, 1 << 20);
    return 2;
  }
  EvaluationService service(threads, int64_t{cache_mb} << 20);
  WorkerServiceImpl impl(&service, max_queue,
                         absl::GetFlag(FLAGS_testonly_numerics_hash));
  if (max_streams > 0) impl.set_max_streams(max_streams);
  const std::string listen = absl::GetFlag(FLAGS_listen);
  const int admitted = threads + (max_queue < 0 ? threads : max_queue);
  ServerOptions server_options;
  // Threads for the synchronous methods (GetInfo, health, reflection); the
  // evaluations run on the service's own pool of --threads.
  server_options.max_threads = 8;
  // gRPC's buffers for the requests it may hold at once (admitted calls and
  // a few being refused), each at most kMaxMessageBytes.
  server_options.max_memory_bytes =
      static_cast<int64_t>(admitted + 4) * kMaxMessageBytes;
  // One connection (a coordinator's) needs a stream and a few calls; a
  // client's data beyond what the service reads waits in its own buffers.
  server_options.max_concurrent_streams = 2 * admitted + 8;
  server_options.stream_lookahead_bytes = 256 << 10;
  auto handle = StartServer(listen, {&impl}, kMaxMessageBytes, server_options);
  if (!handle.ok()) {
    std::fprintf(stderr, "mlin_worker: %s\n",
                 std::string(handle.status().message()).c_str());
    return 1;
  }
  const v1::WorkerInfo info = LocalWorkerInfo(threads, service.cache_bytes());
  LOG(INFO) << "mlin_worker " << info.version() << " serving on port "
            << handle->port << " (" << listen << "), " << threads
            << " threads, lineage cache " << cache_mb << " MiB, "
            << NumericsDescription(info.numerics_hash()) << ", " << info.isa();
  if (const std::string pf = absl::GetFlag(FLAGS_port_file); !pf.empty()) {
    absl::Status st = WritePortFile(pf, handle->port);
    if (!st.ok()) LOG(ERROR) << st;
  }
  HttpServer http;
  if (const std::string hl = absl::GetFlag(FLAGS_http_listen); !hl.empty()) {
    http.Get("/metrics", [&impl, &service, info](const HttpRequest&) {
      HttpResponse r;
      r.content_type = kPrometheusContentType;
      r.body =
          WorkerMetrics(impl.GetCounters(), info, service.mutations_replayed(),
                        service.base_misses());
      return r;
    });
    auto port = http.Start(hl);
    if (!port.ok()) {
      std::fprintf(stderr, "mlin_worker: %s\n",
                   std::string(port.status().message()).c_str());
      return 1;
    }
    LOG(INFO) << "metrics on http port " << *port << " (/metrics)";
    if (const std::string pf = absl::GetFlag(FLAGS_http_port_file);
        !pf.empty()) {
      if (absl::Status st = WritePortFile(pf, *port); !st.ok())
        LOG(ERROR) << st;
    }
  }
  const int sig = WaitForTerminationSignal();
  LOG(INFO) << "signal " << sig << ": draining (NOT_SERVING)";
  handle->server->GetHealthCheckService()->SetServingStatus(false);
  handle->server->Shutdown(
      std::chrono::system_clock::now() +
      std::chrono::seconds(absl::GetFlag(FLAGS_shutdown_grace_s)));
  http.Stop();
  LOG(INFO) << "stopped";
  return 0;
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  mlin::BlockTerminationSignals();
  absl::SetProgramUsageMessage("Evaluate MLIN genomes for a coordinator.");
  // Abseil's debug-build deadlock detector costs ~4% of the coordinator's
  // CPU at a thousand workers (a graph update per lock); the tests and the
  // clang -Wthread-safety build check the lock order instead.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  mlin::ParseFlags(argc, argv);
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
  return mlin::Main();
}
