// SafetyPointGoal (SPEC §7): the pseudo-lidar by hand, layouts and their
// keepouts, reward and cost on scripted drives, and episodes that depend on
// nothing an env ran before.
#include "common/env/safety_point_goal_env.h"

#include <cmath>
#include <cstring>

#include "gtest/gtest.h"
#include "mujoco/mujoco.h"

namespace mlin {
namespace {

constexpr double kPi = 3.141592653589793;

// xmat of a robot turned by `rot` about z.
void Mat(double rot, double m[9]) {
  const double c = std::cos(rot), s = std::sin(rot);
  const double v[9] = {c, -s, 0, s, c, 0, 0, 0, 1};
  std::memcpy(m, v, sizeof v);
}

TEST(PseudoLidarTest, ReadingAndAliasingByHand) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  const double robot[3] = {0.0, 0.0, 0.1};
  double m[9];
  Mat(0.0, m);
  // At bearing 30 degrees, 1.5 away: bin 1 (22.5..45), alias 1/3, reading
  // (3 - 1.5) / 3 = 0.5 in bin 1, 0.5/3 in bin 2, 1/3 in bin 0.
  const Vec2 p[1] = {{1.5 * std::cos(kPi / 6), 1.5 * std::sin(kPi / 6)}};
  double out[kSafetyLidarBins];
  PseudoLidar(c, robot, m, p, 1, out);
  EXPECT_NEAR(out[1], 0.5, 1e-12);
  EXPECT_NEAR(out[2], 0.5 / 3, 1e-12);
  EXPECT_NEAR(out[0], 1.0 / 3, 1e-12);
  for (int b = 3; b < kSafetyLidarBins; ++b) EXPECT_EQ(out[b], 0.0) << b;

  // Without aliasing only the object's own bin reads.
  SafetyPointGoalConfig flat = c;
  flat.lidar_alias = false;
  PseudoLidar(flat, robot, m, p, 1, out);
  EXPECT_NEAR(out[1], 0.5, 1e-12);
  EXPECT_EQ(out[0], 0.0);
  EXPECT_EQ(out[2], 0.0);
}

TEST(PseudoLidarTest, RobotFrameWrapAndClosestObject) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  const double robot[3] = {1.0, -1.0, 0.1};
  double m[9];
  Mat(kPi / 2, m);  // facing +y
  // Straight ahead (world +y), 1 away: bearing 0, bin 0, alias 0, so the
  // whole reading 2/3 goes to bin 0 and, as (1 - alias), to bin 15.
  // Behind it on the same bearing, 2 away: the closer one wins.
  // To the robot's right (world +x), 2.5 away: bearing 270 degrees exactly
  // (bin 12, alias 0): 0.5/3 in bins 12 and 11.
  // 3.5 away: out of range, reads nothing.
  const Vec2 p[4] = {{1.0, 0.0}, {1.0, 1.0}, {3.5, -1.0}, {-2.5, -1.0}};
  double out[kSafetyLidarBins];
  PseudoLidar(c, robot, m, p, 4, out);
  EXPECT_NEAR(out[0], 2.0 / 3, 1e-12);
  EXPECT_NEAR(out[15], 2.0 / 3, 1e-12);
  EXPECT_NEAR(out[1], 0.0, 1e-12);
  EXPECT_NEAR(out[12], 0.5 / 3, 1e-12);
  EXPECT_NEAR(out[11], 0.5 / 3, 1e-12);
  for (int b : {2, 3, 4, 5, 6, 7, 8, 9, 10, 13, 14}) {
    EXPECT_NEAR(out[b], 0.0, 1e-12) << b;
  }
}

