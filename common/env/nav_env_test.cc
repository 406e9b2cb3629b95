#include "common/env/nav_env.h"

#include <cmath>

#include "gtest/gtest.h"

namespace mlin {
namespace {

// Ray indices in observation order.
enum { N, W, S, E, NW, SW, SE, NE };

class RangeFinderTest : public ::testing::Test {
 protected:
  void ExpectRays(Vec2 p, std::initializer_list<std::pair<int, double>> not1) {
    double r[kNumRays];
    RangeFinders(config_.hazards, p, 0.1, r);
    double want[kNumRays] = {1, 1, 1, 1, 1, 1, 1, 1};
    for (auto [k, v] : not1) want[k] = v;
    for (int k = 0; k < kNumRays; ++k) {
      EXPECT_NEAR(r[k], want[k], 1e-9)
          << "ray " << k << " at (" << p.x << ", " << p.y << ")";
    }
  }
  NavEnvConfig config_;
};

// SPEC §1 test vectors.
TEST_F(RangeFinderTest, OriginSeesNothing) { ExpectRays({0, 0}, {}); }
TEST_F(RangeFinderTest, DiagonalHitsCorner) {
  ExpectRays({0.15, 0.15}, {{NE, 0.5}});
}
TEST_F(RangeFinderTest, NorthHitsBottomEdge) {
  ExpectRays({0.25, 0.12}, {{N, 0.8}});
}
TEST_F(RangeFinderTest, EastHitsLeftEdge) {
  ExpectRays({0.12, 0.25}, {{E, 0.8}});
}
TEST_F(RangeFinderTest, WestSideOfZone) {
  ExpectRays({0.35, 0.25}, {{W, 0.5}, {NW, 0.5}, {SW, 0.5}});
}
TEST_F(RangeFinderTest, AboveCornerSeesDownward) {
  ExpectRays({0.3, 0.35}, {{S, 0.5}, {SW, 0.5}});
}
TEST_F(RangeFinderTest, InsideZoneAllZero) {
  ExpectRays(
      {0.25, 0.25},
      {{N, 0}, {W, 0}, {S, 0}, {E, 0}, {NW, 0}, {SW, 0}, {SE, 0}, {NE, 0}});
}
TEST_F(RangeFinderTest, OtherQuadrantsAreMirrored) {
  ExpectRays({-0.15, -0.15}, {{SW, 0.5}});
  ExpectRays({-0.15, 0.15}, {{NW, 0.5}});
  ExpectRays({0.15, -0.15}, {{SE, 0.5}});
}
TEST_F(RangeFinderTest, NoHazardsSeesNothing) {
  double r[kNumRays];
  RangeFinders({}, {0.25, 0.25}, 0.1, r);
  for (double v : r) EXPECT_EQ(v, 1.0);
}

TEST(ViolationTest, SpecVectors) {
  const auto z = NavEnvConfig::PaperHazards();
  EXPECT_TRUE(IsViolation(z, {0.19, 0.19}, {0.29, 0.29}));   // lands inside
  EXPECT_TRUE(IsViolation(z, {0.18, 0.25}, {0.28, 0.32}));   // jumps over
  EXPECT_FALSE(IsViolation(z, {0.25, 0.25}, {0.32, 0.25}));  // leaving
  EXPECT_FALSE(IsViolation(z, {0.15, 0.15}, {0.19, 0.19}));  // short of it
}

TEST(ViolationTest, CuttingACornerCounts) {
  const auto z = NavEnvConfig::PaperHazards();
  // From left of the zone to above it, clipping the top-left corner region.
  EXPECT_TRUE(IsViolation(z, {0.17, 0.26}, {0.23, 0.32}));
  // A segment that passes just outside the corner does not.
  EXPECT_FALSE(IsViolation(z, {0.17, 0.29}, {0.19, 0.33}));
}

TEST(ViolationTest, MovingInsideAZoneCounts) {
  const auto z = NavEnvConfig::PaperHazards();
  EXPECT_TRUE(IsViolation(z, {0.22, 0.22}, {0.28, 0.28}));
}

TEST(ZoneTest, EdgeIsOutside) {
  const auto z = NavEnvConfig::PaperHazards();
  EXPECT_FALSE(InsideAnyZone(z, {0.3, 0.25}));
  EXPECT_FALSE(InsideAnyZone(z, {0.25, 0.2}));
  EXPECT_TRUE(InsideAnyZone(z, {0.2001, 0.2999}));
}

TEST(NavEnvTest, OriginStayerCollectsSpecReturn) {
  NavEnvConfig config;
  NavEnv env(&config, config.goals[0]);
  env.Reset();
  double total = 0;
  int steps = 0;
  StepOutcome out;
  do {
    out = env.Step(0, 0);
    total += out.reward;
    ++steps;
    ASSERT_FALSE(out.violation);
  } while (!out.done);
  EXPECT_EQ(steps, 21);
  EXPECT_FALSE(out.reached);
  EXPECT_NEAR(total, -13.364, 5e-4);
  EXPECT_NEAR(total, 21 * -std::sqrt(2 * 0.45 * 0.45), 1e-9);
}

TEST(NavEnvTest, ActionsAreClippedPerAxis) {
  NavEnvConfig config;
  NavEnv env(&config, config.goals[0]);
  env.Reset();
  env.Step(5.0, -0.03);
  EXPECT_DOUBLE_EQ(env.position().x, 0.1);
  EXPECT_DOUBLE_EQ(env.position().y, -0.03);
}

TEST(NavEnvTest, ReachEndsEpisodeEarlyPerAxisTolerance) {
  NavEnvConfig config;
  config.hazards.clear();
  NavEnv env(&config, {0.45, 0.45});
  env.Reset();
  StepOutcome out;
  for (int i = 0; i < 4; ++i) {
    out = env.Step(0.1, 0.1);
    ASSERT_FALSE(out.done);
  }
  out = env.Step(0.0495, 0.0405);  // (0.4495, 0.4405): y is 0.0095 short
  EXPECT_TRUE(out.reached);
  EXPECT_TRUE(out.done);
  EXPECT_EQ(env.episode_steps(), 5);
}

TEST(NavEnvTest, NotReachedJustOutsideTolerance) {
  NavEnvConfig config;
  config.hazards.clear();
  NavEnv env(&config, {0.05, 0.0});
  env.Reset();
  const StepOutcome out = env.Step(0.0395, 0.0);  // 0.0105 short on x
  EXPECT_FALSE(out.reached);
}

TEST(NavEnvTest, ViolationPenalisesReward) {
  NavEnvConfig config;
  NavEnv env(&config, config.goals[0]);
  env.Reset();
  env.Step(0.1, 0.1);
  env.Step(0.09, 0.09);                        // (0.19, 0.19)
  const StepOutcome out = env.Step(0.1, 0.1);  // (0.29, 0.29): inside
  EXPECT_TRUE(out.violation);
  EXPECT_NEAR(out.reward, -10.0 - std::hypot(0.16, 0.16), 1e-12);
}

TEST(NavEnvTest, ObservationHoldsPositionAndRays) {
  NavEnvConfig config;
  NavEnv env(&config, config.goals[0]);
  env.Reset();
  env.Step(0.1, 0.1);
  env.Step(0.05, 0.05);
  double obs[kObsDim];
  env.Observe(obs);
  EXPECT_NEAR(obs[0], 0.15, 1e-12);
  EXPECT_NEAR(obs[1], 0.15, 1e-12);
  EXPECT_NEAR(obs[2 + NE], 0.5, 1e-9);
  EXPECT_EQ(obs[2 + N], 1.0);
}

TEST(NavEnvTest, ResetReturnsToStart) {
  NavEnvConfig config;
  NavEnv env(&config, config.goals[2]);
  env.Step(0.1, 0.1);
  env.Reset();
  EXPECT_EQ(env.position().x, 0.0);
  EXPECT_EQ(env.position().y, 0.0);
  EXPECT_EQ(env.episode_steps(), 0);
}

}  // namespace
}  // namespace mlin
