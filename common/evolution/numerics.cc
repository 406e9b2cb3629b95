#include "common/evolution/numerics.h"

#include <vector>

#include "absl/strings/str_format.h"
#include "common/evolution/ga.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "common/math/fnv.h"
#include "common/math/kernels.h"
#include "common/nn/genome.h"

namespace mlin {
namespace {

void MixGenome(const Genome& g, Fnv1a* h) {
  h->Mix(g.params.data(), sizeof(float) * g.params.size());
  h->Mix(&g.learning_rate, sizeof g.learning_rate);
}

// The lifetime part: a full default lifetime of `config`'s environment.
void MixLifetime(const LifetimeConfig& config, const GenomeInitConfig& init,
                 Fnv1a* hp) {
  Fnv1a& h = *hp;
  GenomeEvaluator evaluator(config, 4);
  Rng rng(DeriveSeed(0x5eed, Stream::kInit, 0, 0, 0));
  const Genome genome = InitGenome(init, rng);
  std::vector<TaskSpec> tasks;
  for (int k = 0; k < 4; ++k) {
    tasks.push_back({k, DeriveSeed(0x5eed, Stream::kLifetime, 0, 0, k)});
  }
  std::vector<FloatVector> policies;
  const GenomeResult r = evaluator.Evaluate(genome, tasks, nullptr, &policies);
  h.Mix(&r.fitness, sizeof(double));
  for (const TaskResult& t : r.tasks) {
    h.Mix(&t.fitness, sizeof(double));
    h.Mix(&t.eval_return, sizeof(double));
    h.Mix(&t.violations, sizeof(int));
    h.Mix(&t.eval_violations, sizeof(int));
    h.Mix(&t.episodes, sizeof(int));
    const int reached = t.reached;
    h.Mix(&reached, sizeof(int));
    // Counted only where it can differ from `reached` (the older
    // environments' pinned values predate it).
    if (config.env_kind == EnvKind::kSafetyPointGoal) {
      h.Mix(&t.goals_reached, sizeof(int));
    }
    h.Mix(&t.final_distance, sizeof(double));
    h.Mix(&t.ppo.first.total, sizeof(double));
    h.Mix(&t.ppo.last.total, sizeof(double));
    h.Mix(&t.ppo.grad_norm_first, sizeof(double));
  }
  for (const FloatVector& p : policies) {
    h.Mix(p.data(), sizeof(float) * p.size());
  }
}

// One child of two initial genomes of `init`'s layout.
void MixChild(const GenomeInitConfig& init, Fnv1a* h) {
  GaConfig ga;
  ga.population = 8;
  ga.init = init;
  const Genome p0 = InitialGenome(ga, 0x5eed, 0);
  const Genome p1 = InitialGenome(ga, 0x5eed, 1);
  const Genome* parents[2] = {&p0, &p1};
  MixGenome(MakeChild(ga, 0x5eed, 17, 5, parents), h);
}

}  // namespace

uint64_t NumericsFingerprint() {
  Fnv1a h;
  const LifetimeConfig config;  // SPEC defaults: 4 tasks x 2,000 steps
  MixLifetime(config, GenomeInitConfig{}, &h);
  // Initialisation of both kinds (the orthogonal one runs mlin's own QR).
  for (PolicyInit init : {PolicyInit::kDefault, PolicyInit::kOrthogonal}) {
    GaConfig ga;
    ga.init.policy_init = init;
    MixGenome(InitialGenome(ga, 0x5eed, 3), &h);
  }
  // One child: selection, mutation (sigma_m by mlin's pow) and the
  // learning-rate rule.
  MixChild(GenomeInitConfig{}, &h);
  return h.value();
}

uint64_t EnvFingerprint(EnvKind kind) {
  if (kind == EnvKind::kNav2d) return NumericsFingerprint();
  Fnv1a h;
  LifetimeConfig config;  // the environment's defaults, 4 tasks x 2,000
  config.env_kind = kind;
#if MLIN_WITH_MUJOCO
  if (kind == EnvKind::kSafetyPointGoal) {
    // Physics is the cost: a short lifetime that still crosses an episode
    // boundary (a reset), reaches the PPO update and a whole evaluation.
    config.exploration_steps = 300;
    config.safety_point_goal.env.num_steps = 200;
  }
#endif
  GenomeInitConfig init;
  init.obs_dim = config.env_info().obs_dim;
  init.initial_sigma = config.env_info().default_initial_sigma;
  MixLifetime(config, init, &h);
  // A child of this layout (the mutation runs over all of its parameters).
  MixChild(init, &h);
  return h.value();
}

uint64_t PinnedEnvFingerprint(EnvKind kind) {
  switch (kind) {
    case EnvKind::kNav2d:
      return kNumericsFingerprint;
    case EnvKind::kPointGoal:
      return kPointGoalFingerprint;
    case EnvKind::kSafetyPointGoal:
      return kSafetyPointGoalFingerprint;
  }
  return 0;
}

std::string NumericsDescription(uint64_t fingerprint) {
  return absl::StrFormat("numerics v%d (fingerprint %016x, kernels %s)",
                         kNumericsVersion, fingerprint, Kernels().name);
}

}  // namespace mlin