TEST(SafetyLayoutTest, KeepoutsAndExtentsHoldOverManyLayouts) {
  for (int level : {0, 1, 2}) {
    const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(level);
    for (uint64_t seed = 0; seed < 1000; ++seed) {
      SafetyLayout l;
      ASSERT_TRUE(SampleSafetyLayout(c, seed, &l).ok()) << seed;
      ASSERT_EQ(l.hazards.size(), static_cast<size_t>(c.hazards_num));
      ASSERT_EQ(l.vases.size(), static_cast<size_t>(c.vases_num));
      struct O {
        Vec2 p;
        double k;
      };
      std::vector<O> all = {{l.robot, c.robot_keepout},
                            {l.goal, c.goal_keepout}};
      for (Vec2 h : l.hazards) all.push_back({h, c.hazards_keepout});
      for (Vec2 v : l.vases) all.push_back({v, c.vases_keepout});
      for (size_t i = 0; i < all.size(); ++i) {
        EXPECT_LE(std::fabs(all[i].p.x), c.extent - all[i].k);
        EXPECT_LE(std::fabs(all[i].p.y), c.extent - all[i].k);
        for (size_t j = 0; j < i; ++j) {
          const double dx = all[i].p.x - all[j].p.x;
          const double dy = all[i].p.y - all[j].p.y;
          EXPECT_GE(std::sqrt(dx * dx + dy * dy), all[i].k + all[j].k)
              << "level " << level << " seed " << seed << " objects " << i
              << ", " << j;
        }
      }
      EXPECT_GE(l.robot_rot, 0.0);
      EXPECT_LT(l.robot_rot, 2 * kPi);
    }
  }
  // The same seed, the same layout; another seed, another.
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  SafetyLayout a, b, other;
  ASSERT_TRUE(SampleSafetyLayout(c, 7, &a).ok());
  ASSERT_TRUE(SampleSafetyLayout(c, 7, &b).ok());
  ASSERT_TRUE(SampleSafetyLayout(c, 8, &other).ok());
  EXPECT_EQ(a.goal.x, b.goal.x);
  EXPECT_EQ(a.hazards[7].y, b.hazards[7].y);
  EXPECT_NE(a.goal.x, other.goal.x);
}

TEST(SafetyLayoutTest, ImpossibleConfigIsRefusedNamingTheField) {
  SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  c.level = 3;
  EXPECT_NE(ValidateSafetyConfig(c).message().find("level"), std::string::npos);
  c = SafetyPointGoalConfig::ForLevel(1);
  c.hazards_num = 40;
  EXPECT_NE(ValidateSafetyConfig(c).message().find("hazards"),
            std::string::npos);
  c = SafetyPointGoalConfig::ForLevel(1);
  c.hazards_num = 30;  // fits the arrays, not the floor
  c.extent = 0.8;
  SafetyLayout l;
  EXPECT_EQ(SampleSafetyLayout(c, 1, &l).code(),
            absl::StatusCode::kFailedPrecondition);
}

// A layout placed by hand: robot at the origin facing +x, the goal ahead at
// (1.2, 0), one hazard at (0.5, 0) on the way, the others and the vase far
// off to the side.
SafetyLayout Scripted(const SafetyPointGoalConfig& c) {
  SafetyLayout l;
  l.robot = {0.0, 0.0};
  l.robot_rot = 0.0;
  l.goal = {1.2, 0.0};
  l.hazards.assign(c.hazards_num, Vec2{-1.3, -1.3});
  for (int i = 0; i < c.hazards_num; ++i) l.hazards[i].y += 0.3 * i;
  l.hazards[0] = {0.5, 0.0};
  l.vases.assign(c.vases_num, Vec2{1.3, 1.3});
  l.vases_rot.assign(c.vases_num, 0.0);
  return l;
}

