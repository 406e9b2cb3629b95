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
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "common/cli/cli.h"
#include "common/cli/server_init.h"
#include "common/evolution/numerics.h"
#include "glog/logging.h"
#include "http/http_server.h"
#include "http/prometheus.h"
#include "mlin/v1/service.grpc.pb.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"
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

// Every flag, read when the struct is made (once, in Main).
struct WorkerFlags {
  std::string listen = absl::GetFlag(FLAGS_listen),
              port_file = absl::GetFlag(FLAGS_port_file);
  std::string http_listen = absl::GetFlag(FLAGS_http_listen),
              http_port_file = absl::GetFlag(FLAGS_http_port_file);
  uint64_t numerics_hash_override = absl::GetFlag(FLAGS_testonly_numerics_hash);
  int threads = absl::GetFlag(FLAGS_threads),  // 0: the machine's cores
      max_queue = absl::GetFlag(FLAGS_max_queue),
      max_streams = absl::GetFlag(FLAGS_max_streams);
  int cache_mb = absl::GetFlag(FLAGS_lineage_cache_mb),
      shutdown_grace_s = absl::GetFlag(FLAGS_shutdown_grace_s);
};

// TLS, and every numeric flag in its range; errors name the flag.
absl::Status ValidateFlags(const WorkerFlags& f) {
  if (absl::Status st = ConfigureTlsFromFlags(); !st.ok()) return st;
  if (f.threads < 0 || f.threads > kMaxWorkerThreads) {
    return absl::InvalidArgumentError(absl::StrCat("--threads=", f.threads,
                                                   " is out of range [0, ",
                                                   kMaxWorkerThreads, "]"));
  }
  if (f.max_queue < -1 || f.max_queue > 1024) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--max_queue=", f.max_queue, " is out of range [-1, 1024]"));
  }
  if (f.max_streams < 0 || f.max_streams > 4096) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--max_streams=", f.max_streams, " is out of range [0, 4096]"));
  }
  return CheckLineageCacheMb(f.cache_mb);
}

// The gRPC server's bounds for `admitted` calls at once.
ServerOptions WorkerServerOptions(int admitted) {
  ServerOptions o;
  // Threads for the synchronous methods (GetInfo, health, reflection); the
  // evaluations run on the service's own pool of --threads.
  o.max_threads = 8;
  // gRPC's buffers for the requests it may hold at once (admitted calls and
  // a few being refused), each at most kMaxMessageBytes.
  o.max_memory_bytes = static_cast<int64_t>(admitted + 4) * kMaxMessageBytes;
  // One connection (a coordinator's) needs a stream and a few calls; a
  // client's data beyond what the service reads waits in its own buffers.
  o.max_concurrent_streams = 2 * admitted + 8;
  o.stream_lookahead_bytes = 256 << 10;
  return o;
}

// /metrics on --http_listen (empty: off).
absl::Status StartMetrics(const WorkerFlags& f, const WorkerServiceImpl* impl,
                          const EvaluationService* service,
                          const v1::WorkerInfo& info, HttpServer* http) {
  if (f.http_listen.empty()) return absl::OkStatus();
  http->Get("/metrics", [impl, service, info](const HttpRequest&) {
    HttpResponse r;
    r.content_type = kPrometheusContentType;
    r.body =
        WorkerMetrics(impl->GetCounters(), info, service->mutations_replayed(),
                      service->base_misses());
    return r;
  });
  auto port = http->Start(f.http_listen);
  if (!port.ok()) return port.status();
  LOG(INFO) << "metrics on http port " << *port << " (/metrics)";
  if (!f.http_port_file.empty()) {
    if (absl::Status st = WritePortFile(f.http_port_file, *port); !st.ok())
      LOG(ERROR) << st;
  }
  return absl::OkStatus();
}

// Serves until SIGTERM/SIGINT, then drains: health NOT_SERVING, what is in
// flight finishes (up to --shutdown_grace_s).
int Serve(const WorkerFlags& f) {
  const int threads = f.threads == 0
                          ? std::max(1u, std::thread::hardware_concurrency())
                          : f.threads;
  EvaluationService service(threads, int64_t{f.cache_mb} << 20);
  WorkerServiceImpl impl(&service, f.max_queue, f.numerics_hash_override);
  if (f.max_streams > 0) impl.set_max_streams(f.max_streams);
  const int admitted = threads + (f.max_queue < 0 ? threads : f.max_queue);
  auto handle = StartServer(f.listen, {&impl}, kMaxMessageBytes,
                            WorkerServerOptions(admitted));
  if (!handle.ok()) {
    std::fprintf(stderr, "mlin_worker: %s\n",
                 std::string(handle.status().message()).c_str());
    return 1;
  }
  const v1::WorkerInfo info = LocalWorkerInfo(threads, service.cache_bytes());
  LOG(INFO) << "mlin_worker " << info.version() << " serving on port "
            << handle->port << " (" << f.listen << "), " << threads
            << " threads, lineage cache " << f.cache_mb << " MiB, "
            << NumericsDescription(info.numerics_hash()) << ", " << info.isa();
  if (!f.port_file.empty()) {
    absl::Status st = WritePortFile(f.port_file, handle->port);
    if (!st.ok()) LOG(ERROR) << st;
  }
  HttpServer http;
  if (absl::Status st = StartMetrics(f, &impl, &service, info, &http);
      !st.ok()) {
    std::fprintf(stderr, "mlin_worker: %s\n",
                 std::string(st.message()).c_str());
    return 1;
  }
  const int sig = WaitForTerminationSignal();
  LOG(INFO) << "signal " << sig << ": draining (NOT_SERVING)";
  handle->server->GetHealthCheckService()->SetServingStatus(false);
  handle->server->Shutdown(std::chrono::system_clock::now() +
                           std::chrono::seconds(f.shutdown_grace_s));
  http.Stop();
  LOG(INFO) << "stopped";
  return 0;
}

// Exit codes: 2 for a flag out of range, 1 when the servers cannot start,
// 0 after a drain.
int Main() {
  const WorkerFlags flags;
  if (absl::Status st = ValidateFlags(flags); !st.ok()) {
    std::fprintf(stderr, "%s\n", std::string(st.message()).c_str());
    return 2;
  }
  return Serve(flags);
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  mlin::BlockTerminationSignals();
  mlin::InitServerProcess(argc, argv,
                          "Evaluate MLIN genomes for a coordinator.");
  return mlin::Main();
}
