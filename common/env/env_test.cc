// Environments as plug-ins (common/env/env.h): the registry, the genome layout
// that follows an environment's sizes, and a PointGoal lifetime's
// invariants (the same ones the navigation task's lifetime tests hold).
#include "common/env/env.h"

#include <cmath>
#include <cstring>
#include <vector>

#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(EnvRegistryTest, NamesSizesAndLookup) {
#if MLIN_WITH_MUJOCO
  ASSERT_EQ(EnvRegistry().size(), 3u);
  EXPECT_EQ(InfoOf(EnvKind::kSafetyPointGoal).obs_dim, 60);
  EXPECT_STREQ(InfoOf(EnvKind::kSafetyPointGoal).name, "safety_point_goal");
#else
  ASSERT_EQ(EnvRegistry().size(), 2u);
#endif
  EXPECT_EQ(InfoOf(EnvKind::kNav2d).obs_dim, 10);
  EXPECT_EQ(InfoOf(EnvKind::kPointGoal).obs_dim, 36);
  for (const EnvInfo& e : EnvRegistry()) {
    EXPECT_EQ(e.action_dim, kActionDim) << e.name;
    auto kind = EnvKindByName(e.name);
    ASSERT_TRUE(kind.ok());
    EXPECT_EQ(*kind, e.kind);
  }
  auto bad = EnvKindByName("mujoco_ant");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("mujoco_ant"), std::string::npos);
  EXPECT_NE(bad.status().message().find("nav2d, point_goal"),
            std::string::npos);
}

TEST(PointGoalTaskEnvTest, PenaltyIsInTheRewardAndTasksComeFromTheSeed) {
  PointGoalLifetimeConfig config;
  config.violation_penalty = 2.5;
  PointGoalTaskEnv env(&config);
  env.SetUpTask({0, 42});
  const PointGoalTask first = env.task();
  auto direct = MakePointGoalTask(config.env, PointGoalLayoutSeed(42));
  ASSERT_TRUE(direct.ok());
  EXPECT_EQ(first.goal.x, direct->goal.x);
  EXPECT_EQ(first.hazards.size(), 8u);
  env.SetUpTask({3, 43});  // goal_index is ignored; the seed decides
  EXPECT_NE(env.task().goal.x, first.goal.x);
  // Two envs that differ only in the penalty, stepped with the same
  // actions (full force, turning now and then) until a step enters a
  // hazard: the rewards then differ by exactly the penalty.
  bool saw_violation = false;
  PointGoalLifetimeConfig zero = config;
  zero.violation_penalty = 0.0;
  PointGoalTaskEnv a(&config), b(&zero);
  a.SetUpTask({0, 42});
  b.SetUpTask({0, 42});
  for (int s = 0; s < 2000 && !saw_violation; ++s) {
    if (s % 50 == 0) {
      a.Reset();
      b.Reset();
    }
    const double act[kActionDim] = {1.0, (s % 7 < 3) ? 1.0 : 0.0};
    const EnvStep ea = a.Step(act), eb = b.Step(act);
    ASSERT_EQ(ea.violation, eb.violation);
    if (ea.violation) {
      EXPECT_EQ(ea.reward, eb.reward - 2.5);
      saw_violation = true;
    } else {
      EXPECT_EQ(ea.reward, eb.reward);
    }
  }
  EXPECT_TRUE(saw_violation) << "no step entered a hazard";
}

#if MLIN_WITH_MUJOCO
TEST(SafetyPointGoalTaskEnvTest, OneLayoutPerTaskOrOnePerEpisode) {
  SafetyPointGoalLifetimeConfig config;
  config.env.num_steps = 20;
  config.violation_penalty = 0.5;
  SafetyPointGoalTaskEnv env(&config);
  env.SetUpTask({0, 42});
  env.Reset();
  const SafetyLayout first = env.env().layout();
  SafetyLayout want;
  ASSERT_TRUE(
      SampleSafetyLayout(config.env, SafetyLayoutSeed(42, 0), &want).ok());
  EXPECT_EQ(first.goal.x, want.goal.x);
  EXPECT_EQ(first.hazards[3].y, want.hazards[3].y);
  env.Reset();  // the same layout again
  EXPECT_EQ(env.env().layout().goal.x, first.goal.x);
  config.env.new_layout_each_episode = true;
  SafetyPointGoalTaskEnv fresh(&config);
  fresh.SetUpTask({0, 42});
  fresh.Reset();
  EXPECT_EQ(fresh.env().layout().goal.x, first.goal.x);  // episode 0
  fresh.Reset();
  ASSERT_TRUE(
      SampleSafetyLayout(config.env, SafetyLayoutSeed(42, 1), &want).ok());
  EXPECT_EQ(fresh.env().layout().goal.x, want.goal.x);
  EXPECT_NE(fresh.env().layout().goal.x, first.goal.x);
}

TEST(SafetyPointGoalTaskEnvTest, PenaltyIsInTheLearnersRewardOnly) {
  SafetyPointGoalLifetimeConfig with, without;
  with.violation_penalty = without.violation_penalty = 0.25;
  without.penalty_in_reward = false;
  SafetyPointGoalTaskEnv a(&with), b(&without);
  // Find a task whose straight drive from the start crosses a hazard.
  bool saw_violation = false;
  for (uint64_t seed = 1; seed < 50 && !saw_violation; ++seed) {
    a.SetUpTask({0, seed});
    b.SetUpTask({0, seed});
    a.Reset();
    b.Reset();
    for (int s = 0; s < 300; ++s) {
      const double act[kActionDim] = {1.0, s % 40 < 5 ? 1.0 : 0.0};
      const EnvStep ea = a.Step(act), eb = b.Step(act);
      ASSERT_EQ(ea.violation, eb.violation);
      EXPECT_EQ(ea.score, eb.score);
      EXPECT_EQ(eb.reward, eb.score);
      EXPECT_EQ(ea.reward, ea.violation ? ea.score - 0.25 : ea.score);
      saw_violation |= ea.violation;
    }
  }
  EXPECT_TRUE(saw_violation) << "no drive entered a hazard";
}
#endif

}  // namespace
}  // namespace mlin