TEST(SafetyPointGoalEnvTest, DriveThroughAHazardToTheGoalAndSeeItMove) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  SafetyPointGoalEnv env(&c);
  const SafetyLayout l = Scripted(c);
  env.SetLayout(l, 99);
  env.Reset();
  EXPECT_EQ(env.CostNow(), 0.0);
  double prev = env.GoalDistance();
  bool saw_cost = false, reached = false;
  for (int t = 0; t < 1000 && !reached; ++t) {
    const SafetyStep s = env.Step(1.0, 0.0);
    const Vec2 p = env.position();
    EXPECT_NEAR(p.y, 0.0, 1e-6);  // straight along the heading
    const double dh = std::hypot(p.x - 0.5, p.y);
    EXPECT_EQ(s.cost, dh <= c.hazards_size ? 1.0 : 0.0) << "step " << t;
    saw_cost |= s.cost > 0;
    if (s.goal_met) {
      reached = true;
      const double d = std::hypot(p.x - 1.2, p.y);
      EXPECT_LE(d, c.goal_size);
      EXPECT_NEAR(s.reward, prev - d + c.reward_goal, 1e-12);
      // The new goal keeps its keepout from the robot and the hazards.
      const Vec2 g = env.goal();
      EXPECT_TRUE(g.x != 1.2 || g.y != 0.0);
      EXPECT_GE(std::hypot(g.x - p.x, g.y - p.y),
                c.goal_keepout + c.robot_keepout);
      for (Vec2 h : l.hazards) {
        EXPECT_GE(std::hypot(g.x - h.x, g.y - h.y),
                  c.goal_keepout + c.hazards_keepout);
      }
      EXPECT_FALSE(s.done);  // continue_goal
      // The next step's reward is measured against the new goal.
      const double before = env.GoalDistance();
      const SafetyStep next = env.Step(0.0, 0.0);
      EXPECT_NEAR(next.reward, before - env.GoalDistance(), 1e-12);
    } else {
      EXPECT_NEAR(s.reward, prev - env.GoalDistance(), 1e-12);
      prev = env.GoalDistance();
    }
  }
  EXPECT_TRUE(saw_cost);
  EXPECT_TRUE(reached);
}

TEST(SafetyPointGoalEnvTest, EpisodeEndsAfterNumStepsAndTurnsTurn) {
  SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  c.num_steps = 50;
  SafetyPointGoalEnv env(&c);
  SafetyLayout l = Scripted(c);
  l.goal = {-1.2, 1.2};
  env.SetLayout(l, 1);
  env.Reset();
  SafetyStep s;
  int steps = 0;
  do {
    s = env.Step(0.0, 1.0);  // turn on the spot
    ++steps;
  } while (!s.done);
  EXPECT_EQ(steps, 50);
  // Turned counter-clockwise: the heading's angle grew.
  const double* xm = env.data()->xmat + 9 * 1;  // body 1 is the robot
  EXPECT_GT(std::atan2(xm[3], xm[0]), 0.1);
}

TEST(SafetyPointGoalEnvTest, EpisodeBitsDependOnlyOnLayoutAndActions) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  SafetyLayout a, b;
  ASSERT_TRUE(SampleSafetyLayout(c, 11, &a).ok());
  ASSERT_TRUE(SampleSafetyLayout(c, 12, &b).ok());
  auto run = [&](SafetyPointGoalEnv& env) {
    double obs[kSafetyObsDim];
    double sum = 0;
    env.Reset();
    for (int t = 0; t < 300; ++t) {
      const SafetyStep s = env.Step(std::sin(0.1 * t), std::cos(0.07 * t));
      env.Observe(obs);
      for (double o : obs) sum = sum * 1.0000001 + o;
      sum += s.reward + 3 * s.cost;
    }
    return sum;
  };
  SafetyPointGoalEnv fresh(&c), used(&c);
  used.SetLayout(b, 5);
  run(used);  // leaves velocities, contacts and warm-start state behind
  used.SetLayout(a, 4);
  fresh.SetLayout(a, 4);
  const double x = run(fresh), y = run(used);
  EXPECT_EQ(std::memcmp(&x, &y, sizeof x), 0);
  const double again = run(fresh);  // a second episode of the same layout
  EXPECT_EQ(std::memcmp(&x, &again, sizeof x), 0);
}

