#include "common/evolution/lineage.h"

#include <cstring>
#include <string>
#include <vector>

#include "common/math/sha256.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

GaConfig SmallGa(LearningRateRule rule) {
  GaConfig ga;
  ga.population = 12;
  ga.parent_fraction = 0.25;  // 3 parents
  ga.lr_rule = rule;
  ga.lr_mutation_sd = 0.05;  // large, so the rate visibly changes
  return ga;
}

TEST(LineageTest, PlanAndApplyAreMakeChild) {
  for (auto rule :
       {LearningRateRule::kInherited, LearningRateRule::kAuthorsCode,
        LearningRateRule::kPaperText}) {
    const GaConfig ga = SmallGa(rule);
    std::vector<Genome> parents;
    for (int i = 0; i < 5; ++i) parents.push_back(InitialGenome(ga, 9, i));
    parents[1].learning_rate = 0.3;
    std::vector<const Genome*> ptrs;
    for (const Genome& g : parents) ptrs.push_back(&g);
    for (int np : {1, 3, 5}) {
      for (int slot : {1, 2, 7}) {
        const Genome want =
            MakeChild(ga, 9, 4, slot, absl::MakeSpan(ptrs).first(np));
        int pick = -1;
        const MutationStep step = PlanChild(ga, 9, 4, slot, np, &pick);
        ASSERT_GE(pick, 0);
        ASSERT_LT(pick, np);
        EXPECT_GE(step.skip, 1u);
        EXPECT_EQ(step.sigma, MutationSd(ga, 4));
        Genome got = parents[pick];
        ApplyStep(step, ga.init.initial_learning_rate, &got);
        EXPECT_TRUE(got == want) << "rule " << static_cast<int>(rule)
                                 << " parents " << np << " slot " << slot;
        EXPECT_NE(got.learning_rate, parents[pick].learning_rate);
      }
    }
  }
}

TEST(LineageTest, InitIsInitialGenome) {
  const GaConfig ga = SmallGa(LearningRateRule::kInherited);
  for (int slot : {0, 5}) {
    EXPECT_TRUE(BuildInitial(InitOf(ga, 3, slot)) ==
                InitialGenome(ga, 3, slot));
  }
}

// A small GA run kept both ways: floats through NextPopulation, and lineage
// nodes through PlanChild. Every genome of every generation rebuilds from
// its lineage bit for bit, cold and through a cache of any size.
struct TwoWayRun {
  std::vector<std::vector<Genome>> genomes;
  std::vector<std::vector<std::shared_ptr<const LineageNode>>> nodes;
};

TwoWayRun RunBothWays(const GaConfig& ga, int generations) {
  TwoWayRun run;
  std::vector<Genome> pop;
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  for (int i = 0; i < ga.population; ++i) {
    pop.push_back(InitialGenome(ga, 5, i));
    nodes.push_back(LineageNode::Root(InitOf(ga, 5, i)));
  }
  for (int g = 0; g < generations; ++g) {
    run.genomes.push_back(pop);
    run.nodes.push_back(nodes);
    // A fake fitness that depends on the genome's bits.
    std::vector<double> fitness;
    for (const Genome& x : pop) fitness.push_back(x.params[7] + x.params[99]);
    const std::vector<int> order = RankByFitness(fitness);
    std::vector<const Genome*> parents;
    std::vector<std::shared_ptr<const LineageNode>> parent_nodes;
    for (int r = 0; r < ga.num_parents(); ++r) {
      parents.push_back(&run.genomes.back()[order[r]]);
      parent_nodes.push_back(nodes[order[r]]);
    }
    pop = NextPopulation(ga, 5, g, parents);
    nodes = NextLineages(ga, 5, g, parent_nodes);
  }
  return run;
}

