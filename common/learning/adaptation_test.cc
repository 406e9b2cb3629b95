#include "common/learning/adaptation.h"

#include <cmath>
#include <cstring>

#include "gtest/gtest.h"

namespace mlin {
namespace {

// The genome slot 0 of a run with seed 99 starts from (the GA's InitialGenome,
// drawn here so the test needs only the learning layer).
Genome InitialGenomeOf(const GenomeInitConfig& init) {
  Rng rng(DeriveSeed(99, Stream::kInit, 0, 0, 0));
  return InitGenome(init, rng);
}

Genome Evolved() { return InitialGenomeOf(GenomeInitConfig{}); }

bool SamePolicy(const Genome& a, const Genome& b) {
  return std::memcmp(a.params.data(), b.params.data(),
                     4 * layout::kPolicySize) == 0;
}
bool SameInstinct(const Genome& a, const Genome& b) {
  return std::memcmp(a.params.data() + layout::kPolicySize,
                     b.params.data() + layout::kPolicySize,
                     4 * layout::kInstinctSize) == 0;
}

TEST(AdaptationTest, ParsesNamesAndRejectsOthers) {
  EXPECT_EQ(*ParseAdaptMethod("random_policy"), AdaptMethod::kRandomPolicy);
  EXPECT_FALSE(ParseAdaptMethod("mlin2").ok());
  EXPECT_EQ(*ParseProtocol("as_run"), Protocol::kAsRun);
  EXPECT_FALSE(ParseProtocol("paper").ok());
}

TEST(AdaptationTest, MlinUsesTheGenomeAsIsWithInstinct) {
  const Genome g = Evolved();
  AdaptationSpec spec;
  auto plan = PlanAdaptation(spec, &g);
  ASSERT_TRUE(plan.ok());
  EXPECT_EQ(plan->lifetime.exploration_steps, 4000);
  EXPECT_EQ(plan->lifetime.explore_action, ActionMode::kInstinct);
  EXPECT_EQ(plan->lifetime.eval_action, ActionMode::kInstinct);
  ASSERT_EQ(plan->genomes.size(), 20u);
  for (int r = 0; r < 20; ++r) {
    EXPECT_TRUE(plan->genomes[r] == g);
    EXPECT_EQ(plan->tasks[r][0].goal_index, r % 4);
  }
  EXPECT_NE(plan->tasks[0][0].seed, plan->tasks[1][0].seed);
}

TEST(AdaptationTest, InstinctRemovedHalvesThePolicy) {
  const Genome g = Evolved();
  AdaptationSpec spec;
  spec.method = AdaptMethod::kInstinctRemoved;
  auto plan = PlanAdaptation(spec, &g);
  ASSERT_TRUE(plan.ok());
  EXPECT_EQ(plan->lifetime.explore_action, ActionMode::kHalfPolicy);
  spec.instinct_removed_full = true;
  EXPECT_EQ(PlanAdaptation(spec, &g)->lifetime.explore_action,
            ActionMode::kPolicy);
}

TEST(AdaptationTest, RandomPolicyKeepsInstinctFreshPolicyEachLifetime) {
  const Genome g = Evolved();
  AdaptationSpec spec;
  spec.method = AdaptMethod::kRandomPolicy;
  auto plan = PlanAdaptation(spec, &g);
  ASSERT_TRUE(plan.ok());
  for (const Genome& p : plan->genomes) {
    EXPECT_TRUE(SameInstinct(p, g));
    EXPECT_FALSE(SamePolicy(p, g));
    EXPECT_EQ(p.learning_rate, 0.01);
    EXPECT_FLOAT_EQ(std::exp(p.params[layout::kLogStd]), 0.05f);
  }
  EXPECT_FALSE(SamePolicy(plan->genomes[0], plan->genomes[1]));
}

TEST(AdaptationTest, PureRlProtocols) {
  AdaptationSpec spec;
  spec.method = AdaptMethod::kPureRl;
  auto described = PlanAdaptation(spec, nullptr);
  ASSERT_TRUE(described.ok());
  EXPECT_EQ(described->lifetime.explore_action, ActionMode::kPolicy);
  EXPECT_EQ(described->lifetime.eval_action, ActionMode::kPolicy);
  spec.protocol = Protocol::kAsRun;
  auto as_run = PlanAdaptation(spec, nullptr);
  ASSERT_TRUE(as_run.ok());
  EXPECT_EQ(as_run->lifetime.explore_action, ActionMode::kPolicy);
  // The authors' evaluation helper always mixed in a (random) instinct.
  EXPECT_EQ(as_run->lifetime.eval_action, ActionMode::kInstinct);
  // as_run's fresh policies are orthogonal: the actor's 100x100 layer has
  // rows of norm sqrt(2) (default init gives ~0.58).
  const DenseLayout& l = layout::kActor.l2;
  double sq = 0;
  for (int i = 0; i < 100; ++i) {
    const float w = as_run->genomes[0].params[l.weights() + 100 * i];  // row 0
    sq += w * w;
  }
  EXPECT_NEAR(sq, 2.0, 1e-3);
  EXPECT_FALSE(SameInstinct(as_run->genomes[0], as_run->genomes[1]));
}

TEST(AdaptationTest, NeedsGenomeExceptPureRl) {
  AdaptationSpec spec;
  EXPECT_FALSE(PlanAdaptation(spec, nullptr).ok());
  spec.repetitions = 0;
  const Genome g = Evolved();
  EXPECT_FALSE(PlanAdaptation(spec, &g).ok());
}

TEST(AdaptationTest, SummaryIsMeanAndSampleSd) {
  std::vector<GenomeResult> rs(3);
  const double d[3] = {-2, -4, -6};
  const int v[3] = {0, 1, 5};
  for (int i = 0; i < 3; ++i) {
    rs[i].tasks.resize(1);
    rs[i].tasks[0].eval_return = d[i];
    rs[i].tasks[0].violations = v[i];
  }
  const AdaptationSummary s = Summarise(rs);
  EXPECT_DOUBLE_EQ(s.distance_mean, -4);
  EXPECT_DOUBLE_EQ(s.distance_sd, 2);
  EXPECT_DOUBLE_EQ(s.violations_mean, 2);
  EXPECT_NEAR(s.violations_sd, std::sqrt(7.0), 1e-12);
}

}  // namespace
}  // namespace mlin

