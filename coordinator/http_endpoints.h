// The coordinator's HTTP face (--http_listen): the live dashboard at /, its
// JSON API, and /metrics for Prometheus. Everything is read from the
// RunMonitor and the run dir; nothing here changes the run.
//
//   /                  the dashboard (http/dashboard.html)
//   /metrics           Prometheus text format (CoordinatorMetrics)
//   /api/status        the RunStatus as JSON (as mlinctl status, in full)
//   /api/generations   metrics.jsonl as a JSON array; ?since=N skips the
//                      first N generations
//   /api/workers       the WorkerList as JSON
//   /api/config        the run's resolved config.textproto
//   /api/runs          the runs (RunList) as JSON
//
// On a coordinator that hosts many runs (--serve) /api/status,
// /api/generations and /api/config take ?run=NAME (400 naming `run` when
// several runs and none is named, 404 for a name unknown), and /metrics
// carries every listed run's series with a `run` label: the runs with work
// left, then the most recently ended, kMetricsRuns at most (a bounded
// label set), beside the fleet's worker series and the runs by state.
#ifndef MLIN_COORDINATOR_HTTP_ENDPOINTS_H_
#define MLIN_COORDINATOR_HTTP_ENDPOINTS_H_

#include <memory>
#include <string>

#include "coordinator/coordinator_service.h"
#include "coordinator/evolution.h"
#include "http/http_server.h"
#include "mlin/v1/service.pb.h"

namespace mlin {

// Registers every endpoint above on `server` (before its Start), for one
// run, or for a RunHost's runs.
void AddCoordinatorEndpoints(HttpServer* server, const RunMonitor* monitor,
                             const std::string& run_dir,
                             const v1::WorkerInfo& local);
void AddRunHostEndpoints(HttpServer* server,
                         std::shared_ptr<const RunHost> host,
                         const v1::WorkerInfo& local);

// The most runs /metrics lists on a coordinator that hosts many.
inline constexpr int kMetricsRuns = 64;

// The /metrics page of a RunHost that hosts many runs (testable alone).
std::string ServiceMetrics(const RunHost& host, const v1::WorkerInfo& local,
                           int max_runs);

// The /metrics page for one status and worker list (testable alone).
std::string CoordinatorMetrics(const v1::RunStatus& status,
                               const v1::WorkerList& workers,
                               const v1::WorkerInfo& local);

// metrics.jsonl's complete lines from generation `since` on, as a JSON array.
std::string GenerationsJson(const std::string& metrics_jsonl, long long since);

}  // namespace mlin

#endif  // MLIN_COORDINATOR_HTTP_ENDPOINTS_H_