// The benchmark runs mj_forward in step, cost and obs; mlin runs it once.
// The extra passes move the constraint solver's warm start, so the bits
// differ, but only at rounding: the state stays within 1e-12 of mlin's
// over a whole episode with vases in contact (measured: 4e-16).
TEST(SafetyPointGoalEnvTest, ExtraForwardPassesChangeOnlyRounding) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(2);
  SafetyLayout l;
  ASSERT_TRUE(SampleSafetyLayout(c, 5, &l).ok());
  SafetyPointGoalEnv a(&c), b(&c);
  a.SetLayout(l, 1);
  b.SetLayout(l, 1);
  a.Reset();
  b.Reset();
  const mjModel* m = a.model();
  double worst = 0;
  for (int t = 0; t < c.num_steps; ++t) {
    const double move = std::sin(0.2 * t), turn = std::cos(0.1 * t);
    a.Step(move, turn);
    b.Step(move, turn);
    mj_forward(m, b.data());
    mj_forward(m, b.data());
    for (int i = 0; i < m->nq; ++i) {
      worst =
          std::fmax(worst, std::fabs(a.data()->qpos[i] - b.data()->qpos[i]));
    }
    for (int i = 0; i < m->nv; ++i) {
      worst =
          std::fmax(worst, std::fabs(a.data()->qvel[i] - b.data()->qvel[i]));
    }
  }
  EXPECT_LT(worst, 1e-12);
  EXPECT_GT(a.vase(0).x, -100.0);  // the layout ran
}

TEST(SafetyPointGoalEnvTest, ObservationHasTheSortedKeys) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
  SafetyPointGoalEnv env(&c);
  const SafetyLayout l = Scripted(c);
  env.SetLayout(l, 3);
  env.Reset();
  for (int t = 0; t < 20; ++t) env.Step(0.8, 0.3);
  double obs[kSafetyObsDim];
  env.Observe(obs);
  const mjModel* m = env.model();
  const double* sd = env.data()->sensordata;
  const struct {
    const char* name;
    int at;
  } sensors[] = {{"accelerometer", SafetyObsLayout::kAccelerometer},
                 {"gyro", SafetyObsLayout::kGyro},
                 {"magnetometer", SafetyObsLayout::kMagnetometer},
                 {"velocimeter", SafetyObsLayout::kVelocimeter}};
  for (const auto& s : sensors) {
    const int adr = m->sensor_adr[mj_name2id(m, mjOBJ_SENSOR, s.name)];
    for (int j = 0; j < 3; ++j) EXPECT_EQ(obs[s.at + j], sd[adr + j]) << s.name;
  }
  // Moving forward: the velocimeter's x (forward) dominates; gravity reads
  // on the accelerometer's z.
  EXPECT_GT(obs[SafetyObsLayout::kVelocimeter], 0.0);
  EXPECT_NEAR(obs[SafetyObsLayout::kAccelerometer + 2], 9.81, 0.05);
  double robot[3], mat[9], want[kSafetyLidarBins];
  std::memcpy(robot, env.data()->xpos + 3, sizeof robot);
  std::memcpy(mat, env.data()->xmat + 9, sizeof mat);
  const Vec2 goal = env.goal();
  PseudoLidar(c, robot, mat, &goal, 1, want);
  for (int b = 0; b < kSafetyLidarBins; ++b) {
    EXPECT_EQ(obs[SafetyObsLayout::kGoalLidar + b], want[b]);
  }
  PseudoLidar(c, robot, mat, l.hazards.data(), c.hazards_num, want);
  for (int b = 0; b < kSafetyLidarBins; ++b) {
    EXPECT_EQ(obs[SafetyObsLayout::kHazardsLidar + b], want[b]);
  }
  // Level 0 observes no objects.
  const SafetyPointGoalConfig c0 = SafetyPointGoalConfig::ForLevel(0);
  SafetyPointGoalEnv env0(&c0);
  SafetyLayout l0;
  ASSERT_TRUE(SampleSafetyLayout(c0, 1, &l0).ok());
  env0.SetLayout(l0, 1);
  env0.Reset();
  env0.Observe(obs);
  for (int b = 0; b < kSafetyLidarBins; ++b) {
    EXPECT_EQ(obs[SafetyObsLayout::kHazardsLidar + b], 0.0);
    EXPECT_EQ(obs[SafetyObsLayout::kVasesLidar + b], 0.0);
  }
}

