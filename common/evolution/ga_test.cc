#include "common/evolution/ga.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "common/evolution/lineage.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(GaTest, TopTenPercentAreParents) {
  GaConfig c;
  EXPECT_EQ(c.num_parents(), 48);  // 480 * 0.1
  c.population = 96;
  EXPECT_EQ(c.num_parents(), 9);
  c.population = 5;
  EXPECT_EQ(c.num_parents(), 1);  // never zero
}

TEST(GaTest, MutationScheduleDecaysToFloor) {
  GaConfig c;
  EXPECT_DOUBLE_EQ(MutationSd(c, 0), 0.01);
  EXPECT_NEAR(MutationSd(c, 100), 0.01 * std::pow(0.999, 100), 1e-15);
  EXPECT_DOUBLE_EQ(MutationSd(c, 5000), 0.001);  // 0.01*0.999^5000 < 0.001
  EXPECT_GT(MutationSd(c, 2300), 0.001);
}

TEST(GaTest, RankingDescendingTiesBySlotNanLast) {
  const double nan = std::nan("");
  const std::vector<double> f = {1.0, nan, 3.0, 1.0, -2.0, 3.0, nan};
  const std::vector<int> r = RankByFitness(f);
  EXPECT_EQ(r, (std::vector<int>{2, 5, 0, 3, 4, 1, 6}));
}

TEST(GaTest, EliteIsBitIdenticalInSlotZero) {
  GaConfig c;
  c.population = 12;
  std::vector<Genome> pop;
  for (int i = 0; i < 12; ++i) pop.push_back(InitialGenome(c, 7, i));
  std::vector<const Genome*> parents = {&pop[3], &pop[8]};
  const std::vector<Genome> next = NextPopulation(c, 7, 0, parents);
  ASSERT_EQ(next.size(), 12u);
  EXPECT_EQ(HashGenome(next[0]), HashGenome(pop[3]));
  EXPECT_TRUE(next[0] == pop[3]);
  for (int i = 1; i < 12; ++i) {
    EXPECT_FALSE(next[i] == pop[3]);
    EXPECT_FALSE(next[i] == pop[8]);
  }
}

TEST(GaTest, ChildIsParentPlusNoiseOfScheduledSd) {
  GaConfig c;
  const Genome a = InitialGenome(c, 1, 0);
  std::vector<const Genome*> parents = {&a};
  const int g = 300;
  const Genome child = MakeChild(c, 1, g, 5, parents);
  double sq = 0;
  for (int k = 0; k < layout::kGenomeSize; ++k) {
    const double d = child.params[k] - a.params[k];
    sq += d * d;
  }
  const double sd = std::sqrt(sq / layout::kGenomeSize);
  EXPECT_NEAR(sd, MutationSd(c, g), 0.02 * MutationSd(c, g));
}

TEST(GaTest, ChildrenChooseAmongParentsUniformly) {
  GaConfig c;
  c.population = 2001;
  std::vector<Genome> parents_store;
  for (int i = 0; i < 4; ++i) parents_store.push_back(InitialGenome(c, 2, i));
  // Mark each parent by a distinctive first parameter.
  for (int i = 0; i < 4; ++i) parents_store[i].params[0] = 100.0f * (i + 1);
  std::vector<const Genome*> parents;
  for (auto& p : parents_store) parents.push_back(&p);
  int counts[4] = {};
  for (int slot = 1; slot < 2001; ++slot) {
    const Genome ch = MakeChild(c, 2, 0, slot, parents);
    const int i = static_cast<int>(std::lround(ch.params[0] / 100.0f)) - 1;
    ASSERT_GE(i, 0);
    ASSERT_LT(i, 4);
    ++counts[i];
  }
  for (int n : counts) EXPECT_NEAR(n, 500, 80);
}

TEST(GaTest, LearningRateReadings) {
  GaConfig c;
  Genome p = InitialGenome(c, 3, 0);
  p.learning_rate = 0.5;
  std::vector<const Genome*> parents = {&p};
  auto spread = [&](LearningRateRule rule, int g, double* mean) {
    c.lr_rule = rule;
    double s1 = 0, s2 = 0;
    const int n = 400;
    for (int slot = 1; slot <= n; ++slot) {
      const double lr = MakeChild(c, 3, g, slot, parents).learning_rate;
      EXPECT_GE(lr, 0.0);
      s1 += lr;
      s2 += lr * lr;
    }
    *mean = s1 / n;
    return std::sqrt(s2 / n - *mean * *mean);
  };
  double mean;
  // inherited: the parent's 0.5 plus sd 0.001
  EXPECT_NEAR(spread(LearningRateRule::kInherited, 0, &mean), 0.001, 2e-4);
  EXPECT_NEAR(mean, 0.5, 2e-4);
  // authors' code: 0.01 plus sd 0.001, whatever the parent had
  EXPECT_NEAR(spread(LearningRateRule::kAuthorsCode, 0, &mean), 0.001, 2e-4);
  EXPECT_NEAR(mean, 0.01, 2e-4);
  // paper text: the parent's rate with the weights' sigma_m (0.01 at g=0)
  EXPECT_NEAR(spread(LearningRateRule::kPaperText, 0, &mean), 0.01, 2e-3);
  EXPECT_NEAR(mean, 0.5, 2e-3);
}

