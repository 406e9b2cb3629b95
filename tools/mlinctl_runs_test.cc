// mlinctl sweep's grid: seeds, --set values, the runs' names and configs.
#include "tools/mlinctl_runs.h"

#include "gtest/gtest.h"
#include "wire/experiment_config.h"

namespace mlin {
namespace {

v1::ExperimentConfig Base() {
  auto c = ParseExperimentText(
      "name: \"tiny\" seed: 7 evolution { population: 8 generations: 5 }");
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

TEST(ParseSeeds, RangesAndLists) {
  EXPECT_EQ(*ParseSeeds("1-5"), (std::vector<uint64_t>{1, 2, 3, 4, 5}));
  EXPECT_EQ(*ParseSeeds("3,7, 9"), (std::vector<uint64_t>{3, 7, 9}));
  EXPECT_EQ(*ParseSeeds("1-2,9"), (std::vector<uint64_t>{1, 2, 9}));
  for (const char* bad : {"", "0", "5-1", "a", "1-", "-3", "1-20000", "1,,2"}) {
    auto s = ParseSeeds(bad);
    ASSERT_FALSE(s.ok()) << bad;
    EXPECT_NE(s.status().message().find("--seeds"), absl::string_view::npos);
  }
}

TEST(ExpandSweep, SeedsAloneNameRunsBySeed) {
  auto runs = ExpandSweep(Base(), "tiny", {1, 2, 3}, {});
  ASSERT_TRUE(runs.ok()) << runs.status();
  ASSERT_EQ(runs->size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const SweepRun& r = (*runs)[i];
    EXPECT_EQ(r.name, "tiny_s" + std::to_string(i + 1));
    EXPECT_EQ(r.config.seed(), static_cast<uint64_t>(i + 1));
    EXPECT_EQ(r.config.name(), r.name);
    EXPECT_EQ(r.config.evolution().population(), 8);
  }
}

TEST(ExpandSweep, TheGridOfSetsAndSeeds) {
  auto runs =
      ExpandSweep(Base(), "tiny", {1, 2},
                  {"evolution.population=16,32", "lifetime.updates=1,4"});
  ASSERT_TRUE(runs.ok()) << runs.status();
  ASSERT_EQ(runs->size(), 8u);
  // The first --set varies slowest, the seed fastest.
  EXPECT_EQ((*runs)[0].name, "tiny_population16_updates1_s1");
  EXPECT_EQ((*runs)[1].name, "tiny_population16_updates1_s2");
  EXPECT_EQ((*runs)[2].name, "tiny_population16_updates4_s1");
  EXPECT_EQ((*runs)[7].name, "tiny_population32_updates4_s2");
  EXPECT_EQ((*runs)[7].config.evolution().population(), 32);
  EXPECT_EQ((*runs)[7].config.lifetime().updates(), 4);
  EXPECT_EQ((*runs)[7].config.evolution().generations(), 5);  // kept
  // Every run's config resolves.
  for (const SweepRun& r : *runs) {
    EXPECT_TRUE(ResolveExperiment(r.config).ok()) << r.name;
  }
}

TEST(ExpandSweep, EnumValuesAndBadSets) {
  auto runs = ExpandSweep(Base(), "x", {1}, {"variant=VARIANT_NO_INSTINCT"});
  ASSERT_TRUE(runs.ok()) << runs.status();
  EXPECT_EQ((*runs)[0].config.variant(), v1::VARIANT_NO_INSTINCT);
  EXPECT_EQ((*runs)[0].name, "x_variantVARIANT_NO_INSTINCT_s1");
  for (const char* bad :
       {"evolution.population", "=3", "evolution.nosuch=3",
        "evolution.population=abc", "evolution.population="}) {
    auto r = ExpandSweep(Base(), "x", {1}, {bad});
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.status().message().find("--set"), absl::string_view::npos);
  }
}

}  // namespace
}  // namespace mlin
