// How the coordinator gets a generation evaluated. Two implementations behind
// one interface: `LocalEvaluator` (the coordinator's own threads; the
// embedded default) and `RemoteEvaluator` (gRPC workers, remote_evaluator.h).
// Both compute the same numbers: the genome, its tasks and their seeds fully
// determine a result.
#ifndef MLIN_COORDINATOR_POPULATION_EVALUATOR_H_
#define MLIN_COORDINATOR_POPULATION_EVALUATOR_H_

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "mlin/v1/service.pb.h"

namespace mlin {

struct EvalJob {
  int slot = 0;
  // The genome: its parameters, or (remote evaluation) its lineage, which
  // the workers rebuild; when both are set the lineage goes on the wire.
  const Genome* genome = nullptr;
  const LineageNode* lineage = nullptr;
  std::vector<TaskSpec> tasks;
  // Spot-check replication: evaluate twice, on two different workers, and
  // compare bit for bit (remote evaluation only; see remote_evaluator.h).
  bool verify = false;
};

// Dispatch counters for the progress API (cumulative).
// Upper bounds (seconds) of the evaluation-latency histogram's buckets.
inline constexpr double kLatencyBoundsSeconds[] = {
    0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 300};
inline constexpr int kLatencyBuckets =
    sizeof(kLatencyBoundsSeconds) / sizeof(kLatencyBoundsSeconds[0]) + 1;

// A histogram over kLatencyBoundsSeconds (counts per bucket, not
// cumulative; the last bucket is above every bound).
struct LatencyHistogram {
  int64_t counts[kLatencyBuckets] = {};
  double sum_seconds = 0;
  void Add(double seconds);
};

struct EvaluatorCounters {
  int64_t lineage_jobs = 0;        // answers to lineage jobs
  int64_t mutations_replayed = 0;  // mutation steps the workers replayed
  int64_t wire_bytes = 0;          // request bytes sent
  int64_t wire_jobs = 0;           // genomes in those requests
  // Lineage jobs sent from a genome their worker holds (only the steps
  // after it), and the answers that said it no longer held it.
  int64_t based_jobs = 0;
  int64_t base_misses = 0;
  // Remote: each Evaluate call's round trip; local threads: each genome.
  LatencyHistogram latency;
};

class PopulationEvaluator {
 public:
  virtual ~PopulationEvaluator() = default;
  // Evaluates every job; (*results)[i] belongs to jobs[i]. `progress(done)` is
  // called from the evaluating thread as results arrive. An error means the
  // run cannot go on.
  virtual absl::Status EvaluateAll(
      const std::vector<EvalJob>& jobs, std::vector<GenomeResult>* results,
      const std::function<void(int)>& progress) = 0;
  // Thread-safe views for the progress API.
  virtual v1::WorkerList Workers() const = 0;
  virtual int WorkersUp() const = 0;
  virtual int64_t Retries() const = 0;
  // Replicated evaluations settled, and answers found to disagree (cumulative
  // over this evaluator's life).
  virtual int64_t Verifications() const { return 0; }
  virtual int64_t Mismatches() const { return 0; }
  // What the operator should know now (why the run waits; a warning), or "".
  virtual std::string Note() const { return ""; }
  // What stays true of the run's results once said (a liar caught after
  // its answers were believed), or "": unlike Note, never cleared.
  virtual std::string Warning() const { return ""; }
  // Whether jobs must carry the parameters (local threads) or may carry
  // only lineages (remote workers rebuild them).
  virtual bool NeedsGenomes() const { return true; }
  virtual void Counters(EvaluatorCounters* out) const { *out = {}; }
};

class LocalEvaluator : public PopulationEvaluator {
 public:
  LocalEvaluator(const LifetimeConfig& lifetime, int threads, int max_tasks);
  ~LocalEvaluator() override;

  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override;
  v1::WorkerList Workers() const override;
  int WorkersUp() const override { return 1; }
  int64_t Retries() const override { return 0; }
  void Counters(EvaluatorCounters* out) const override;

 private:
  std::vector<std::unique_ptr<GenomeEvaluator>> evaluators_;
  std::atomic<int64_t> evaluations_{0};
  mutable absl::Mutex latency_mu_;
  LatencyHistogram latency_ ABSL_GUARDED_BY(latency_mu_);
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_POPULATION_EVALUATOR_H_
