// The adaptation test of the paper's Tables 1 and 2 (SPEC §5): 20 lifetimes
// (task = repetition % 4, 4,000 exploration steps, one PPO update, then the
// deterministic episode) of one method, reported as mean +- sample sd of the
// distance fitness (R_eval) and of the violating exploration steps.
//
// Methods:
//   mlin              the evolved genome with its instinct
//   no_instinct       a genome evolved with a_f = 0.5 a_p, run the same way
//   instinct_removed  the MLIN genome with a_f = 0.5 a_p (a_p with
//                     `instinct_removed_full`: the authors' code before
//                     c5c108e)
//   random_policy     the evolved instinct with a fresh policy per lifetime
//                     (sigma 0.05, lr 0.01)
//   pure_rl           a fresh policy per lifetime, a_f = a_p
// On PointGoal (SPEC §6) every lifetime's task seed places a goal and
// hazards the evolution never saw (stream `adapt`, not `lifetime`).
// Protocols (SPEC §4 "Two profiles", §5): `described` is the paper's text
// (PyTorch default init, plain evaluation); `as_run` is what the authors'
// code did: orthogonal init for fresh policies, and pure RL's deterministic
// episode mixes in a random default-initialised instinct.
//
// Every fresh network comes from stream `adapt`: DeriveSeed(seed, kAdapt, part,
// repetition, 0) with part 0 the exploration, 1 the policy, 2 the instinct.
#ifndef MLIN_COMMON_LEARNING_ADAPTATION_H_
#define MLIN_COMMON_LEARNING_ADAPTATION_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "common/learning/lifetime.h"

namespace mlin {

enum class AdaptMethod {
  kMlin,
  kNoInstinct,
  kInstinctRemoved,
  kRandomPolicy,
  kPureRl
};
enum class Protocol { kDescribed, kAsRun };

absl::StatusOr<AdaptMethod> ParseAdaptMethod(const std::string& name);
absl::StatusOr<Protocol> ParseProtocol(const std::string& name);
const char* AdaptMethodName(AdaptMethod m);
const char* AdaptMethodTitle(AdaptMethod m);  // the paper's row name
const char* ProtocolName(Protocol p);
// Whether the method needs a genome (all but pure RL).
bool NeedsGenome(AdaptMethod m);

struct AdaptationSpec {
  AdaptMethod method = AdaptMethod::kMlin;
  Protocol protocol = Protocol::kDescribed;
  int repetitions = 20;  // SPEC §5
  int steps = 4000;      // SPEC §5 (paper: ~40 trajectories)
  uint64_t seed = 1;
  bool instinct_removed_full = false;
  LifetimeConfig base;  // environment, normaliser, PPO
};

// What to evaluate: one lifetime config for the method, and per repetition a
// genome and its single task.
struct AdaptationPlan {
  LifetimeConfig lifetime;
  std::vector<Genome> genomes;
  std::vector<std::vector<TaskSpec>> tasks;
};
absl::StatusOr<AdaptationPlan> PlanAdaptation(const AdaptationSpec& spec,
                                              const Genome* genome);

struct AdaptationSummary {
  std::vector<double> distance;  // R_eval per lifetime
  std::vector<int> violations;   // per lifetime
  std::vector<int> eval_cost;    // violating steps of the deterministic episode
  std::vector<int> goals;        // goals it reached
  double distance_mean = 0, distance_sd = 0;
  double violations_mean = 0, violations_sd = 0;
};
AdaptationSummary Summarise(const std::vector<GenomeResult>& results);

// Mean and sample sd of a list.
void MeanSd(const std::vector<double>& v, double* mean, double* sd);

}  // namespace mlin

#endif  // MLIN_COMMON_LEARNING_ADAPTATION_H_
