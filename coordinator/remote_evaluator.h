// Evaluation on gRPC workers: a facade over the
// dispatch parts in coordinator/dispatch/, which it wires together:
//  - pool.h: the workers (name resolution, probing, back-off, states);
//  - transport.h: unary calls and streams over one completion queue, the
//    call trace;
//  - scheduler.h: which jobs go where and how many per call (call_sizing.h),
//    stealing;
//  - verifier.h: the result checks, replication, the audit, arbitration and
//    quarantine.
// The parts hold no lifetime of their own: each EvaluateAll's Generation
// carries this run's (dispatch::RunConfig, made from Options::lifetime).
//
// Workers are named by `targets` ("host:port"); a DNS name that resolves to
// several addresses counts as several workers, and names are re-resolved
// every `resolve_interval_s` so workers added mid-run join. Before use, each
// worker is probed (GetInfo) and refused, with a log line, if its numerics
// fingerprint differs from the coordinator's build.
//
// Dispatch runs on the thread that calls EvaluateAll, over one completion
// queue. A call carries genomes (lineages where the job has one, else the
// parameters), as many as call_sizing.h says: whole rounds of the worker's
// slots up to when the generation should end, once workers are timed; a
// worker holds at most two calls; a child goes first to the worker that
// evaluated its parent (its lineage cache holds it). Every call has a
// deadline sized from the work it carries and the work queued before it. A
// call that fails or times out puts its genomes back at the front of the
// queue (another worker takes them) and the worker is probed again with
// exponential backoff. The run
// goes on while one worker is alive and logs clearly while none is.
//
// No answer is believed unchecked (the volunteer-computing stance: a worker
// may be broken or lying):
//  - Every answer passes CheckGenomeResult (shape, ranges, no infinity, the
//    fitness sums), one per job of the call, and names the genome it
//    evaluated (ParamHash and learning rate) where the coordinator knows it.
//    One that does not is a fault: the worker is quarantined for the run and
//    everything it returned in this EvaluateAll is computed again elsewhere. So
//    is an INVALID_ARGUMENT for a request that passes the coordinator's own
//    validation, run when a worker refuses a call (ValidateOwnRequest: the
//    worker's checks; a request that fails them ends the run instead).
//  - A job with `verify` set, and any job whose first answer is NaN, needs
//    two answers from different workers that agree bit for bit (fitness is
//    deterministic). When they differ, the coordinator evaluates the genome
//    itself and quarantines every worker that disagrees with it; when all
//    differ the run stops with an error. When no other worker can take the
//    second evaluation, the coordinator computes it itself.
//  - When every known worker is quarantined, EvaluateAll fails.
//
// Thread-safety: EvaluateAll runs on one thread at a time; Workers(),
// WorkersUp(), Retries(), Verifications() and Mismatches() may be called from
// any thread.
#ifndef MLIN_COORDINATOR_REMOTE_EVALUATOR_H_
#define MLIN_COORDINATOR_REMOTE_EVALUATOR_H_

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "coordinator/dispatch/pool.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "coordinator/dispatch/run_config.h"
#include "coordinator/dispatch/scheduler.h"
#include "coordinator/dispatch/slot_broker.h"
#include "coordinator/dispatch/transport.h"
#include "coordinator/dispatch/verifier.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin {

