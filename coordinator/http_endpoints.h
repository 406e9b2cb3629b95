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
#ifndef MLIN_COORDINATOR_HTTP_ENDPOINTS_H_
#define MLIN_COORDINATOR_HTTP_ENDPOINTS_H_

#include <string>

#include "coordinator/evolution.h"
#include "http/http_server.h"
#include "mlin/v1/service.pb.h"

namespace mlin {

// Registers every endpoint above on `server` (before its Start).
void AddCoordinatorEndpoints(HttpServer* server, const RunMonitor* monitor,
                             const std::string& run_dir,
                             const v1::WorkerInfo& local);

// The /metrics page for one status and worker list (testable alone).
std::string CoordinatorMetrics(const v1::RunStatus& status,
                               const v1::WorkerList& workers,
                               const v1::WorkerInfo& local);

// metrics.jsonl's complete lines from generation `since` on, as a JSON array.
std::string GenerationsJson(const std::string& metrics_jsonl, long long since);

}  // namespace mlin

#endif  // MLIN_COORDINATOR_HTTP_ENDPOINTS_H_
