// The coordinator's gRPC face: status, a server-streaming watch, the
// champion and the worker list, all read from a run's RunMonitor, and the
// runs themselves (submit, list, cancel) where the coordinator hosts many.
// A RunHost says which runs there are: one (the single-run coordinator) or
// the service's (run_manager.h).
//
// Every method uses the callback API, so no call holds a thread while it
// waits: a Watch stream is a reactor that one broadcast thread feeds (the
// status is built once per change, at most ~20 times a second, and each
// stream is sent the newest; a client that does not read holds one pending
// status, never a queue). Open Watch streams are capped (`max_watchers`);
// past the cap a Watch is refused RESOURCE_EXHAUSTED at once, and GetStatus,
// health and the rest keep answering. Thread-safe.
#ifndef MLIN_COORDINATOR_COORDINATOR_SERVICE_H_
#define MLIN_COORDINATOR_COORDINATOR_SERVICE_H_

#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "coordinator/evolution.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin {

// The runs a coordinator serves. Thread-safe; a monitor it returns lives as
// long as the host.
class RunHost {
 public:
  virtual ~RunHost() = default;
  // The run named `run` (empty: the only one); NOT_FOUND or
  // INVALID_ARGUMENT, naming the field `run`, otherwise.
  virtual absl::StatusOr<const RunMonitor*> Find(
      const std::string& run) const = 0;
  virtual v1::WorkerList Workers() const = 0;
  virtual absl::StatusOr<v1::SubmitRunResponse> Submit(
      const v1::SubmitRunRequest& request) = 0;
  virtual v1::RunList List() const = 0;
  virtual absl::Status Cancel(const std::string& name) = 0;
  virtual absl::Status Pause(const std::string& name, bool paused) = 0;
  // The run dir of the run Find would return (empty: unknown).
  virtual std::string RunDir(const std::string& run) const = 0;
  // Whether it hosts many runs (--serve): /metrics then labels every run's
  // series with its name, and the dashboard lists the runs.
  virtual bool Hosts() const { return false; }
  // The runs whose series /metrics carries, at most `max`: those with work
  // left first, then those ended most recently (a bounded label set).
  virtual std::vector<std::string> MetricsRuns(int max) const { return {}; }
};

// The single-run coordinator's host: its one run; submitting and cancelling
// are refused (FAILED_PRECONDITION).
class SingleRunHost : public RunHost {
 public:
  explicit SingleRunHost(const RunMonitor* monitor, std::string run_dir = "")
      : monitor_(monitor), run_dir_(std::move(run_dir)) {}
  absl::StatusOr<const RunMonitor*> Find(const std::string& run) const override;
  v1::WorkerList Workers() const override { return monitor_->Workers(); }
  absl::StatusOr<v1::SubmitRunResponse> Submit(
      const v1::SubmitRunRequest& request) override;
  v1::RunList List() const override;
  absl::Status Cancel(const std::string& name) override;
  absl::Status Pause(const std::string& name, bool paused) override;
  std::string RunDir(const std::string&) const override { return run_dir_; }

 private:
  const RunMonitor* monitor_;
  const std::string run_dir_;
};

class CoordinatorServiceImpl final : public v1::Coordinator::CallbackService {
 public:
  static constexpr int kDefaultMaxWatchers = 256;
  explicit CoordinatorServiceImpl(const RunMonitor* monitor,
                                  int max_watchers = kDefaultMaxWatchers);
  explicit CoordinatorServiceImpl(RunHost* host,
                                  int max_watchers = kDefaultMaxWatchers);
  ~CoordinatorServiceImpl() override;

  // Ends open Watch streams (OK), refuses new ones and joins the broadcast
  // thread (at shutdown, before the server's Shutdown, which waits for every
  // stream to end, and before the monitor's evaluator is freed).
  void Stop();

  grpc::ServerUnaryReactor* GetStatus(grpc::CallbackServerContext* ctx,
                                      const v1::StatusRequest* request,
                                      v1::RunStatus* out) override;
  grpc::ServerWriteReactor<v1::RunStatus>* Watch(
      grpc::CallbackServerContext* ctx,
      const v1::WatchRequest* request) override;
  grpc::ServerUnaryReactor* GetChampion(grpc::CallbackServerContext* ctx,
                                        const v1::ChampionRequest* request,
                                        v1::Champion* out) override;
  grpc::ServerUnaryReactor* ListWorkers(grpc::CallbackServerContext* ctx,
                                        const v1::WorkersRequest*,
                                        v1::WorkerList* out) override;
  grpc::ServerUnaryReactor* SubmitRun(grpc::CallbackServerContext* ctx,
                                      const v1::SubmitRunRequest* request,
                                      v1::SubmitRunResponse* out) override;
  grpc::ServerUnaryReactor* ListRuns(grpc::CallbackServerContext* ctx,
                                     const v1::ListRunsRequest*,
                                     v1::RunList* out) override;
  grpc::ServerUnaryReactor* CancelRun(grpc::CallbackServerContext* ctx,
                                      const v1::CancelRunRequest* request,
                                      v1::CancelRunResponse*) override;
  grpc::ServerUnaryReactor* PauseRun(grpc::CallbackServerContext* ctx,
                                     const v1::PauseRunRequest* request,
                                     v1::PauseRunResponse*) override;

  int watchers() const;

  // Under mutual TLS: SubmitRun and CancelRun only from a peer whose
  // certificate's common name is `cn` (a client's, not a worker's or
  // another node's); others are refused PERMISSION_DENIED. Empty (the
  // default, and without TLS): anyone who can connect.
  void set_submit_cn(std::string cn) { submit_cn_ = std::move(cn); }

  class WatchReactor;  // one open Watch stream

 private:
  void Broadcast();  // the broadcast thread
  // set_submit_cn's check of the caller of `method`.
  absl::Status CheckSubmitter(grpc::CallbackServerContext* ctx,
                              const char* method) const;
  void Remove(WatchReactor* w);

  std::unique_ptr<SingleRunHost> own_host_;  // the monitor constructor's
  RunHost* host_;
  std::string submit_cn_;
  const int max_watchers_;
  mutable absl::Mutex mu_;
  // Each open stream and the monitor of the run it watches.
  absl::flat_hash_map<WatchReactor*, const RunMonitor*> watchers_
      ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  absl::Mutex join_mu_;  // Stop may be called twice (and at destruction)
  std::thread broadcaster_ ABSL_GUARDED_BY(join_mu_);
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_COORDINATOR_SERVICE_H_