TEST(LineageTest, LineagesRebuildTheFloatRun) {
  const GaConfig ga = SmallGa(LearningRateRule::kInherited);
  const TwoWayRun run = RunBothWays(ga, 6);
  GenomeCache big(int64_t{1} << 30);
  GenomeCache tiny(2 * GenomeCache::EntryBytes());  // evicts all the time
  int warm_replays = 0, cold_replays = 0, jobs = 0;
  for (size_t g = 0; g < run.genomes.size(); ++g) {
    for (int i = 0; i < ga.population; ++i) {
      const LineageNode& node = *run.nodes[g][i];
      const FlatLineage flat = Flatten(node);
      EXPECT_EQ(static_cast<int>(flat.steps.size()), node.depth);
      for (GenomeCache* cache :
           {static_cast<GenomeCache*>(nullptr), &tiny, &big}) {
        BuildStats stats;
        auto built = BuildLineage(flat, cache, &stats);
        ASSERT_TRUE(built.ok()) << built.status();
        ASSERT_TRUE(**built == run.genomes[g][i])
            << "generation " << g << " slot " << i;
        if (cache == nullptr) cold_replays += stats.replayed;
        if (cache == &big) warm_replays += stats.replayed;
      }
      ++jobs;
    }
  }
  // A cache that holds everything replays each new child's step once.
  EXPECT_LT(warm_replays, cold_replays / 2);
  EXPECT_LE(warm_replays, jobs);
  EXPECT_LE(tiny.bytes(), tiny.max_bytes());
  EXPECT_LE(tiny.size(), 2);
}

TEST(LineageTest, StoredHashesAreChecked) {
  const GaConfig ga = SmallGa(LearningRateRule::kInherited);
  const TwoWayRun run = RunBothWays(ga, 3);
  int slot = 1;
  while (slot < ga.population && run.nodes[2][slot]->depth != 2) ++slot;
  ASSERT_LT(slot, ga.population);
  const LineageNode& node = *run.nodes[2][slot];
  const Genome& want = run.genomes[2][slot];
  FlatLineage flat = Flatten(node);
  flat.hash_known = true;
  flat.hash = ParamHash(want);
  flat.parent_hash_known = true;
  flat.parent_hash = ParamHash(**BuildLineage(
      FlatLineage{flat.init, {flat.steps[0]}, false, 0, false, 0}, nullptr,
      nullptr));
  EXPECT_TRUE(BuildLineage(flat, nullptr, nullptr).ok());
  FlatLineage wrong = flat;
  wrong.hash ^= 1;
  auto r = BuildLineage(wrong, nullptr, nullptr);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("after step 2 of 2"), std::string::npos)
      << r.status();
  wrong = flat;
  wrong.parent_hash ^= 1;
  r = BuildLineage(wrong, nullptr, nullptr);
  EXPECT_NE(r.status().message().find("after step 1 of 2"), std::string::npos)
      << r.status();
  // A cached genome is checked against the stored hash too.
  GenomeCache cache(int64_t{1} << 26);
  ASSERT_TRUE(BuildLineage(flat, &cache, nullptr).ok());
  wrong = flat;
  wrong.hash ^= 1;
  EXPECT_FALSE(BuildLineage(wrong, &cache, nullptr).ok());
}

TEST(LineageTest, KeysAndHashesSeeEveryField) {
  const GaConfig ga = SmallGa(LearningRateRule::kInherited);
  const LineageInit init = InitOf(ga, 1, 0);
  MutationStep s;
  s.seed = 1;
  s.sigma = 0.01;
  s.skip = 1;
  s.lr_sd = 0.001;
  const LineageKey k0 = KeyOf(init);
  const LineageKey k = KeyOf(k0, s);
  EXPECT_NE(k0, k);
  for (int f = 0; f < 5; ++f) {
    MutationStep t = s;
    if (f == 0) t.seed ^= 1;
    if (f == 1) t.sigma = std::nextafter(t.sigma, 1.0);
    if (f == 2) t.skip = 2;
    if (f == 3) t.lr_rule = LearningRateRule::kPaperText;
    if (f == 4) t.lr_sd = std::nextafter(t.lr_sd, 1.0);
    EXPECT_NE(KeyOf(k0, t), k) << "field " << f;
  }
  LineageInit other = init;
  other.config.policy_init = PolicyInit::kOrthogonal;
  EXPECT_NE(KeyOf(other), k0);
  Genome g = BuildInitial(init);
  const uint64_t h = ParamHash(g);
  g.learning_rate = std::nextafter(g.learning_rate, 1.0);
  EXPECT_NE(ParamHash(g), h);
  g = BuildInitial(init);
  g.params.back() = std::nextafter(g.params.back(), 1.0f);
  EXPECT_NE(ParamHash(g), h);
}

