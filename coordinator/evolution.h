// The coordinator's main loop: the GA of common/evolution/ga.h over a
// PopulationEvaluator, with a metrics line, kept genomes and an atomic
// checkpoint after every generation (coordinator/run_store.h), and progress
// published to a RunMonitor for the gRPC service.
//
// The population is kept as lineages (common/evolution/lineage.h): a genome is
// its init and the MakeChild steps that made it. Remote workers get lineages
// and rebuild them; only local threads need the parameters, and only then are
// they materialised here. The champion is rebuilt from its lineage.
//
// Resume: the checkpoint holds the lineages of the parents of the last
// completed generation (coordinator/ancestry.h); every random stream is
// derived from (run seed, generation, slot), so the next population is
// rebuilt bit for bit and the run continues exactly.
#ifndef MLIN_COORDINATOR_EVOLUTION_H_
#define MLIN_COORDINATOR_EVOLUTION_H_

#include <chrono>
#include <functional>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "common/evolution/lineage.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "coordinator/run_store.h"
#include "mlin/v1/service.pb.h"
#include "wire/experiment_config.h"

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

  // The evaluator whose workers Workers() lists (null: none). Setting
  // another waits for a Workers() call in progress.
  void SetEvaluator(const PopulationEvaluator* e);
  v1::WorkerList Workers() const;

 private:
  mutable absl::Mutex mu_;
  v1::RunStatus status_ ABSL_GUARDED_BY(mu_);
  uint64_t version_ ABSL_GUARDED_BY(mu_) = 0;
  v1::Champion champion_ ABSL_GUARDED_BY(mu_);
  bool has_champion_ ABSL_GUARDED_BY(mu_) = false;
  mutable absl::Mutex evaluator_mu_;
  const PopulationEvaluator* evaluator_ ABSL_GUARDED_BY(evaluator_mu_) =
      nullptr;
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
  int64_t evaluations = 0;    // cumulative
  int64_t retries = 0;        // cumulative
  int64_t verifications = 0;  // cumulative: replicated evaluations settled
  int64_t mismatches = 0;     // cumulative: answers that disagreed
  int workers = 0;
  double seconds = 0;
  // RunStatus.warning so far ("warning" in the line only when set).
  std::string warning;
};
std::string MetricsJson(const GenerationMetrics& m);

// Every field of a loaded checkpoint checked against the run's GA settings
// (a checksum proves only that the bytes are what was written, not that a
// writer was sane). Errors are DataLoss and name the field.
absl::Status ValidateCheckpoint(const v1::Checkpoint& c, const GaConfig& ga);

class EvolutionRun {
 public:
  EvolutionRun(Experiment experiment, RunStore* store,
               PopulationEvaluator* evaluator, RunMonitor* monitor);
  // Spot-check replication: the fraction of each generation's genomes that
  // the evaluator evaluates twice (SlotsToVerify). Default 0.
  void set_verify_fraction(double f) { verify_fraction_ = f; }
  // Benchmarks only: rebuild champions without checking their stored hashes.
  void set_unchecked_champion(bool u) { unchecked_champion_ = u; }
  // Called with each generation's metrics once its checkpoint is written
  // (e.g. the TensorBoard writer). Runs on the evolution's thread.
  void set_on_generation(std::function<void(const GenerationMetrics&)> f) {
    on_generation_ = std::move(f);
  }

  // Runs to the last generation. `resume_from` continues after a checkpoint.
  absl::Status Run(const v1::Checkpoint* resume_from);

 private:
  // What the loop carries from one generation to the next (evolution.cc).
  struct Loop;
  // The first generation to run and its population: a fresh run's, or the
  // one bred from `resume_from`'s parents (validated first); metrics lines
  // past the checkpoint are dropped.
  absl::Status Start(const v1::Checkpoint* resume_from, Loop* loop);
  // Generation `g`: evaluated, checked, its metrics line, kept genomes and
  // checkpoint written, progress published, the next population bred.
  absl::Status Step(int g, Loop* loop);
  // Step's parts, in the order they run.
  absl::Status Evaluate(int g, Loop* loop, double* eval_cpu);
  GenerationMetrics Summarise(int g, const std::vector<double>& fitness,
                              int best,
                              std::chrono::steady_clock::time_point t0,
                              Loop* loop) const;
  absl::StatusOr<std::shared_ptr<const Genome>> SaveResults(
      int g, const GenerationMetrics& m, const Loop& loop);
  absl::Status SaveCheckpoint(
      int g, const GenerationMetrics& m, const std::vector<double>& fitness,
      const std::vector<int>& order, Loop* loop,
      std::vector<std::shared_ptr<const LineageNode>>* parent_nodes,
      std::vector<Genome>* parents);
  void Publish(int g, const GenerationMetrics& m, double best_fitness,
               const Genome& best_genome, Loop* loop);
  // The generation's log line; returns the thread CPU at its end.
  double LogGeneration(int g, const GenerationMetrics& m, double eval_cpu,
                       Loop* loop) const;
  // The next population from the ranked parents of `generation`: lineages,
  // and parameters when `parents` (their genomes) is not empty.
  void Breed(
      int generation,
      const std::vector<std::shared_ptr<const LineageNode>>& parent_nodes,
      const std::vector<Genome>& parents,
      std::vector<std::shared_ptr<const LineageNode>>* nodes,
      std::vector<Genome>* population) const;

  Experiment x_;
  RunStore* store_;
  PopulationEvaluator* evaluator_;
  RunMonitor* monitor_;
  double verify_fraction_ = 0;
  bool unchecked_champion_ = false;
  std::function<void(const GenerationMetrics&)> on_generation_;
  // Champions rebuilt from lineages (remote evaluation): every 8th ancestor
  // of a 250-step lineage and then some (~9 MB), so a new champion replays
  // only the steps since it parted from an earlier one.
  GenomeCache champion_cache_{
      64 * GenomeCache::EntryBytes(GenomeLayout::For(kMaxObsDim).genome_size)};
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_EVOLUTION_H_