// ResolveTargets (host:port entries -> addresses): dispatch/pool.h.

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
    // Most jobs per call (<= kMaxJobsPerRequest); 0: exactly the worker's
    // capacity.
    int max_jobs_per_call = 64;
    // Batches go over one EvaluateStream per worker that serves it
    // (WorkerInfo.streams) rather than one Evaluate call each: the same
    // requests and answers, without gRPC's per-call cost. A stream call's
    // deadline is the coordinator's own timer; a call past it breaks the
    // worker's stream (its other calls fail as a unary call's would, and the
    // worker is probed again).
    bool use_streams = true;
    // Benchmarks (bench/coordinator_scale.py --trace): appends a line per
    // answered call after each EvaluateAll: its EvaluateAll's number, its
    // stream call id (0 on a unary call), and when it was sent and
    // answered, in steady-clock nanoseconds (CLOCK_MONOTONIC: comparable
    // with another process's on the same host).
    std::string call_trace_path;
    v1::WorkerInfo local;  // the coordinator's own fingerprint
    LifetimeConfig lifetime;
    // A run of several sharing one fleet (mlin_coordinator --serve): the
    // broker deals it its slots, and a worker quarantined by any run is
    // quarantined for this one (slot_broker.h). Null: the fleet is the
    // run's alone.
    dispatch::SlotBroker* broker = nullptr;
    std::string run_name;
    dispatch::SlotBroker::Share share;
    // Set: EvaluateAll stops, CANCELLED, within one dispatch round.
    const std::atomic<bool>* cancel = nullptr;
  };
  explicit RemoteEvaluator(Options options);
  ~RemoteEvaluator() override;

  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override;
  v1::WorkerList Workers() const override;
  int WorkersUp() const override;
  int64_t Retries() const override;
  int64_t Verifications() const override;
  int64_t Mismatches() const override;
  std::string Note() const override;
  std::string Warning() const override;
  void Counters(EvaluatorCounters* out) const override;
  bool NeedsGenomes() const override { return false; }

 private:
  using Clock = dispatch::Clock;
  using Call = dispatch::Call;
  using Generation = dispatch::Generation;
  using Worker = dispatch::Worker;

  void MaybeResolve(Clock::time_point now) ABSL_LOCKS_EXCLUDED(mu_);
  void StartProbes(Clock::time_point now) ABSL_LOCKS_EXCLUDED(mu_);
  // The dispatch state of a new EvaluateAll, and what happened since the
  // last one (a stream that died between generations, say) handled.
  absl::Status BeginGeneration(const std::vector<EvalJob>& jobs,
                               std::vector<GenomeResult>* results,
                               Generation* gen) ABSL_LOCKS_EXCLUDED(mu_);
  // One dispatch round: resolution, probes, calls on every worker with
  // room, and the jobs only the coordinator can take now computed here.
  absl::Status DispatchRound(Generation* gen,
                             const std::function<void(int)>& report)
      ABSL_LOCKS_EXCLUDED(mu_);
  // Completions for up to 100 ms, then the streams' deadlines.
  absl::Status WaitForEvents(Generation* gen,
                             const std::function<void(int)>& report)
      ABSL_LOCKS_EXCLUDED(mu_);
  // A run sharing the fleet: the fleet-wide quarantine both ways, the run's
  // demand told and its grants applied to the workers' capacities.
  void ApplyBroker(Generation* gen) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The generation's logs (latencies, lineage and wire figures, timings)
  // and the call trace.
  void EndGeneration() ABSL_LOCKS_EXCLUDED(mu_);
  // Sends `batch` (job indices) to `w` as one call.
  absl::Status StartCall(Worker* w, std::vector<int> batch, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Starts calls on every worker with room.
  absl::Status Dispatch(Generation* gen) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Jobs no worker may take (into `here`), every worker quarantined (an
  // error), or no worker up (a note and a log line).
  absl::Status FindStranded(Generation* gen, std::vector<int>* here,
                            Clock::time_point now)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // A finished call (answered, failed or timed out): handled, its response
  // kept for reuse. `done_now`: the generation's settled jobs.
  absl::Status Complete(std::unique_ptr<Call> c, Generation* gen, int* done_now)
      ABSL_LOCKS_EXCLUDED(mu_);
  void HandleProbe(const Call& c, Clock::time_point t, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status HandleEvaluate(const Call& c, Clock::time_point t,
                              Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status HandleFailedCall(const Call& c, Clock::time_point t,
                                Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // INVALID_ARGUMENT or DATA_LOSS: the coordinator's own validation or
  // rebuild decides whose fault it is.
  absl::Status HandleRefusal(const Call& c, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status HandleAnswers(const Call& c, Clock::time_point t,
                             Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // One completion-queue event.
  absl::Status HandleEvent(void* tag, bool ok, Generation* gen, int* done_now)
      ABSL_LOCKS_EXCLUDED(mu_);
  // The coordinator's own evaluation of job j, with mu_ released meanwhile
  // (a lifetime takes a while: let the monitors read).
  absl::StatusOr<GenomeResult> EvaluateHereUnlocked(const Generation& gen,
                                                    int j)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  Options options_;
  int broker_id_ = 0;                 // options_.broker's id for this run
  const dispatch::RunConfig run_;     // this run's: every Generation carries it
  dispatch::Arbiter arbiter_{&run_};  // this run's; the dispatch thread's
  uint64_t epoch_ = 0;  // one per EvaluateAll; stale completions are dropped
  mutable absl::Mutex mu_;
  // The Worker objects' fields are guarded by mu_ too (read by Workers()).
  dispatch::WorkerPool pool_ ABSL_GUARDED_BY(mu_);
  dispatch::Scheduler scheduler_ ABSL_GUARDED_BY(mu_);
  dispatch::Verifier verifier_ ABSL_GUARDED_BY(mu_);
  int64_t retries_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t replayed_ ABSL_GUARDED_BY(mu_) = 0;      // mutations, all jobs
  int64_t lineage_jobs_ ABSL_GUARDED_BY(mu_) = 0;  // answers to lineage jobs
  int64_t replayed_logged_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t lineage_jobs_logged_ ABSL_GUARDED_BY(mu_) = 0;
  // Lineage jobs sent from a genome their worker holds, and the answers
  // that said it no longer did (the job then went whole).
  int64_t based_jobs_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t base_misses_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t based_jobs_logged_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t base_misses_logged_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t wire_bytes_ ABSL_GUARDED_BY(mu_) = 0;    // request bytes sent
  int64_t wire_jobs_ ABSL_GUARDED_BY(mu_) = 0;     // genomes in them
  LatencyHistogram latency_ ABSL_GUARDED_BY(mu_);  // answered calls
  // The dispatch thread's. Last: destroyed first, while the workers it
  // drains are still there.
  dispatch::Transport transport_{&mu_};
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_REMOTE_EVALUATOR_H_
