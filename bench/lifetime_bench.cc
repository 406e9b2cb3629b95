// Google Benchmarks of the MLIN core, single-threaded.
//
//   build/bench/lifetime_bench --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true   (one command line)
//
// Rows named .../<kernels> run once per dispatch path this CPU has
// (avx512, avx2, portable; common/math/kernels.h):
//  - BM_GenomeEvaluation: one genome at SPEC's defaults (4 tasks x 2,000
//    exploration steps, one PPO update each, one deterministic episode each);
//    counters: GFLOP/s over the lifetime's multiply-adds (LifetimeFlops),
//    environment steps per second, the shares of exploration and PPO.
//  - BM_GenomeEvaluationPointGoal: the same on PointGoal (SPEC §6), best
//    kernels only; env_steps_per_s of both rows compare the environments.
//  - BM_FmaPeak: independent FMAs at the path's widest vector, the core's
//    peak to hold the lifetime against (docs/PERFORMANCE.md).
//  - BM_RowGemm / BM_WeightGrad: the PPO's 100 x 100 layer over 2,000
//    samples (forward with tanh; weight gradient).
//  - BM_MutationStep and BM_LineageRebuild/250: a lineage genome rebuilt
//    from its parent (one mutation) and from its init (250 steps, no cache);
//    BM_ParamHash: the genome hash every evaluation reports; BM_LineageKey:
//    one lineage key (SHA-256).
//  - BM_MlpForwardBackward: actor + critic forward and backward on 2,000
//    samples, mlin's kernels against the Eigen path the numerics used before
//    version 2 (kept as this row for one release, to measure the ratio).
#include <string>
#include <vector>

#include "benchmark/benchmark.h"
#include "common/env/nav_env.h"
#include "common/env/point_goal_env.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "common/math/kernels.h"
#include "common/nn/mlp.h"
#include "glog/logging.h"

