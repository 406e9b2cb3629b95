#include "common/evolution/ga.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "common/math/fp_env.h"
#include "common/math/kernels.h"
#include "glog/logging.h"

namespace mlin {

int GaConfig::num_parents() const {
  const int k =
      static_cast<int>(std::floor(population * parent_fraction + 1e-9));
  return std::clamp(k, 1, population);
}

double MutationSd(const GaConfig& config, int generation) {
  return std::max(config.mutation_sd_min,
                  config.mutation_sd * PowD(config.mutation_decay, generation));
}

std::vector<int> RankByFitness(absl::Span<const double> fitness) {
  std::vector<int> order(fitness.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    const bool na = std::isnan(fitness[a]), nb = std::isnan(fitness[b]);
    if (na != nb) return nb;  // non-NaN first
    if (na) return a < b;
    if (fitness[a] != fitness[b]) return fitness[a] > fitness[b];
    return a < b;
  });
  return order;
}

Genome InitialGenome(const GaConfig& config, uint64_t run_seed, int slot) {
  EnsureIeeeEnvironment();
  Rng rng(DeriveSeed(run_seed, Stream::kInit, 0, slot, 0));
  return InitGenome(config.init, rng);
}

std::vector<bool> SlotsToVerify(double fraction, uint64_t run_seed,
                                int generation, int population) {
  std::vector<bool> verify(population, false);
  if (!(fraction > 0)) return verify;
  const int k = std::clamp(
      static_cast<int>(std::ceil(fraction * population - 1e-9)), 1, population);
  // A partial Fisher-Yates shuffle of the slots, from a stream of its own.
  std::vector<int> slots(population);
  std::iota(slots.begin(), slots.end(), 0);
  Rng rng(DeriveSeed(run_seed, Stream::kVerify, generation, 0, 0));
  for (int i = 0; i < k; ++i) {
    const int pick = i + static_cast<int>(rng.UniformInt(population - i));
    std::swap(slots[i], slots[pick]);
    verify[slots[i]] = true;
  }
  return verify;
}

std::vector<TaskSpec> TasksFor(const GaConfig& config, uint64_t run_seed,
                               int generation, int slot) {
  std::vector<TaskSpec> tasks(config.tasks_per_genome);
  for (int k = 0; k < config.tasks_per_genome; ++k) {
    tasks[k].goal_index = k;  // task k uses goal k % goals
    tasks[k].seed =
        DeriveSeed(run_seed, Stream::kLifetime, generation, slot, k);
  }
  return tasks;
}

FitnessStats SummariseFitness(absl::Span<const double> fitness) {
  FitnessStats s;
  std::vector<double> v;
  for (double f : fitness) {
    if (!std::isnan(f)) v.push_back(f);
  }
  s.finite = static_cast<int>(v.size());
  if (v.empty()) {
    s.best = s.mean = s.median = s.sd = std::nan("");
    return s;
  }
  std::sort(v.begin(), v.end());
  s.best = v.back();
  double sum = 0;
  for (double f : v) sum += f;
  s.mean = sum / v.size();
  const size_t n = v.size();
  s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  double sq = 0;
  for (double f : v) sq += (f - s.mean) * (f - s.mean);
  s.sd = n > 1 ? std::sqrt(sq / (n - 1)) : 0.0;
  return s;
}

}  // namespace mlin
