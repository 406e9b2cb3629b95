// The outer loop: a mutation-only genetic algorithm (SPEC §4; paper
// §"Evolution").
//
// Each generation: rank by fitness (descending, ties by slot ascending, NaN
// last); the top `parent_fraction` are parents; slot 0 of the next
// generation is the best genome unchanged (the elite, evaluated again); every
// other slot is a uniformly chosen parent plus N(0, sigma_m(g)^2) on every
// parameter, sigma_m(g) = max(min, sd * decay^g); the learning rate follows
// one of three readings (LearningRateRule).
//
// Every draw comes from a stream derived from the run seed (SPEC §4 "Seeds"):
// the initial genome of slot i from (init, 0, i), the parent choice and noise
// of the child in slot i of generation g+1 from (select, g, i), and the
// exploration of task k of slot i in generation g from (lifetime, g, i, k).
// Nothing depends on evaluation order, so any worker set, failure or resume
// gives the same run. Stateless functions; thread-safe.
#ifndef MLIN_COMMON_EVOLUTION_GA_H_
#define MLIN_COMMON_EVOLUTION_GA_H_

#include <cstdint>
#include <vector>

#include "absl/types/span.h"
#include "common/learning/lifetime.h"
#include "common/nn/genome.h"

namespace mlin {

enum class LearningRateRule {
  kInherited,    // |parent + N(0, lr_mutation_sd^2)| (SPEC default)
  kAuthorsCode,  // |initial + lr_mutation_sd * N(0,1)| (the code's bug)
  kPaperText,    // |parent + N(0, sigma_m(g)^2)|
};

// Bounds of the GA's settings: the config is validated against them
// (wire/experiment_config.cc), and so are lineages from the wire and from
// checkpoints (common/evolution/lineage.h), whose values come from those
// settings.
inline constexpr int kMaxGenerations = 1000000;
// mutation_sd, mutation_sd_min, lr_mutation_sd and initial_sigma.
inline constexpr double kMaxSd = 10;

struct GaConfig {
  int population = 480;            // paper: 60 CPUs x 8
  double parent_fraction = 0.1;    // paper: top 10%
  int generations = 250;           // paper's plots run to ~220-250
  int tasks_per_genome = 4;        // paper: the four goals
  double mutation_sd = 0.01;       // paper: initial sigma_m
  double mutation_decay = 0.999;   // paper
  double mutation_sd_min = 0.001;  // paper
  double lr_mutation_sd = 0.001;   // authors' code
  LearningRateRule lr_rule = LearningRateRule::kInherited;
  GenomeInitConfig init;
  int keep_best_every = 1;  // best-of-generation genomes kept

  int num_parents() const;
};

// sigma_m of the mutation that makes generation g+1 from generation g.
double MutationSd(const GaConfig& config, int generation);

// Slot indices ordered best first: fitness descending, ties by slot
// ascending, NaN last.
std::vector<int> RankByFitness(absl::Span<const double> fitness);

Genome InitialGenome(const GaConfig& config, uint64_t run_seed, int slot);

// Which slots of generation `generation` are evaluated twice by spot-check
// replication: ceil(fraction * population) of them (none at fraction 0),
// drawn from the stream (verify, generation), so any worker set picks the
// same ones.
std::vector<bool> SlotsToVerify(double fraction, uint64_t run_seed,
                                int generation, int population);

// The tasks of slot `slot` in generation `generation`.
std::vector<TaskSpec> TasksFor(const GaConfig& config, uint64_t run_seed,
                               int generation, int slot);

// Summary statistics of one generation's fitness values (NaN excluded from
// mean/median/sd; `finite` counts the rest).
struct FitnessStats {
  double best = 0, mean = 0, median = 0, sd = 0;
  int finite = 0;
};
FitnessStats SummariseFitness(absl::Span<const double> fitness);

}  // namespace mlin

#endif  // MLIN_COMMON_EVOLUTION_GA_H_
