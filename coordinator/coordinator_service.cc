#include "coordinator/coordinator_service.h"

#include <chrono>
#include <thread>

namespace mlin {

grpc::Status CoordinatorServiceImpl::GetStatus(grpc::ServerContext*,
                                               const v1::StatusRequest*,
                                               v1::RunStatus* out) {
  *out = monitor_->Status();
  return grpc::Status::OK;
}

grpc::Status CoordinatorServiceImpl::Watch(
    grpc::ServerContext* ctx, const v1::WatchRequest*,
    grpc::ServerWriter<v1::RunStatus>* writer) {
  uint64_t seen = monitor_->version();
  auto last_sent = std::chrono::steady_clock::now();
  const v1::RunStatus first = monitor_->Status();
  if (!writer->Write(first)) return grpc::Status::OK;
  // A run that has already ended (a lingering coordinator) sends its final
  // status once and closes the stream: there is nothing more to wait for.
  if (first.state() == v1::RUN_STATE_FINISHED ||
      first.state() == v1::RUN_STATE_FAILED) {
    return grpc::Status::OK;
  }
  // Bounded waits: the loop re-checks cancellation and shutdown every 200 ms,
  // and sends at most ~20 updates per second.
  while (!ctx->IsCancelled() && !stopping_) {
    const uint64_t now_version =
        monitor_->WaitForChange(seen, std::chrono::milliseconds(200));
    if (now_version == seen) continue;
    const auto now = std::chrono::steady_clock::now();
    if (now - last_sent < std::chrono::milliseconds(50)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50) -
                                  (now - last_sent));
    }
    seen = monitor_->version();
    const v1::RunStatus s = monitor_->Status();
    if (!writer->Write(s)) break;
    last_sent = std::chrono::steady_clock::now();
    if (s.state() == v1::RUN_STATE_FINISHED ||
        s.state() == v1::RUN_STATE_FAILED)
      break;
  }
  return grpc::Status::OK;
}

grpc::Status CoordinatorServiceImpl::GetChampion(grpc::ServerContext*,
                                                 const v1::ChampionRequest*,
                                                 v1::Champion* out) {
  if (!monitor_->Champion(out)) {
    return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                        "no generation has completed yet");
  }
  return grpc::Status::OK;
}

grpc::Status CoordinatorServiceImpl::ListWorkers(grpc::ServerContext*,
                                                 const v1::WorkersRequest*,
                                                 v1::WorkerList* out) {
  *out = monitor_->Workers();
  return grpc::Status::OK;
}

}  // namespace mlin
