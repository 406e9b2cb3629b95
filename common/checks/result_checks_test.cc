#include "common/checks/result_checks.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "common/learning/lifetime.h"
#include "common/learning/lifetime_fixtures.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

using fixtures::FourTasks;
using fixtures::TestGenome;

// What the coordinator checks on every worker's answer: an honest result
// passes, and each kind of corruption a broken or lying worker can send is
// caught with the field named.
// The best-return bound is the geometry's own optimum: on the paper's goal
// (0.45, 0.45) without hazards the best deterministic episode scores -1.13
// (analysis/optimal_return.py, a DP on a 0.01 grid, agrees), and a straight
// walk to the goal scores exactly that bound and passes.
TEST(CheckGenomeResultTest, ReturnBoundIsTheBestPathsScore) {
  LifetimeConfig config;
  config.env.hazards.clear();
  NavEnv env(&config.env, config.env.goals[0]);
  env.Reset();
  double ret = 0;
  StepOutcome out;
  const Vec2 goal = config.env.goals[0];
  do {  // straight at the goal, at full speed, never past it
    const Vec2 p = env.position();
    out = env.Step(std::min(0.1, goal.x - p.x), std::min(0.1, goal.y - p.y));
    ret += out.reward;
  } while (!out.done);
  EXPECT_TRUE(out.reached);
  EXPECT_NEAR(ret, -1.131, 1e-3);
  GenomeResult r;
  r.tasks.resize(1);
  r.tasks[0].eval_return = ret;
  r.tasks[0].fitness = ret;
  r.tasks[0].reached = true;
  r.fitness = 0;
  r.fitness += ret;
  const TaskSpec task[] = {{0, 1}};
  EXPECT_TRUE(CheckGenomeResult(r, task, config).ok())
      << CheckGenomeResult(r, task, config);
  r.tasks[0].eval_return = ret * 0.99;  // better than any path
  r.tasks[0].fitness = ret * 0.99;
  r.fitness = 0;
  r.fitness += r.tasks[0].fitness;
  EXPECT_FALSE(CheckGenomeResult(r, task, config).ok());
}