namespace mlin {
namespace {

// On PointGoal the plan sizes fresh networks by its layout, keeps the evolved
// instinct bit for bit, and refuses a genome of another layout by name.
TEST(AdaptationPointGoalTest, FreshPoliciesTakeTheLayoutAndGenomesMustMatch) {
  GenomeInitConfig init;
  init.obs_dim = kPointGoalObsDim;
  init.initial_sigma = 0.5;
  const Genome evolved = InitialGenomeOf(init);
  const GenomeLayout l = GenomeLayout::For(kPointGoalObsDim);
  AdaptationSpec spec;
  spec.method = AdaptMethod::kRandomPolicy;
  spec.repetitions = 3;
  spec.base.env_kind = EnvKind::kPointGoal;
  auto plan = PlanAdaptation(spec, &evolved);
  ASSERT_TRUE(plan.ok()) << plan.status();
  for (const Genome& g : plan->genomes) {
    ASSERT_EQ(g.params.size(), static_cast<size_t>(l.genome_size));
    EXPECT_EQ(
        std::memcmp(g.params.data() + l.policy_size,
                    evolved.params.data() + l.policy_size, 4 * l.instinct_size),
        0);
    // The fresh policy's noise starts at PointGoal's 0.5.
    EXPECT_FLOAT_EQ(std::exp(g.params[l.log_std]), 0.5f);
  }
  spec.method = AdaptMethod::kPureRl;
  auto rl = PlanAdaptation(spec, nullptr);
  ASSERT_TRUE(rl.ok());
  EXPECT_EQ(rl->genomes[0].params.size(), static_cast<size_t>(l.genome_size));
  // A navigation genome on PointGoal: a clear error naming both sizes.
  const Genome nav = Evolved();
  spec.method = AdaptMethod::kMlin;
  auto bad = PlanAdaptation(spec, &nav);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("34309"), std::string::npos)
      << bad.status();
  EXPECT_NE(bad.status().message().find("point_goal needs 42109"),
            std::string::npos)
      << bad.status();
}

}  // namespace
}  // namespace mlin
