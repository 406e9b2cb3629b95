// Evaluation on gRPC workers (the design card's farm-out).
//
// Workers are named by `targets` ("host:port"); a DNS name that resolves to
// several addresses counts as several workers, and names are re-resolved
// every `resolve_interval_s` so workers added mid-run join. Before use, each
// worker is probed (GetInfo) and refused, with a log line, if its numerics
// fingerprint differs from the coordinator's build.
//
// Dispatch runs on the thread that calls EvaluateAll, over one completion
// queue: at most a worker's capacity in flight on it, one genome per call, a
// deadline on every call sized from the work it carries. A call that fails
// or times out puts its genome back at the front of the queue (another worker
// takes it) and the worker is probed again with exponential backoff. The run
// goes on while one worker is alive and logs clearly while none is.
#ifndef MLIN_COORDINATOR_REMOTE_EVALUATOR_H_
#define MLIN_COORDINATOR_REMOTE_EVALUATOR_H_

#include <chrono>
#include <deque>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "coordinator/population_evaluator.h"
#include "grpcpp/grpcpp.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin {

// host:port entries -> concrete addresses (IPv4 preferred; IPv6 as [a]:p).
std::vector<std::string> ResolveTargets(
    const std::vector<std::string>& targets);

class RemoteEvaluator : public PopulationEvaluator {
 public:
  struct Options {
    std::vector<std::string> targets;
    double resolve_interval_s = 10;
    double min_deadline_s = 10;  // every call gets at least this
    double probe_timeout_s = 5;
    double max_backoff_s = 30;
    double recheck_interval_s = 30;  // re-probe live workers (numerics)
    int max_attempts = 100;          // per genome, before the run fails
    v1::WorkerInfo local;            // the coordinator's own fingerprint
    LifetimeConfig lifetime;
  };
  explicit RemoteEvaluator(Options options);
  ~RemoteEvaluator() override;

  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override;
  v1::WorkerList Workers() const override;
  int WorkersUp() const override;
  int64_t Retries() const override;

 private:
  using Clock = std::chrono::steady_clock;
  enum class State { kNew, kProbing, kUp, kDown, kRefused };
  struct Worker {
    std::string address;
    std::unique_ptr<v1::Worker::Stub> stub;
    State state = State::kNew;
    int capacity = 0;
    int in_flight = 0;
    int64_t evaluations = 0;
    int64_t failures = 0;
    int consecutive_failures = 0;
    Clock::time_point next_probe{};  // kDown / kRefused: when to probe again
    Clock::time_point next_check{};  // kUp: when to re-check its numerics
    bool probe_in_flight = false;
    std::string note;
  };
  struct Call;
  friend struct Call;

  void MaybeResolve(Clock::time_point now);
  void StartProbes(Clock::time_point now);
  void StartEvaluate(Worker* w, int job, const EvalJob& spec);
  void MarkFailed(Worker* w, const std::string& why, Clock::time_point now);

  Options options_;
  std::string lifetime_bytes_;  // the exported lifetime, serialized once
  double expected_seconds_per_task_;
  grpc::CompletionQueue cq_;
  std::set<Call*> outstanding_;  // owned; only the dispatch thread touches
  Clock::time_point last_resolve_{};
  mutable std::mutex mu_;  // guards workers_' fields read by Workers()
  std::vector<std::unique_ptr<Worker>> workers_;
  int64_t retries_ = 0;
  uint64_t epoch_ = 0;  // one per EvaluateAll; stale completions are dropped
  // Latencies of the successful calls of the last EvaluateAll.
  std::vector<double> latencies_ms_;
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_REMOTE_EVALUATOR_H_