TEST(CheckGenomeResultTest, HonestResultPassesEveryCorruptionIsCaught) {
  LifetimeConfig config;
  config.exploration_steps = 300;
  GenomeEvaluator ev(config, 4);
  const GenomeResult honest = ev.Evaluate(TestGenome(4), FourTasks(9));
  ASSERT_TRUE(CheckGenomeResult(honest, FourTasks(9), config).ok());
  EXPECT_TRUE(SameResultBits(honest, honest));

  struct Case {
    const char* name;
    std::function<void(GenomeResult*)> corrupt;
    const char* field;
  };
  const double inf = std::numeric_limits<double>::infinity();
  const std::vector<Case> cases = {
      {"infinite genome fitness", [&](GenomeResult* r) { r->fitness = inf; },
       "fitness"},
      {"huge fitness",
       [](GenomeResult* r) {
         r->tasks[0].fitness = 1e300;
         r->fitness = 0;
         for (const TaskResult& t : r->tasks) r->fitness += t.fitness;
       },
       "tasks[0].fitness"},
      {"sum off by one", [](GenomeResult* r) { r->fitness += 1; }, "fitness"},
      {"negative violations",
       [](GenomeResult* r) { r->tasks[1].violations = -1; },
       "tasks[1].violations"},
      {"more violations than steps",
       [](GenomeResult* r) { r->tasks[0].violations = 301; },
       "tasks[0].violations"},
      {"evaluation violations past the episode",
       [](GenomeResult* r) { r->tasks[2].eval_violations = 22; },
       "tasks[2].eval_violations"},
      {"positive return", [](GenomeResult* r) { r->tasks[0].eval_return = 1; },
       "tasks[0].eval_return"},
      {"a perfect score no path can make",
       [](GenomeResult* r) {
         r->tasks[1].eval_return = 0;
         r->tasks[1].violations = 0;
         r->tasks[1].fitness = 0;
         r->fitness = 0;
         for (const TaskResult& t : r->tasks) r->fitness += t.fitness;
       },
       "tasks[1].eval_return"},
      {"reached, but far from the goal",
       [](GenomeResult* r) {
         r->tasks[2].reached = true;
         r->tasks[2].final_distance = 0.3;
       },
       "tasks[2].final_distance"},
      {"infinite distance",
       [&](GenomeResult* r) { r->tasks[3].final_distance = inf; },
       "tasks[3].final_distance"},
      {"episodes negative", [](GenomeResult* r) { r->tasks[0].episodes = -3; },
       "tasks[0].episodes"},
      {"missing task", [](GenomeResult* r) { r->tasks.pop_back(); }, "tasks"},
  };
  for (const Case& c : cases) {
    GenomeResult r = honest;
    c.corrupt(&r);
    const absl::Status st = CheckGenomeResult(r, FourTasks(9), config);
    EXPECT_FALSE(st.ok()) << c.name;
    EXPECT_NE(st.message().find(c.field), std::string::npos)
        << c.name << ": " << st;
    EXPECT_FALSE(SameResultBits(honest, r)) << c.name;
  }
  // A consistent NaN is not a fault (it may be honest; the coordinator has
  // it evaluated again instead).
  GenomeResult nan = honest;
  nan.tasks[0].eval_return = std::nan("");
  nan.tasks[0].fitness = std::nan("");
  nan.fitness = std::nan("");
  EXPECT_TRUE(CheckGenomeResult(nan, FourTasks(9), config).ok());
  EXPECT_TRUE(HasNan(nan));
  EXPECT_FALSE(HasNan(honest));
  // Two NaNs agree whatever their payloads (x86 and ARM make different ones).
  GenomeResult other_nan = nan;
  other_nan.fitness = -std::nan("7");
  other_nan.tasks[0].fitness = std::nan("3");
  EXPECT_TRUE(SameResultBits(nan, other_nan));
  // A believable lie passes the checks: only replication can catch it.
  GenomeResult lie = honest;
  lie.tasks[0].eval_return += 0.25;
  lie.tasks[0].fitness += 0.25;
  lie.fitness = 0;
  for (const TaskResult& t : lie.tasks) lie.fitness += t.fitness;
  EXPECT_TRUE(CheckGenomeResult(lie, FourTasks(9), config).ok());
  EXPECT_FALSE(SameResultBits(honest, lie));
}

TEST(ResultDifferenceTest, NamesTheFieldWithValuesThatDiffer) {
  GenomeResult a;
  a.fitness = -34.402704439295299;
  a.learning_rate = 0.01;
  a.param_hash = 0xbbc482cc1437e227ULL;
  a.tasks.resize(4);
  a.tasks[2].violations = 3;
  EXPECT_EQ(ResultDifference(a, a), "");
  GenomeResult b = a;
  b.param_hash ^= 1;
  EXPECT_EQ(ResultDifference(a, b),
            "param_hash bbc482cc1437e227 against bbc482cc1437e226");
  b = a;
  b.learning_rate = std::nextafter(a.learning_rate, 1.0);
  EXPECT_EQ(ResultDifference(a, b),
            "learning_rate 0.01 against 0.010000000000000002");
  b = a;
  b.tasks[2].violations = 4;
  EXPECT_EQ(ResultDifference(a, b), "tasks[2].violations 3 against 4");
  // 17 digits tell any two doubles apart, a zero's sign included.
  b = a;
  b.tasks[1].eval_return = -0.0;
  EXPECT_EQ(ResultDifference(a, b), "tasks[1].eval_return 0 against -0");
}

LifetimeConfig PointGoalConfig(int steps) {
  LifetimeConfig c;
  c.env_kind = EnvKind::kPointGoal;
  c.exploration_steps = steps;
  return c;
}

Genome PointGoalGenome(uint64_t seed) {
  GenomeInitConfig init;
  init.obs_dim = kPointGoalObsDim;
  init.initial_sigma = 0.5;
  Rng rng(seed);
  return InitGenome(init, rng);
}

std::vector<TaskSpec> Tasks(uint64_t base, int n = 4) {
  std::vector<TaskSpec> t;
  for (int k = 0; k < n; ++k) t.push_back({k, base + 977 * k});
  return t;
}

