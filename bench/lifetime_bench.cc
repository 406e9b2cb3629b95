// Google Benchmarks of the MLIN core, single-threaded.
//
//   build/bench/lifetime_bench --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true   (one command line)
//
// BM_GenomeEvaluation is one genome at SPEC's defaults (4 tasks x 2,000
// exploration steps, one PPO update each, one deterministic episode each);
// its counters give environment steps per second and the shares of time in
// exploration and in the PPO updates.
#include <vector>

#include "benchmark/benchmark.h"
#include "common/lifetime.h"

namespace mlin {
namespace {

std::vector<TaskSpec> Tasks(int n, uint64_t round) {
  std::vector<TaskSpec> t;
  for (int k = 0; k < n; ++k)
    t.push_back({k, DeriveSeed(1, Stream::kLifetime, round, 0, k)});
  return t;
}

void BM_GenomeEvaluation(benchmark::State& state) {
  LifetimeConfig config;
  const int tasks = static_cast<int>(state.range(0));
  GenomeEvaluator ev(config, tasks);
  Rng rng(7);
  const Genome g = InitGenome({}, rng);
  uint64_t round = 0;
  double fitness = 0;
  for (auto _ : state) {
    const GenomeResult r = ev.Evaluate(g, Tasks(tasks, round++));
    fitness += r.fitness;
  }
  benchmark::DoNotOptimize(fitness);
  const EvaluatorTimings& t = ev.timings();
  const double total =
      t.explore_seconds + t.update_seconds + t.evaluate_seconds;
  state.counters["env_steps_per_s"] = benchmark::Counter(
      static_cast<double>(t.env_steps), benchmark::Counter::kIsRate);
  state.counters["ppo_share"] = t.update_seconds / total;
  state.counters["explore_share"] = t.explore_seconds / total;
}
BENCHMARK(BM_GenomeEvaluation)->Arg(4)->Unit(benchmark::kMillisecond);

void BM_PpoUpdate(benchmark::State& state) {
  LifetimeConfig config;
  GenomeEvaluator ev(config, 1);
  Rng rng(8);
  const Genome g = InitGenome({}, rng);
  ev.Evaluate(g, Tasks(1, 0));  // fills a real rollout
  const Rollout rollout = ev.rollout(0);
  PpoUpdater up(config.ppo, config.exploration_steps);
  FloatVector policy(g.params.begin(), g.params.begin() + layout::kPolicySize);
  for (auto _ : state) {
    std::copy(g.params.begin(), g.params.begin() + layout::kPolicySize,
              policy.begin());
    up.Update(rollout, g.learning_rate, rng, policy.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_PpoUpdate)->Unit(benchmark::kMillisecond);

void BM_ActorInstinctStep(benchmark::State& state) {
  const int batch = static_cast<int>(state.range(0));
  Rng rng(9);
  const Genome g = InitGenome({}, rng);
  FloatVector x(kObsDim * batch, 0.3f), mu(kActionDim * batch),
      a(kActionDim * batch), s(kActionDim * batch);
  StepScratch scratch(batch);
  for (auto _ : state) {
    ActorMeanStep(g.params.data(), x.data(), batch, &scratch, mu.data());
    InstinctStep(g.params.data(), x.data(), batch, &scratch, a.data(),
                 s.data());
    benchmark::DoNotOptimize(s.data());
  }
  state.SetItemsProcessed(state.iterations() * batch);
}
BENCHMARK(BM_ActorInstinctStep)->Arg(1)->Arg(4);

}  // namespace
}  // namespace mlin

BENCHMARK_MAIN();