namespace mlin {
namespace {

std::vector<TaskSpec> Tasks(int n, uint64_t round) {
  std::vector<TaskSpec> t;
  for (int k = 0; k < n; ++k)
    t.push_back({k, DeriveSeed(1, Stream::kLifetime, round, 0, k)});
  return t;
}

// Floating-point operations (multiply and add counted apart) of one genome's
// lifetime at SPEC defaults, from the layer sizes: exploration (actor and
// instinct per step and task), the PPO forwards (n + 1 samples once, then n
// per later epoch) and backwards (weight gradients and the data gradients of
// layers 2 and 3). Evaluation episodes (at most 4 x 100 steps) are left out.
double LifetimeFlops(const LifetimeConfig& c, int tasks) {
  auto dense = [](const DenseLayout& d) { return 2.0 * d.out * d.in; };
  const GenomeLayout l = c.genome_layout();  // the environment's sizes
  const MlpLayout& a = l.actor;
  const MlpLayout& v = l.critic;
  const InstinctLayout& i = l.instinct;
  const double actor = dense(a.l1) + dense(a.l2) + dense(a.l3);
  const double critic = dense(v.l1) + dense(v.l2) + dense(v.l3);
  const double instinct =
      dense(i.l1) + dense(i.l2) + dense(i.action) + dense(i.suppression);
  const double n = c.exploration_steps;
  const double explore = n * (actor + instinct);
  const double forward = (n + 1 + n * (c.ppo.epochs - 1)) * (actor + critic);
  const double backward = n * c.ppo.epochs *
                          ((actor + critic) + dense(a.l2) + dense(a.l3) +
                           dense(v.l2) + dense(v.l3));
  return tasks * (explore + forward + backward);
}

// Selects the named kernels for this benchmark and labels its row.
void WithKernels(benchmark::State& state, const std::string& kernels) {
  CHECK(SelectKernels(kernels).ok()) << kernels;
  state.SetLabel(kernels);
}

void GenomeEvaluationOn(benchmark::State& state, const std::string& kernels,
                        EnvKind env) {
  WithKernels(state, kernels);
  LifetimeConfig config;
  config.env_kind = env;
  const int tasks = static_cast<int>(state.range(0));
  GenomeEvaluator ev(config, tasks);
  Rng rng(7);
  GenomeInitConfig init;
  init.obs_dim = config.env_info().obs_dim;
  init.initial_sigma = config.env_info().default_initial_sigma;
  const Genome g = InitGenome(init, rng);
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
  state.counters["GFLOP/s"] = benchmark::Counter(
      LifetimeFlops(config, tasks) * 1e-9 * state.iterations(),
      benchmark::Counter::kIsRate);
}

void BM_GenomeEvaluation(benchmark::State& state, std::string kernels) {
  GenomeEvaluationOn(state, kernels, EnvKind::kNav2d);
}

// The same at PointGoal's defaults (SPEC §6: 36 observation inputs, 50-step
// episodes, 4 tasks x 2,000 exploration steps), on the best kernels.
void BM_GenomeEvaluationPointGoal(benchmark::State& state) {
  GenomeEvaluationOn(state, "auto", EnvKind::kPointGoal);
}
BENCHMARK(BM_GenomeEvaluationPointGoal)->Arg(4)->Unit(benchmark::kMillisecond);

void BM_FmaPeak(benchmark::State& state, std::string kernels) {
  WithKernels(state, kernels);
  const long iters = 1 << 20;
  float sink = 0;
  for (auto _ : state) sink += Kernels().fma_peak(iters);
  benchmark::DoNotOptimize(sink);
  state.counters["GFLOP/s"] = benchmark::Counter(
      1e-9 * Kernels().fma_peak_flops_per_iter * iters * state.iterations(),
      benchmark::Counter::kIsRate);
}

void BM_RowGemm(benchmark::State& state, std::string kernels) {
  WithKernels(state, kernels);
  const int n = 2000, ld = FloatMlp::LeadingDim(n);
  Rng rng(3);
  FloatVector w(100 * 100 + 100), x(100 * ld), y(100 * ld);
  for (float& v : w) v = static_cast<float>(rng.Uniform() - 0.5) * 0.2f;
  for (float& v : x) v = static_cast<float>(rng.Uniform() - 0.5);
  RowGemmArgs g;
  g.R = 100;
  g.K = 100;
  g.n = n;
  g.a = w.data();
  g.ars = 1;
  g.aks = 100;
  g.bias = w.data() + 100 * 100;
  g.b = x.data();
  g.ldb = ld;
  g.c = y.data();
  g.ldc = ld;
  g.epilogue = static_cast<Epilogue>(state.range(0));
  for (auto _ : state) {
    Kernels().row_gemm(g);
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] = benchmark::Counter(
      2e-9 * 100 * 100 * n * state.iterations(), benchmark::Counter::kIsRate);
}

void BM_WeightGrad(benchmark::State& state, std::string kernels) {
  WithKernels(state, kernels);
  const int n = static_cast<int>(state.range(0)), ld = FloatMlp::LeadingDim(n);
  Rng rng(4);
  FloatVector d(100 * ld), x(100 * ld), g(100 * 100), gb(100);
  for (float& v : d) v = static_cast<float>(rng.Uniform() - 0.5);
  for (float& v : x) v = static_cast<float>(rng.Uniform() - 0.5);
  WeightGradArgs a;
  a.O = 100;
  a.I = 100;
  a.n = n;
  a.d = d.data();
  a.ldd = ld;
  a.x = x.data();
  a.ldx = ld;
  a.g = g.data();
  a.gos = 1;
  a.gis = 100;
  a.gb = gb.data();
  FloatVector scratch(100 * 100 * 16);
  a.scratch = scratch.data();
  for (auto _ : state) {
    Kernels().weight_grad(a);
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] = benchmark::Counter(
      2e-9 * 100 * 100 * n * state.iterations(), benchmark::Counter::kIsRate);
}

// Actor + critic, forward and backward, on n = 2,000 samples.
double MlpFlops(int n) {
  return n * 2.0 * 2 * (2 * (1000 + 10000) + 200 + 100) +
         n * 2.0 * (2 * 10000 + 200 + 100);
}

void BM_MlpForwardBackward(benchmark::State& state, std::string kernels) {
  WithKernels(state, kernels);
  const int n = 2000;
  Rng rng(5);
  const Genome genome = InitGenome({}, rng);
  FloatVector grad(layout::kPolicySize);
  FloatMlp actor(layout::kActor, static_cast<float>(kActionScale), n);
  FloatMlp critic(layout::kCritic, 0.0f, n);
  FloatVector x(kObsDim * actor.ld());
  for (float& v : x) v = static_cast<float>(rng.Normal());
  for (int j = 0; j < n; ++j) {
    for (int d = 0; d < kActionDim; ++d) actor.d_out(d)[j] = 1e-3f;
    critic.d_out(0)[j] = 1e-3f;
  }
  for (auto _ : state) {
    actor.Forward(genome.params.data(), x.data(), n);
    critic.Forward(genome.params.data(), x.data(), n);
    actor.Backward(genome.params.data(), x.data(), n, grad.data());
    critic.Backward(genome.params.data(), x.data(), n, grad.data());
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] = benchmark::Counter(
      1e-9 * MlpFlops(n) * state.iterations(), benchmark::Counter::kIsRate);
}

void BM_MlpForwardBackwardLegacyEigen(benchmark::State& state) {
  using Mat = TanhMlp<float>::Mat;
  const int n = 2000;
  Rng rng(5);
  const Genome genome = InitGenome({}, rng);
  FloatVector grad(layout::kPolicySize);
  TanhMlp<float> actor(layout::kActor, kActionScale, n);
  TanhMlp<float> critic(layout::kCritic, 0.0, n);
  Mat x(kObsDim, n), d_mean = Mat::Constant(kActionDim, n, 1e-3f),
                     d_value = Mat::Constant(1, n, 1e-3f);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < kObsDim; ++i)
      x(i, j) = static_cast<float>(rng.Normal());
  for (auto _ : state) {
    actor.Forward(genome.params.data(), x, n);
    critic.Forward(genome.params.data(), x, n);
    actor.Backward(genome.params.data(), x, d_mean, n, grad.data());
    critic.Backward(genome.params.data(), x, d_value, n, grad.data());
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] = benchmark::Counter(
      1e-9 * MlpFlops(n) * state.iterations(), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_MlpForwardBackwardLegacyEigen)->Unit(benchmark::kMillisecond);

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

// Rebuilding a lineage genome (common/evolution/lineage.h): one mutation step
// (a child whose parent a worker holds), and a whole lineage of `depth` steps
// from its init with no cache (a cold worker at generation `depth`).
void BM_LineageRebuild(benchmark::State& state) {
  GaConfig ga;
  const int depth = static_cast<int>(state.range(0));
  auto node = LineageNode::Root(InitOf(ga, 1, 0));
  for (int g = 0; g < depth; ++g) {
    int pick = 0;
    node = LineageNode::Child(node, PlanChild(ga, 1, g, 1, 1, &pick));
  }
  const FlatLineage flat = Flatten(*node);
  for (auto _ : state) {
    auto g = BuildLineage(flat, nullptr, nullptr);
    benchmark::DoNotOptimize(g);
  }
}
BENCHMARK(BM_LineageRebuild)->Arg(250)->Unit(benchmark::kMillisecond);

void BM_MutationStep(benchmark::State& state) {
  GaConfig ga;
  const Genome parent = InitialGenome(ga, 1, 0);
  int pick = 0;
  const MutationStep step = PlanChild(ga, 1, 0, 1, 1, &pick);
  Genome child;
  for (auto _ : state) {
    child = parent;
    ApplyStep(step, ga.init.initial_learning_rate, &child);
    benchmark::DoNotOptimize(child.params.data());
  }
}
BENCHMARK(BM_MutationStep)->Unit(benchmark::kMillisecond);

// The hash every evaluation reports of its genome (common/evolution/lineage.h).
void BM_ParamHash(benchmark::State& state) {
  const Genome g = InitialGenome(GaConfig{}, 1, 0);
  for (auto _ : state) benchmark::DoNotOptimize(ParamHash(g));
}
BENCHMARK(BM_ParamHash)->Unit(benchmark::kMicrosecond);

// A child's lineage key (128 bits of SHA-256): the coordinator makes one per
// genome per generation, a worker one per step it rebuilds.
void BM_LineageKey(benchmark::State& state) {
  GaConfig ga;
  const LineageKey root = KeyOf(InitOf(ga, 1, 0));
  int pick = 0;
  MutationStep step = PlanChild(ga, 1, 0, 1, 1, &pick);
  for (auto _ : state) {
    ++step.seed;
    benchmark::DoNotOptimize(KeyOf(root, step));
  }
}
BENCHMARK(BM_LineageKey)->Unit(benchmark::kNanosecond);

// One environment step with its observation, as a lifetime takes it: the
// navigation task (SPEC §1) and PointGoal (SPEC §6). items/s = env steps/s.
void BM_NavEnvStep(benchmark::State& state) {
  const NavEnvConfig cfg;
  NavEnv env(&cfg, cfg.goals[0]);
  double obs[kObsDim];
  int64_t n = 0;
  for (auto _ : state) {
    const StepOutcome o = env.Step(0.07 * ((n & 3) - 1.5), 0.05);
    env.Observe(obs);
    benchmark::DoNotOptimize(obs[3]);
    if (o.done) env.Reset();
    ++n;
  }
  state.SetItemsProcessed(n);
}
BENCHMARK(BM_NavEnvStep);

void BM_PointGoalStep(benchmark::State& state) {
  const PointGoalConfig cfg;
  const PointGoalTask task = *MakePointGoalTask(cfg, 7);
  PointGoalEnv env(&cfg, &task);
  double obs[kPointGoalObsDim];
  int64_t n = 0;
  for (auto _ : state) {
    const PointGoalStep o = env.Step(0.8, 0.3 * ((n & 3) - 1.5));
    env.Observe(obs);
    benchmark::DoNotOptimize(obs[7]);
    if (o.done) env.Reset();
    ++n;
  }
  state.SetItemsProcessed(n);
}
BENCHMARK(BM_PointGoalStep);

void RegisterPerKernels() {
  for (const std::string& k : AvailableKernels()) {
    benchmark::RegisterBenchmark(("BM_GenomeEvaluation/" + k).c_str(),
                                 BM_GenomeEvaluation, k)
        ->Arg(4)
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("BM_FmaPeak/" + k).c_str(), BM_FmaPeak, k)
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(("BM_RowGemm/" + k).c_str(), BM_RowGemm, k)
        ->Arg(static_cast<int>(Epilogue::kNone))
        ->Arg(static_cast<int>(Epilogue::kTanh))
        ->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(("BM_WeightGrad/" + k).c_str(), BM_WeightGrad,
                                 k)
        ->Arg(2000)
        ->Arg(256)
        ->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(("BM_MlpForwardBackward/" + k).c_str(),
                                 BM_MlpForwardBackward, k)
        ->Unit(benchmark::kMillisecond);
  }
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  const absl::Status s = mlin::InitKernels();
  if (!s.ok()) {
    fprintf(stderr, "%s\n", std::string(s.message()).c_str());
    return 2;
  }
  mlin::RegisterPerKernels();
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
