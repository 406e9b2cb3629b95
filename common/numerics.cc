#include "common/numerics.h"

#include <vector>

#include "absl/strings/str_format.h"
#include "common/fnv.h"
#include "common/ga.h"
#include "common/genome.h"
#include "common/kernels.h"
#include "common/lifetime.h"

namespace mlin {
namespace {

void MixGenome(const Genome& g, Fnv1a* h) {
  h->Mix(g.params.data(), sizeof(float) * g.params.size());
  h->Mix(&g.learning_rate, sizeof g.learning_rate);
}

}  // namespace

uint64_t NumericsFingerprint() {
  Fnv1a h;
  const LifetimeConfig config;  // SPEC defaults: 4 tasks x 2,000 steps
  GenomeEvaluator evaluator(config, 4);
  Rng rng(DeriveSeed(0x5eed, Stream::kInit, 0, 0, 0));
  const Genome genome = InitGenome(GenomeInitConfig{}, rng);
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
    h.Mix(&t.final_distance, sizeof(double));
    h.Mix(&t.ppo.first.total, sizeof(double));
    h.Mix(&t.ppo.last.total, sizeof(double));
    h.Mix(&t.ppo.grad_norm_first, sizeof(double));
  }
  for (const FloatVector& p : policies) {
    h.Mix(p.data(), sizeof(float) * p.size());
  }
  // Initialisation of both kinds (the orthogonal one runs mlin's own QR).
  for (PolicyInit init : {PolicyInit::kDefault, PolicyInit::kOrthogonal}) {
    GaConfig ga;
    ga.init.policy_init = init;
    MixGenome(InitialGenome(ga, 0x5eed, 3), &h);
  }
  // One child: selection, mutation (sigma_m by mlin's pow) and the
  // learning-rate rule.
  GaConfig ga;
  ga.population = 8;
  const Genome p0 = InitialGenome(ga, 0x5eed, 0);
  const Genome p1 = InitialGenome(ga, 0x5eed, 1);
  const Genome* parents[2] = {&p0, &p1};
  MixGenome(MakeChild(ga, 0x5eed, 17, 5, parents), &h);
  return h.value();
}

std::string NumericsDescription(uint64_t fingerprint) {
  return absl::StrFormat("numerics v%d (fingerprint %016x, kernels %s)",
                         kNumericsVersion, fingerprint, Kernels().name);
}

}  // namespace mlin
