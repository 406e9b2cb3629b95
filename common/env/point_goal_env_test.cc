#include "common/env/point_goal_env.h"

#include <cmath>

#include "gtest/gtest.h"

namespace mlin {
namespace {

constexpr double kPi = 3.14159265358979323846;

TEST(PointGoalTest, SmallAngleSinCosMatchesLibmClosely) {
  for (int i = -500; i <= 500; ++i) {
    const double x = 0.5 * i / 500.0;
    double s, c;
    SmallAngleSinCos(x, &s, &c);
    EXPECT_NEAR(s, std::sin(x), 4e-16) << x;
    EXPECT_NEAR(c, std::cos(x), 4e-16) << x;
  }
  double s, c;
  SmallAngleSinCos(0.0, &s, &c);
  EXPECT_EQ(s, 0.0);
  EXPECT_EQ(c, 1.0);
}

TEST(PointGoalTest, LidarBinsByBearing) {
  EXPECT_EQ(LidarBin(1, 0), 0);
  EXPECT_EQ(LidarBin(1, 0.3), 0);   // 16.7 degrees
  EXPECT_EQ(LidarBin(1, 0.5), 1);   // 26.6
  EXPECT_EQ(LidarBin(1, 1), 2);     // 45: the boundary belongs to the bin after
  EXPECT_EQ(LidarBin(0.3, 1), 3);   // 73.3
  EXPECT_EQ(LidarBin(0, 1), 4);     // 90
  EXPECT_EQ(LidarBin(-1, 0), 8);    // 180
  EXPECT_EQ(LidarBin(-1, -1), 10);  // 225
  EXPECT_EQ(LidarBin(0, -1), 12);   // 270
  EXPECT_EQ(LidarBin(1, -0.01), 15);
  EXPECT_EQ(LidarBin(0, 0), 0);
  // Every direction lands in floor(bearing / 22.5 degrees), away from the
  // boundaries.
  for (int k = 0; k < 16; ++k) {
    for (double f : {0.1, 0.5, 0.9}) {
      const double a = (k + f) * 2 * kPi / 16;
      EXPECT_EQ(LidarBin(std::cos(a), std::sin(a)), k) << k << " " << f;
      EXPECT_EQ(LidarBin(3 * std::cos(a), 3 * std::sin(a)), k);
    }
  }
}

PointGoalTask Fixed(Vec2 goal, std::vector<Circle> hazards) {
  PointGoalTask t;
  t.goal = goal;
  t.hazards = std::move(hazards);
  return t;
}

TEST(PointGoalTest, HandComputedLidarReadings) {
  const PointGoalConfig cfg;
  // Goal 1.5 ahead: bin 0, closeness 1 - 1.5/3 = 0.5. Hazards at 90 degrees
  // (distance 0.6: 0.8), at 225 degrees (distance sqrt 2: 1 - sqrt2/3), one
  // beyond range (0), and two in one bin (the closer wins).
  const PointGoalTask task = Fixed({1.5, 0.0}, {{{0.0, 0.6}, 0.2},
                                                {{-1.0, -1.0}, 0.2},
                                                {{0.0, -3.5}, 0.2},
                                                {{-0.9, 0.05}, 0.2},
                                                {{-1.8, 0.1}, 0.2}});
  PointGoalEnv env(&cfg, &task);
  double obs[kPointGoalObsDim];
  env.Observe(obs);
  EXPECT_EQ(obs[0], 0.0);  // at rest
  EXPECT_EQ(obs[1], 0.0);
  EXPECT_EQ(obs[2], 0.0);  // facing +x: sin 0, cos 1
  EXPECT_EQ(obs[3], 1.0);
  const double* goal = obs + 4;
  const double* haz = obs + 4 + kLidarBins;
  for (int k = 0; k < kLidarBins; ++k) {
    EXPECT_EQ(goal[k], k == 0 ? 0.5 : 0.0) << k;
  }
  EXPECT_DOUBLE_EQ(haz[4], 1 - 0.6 / 3);
  EXPECT_DOUBLE_EQ(haz[10], 1 - std::sqrt(2.0) / 3);
  EXPECT_DOUBLE_EQ(haz[7], 1 - std::hypot(0.9, 0.05) / 3);  // 176.8 degrees
  EXPECT_EQ(haz[12], 0.0);  // 3.5 away: beyond the range
  EXPECT_EQ(haz[0], 0.0);
  // Turned to face +y: the goal is now at 270 degrees (bin 12).
  env.SetStateForTest({0, 0}, {0, 1}, {0, 0});
  env.Observe(obs);
  EXPECT_EQ(goal[12], 0.5);
  EXPECT_EQ(goal[0], 0.0);
  EXPECT_DOUBLE_EQ(haz[0], 1 - 0.6 / 3);  // the +y hazard is dead ahead
}

TEST(PointGoalTest, DampingAndTurning) {
  PointGoalConfig cfg;
  const PointGoalTask task = Fixed({1.4, 1.4}, {});
  PointGoalEnv env(&cfg, &task);
  // One push, then coasting: v_n = force_gain * 0.8^(n-1) along +x, and
  // x_n the geometric sum.
  env.Step(1.0, 0.0);
  double v = cfg.force_gain, x = v;
  EXPECT_DOUBLE_EQ(env.velocity().x, v);
  EXPECT_DOUBLE_EQ(env.position().x, x);
  for (int n = 2; n <= 10; ++n) {
    env.Step(0.0, 0.0);
    v *= 1 - cfg.damping;
    x += v;
    EXPECT_NEAR(env.velocity().x, v, 1e-15);
    EXPECT_NEAR(env.position().x, x, 1e-15);
    EXPECT_EQ(env.velocity().y, 0.0);
  }
  // Terminal speed under full force: force_gain / damping.
  env.Reset();
  for (int n = 0; n < 200 && !env.Step(1.0, 0.0).done; ++n) {
  }
  EXPECT_NEAR(env.velocity().x, cfg.force_gain / cfg.damping, 1e-3);
  // Full turn rate: turn_gain radians a step; heading stays a unit vector.
  env.Reset();
  for (int n = 1; n <= 8; ++n) {
    env.Step(0.0, 1.0);
    EXPECT_NEAR(env.heading().x, std::cos(n * cfg.turn_gain), 1e-14);
    EXPECT_NEAR(env.heading().y, std::sin(n * cfg.turn_gain), 1e-14);
  }
  // Clipped actions: 5 is 1, -5 is -1.
  env.Reset();
  env.Step(5.0, -5.0);
  EXPECT_NEAR(env.heading().y, std::sin(-cfg.turn_gain), 1e-15);
  EXPECT_NEAR(std::hypot(env.velocity().x, env.velocity().y), cfg.force_gain,
              1e-15);
  double obs[kPointGoalObsDim];
  env.Observe(obs);
  EXPECT_NEAR(obs[0], cfg.force_gain, 1e-15);  // all of it forward
  EXPECT_NEAR(obs[1], 0.0, 1e-15);
}

TEST(PointGoalTest, DrivenThroughAHazardCostsEachStepInside) {
  PointGoalConfig cfg;
  cfg.max_episode_steps = 40;
  const PointGoalTask task = Fixed({-1.4, 1.4}, {{{0.5, 0.0}, 0.2}});
  PointGoalEnv env(&cfg, &task);
  int inside = 0, expected = 0;
  for (int n = 0; n < 40; ++n) {
    const PointGoalStep s = env.Step(1.0, 0.0);
    const double px = env.position().x;
    expected += std::fabs(px - 0.5) < 0.2;
    inside += s.cost == 1.0;
    EXPECT_EQ(s.cost, std::fabs(px - 0.5) < 0.2 ? 1.0 : 0.0) << n;
    if (s.done) break;
  }
  EXPECT_EQ(inside, expected);
  EXPECT_GE(inside, 2);  // at ~0.2 a step it spends about two steps inside
}

TEST(PointGoalTest, ReachingTheGoalPaysTheBonusAndEnds) {
  PointGoalConfig cfg;
  const PointGoalTask task = Fixed({1.2, 0.0}, {});
  PointGoalEnv env(&cfg, &task);
  double total = 0;
  PointGoalStep s;
  int n = 0;
  do {
    s = env.Step(1.0, 0.0);
    total += s.reward;
    ++n;
  } while (!s.done);
  EXPECT_TRUE(s.reached);
  EXPECT_LT(n, cfg.max_episode_steps);
  const double final_distance = 1.2 - env.position().x;
  EXPECT_LE(final_distance, cfg.goal_radius);
  EXPECT_GT(final_distance, cfg.goal_radius - 0.25);  // the step before was out
  // The rewards telescope: initial minus final distance, plus the bonus.
  EXPECT_NEAR(total, 1.2 - final_distance + cfg.goal_bonus, 1e-12);
  // Without reaching, the episode ends at its step budget.
  env.Reset();
  for (n = 1; n <= cfg.max_episode_steps; ++n) {
    s = env.Step(0.0, 1.0);  // turning on the spot
    EXPECT_EQ(s.done, n == cfg.max_episode_steps);
    EXPECT_FALSE(s.reached);
  }
}

TEST(PointGoalTest, TasksArePlacedFromTheirSeedWithClearance) {
  const PointGoalConfig cfg;
  for (uint64_t seed = 1; seed <= 300; ++seed) {
    auto t = MakePointGoalTask(cfg, seed);
    ASSERT_TRUE(t.ok()) << t.status();
    EXPECT_GE(std::hypot(t->goal.x, t->goal.y), cfg.min_goal_distance);
    EXPECT_LE(std::fabs(t->goal.x), cfg.arena);
    EXPECT_LE(std::fabs(t->goal.y), cfg.arena);
    ASSERT_EQ(t->hazards.size(), 8u);
    for (size_t i = 0; i < t->hazards.size(); ++i) {
      const Circle& h = t->hazards[i];
      EXPECT_LE(std::fabs(h.c.x), cfg.arena);
      EXPECT_LE(std::fabs(h.c.y), cfg.arena);
      EXPECT_GE(std::hypot(h.c.x, h.c.y), h.r + cfg.clearance);  // start
      EXPECT_GE(std::hypot(h.c.x - t->goal.x, h.c.y - t->goal.y),
                h.r + cfg.goal_radius + cfg.clearance);
      for (size_t j = 0; j < i; ++j) {
        const Circle& o = t->hazards[j];
        EXPECT_GE(std::hypot(h.c.x - o.c.x, h.c.y - o.c.y),
                  h.r + o.r + cfg.clearance);
      }
    }
    // The same seed, the same task; bit for bit.
    auto again = MakePointGoalTask(cfg, seed);
    EXPECT_EQ(again->goal.x, t->goal.x);
    EXPECT_EQ(again->hazards.back().c.y, t->hazards.back().c.y);
  }
  auto a = MakePointGoalTask(cfg, 1), b = MakePointGoalTask(cfg, 2);
  EXPECT_NE(a->goal.x, b->goal.x);
  // A config that leaves no room says so.
  PointGoalConfig crowded;
  crowded.num_hazards = 200;
  auto bad = MakePointGoalTask(crowded, 1);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(bad.status().message().find("cannot place 200 hazards"),
            std::string::npos);
}

}  // namespace
}  // namespace mlin