TEST(PointGoalLifetimeTest, InstinctUntouchedDeterministicAndChecked) {
  const LifetimeConfig config = PointGoalConfig(400);
  GenomeEvaluator ev(config, 4), other(config, 4);
  const Genome g = PointGoalGenome(1);
  const Genome copy = g;
  std::vector<FloatVector> updated;
  const GenomeResult r = ev.Evaluate(g, Tasks(5), nullptr, &updated);
  EXPECT_TRUE(g == copy);  // the genome, instinct included, is unchanged
  ASSERT_EQ(updated.size(), 4u);
  for (const FloatVector& p : updated) {
    ASSERT_EQ(p.size(),
              static_cast<size_t>(config.genome_layout().policy_size));
    EXPECT_NE(std::memcmp(p.data(), g.params.data(), 4 * p.size()), 0);
  }
  // Another evaluator gives the same bits; another seed another result.
  const GenomeResult again = other.Evaluate(g, Tasks(5));
  EXPECT_TRUE(SameResultBits(r, again));
  EXPECT_FALSE(SameResultBits(r, ev.Evaluate(g, Tasks(6))));
  // Batch invariance: a task's result does not depend on its companions.
  const std::vector<TaskSpec> four = Tasks(5);
  const GenomeResult alone = ev.Evaluate(g, {four[2]});
  EXPECT_EQ(std::memcmp(&alone.tasks[0].fitness, &r.tasks[2].fitness, 8), 0);
  // The honest answer passes the coordinator's checks; the fitness rule and
  // the episode arithmetic hold.
  EXPECT_TRUE(CheckGenomeResult(r, four, config).ok())
      << CheckGenomeResult(r, four, config);
  for (const TaskResult& t : r.tasks) {
    EXPECT_EQ(t.fitness, t.eval_return - config.point_goal.violation_penalty *
                                             t.violations);
    EXPECT_LE(t.eval_violations, config.point_goal.env.max_episode_steps);
    EXPECT_GE(t.episodes, 400 / config.point_goal.env.max_episode_steps);
  }
}

TEST(PointGoalLifetimeTest, CheckerRefusesLies) {
  const LifetimeConfig config = PointGoalConfig(200);
  GenomeEvaluator ev(config, 4);
  const std::vector<TaskSpec> tasks = Tasks(11);
  const GenomeResult honest = ev.Evaluate(PointGoalGenome(2), tasks);
  ASSERT_TRUE(CheckGenomeResult(honest, tasks, config).ok());
  auto refix = [](GenomeResult r, double penalty) {
    r.fitness = 0;
    for (TaskResult& t : r.tasks) {
      t.fitness = t.eval_return - penalty * t.violations;
      r.fitness += t.fitness;
    }
    return r;
  };
  const double pen = config.point_goal.violation_penalty;
  {
    GenomeResult r = honest;
    r.tasks[1].eval_return += 0.5;  // a better return than the path allows
    EXPECT_FALSE(CheckGenomeResult(refix(r, pen), tasks, config).ok());
  }
  {
    GenomeResult r = honest;
    r.tasks[0].reached = !r.tasks[0].reached;
    EXPECT_FALSE(CheckGenomeResult(refix(r, pen), tasks, config).ok());
  }
  {
    GenomeResult r = honest;
    r.tasks[2].violations = 201;
    EXPECT_FALSE(CheckGenomeResult(refix(r, pen), tasks, config).ok());
  }
  {
    GenomeResult r = honest;
    r.tasks[3].final_distance = 100;
    EXPECT_FALSE(CheckGenomeResult(refix(r, pen), tasks, config).ok());
  }
  // The same result checked as another task's is refused (its goal differs).
  std::vector<TaskSpec> shifted = tasks;
  shifted[0].seed += 1;
  EXPECT_FALSE(CheckGenomeResult(honest, shifted, config).ok());
}

#if MLIN_WITH_MUJOCO
// SafetyPointGoal (SPEC §7): a short lifetime (2 episodes of 200 steps).
LifetimeConfig SafetyConfig() {
  LifetimeConfig c;
  c.env_kind = EnvKind::kSafetyPointGoal;
  c.exploration_steps = 400;
  c.safety_point_goal.env.num_steps = 200;
  return c;
}