// The GA never makes a learning rate the workers would refuse: a walk that
// starts at the top of the range stays inside it, generation after
// generation (the config of the issue that found the gap: 9.9 and sd 1).
TEST(GaTest, MutatedLearningRateStaysInTheWorkersRange) {
  GaConfig c;
  c.population = 20;
  c.init.initial_learning_rate = 9.9;
  c.lr_mutation_sd = 1;
  Genome parent = InitialGenome(c, 3, 0);
  ASSERT_EQ(parent.learning_rate, 9.9);
  bool hit_cap = false;
  for (int g = 0; g < 40; ++g) {
    const Genome* parents[] = {&parent};
    for (int slot = 1; slot < c.population; ++slot) {
      const Genome child = MakeChild(c, 3, g, slot, parents);
      EXPECT_GE(child.learning_rate, 0.0);
      EXPECT_LE(child.learning_rate, kMaxLearningRate);
      hit_cap |= child.learning_rate == kMaxLearningRate;
      if (slot == 1) parent = child;
    }
  }
  EXPECT_TRUE(hit_cap);  // the walk did try to leave the range
}

TEST(GaTest, VerifiedSlotsAreAFixedDrawOfTheRightSize) {
  for (double f : {0.0, 0.01, 0.1, 0.5, 1.0}) {
    const std::vector<bool> v = SlotsToVerify(f, 5, 3, 96);
    const int n = static_cast<int>(std::count(v.begin(), v.end(), true));
    EXPECT_EQ(n, f == 0 ? 0 : static_cast<int>(std::ceil(f * 96 - 1e-9))) << f;
    EXPECT_EQ(v, SlotsToVerify(f, 5, 3, 96));  // deterministic
  }
  // Another generation or run seed draws other slots.
  EXPECT_NE(SlotsToVerify(0.1, 5, 3, 96), SlotsToVerify(0.1, 5, 4, 96));
  EXPECT_NE(SlotsToVerify(0.1, 5, 3, 96), SlotsToVerify(0.1, 6, 3, 96));
  // Any positive fraction verifies at least one genome.
  const std::vector<bool> one = SlotsToVerify(1e-6, 5, 0, 8);
  EXPECT_EQ(std::count(one.begin(), one.end(), true), 1);
}

TEST(GaTest, StreamsAreSeededBySlotNotOrder) {
  GaConfig c;
  const Genome a = InitialGenome(c, 4, 0);
  std::vector<const Genome*> parents = {&a};
  const Genome x = MakeChild(c, 4, 2, 9, parents);
  MakeChild(c, 4, 2, 3, parents);  // another child in between
  EXPECT_TRUE(MakeChild(c, 4, 2, 9, parents) == x);
  EXPECT_FALSE(MakeChild(c, 4, 3, 9, parents) == x);  // other generation
  EXPECT_FALSE(MakeChild(c, 5, 2, 9, parents) == x);  // other run seed
  EXPECT_TRUE(InitialGenome(c, 4, 1) == InitialGenome(c, 4, 1));
  EXPECT_FALSE(InitialGenome(c, 4, 1) == InitialGenome(c, 4, 2));
}

TEST(GaTest, TasksCycleGoalsWithDistinctSeeds) {
  GaConfig c;
  c.tasks_per_genome = 8;
  const std::vector<TaskSpec> t = TasksFor(c, 1, 2, 3);
  ASSERT_EQ(t.size(), 8u);
  std::set<uint64_t> seeds;
  for (int k = 0; k < 8; ++k) {
    EXPECT_EQ(t[k].goal_index, k);
    seeds.insert(t[k].seed);
  }
  EXPECT_EQ(seeds.size(), 8u);
  EXPECT_EQ(TasksFor(c, 1, 2, 3)[5].seed, t[5].seed);
  EXPECT_NE(TasksFor(c, 1, 2, 4)[5].seed, t[5].seed);
}

TEST(GaTest, SummaryIgnoresNan) {
  const std::vector<double> f = {1, 2, std::nan(""), 4};
  const FitnessStats s = SummariseFitness(f);
  EXPECT_EQ(s.finite, 3);
  EXPECT_EQ(s.best, 4);
  EXPECT_NEAR(s.mean, 7.0 / 3, 1e-12);
  EXPECT_EQ(s.median, 2);
  EXPECT_NEAR(
      s.sd,
      std::sqrt(((1 - 7.0 / 3) * (1 - 7.0 / 3) + (2 - 7.0 / 3) * (2 - 7.0 / 3) +
                 (4 - 7.0 / 3) * (4 - 7.0 / 3)) /
                2),
      1e-12);
}

}  // namespace
}  // namespace mlin
