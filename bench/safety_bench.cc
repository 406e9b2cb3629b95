// Safety Gym's PointGoal on MuJoCo (SPEC §7), on the model of level 1:
//  - BM_SafetyPhysicsStep: one mj_step of the environment's model, the unit
//    the rest is held against (bench/safety_speed.sh runs MuJoCo's own
//    mujoco-testspeed on the same MJCF beside it);
//  - BM_SafetyEnvStep: one environment step as the lifetime takes it: the
//    action held for 10 physics steps, mj_forward, reward, cost, and the
//    observation with its three pseudo-lidars;
//  - BM_SafetyStepExtras: the same step without its 10 mj_step calls (the
//    forward pass, reward, cost and observation): the environment's own
//    cost over the physics;
//  - BM_SafetyLayout: a new layout (rejection sampling) moved into the model;
//  - BM_GenomeEvaluationSafety/2: a genome at the experiment's lifetime
//    (configs/safety: 2 tasks x 2,000 exploration steps, one PPO update, a
//    1,000-step deterministic episode).
#include <cmath>

#include "benchmark/benchmark.h"
#include "common/env/env.h"
#include "common/env/safety_point_goal_env.h"
#include "common/learning/lifetime.h"
#include "common/math/rng.h"
#include "common/nn/genome.h"
#include "mujoco/mujoco.h"

namespace mlin {
namespace {

struct World {
  SafetyPointGoalConfig config = SafetyPointGoalConfig::ForLevel(1);
  SafetyPointGoalEnv env{&config};
  World() {
    SafetyLayout layout;
    SampleSafetyLayout(config, 3, &layout).IgnoreError();
    env.SetLayout(layout, 1);
    env.Reset();
  }
};

// Actions that sweep the controls (the robot drives, turns and crosses
// hazards), the same sequence in every row.
inline void Action(int64_t t, double* move, double* turn) {
  *move = std::sin(0.013 * static_cast<double>(t));
  *turn = std::cos(0.007 * static_cast<double>(t));
}

void BM_SafetyPhysicsStep(benchmark::State& state) {
  World w;
  const mjModel* m = w.env.model();
  mjData* d = w.env.data();
  int64_t t = 0;
  for (auto _ : state) {
    if (t % 1000 == 0) w.env.Reset();
    Action(t / 10, &d->ctrl[0], &d->ctrl[1]);
    mj_step(m, d);
    ++t;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SafetyPhysicsStep);

void BM_SafetyEnvStep(benchmark::State& state) {
  World w;
  double obs[kSafetyObsDim];
  int64_t t = 0;
  double sink = 0;
  for (auto _ : state) {
    double move, turn;
    Action(t++, &move, &turn);
    const SafetyStep s = w.env.Step(move, turn);
    w.env.Observe(obs);
    sink += s.reward + obs[SafetyObsLayout::kGoalLidar];
    if (s.done) w.env.Reset();
  }
  benchmark::DoNotOptimize(sink);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SafetyEnvStep);

void BM_SafetyStepExtras(benchmark::State& state) {
  World w;
  const mjModel* m = w.env.model();
  mjData* d = w.env.data();
  double obs[kSafetyObsDim];
  // Some physics first, so contacts and the lidars see a moving robot.
  for (int t = 0; t < 200; ++t) w.env.Step(1.0, 0.2);
  double sink = 0;
  for (auto _ : state) {
    mj_forward(m, d);
    sink += w.env.GoalDistance() + w.env.CostNow();
    w.env.Observe(obs);
    sink += obs[SafetyObsLayout::kHazardsLidar];
  }
  benchmark::DoNotOptimize(sink);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SafetyStepExtras);

void BM_SafetyLayout(benchmark::State& state) {
  World w;
  SafetyLayout layout;
  uint64_t seed = 0;
  for (auto _ : state) {
    SampleSafetyLayout(w.config, seed++, &layout).IgnoreError();
    w.env.SetLayout(layout, seed);
    w.env.Reset();
  }
}
BENCHMARK(BM_SafetyLayout);

void BM_GenomeEvaluationSafety(benchmark::State& state) {
  LifetimeConfig config;
  config.env_kind = EnvKind::kSafetyPointGoal;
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
    std::vector<TaskSpec> specs;
    for (int k = 0; k < tasks; ++k) {
      specs.push_back({k, DeriveSeed(round, Stream::kLifetime, 0, 0, k)});
    }
    ++round;
    fitness += ev.Evaluate(g, specs).fitness;
  }
  benchmark::DoNotOptimize(fitness);
  const EvaluatorTimings& t = ev.timings();
  const double total =
      t.explore_seconds + t.update_seconds + t.evaluate_seconds;
  state.counters["env_steps_per_s"] = benchmark::Counter(
      static_cast<double>(t.env_steps), benchmark::Counter::kIsRate);
  state.counters["ppo_share"] = t.update_seconds / total;
}
BENCHMARK(BM_GenomeEvaluationSafety)->Arg(2)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mlin

BENCHMARK_MAIN();
