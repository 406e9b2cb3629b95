// The coordinator's gRPC face: status, a server-streaming watch, the
// champion and the worker list, all read from a RunMonitor.
#ifndef MLIN_COORDINATOR_COORDINATOR_SERVICE_H_
#define MLIN_COORDINATOR_COORDINATOR_SERVICE_H_

#include <atomic>

#include "coordinator/evolution.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin {

class CoordinatorServiceImpl final : public v1::Coordinator::Service {
 public:
  explicit CoordinatorServiceImpl(const RunMonitor* monitor)
      : monitor_(monitor) {}

  // Ends open Watch streams (at shutdown).
  void Stop() { stopping_ = true; }

  grpc::Status GetStatus(grpc::ServerContext*, const v1::StatusRequest*,
                         v1::RunStatus* out) override;
  grpc::Status Watch(grpc::ServerContext* ctx, const v1::WatchRequest*,
                     grpc::ServerWriter<v1::RunStatus>* writer) override;
  grpc::Status GetChampion(grpc::ServerContext*, const v1::ChampionRequest*,
                           v1::Champion* out) override;
  grpc::Status ListWorkers(grpc::ServerContext*, const v1::WorkersRequest*,
                           v1::WorkerList* out) override;

 private:
  const RunMonitor* monitor_;
  std::atomic<bool> stopping_{false};
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_COORDINATOR_SERVICE_H_