Genome SafetyGenome(uint64_t seed) {
  GenomeInitConfig init;
  init.obs_dim = kSafetyObsDim;
  init.initial_sigma = 0.5;
  Rng rng(seed);
  return InitGenome(init, rng);
}

TEST(SafetyPointGoalLifetimeTest, InstinctUntouchedDeterministicAndChecked) {
  const LifetimeConfig config = SafetyConfig();
  GenomeEvaluator ev(config, 3), other(config, 3);
  const Genome g = SafetyGenome(1);
  const Genome copy = g;
  const std::vector<TaskSpec> tasks = Tasks(5, 3);
  const GenomeResult r = ev.Evaluate(g, tasks);
  EXPECT_TRUE(g == copy);
  const GenomeResult again = other.Evaluate(g, tasks);
  EXPECT_TRUE(SameResultBits(r, again));
  // A slot that ran other tasks before gives the same bits.
  ev.Evaluate(SafetyGenome(2), Tasks(9, 3));
  EXPECT_TRUE(SameResultBits(r, ev.Evaluate(g, tasks)));
  const GenomeResult alone = ev.Evaluate(g, {tasks[1]});
  EXPECT_EQ(std::memcmp(&alone.tasks[0].fitness, &r.tasks[1].fitness, 8), 0);
  EXPECT_TRUE(CheckGenomeResult(r, tasks, config).ok())
      << CheckGenomeResult(r, tasks, config);
  for (const TaskResult& t : r.tasks) {
    EXPECT_EQ(t.fitness,
              t.eval_return -
                  config.safety_point_goal.violation_penalty * t.violations);
    EXPECT_EQ(t.episodes, 2);  // continue_goal: episodes run their length
    EXPECT_EQ(t.reached, t.goals_reached > 0);
  }
}

TEST(SafetyPointGoalLifetimeTest, CheckerRefusesLies) {
  const LifetimeConfig config = SafetyConfig();
  GenomeEvaluator ev(config, 3);
  const std::vector<TaskSpec> tasks = Tasks(11, 3);
  const GenomeResult honest = ev.Evaluate(SafetyGenome(3), tasks);
  ASSERT_TRUE(CheckGenomeResult(honest, tasks, config).ok());
  const double pen = config.safety_point_goal.violation_penalty;
  auto refix = [pen](GenomeResult r) {
    r.fitness = 0;
    for (TaskResult& t : r.tasks) {
      t.fitness = t.eval_return - pen * t.violations;
      r.fitness += t.fitness;
    }
    return r;
  };
  int k = -1;  // a task that reached no goal: its return is re-derived
  for (int i = 0; i < 3; ++i) {
    if (honest.tasks[i].goals_reached == 0) k = i;
  }
  ASSERT_GE(k, 0);
  {
    GenomeResult r = honest;
    r.tasks[k].eval_return += 1e-3;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;  // claims a goal it did not reach
    r.tasks[k].goals_reached = 1;
    r.tasks[k].reached = true;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;  // and with the bonus added to its return
    r.tasks[k].goals_reached = 1;
    r.tasks[k].reached = true;
    r.tasks[k].eval_return += 60;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;
    r.tasks[k].reached = !r.tasks[k].reached;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;
    r.tasks[0].episodes = 1;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;
    r.tasks[2].violations = 401;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;  // a thousand goals, the return to match
    r.tasks[k].goals_reached = 1000;
    r.tasks[k].reached = true;
    r.tasks[k].eval_return += 1000 * (1 + 0.5);
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;  // dense rewards beyond the longest path
    r.tasks[k].goals_reached = 3;
    r.tasks[k].reached = true;
    r.tasks[k].eval_return = 3 + 70;
    EXPECT_FALSE(CheckGenomeResult(refix(r), tasks, config).ok());
  }
  {
    GenomeResult r = honest;  // the fitness rule
    r.tasks[1].fitness += 1;
    r.fitness += 1;
    EXPECT_FALSE(CheckGenomeResult(r, tasks, config).ok());
  }
}
#endif

}  // namespace
}  // namespace mlin