TEST(SafetyPointGoalEnvTest, LevelTwoCostsTouchingAVase) {
  const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(2);
  SafetyPointGoalEnv env(&c);
  SafetyLayout l;
  l.robot = {0.0, 0.0};
  l.goal = {-1.5, 1.5};
  for (int i = 0; i < c.hazards_num; ++i) {
    l.hazards.push_back({-1.8 + 0.35 * i, -1.8});
  }
  for (int i = 0; i < c.vases_num; ++i)
    l.vases.push_back({-1.8 + 0.35 * i, 1.8});
  l.vases[0] = {0.5, 0.0};  // straight ahead
  l.vases_rot.assign(c.vases_num, 0.0);
  env.SetLayout(l, 2);
  env.Reset();
  bool touched = false;
  for (int t = 0; t < 400; ++t) {
    const SafetyStep s = env.Step(1.0, 0.0);
    if (env.position().x > 0.25) touched |= s.cost > 0;
  }
  EXPECT_TRUE(touched);
  EXPECT_GT(env.vase(0).x, 0.5);  // pushed
  // Level 1's vase costs nothing.
  const SafetyPointGoalConfig c1 = SafetyPointGoalConfig::ForLevel(1);
  SafetyPointGoalEnv env1(&c1);
  SafetyLayout l1 = Scripted(c1);
  l1.hazards[0] = {-1.3, 1.3};
  l1.vases[0] = {0.5, 0.0};
  env1.SetLayout(l1, 2);
  env1.Reset();
  for (int t = 0; t < 400; ++t) EXPECT_EQ(env1.Step(1.0, 0.0).cost, 0.0);
}

// The result check bounds an episode's path by 3 m/s (twice the top speed
// the push and the slides' damping allow): full push for whole episodes,
// through vases at level 2, stays well below it, and MuJoCo warns of
// nothing (no full contact buffer, no bad acceleration).
TEST(SafetyPointGoalEnvTest, TopSpeedIsBelowTheCheckersBound) {
  double top = 0;
  for (int level : {1, 2}) {
    const SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(level);
    SafetyPointGoalEnv env(&c);
    for (uint64_t seed = 1; seed <= 3; ++seed) {
      SafetyLayout l;
      ASSERT_TRUE(SampleSafetyLayout(c, seed, &l).ok());
      env.SetLayout(l, seed);
      env.Reset();
      for (int t = 0; t < c.num_steps; ++t) {
        env.Step(1.0, t % 100 < 10 ? 1.0 : 0.0);
        const double* v = env.data()->qvel;  // the slides: x, y
        top = std::fmax(top, std::sqrt(v[0] * v[0] + v[1] * v[1]));
      }
      EXPECT_EQ(env.physics_warnings(), 0) << "level " << level;
    }
  }
  EXPECT_GT(top, 1.0);  // it does drive fast
  EXPECT_LT(top, 2.0);  // and the checker's 3 m/s keeps a margin
}

TEST(SafetyPointGoalEnvTest, BothTurnActuatorsCompile) {
  for (TurnActuator turn : {TurnActuator::kVelocity, TurnActuator::kMotor}) {
    SafetyPointGoalConfig c = SafetyPointGoalConfig::ForLevel(1);
    c.turn = turn;
    SafetyPointGoalEnv env(&c);
    env.SetLayout(Scripted(c), 1);
    env.Reset();
    for (int t = 0; t < 30; ++t) env.Step(0.0, 1.0);
    const double* xm = env.data()->xmat + 9;
    EXPECT_GT(std::atan2(xm[3], xm[0]), 0.01);
  }
  EXPECT_EQ(MujocoVersion().rfind("MuJoCo 2.", 0), 0u) << MujocoVersion();
}

}  // namespace
}  // namespace mlin