void Le64(uint64_t v, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>(v >> (8 * i)));
}
uint64_t Bits(double d) {
  uint64_t b;
  std::memcpy(&b, &d, sizeof b);
  return b;
}
// The first 16 bytes of the digest, as the key's hi and lo.
LineageKey KeyFromDigest(const std::string& in) {
  uint8_t md[32];
  Sha256(reinterpret_cast<const uint8_t*>(in.data()), in.size(), md);
  LineageKey k;
  EXPECT_TRUE(LineageKey::FromBytes(
      std::string(reinterpret_cast<const char*>(md), 16), &k));
  return k;
}

TEST(LineageKeyTest, IsTheDocumentedSha256Encoding) {
  // The wire contract: coordinator and worker derive keys independently, so
  // the encoding is fixed (tag, then little-endian 64-bit fields).
  GaConfig ga;
  const LineageInit init = InitOf(ga, 3, 5);
  std::string in = "mlinINIT";
  Le64(init.seed, &in);
  Le64(static_cast<uint64_t>(init.config.policy_init), &in);
  Le64(Bits(init.config.initial_sigma), &in);
  Le64(Bits(init.config.initial_learning_rate), &in);
  Le64(static_cast<uint64_t>(init.config.obs_dim), &in);
  const LineageKey root = KeyOf(init);
  EXPECT_EQ(root, KeyFromDigest(in));
  int pick = 0;
  const MutationStep step = PlanChild(ga, 3, 0, 1, 1, &pick);
  std::string s = "mlinSTEP";
  Le64(root.hi, &s);
  Le64(root.lo, &s);
  Le64(step.seed, &s);
  Le64(Bits(step.sigma), &s);
  Le64(step.skip, &s);
  Le64(static_cast<uint64_t>(step.lr_rule), &s);
  Le64(Bits(step.lr_sd), &s);
  EXPECT_EQ(KeyOf(root, step), KeyFromDigest(s));
  // The wire form round-trips, and refuses another length.
  LineageKey back;
  ASSERT_TRUE(LineageKey::FromBytes(root.Bytes(), &back));
  EXPECT_EQ(back, root);
  EXPECT_FALSE(LineageKey::FromBytes(std::string(15, 'x'), &back));
  EXPECT_EQ(root.Hex().size(), 32u);
}

TEST(PointGoalLifetimeTest, LineageRebuildsThePointGoalGenome) {
  // The lineage of a PointGoal run carries the observation size in its init,
  // and its key differs from the navigation task's for the same history.
  GaConfig ga;
  ga.init.obs_dim = kPointGoalObsDim;
  ga.init.initial_sigma = 0.5;
  const LineageInit init = InitOf(ga, 7, 3);
  const Genome built = BuildInitial(init);
  EXPECT_TRUE(built == InitialGenome(ga, 7, 3));
  EXPECT_EQ(built.params.size(),
            static_cast<size_t>(GenomeLayout::For(36).genome_size));
  GaConfig nav = ga;
  nav.init.obs_dim = kObsDim;
  EXPECT_NE(KeyOf(init), KeyOf(InitOf(nav, 7, 3)));
}

}  // namespace
}  // namespace mlin
