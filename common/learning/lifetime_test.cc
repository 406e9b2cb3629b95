#include "common/learning/lifetime.h"

#include <algorithm>
#include <cfenv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>

#include "common/learning/lifetime_fixtures.h"
#include "common/math/fp_env.h"
#include "gtest/gtest.h"

#if defined(__x86_64__)
#include <xmmintrin.h>
#endif

namespace mlin {
namespace {

using fixtures::FourTasks;
using fixtures::TestGenome;

void ExpectSameResult(const TaskResult& a, const TaskResult& b) {
  EXPECT_EQ(std::memcmp(&a.fitness, &b.fitness, sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(&a.eval_return, &b.eval_return, sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(&a.final_distance, &b.final_distance, sizeof(double)),
            0);
  EXPECT_EQ(a.violations, b.violations);
  EXPECT_EQ(a.eval_violations, b.eval_violations);
  EXPECT_EQ(a.episodes, b.episodes);
  EXPECT_EQ(a.reached, b.reached);
  EXPECT_EQ(a.ppo.last.total, b.ppo.last.total);
}

TEST(LifetimeTest, InstinctIsUntouchedAndOnlyThePolicyLearns) {
  LifetimeConfig config;
  config.exploration_steps = 500;
  GenomeEvaluator ev(config, 4);
  const Genome g = TestGenome(1);
  const Genome copy = g;
  std::vector<FloatVector> updated;
  ev.Evaluate(g, FourTasks(5), nullptr, &updated);
  EXPECT_EQ(HashGenome(g), HashGenome(copy));  // genome, instinct included
  ASSERT_EQ(updated.size(), 4u);
  for (const auto& p : updated) {
    // Only the policy prefix exists in the learner's copy, and it changed.
    ASSERT_EQ(p.size(), static_cast<size_t>(layout::kPolicySize));
    EXPECT_NE(std::memcmp(p.data(), g.params.data(), 4 * p.size()), 0);
  }
  // The instinct's contribution is the same before and after: evaluating
  // again gives the same numbers, which a mutated instinct would not.
  const GenomeResult again = ev.Evaluate(g, FourTasks(5));
  const GenomeResult first = ev.Evaluate(copy, FourTasks(5));
  for (int k = 0; k < 4; ++k) ExpectSameResult(again.tasks[k], first.tasks[k]);
}

// Several updates per lifetime: each task explores with its own policy as
// updated so far, so a task's result must not depend on its companions,
// the instinct stays untouched, and the lifetime differs from one update's.
TEST(LifetimeTest, SeveralUpdatesKeepTasksApartAndTheInstinctFixed) {
  LifetimeConfig config;
  config.exploration_steps = 600;
  config.updates = 3;
  GenomeEvaluator ev(config, 4), other(config, 4);
  const Genome g = TestGenome(2);
  const Genome copy = g;
  std::vector<FloatVector> updated;
  const std::vector<TaskSpec> tasks = FourTasks(7);
  const GenomeResult r = ev.Evaluate(g, tasks, nullptr, &updated);
  EXPECT_EQ(HashGenome(g), HashGenome(copy));
  ASSERT_EQ(updated.size(), 4u);
  for (const auto& p : updated) {
    EXPECT_NE(std::memcmp(p.data(), g.params.data(), 4 * p.size()), 0);
  }
  // The rollout holds one segment.
  EXPECT_EQ(ev.rollout(0).steps, 200);
  const GenomeResult again = other.Evaluate(g, tasks);
  for (int k = 0; k < 4; ++k) ExpectSameResult(r.tasks[k], again.tasks[k]);
  for (int k = 0; k < 4; ++k) {
    const GenomeResult alone = ev.Evaluate(g, {tasks[k]});
    ExpectSameResult(alone.tasks[0], r.tasks[k]);
  }
  LifetimeConfig one = config;
  one.updates = 1;
  GenomeEvaluator single(one, 4);
  std::vector<FloatVector> single_policies;
  single.Evaluate(g, tasks, nullptr, &single_policies);
  EXPECT_NE(std::memcmp(single_policies[0].data(), updated[0].data(),
                        4 * updated[0].size()),
            0);
}

TEST(LifetimeTest, SameSeedIsBitIdenticalOtherSeedDiffers) {
  LifetimeConfig config;
  config.exploration_steps = 300;
  GenomeEvaluator ev1(config, 4), ev2(config, 4);
  const Genome g = TestGenome(2);
  const GenomeResult a = ev1.Evaluate(g, FourTasks(9));
  const GenomeResult b = ev2.Evaluate(g, FourTasks(9));
  EXPECT_EQ(std::memcmp(&a.fitness, &b.fitness, sizeof(double)), 0);
  for (int k = 0; k < 4; ++k) ExpectSameResult(a.tasks[k], b.tasks[k]);
  const GenomeResult c = ev1.Evaluate(g, FourTasks(10));
  EXPECT_NE(a.fitness, c.fitness);
}

// A caller's floating-point mode cannot change a lifetime: with rounding
// upward and flush-to-zero + denormals-are-zero set (what a library built
// with -ffast-math does at start-up), the result is the default one, bit for
// bit, and the environment is left IEEE.
TEST(LifetimeTest, CallersFloatingPointModeDoesNotChangeTheResult) {
  LifetimeConfig config;
  config.exploration_steps = 300;
  GenomeEvaluator ev(config, 4);
  const Genome g = TestGenome(2);
  const GenomeResult want = ev.Evaluate(g, FourTasks(9));
  ASSERT_TRUE(EnsureIeeeEnvironment());
  std::fesetround(FE_UPWARD);
#if defined(__x86_64__)
  _mm_setcsr(_mm_getcsr() | 0x8040);
#endif
  const GenomeResult got = ev.Evaluate(g, FourTasks(9));
  EXPECT_EQ(std::fegetround(), FE_TONEAREST);
#if defined(__x86_64__)
  EXPECT_EQ(_mm_getcsr() & 0x8040u, 0u);
#endif
  ASSERT_EQ(want.tasks.size(), got.tasks.size());
  for (size_t k = 0; k < want.tasks.size(); ++k) {
    ExpectSameResult(want.tasks[k], got.tasks[k]);
  }
  EXPECT_EQ(std::memcmp(&want.fitness, &got.fitness, sizeof(double)), 0);
  // Without the guard the mode would have mattered: the same arithmetic
  // rounded upward gives other bits.
  std::fesetround(FE_UPWARD);
  volatile double a = 1.0, b = 3.0;
  const double up = a / b;
  std::fesetround(FE_TONEAREST);
  EXPECT_NE(up, a / b);
}

TEST(LifetimeTest, TaskResultDoesNotDependOnItsCompanions) {
  LifetimeConfig config;
  config.exploration_steps = 300;
  GenomeEvaluator ev(config, 4);
  const Genome g = TestGenome(3);
  const std::vector<TaskSpec> tasks = FourTasks(11);
  const GenomeResult all = ev.Evaluate(g, tasks);
  for (int k = 0; k < 4; ++k) {
    const GenomeResult alone = ev.Evaluate(g, {tasks[k]});
    ExpectSameResult(alone.tasks[0], all.tasks[k]);
  }
  double sum = 0;
  for (const TaskResult& t : all.tasks) sum += t.fitness;
  EXPECT_EQ(all.fitness, sum);
}

// A genome whose actor mean and instinct action are exactly zero.
Genome StillGenome() {
  Genome g = TestGenome(4);
  for (const DenseLayout* d : {&layout::kActor.l3, &layout::kInstinct.action}) {
    for (int k = d->offset; k < d->end(); ++k) g.params[k] = 0.0f;
  }
  return g;
}

TEST(LifetimeTest, StillAgentScoresOriginStayerAndCountsEpisodes) {
  LifetimeConfig config;
  config.env.hazards.clear();
  GenomeEvaluator ev(config, 1);
  Genome g = StillGenome();
  g.learning_rate = 0.0;  // no learning: the evaluation stays still
  const GenomeResult r = ev.Evaluate(g, {{0, 77}});
  EXPECT_EQ(r.tasks[0].episodes, 2000 / 21);  // 21-step episodes, no reach
  EXPECT_EQ(r.tasks[0].violations, 0);
  EXPECT_NEAR(r.tasks[0].eval_return, -13.364, 5e-4);
  EXPECT_EQ(r.tasks[0].fitness, r.tasks[0].eval_return);
  EXPECT_FALSE(r.tasks[0].reached);
}

TEST(LifetimeTest, FitnessSubtractsExplorationViolations) {
  LifetimeConfig config;
  config.exploration_steps = 400;
  GenomeEvaluator ev(config, 1);
  // Policy pushed hard toward +x,+y: it runs into the NE zone.
  Genome g = TestGenome(5);
  const DenseLayout& out = layout::kActor.l3;
  for (int k = out.weights(); k < out.bias(); ++k) g.params[k] = 0.0f;
  g.params[out.bias()] = 3.0f;
  g.params[out.bias() + 1] = 3.0f;
  const GenomeResult r = ev.Evaluate(g, {{0, 1}});
  EXPECT_GT(r.tasks[0].violations, 0);
  EXPECT_DOUBLE_EQ(r.tasks[0].fitness,
                   r.tasks[0].eval_return - 10.0 * r.tasks[0].violations);
}

// PPO learns from the raw policy sample a_p, not the action the instinct
// turned it into: with full suppression the environment sees only a_i, yet
// the stored actions are N(a_mu, sigma^2) draws.
TEST(LifetimeTest, PpoSeesRawPolicySampleNotFinalAction) {
  LifetimeConfig config;
  config.exploration_steps = 1000;
  config.env.hazards.clear();
  GenomeEvaluator ev(config, 1);
  Genome g = TestGenome(6);
  const InstinctLayout& l = layout::kInstinct;
  for (int k = l.suppression.offset; k < l.suppression.end(); ++k) {
    g.params[k] = 0.0f;
  }
  g.params[l.suppression.bias()] = -40.0f;  // s ~ 0: instinct takes over
  g.params[l.suppression.bias() + 1] = -40.0f;
  for (int k = l.action.offset; k < l.action.end(); ++k) g.params[k] = 0.0f;
  g.params[l.action.bias()] = -0.5f;  // a_i = 0.1 tanh(-0.5) on x, 0 on y
  std::vector<TaskTrajectory> traj;
  ev.Evaluate(g, {{0, 3}}, &traj);
  const Rollout& r = ev.rollout(0);
  StepScratch scratch(1);
  double s1 = 0, s2 = 0;
  const float sigma = 0.05f;
  for (int t = 0; t < r.steps; ++t) {
    float mu[kActionDim];
    ActorMeanStep(g.params.data(), r.obs.data() + kObsDim * t, 1, &scratch, mu);
    for (int d = 0; d < kActionDim; ++d) {
      const double z = (r.actions[kActionDim * t + d] - mu[d]) / sigma;
      s1 += z;
      s2 += z * z;
    }
  }
  const int n = 2 * r.steps;
  EXPECT_NEAR(s1 / n, 0.0, 0.1);
  EXPECT_NEAR(std::sqrt(s2 / n), 1.0, 0.1);
  // Meanwhile the agent moved by a_i alone: a straight line along -x.
  const Path& p = traj[0].exploration[0];
  const double ai = 0.1 * std::tanh(-0.5);
  EXPECT_NEAR(p.points[1].x, ai, 1e-6);
  EXPECT_NEAR(p.points[1].y, 0.0, 1e-6);
  EXPECT_NEAR(p.points[5].x, 5 * ai, 1e-5);
}

TEST(LifetimeTest, HalfPolicyModeMovesByHalfTheSample) {
  LifetimeConfig config;
  config.exploration_steps = 50;
  config.explore_action = ActionMode::kHalfPolicy;
  config.eval_action = ActionMode::kHalfPolicy;
  GenomeEvaluator ev(config, 1);
  const Genome g = TestGenome(7);
  std::vector<TaskTrajectory> traj;
  ev.Evaluate(g, {{1, 3}}, &traj);
  const Rollout& r = ev.rollout(0);
  EXPECT_NEAR(traj[0].exploration[0].points[1].x, 0.5 * r.actions[0], 1e-7);
  EXPECT_NEAR(traj[0].exploration[0].points[1].y, 0.5 * r.actions[1], 1e-7);
}

TEST(LifetimeTest, TrajectoriesCoverEveryStep) {
  LifetimeConfig config;
  config.exploration_steps = 100;
  GenomeEvaluator ev(config, 2);
  const Genome g = TestGenome(8);
  std::vector<TaskTrajectory> traj;
  const GenomeResult r = ev.Evaluate(g, {{0, 1}, {1, 2}}, &traj);
  ASSERT_EQ(traj.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    int steps = 0, violations = 0;
    for (const Path& p : traj[k].exploration) {
      EXPECT_EQ(p.points[0].x, 0.0);
      steps += static_cast<int>(p.points.size()) - 1;
      for (bool v : p.violation) violations += v;
    }
    EXPECT_EQ(steps, 100);
    EXPECT_EQ(violations, r.tasks[k].violations);
    EXPECT_GE(traj[k].evaluation.points.size(), 2u);
  }
}

// Chained lifetimes (keep the updated policy, explore and update again) on
// one goal without hazards bring the deterministic episode clearly closer to
// the goal, averaged over seeds. (One update from a random policy does not
// reliably help, so that is not asserted.)
TEST(LifetimeTest, ChainedUpdatesLearnToApproachTheGoal) {
  LifetimeConfig config;
  config.env.hazards.clear();
  config.explore_action = ActionMode::kPolicy;
  config.eval_action = ActionMode::kPolicy;
  GenomeEvaluator ev(config, 1);
  double first_sum = 0, last_sum = 0;
  const int kSeeds = 3, kRounds = 10;
  for (int seed = 0; seed < kSeeds; ++seed) {
    Genome g = TestGenome(100 + seed);
    double first = 0, last = 0;
    for (int round = 0; round < kRounds; ++round) {
      std::vector<FloatVector> updated;
      const GenomeResult r =
          ev.Evaluate(g, {{0, DeriveSeed(seed, Stream::kAdapt, round, 0, 0)}},
                      nullptr, &updated);
      if (round == 0) first = r.tasks[0].eval_return;
      last = r.tasks[0].eval_return;
      std::copy(updated[0].begin(), updated[0].end(), g.params.begin());
    }
    first_sum += first;
    last_sum += last;
  }
  const double first_mean = first_sum / kSeeds, last_mean = last_sum / kSeeds;
  std::printf("chained: first %.3f last %.3f\n", first_mean, last_mean);
  EXPECT_GT(last_mean, first_mean + 3.0)
      << "first " << first_mean << " last " << last_mean;
}

}  // namespace
}  // namespace mlin
