// The coordinator's main loop: the GA of common/ga.h over a
// PopulationEvaluator, with a metrics line, kept genomes and an atomic
// checkpoint after every generation (coordinator/run_store.h), and progress
// published to a RunMonitor for the gRPC service.
//
// Resume: the checkpoint holds the parents of the last completed generation;
// every random stream is derived from (run seed, generation, slot), so the
// next population is rebuilt bit for bit and the run continues exactly.
#ifndef MLIN_COORDINATOR_EVOLUTION_H_
#define MLIN_COORDINATOR_EVOLUTION_H_

#include <condition_variable>
#include <mutex>
#include <string>

#include "absl/status/status.h"
#include "common/experiment_config.h"
#include "coordinator/population_evaluator.h"
#include "coordinator/run_store.h"
#include "mlin/v1/service.pb.h"

namespace mlin {

// Progress shared between the evolution loop (writer) and the service
// (readers). Thread-safe.
class RunMonitor {
 public:
  void Update(const std::function<void(v1::RunStatus*)>& f);
  v1::RunStatus Status() const;
  // Blocks until the status version passes `seen` or `timeout` elapses;
  // returns the current version.
  uint64_t WaitForChange(uint64_t seen,
                         std::chrono::milliseconds timeout) const;
  uint64_t version() const;

  void SetChampion(const v1::Champion& c);
  bool Champion(v1::Champion* out) const;

  void SetEvaluator(const PopulationEvaluator* e);
  v1::WorkerList Workers() const;

 private:
  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
  v1::RunStatus status_;                            // guarded by mu_
  uint64_t version_ = 0;                            // guarded by mu_
  v1::Champion champion_;                           // guarded by mu_
  bool has_champion_ = false;                       // guarded by mu_
  const PopulationEvaluator* evaluator_ = nullptr;  // guarded by mu_
};

// The JSON metrics line of one generation (floats round-trip: %.17g).
struct GenerationMetrics {
  int generation = 0;
  FitnessStats fitness;
  double best_eval_return = 0;
  int best_violations = 0;
  int best_slot = 0;
  int best_reached = 0;  // tasks whose deterministic episode reached the goal
  double sigma_m = 0;
  double lr_best = 0, lr_mean = 0;
  int64_t evaluations = 0;  // cumulative
  int64_t retries = 0;      // cumulative
  int workers = 0;
  double seconds = 0;
};
std::string MetricsJson(const GenerationMetrics& m);

class EvolutionRun {
 public:
  EvolutionRun(Experiment experiment, RunStore* store,
               PopulationEvaluator* evaluator, RunMonitor* monitor);

  // Runs to the last generation. `resume_from` continues after a checkpoint.
  absl::Status Run(const v1::Checkpoint* resume_from);

 private:
  Experiment x_;
  RunStore* store_;
  PopulationEvaluator* evaluator_;
  RunMonitor* monitor_;
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_EVOLUTION_H_
