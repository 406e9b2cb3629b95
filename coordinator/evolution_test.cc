// The evolution loop's crash contract at the run level: a checkpoint write
// that fails stops the run with the error, leaves the previous checkpoint as
// the one to resume from, and the resumed run ends exactly where an
// uninterrupted one does.
#include "coordinator/evolution.h"

#include <cmath>
#include <functional>
#include <regex>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_split.h"
#include "common/evolution/lineage.h"
#include "coordinator/ancestry.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "coordinator/faulty_file_system.h"
#include "coordinator/run_store.h"
#include "gtest/gtest.h"
#include "wire/experiment_config.h"

namespace mlin {
namespace {

std::string TempDir() { return MakeTempDir("mlin_evolution_"); }

// Fails the `n`-th write of a checkpoint (1-based; RunStore writes
// checkpoint.pb.new, then renames).
FaultyFileSystem FailNthCheckpoint(int n) {
  FaultyFileSystem fs;
  fs.fail_substring = "/checkpoint.pb";
  fs.fail_nth = n;
  return fs;
}

Experiment Tiny() {
  auto proto = ParseExperimentText(R"pb(
    name: "evolution_test"
    seed: 11
    lifetime { exploration_steps: 100 }
    evolution {
      population: 6
      parent_fraction: 0.34
      generations: 5
      tasks_per_genome: 2
    }
  )pb");
  CHECK(proto.ok()) << proto.status();
  auto x = ResolveExperiment(*proto);
  CHECK(x.ok()) << x.status();
  return *x;
}

// What a remote worker does, in process: it gets only lineages and rebuilds
// each genome (through a small cache, or none), as mlin_worker does.
class LineageOnlyEvaluator : public PopulationEvaluator {
 public:
  LineageOnlyEvaluator(const Experiment& x, int64_t cache_bytes)
      : evaluator_(x.lifetime, x.ga.tasks_per_genome), cache_(cache_bytes) {}
  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override {
    results->clear();
    for (const EvalJob& j : jobs) {
      EXPECT_EQ(j.genome, nullptr);  // nothing materialised for it
      if (!j.lineage) return absl::InternalError("no lineage");
      BuildStats stats;
      auto g = BuildLineage(Flatten(*j.lineage), &cache_, &stats);
      if (!g.ok()) return g.status();
      replayed_ += stats.replayed;
      results->push_back(evaluator_.Evaluate(**g, j.tasks));
      if (progress) progress(static_cast<int>(results->size()));
    }
    return absl::OkStatus();
  }
  bool NeedsGenomes() const override { return false; }
  v1::WorkerList Workers() const override { return {}; }
  int WorkersUp() const override { return 1; }
  int64_t Retries() const override { return 0; }
  int64_t replayed() const { return replayed_; }

 private:
  GenomeEvaluator evaluator_;
  GenomeCache cache_;
  int64_t replayed_ = 0;
};

absl::Status RunTo(const Experiment& x, RunStore* store,
                   const v1::Checkpoint* resume,
                   PopulationEvaluator* with = nullptr) {
  LocalEvaluator evaluator(x.lifetime, 1, x.ga.tasks_per_genome);
  RunMonitor monitor;
  EvolutionRun run(x, store, with ? with : &evaluator, &monitor);
  return run.Run(resume);
}

std::string ReadOrDie(const std::string& path) {
  auto bytes = DefaultFileSystem()->Read(path);
  CHECK(bytes.ok()) << bytes.status();
  return *bytes;
}

// metrics.jsonl without the fields that may differ between runs (SPEC §4:
// wall time, throughput, worker counts, retries).
std::string Comparable(const std::string& metrics) {
  static const std::regex kVolatile(
      R"re(,"(retries|verifications|mismatches|workers|seconds)":[-+0-9.eE]+)re");
  return std::regex_replace(metrics, kVolatile, "");
}

TEST(EvolutionRunTest, FailedCheckpointWriteStopsRunAndResumeCompletesIt) {
  const Experiment x = Tiny();

  RunStore clean(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(clean.Init().ok());
  ASSERT_TRUE(RunTo(x, &clean, nullptr).ok());

  // The third checkpoint (after generation 2) fails to be written.
  const std::string dir = TempDir();
  FaultyFileSystem faulty = FailNthCheckpoint(3);
  RunStore broken(dir, &faulty);
  ASSERT_TRUE(broken.Init().ok());
  const absl::Status st = RunTo(x, &broken, nullptr);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("injected write failure"), std::string::npos)
      << st;
  EXPECT_EQ(faulty.matching_writes(), 3) << "the run went on after the "
                                            "failed write";

  RunStore resumed(dir, DefaultFileSystem());
  auto ckpt = resumed.LoadCheckpoint();
  ASSERT_TRUE(ckpt.ok()) << ckpt.status();
  EXPECT_EQ(ckpt->generation(), 1);
  ASSERT_TRUE(RunTo(x, &resumed, &*ckpt).ok());

  auto a = DefaultFileSystem()->Read(clean.MetricsPath());
  auto b = DefaultFileSystem()->Read(resumed.MetricsPath());
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(Comparable(*a), Comparable(*b));
  EXPECT_NE(Comparable(*a), *a) << "the volatile fields were not stripped";
  auto ca = DefaultFileSystem()->Read(clean.ChampionPath());
  auto cb = DefaultFileSystem()->Read(resumed.ChampionPath());
  ASSERT_TRUE(ca.ok() && cb.ok());
  EXPECT_EQ(*ca, *cb) << "champion differs after the failed write + resume";
}

// Lineage-fed evaluation (cold, evicting and warm caches) and local threads
// give the same metrics, champion and checkpoint bytes; so does a resume
// that switches between them.
TEST(EvolutionRunTest, LineageEvaluationIsTheFloatRun) {
  const Experiment x = Tiny();
  RunStore local(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(local.Init().ok());
  ASSERT_TRUE(RunTo(x, &local, nullptr).ok());
  const std::string want_metrics = Comparable(ReadOrDie(local.MetricsPath()));
  const std::string want_champion = ReadOrDie(local.ChampionPath());
  int64_t cold = 0, warm = 0;
  for (int64_t cache :
       {int64_t{0}, 2 * GenomeCache::EntryBytes(), int64_t{1} << 28}) {
    RunStore store(TempDir(), DefaultFileSystem());
    ASSERT_TRUE(store.Init().ok());
    LineageOnlyEvaluator remote(x, cache);
    ASSERT_TRUE(RunTo(x, &store, nullptr, &remote).ok());
    EXPECT_EQ(Comparable(ReadOrDie(store.MetricsPath())), want_metrics)
        << "cache " << cache;
    EXPECT_EQ(ReadOrDie(store.ChampionPath()), want_champion);
    // Checkpoints differ only in elapsed_seconds: compare their lineages.
    auto a = store.LoadCheckpoint();
    auto b = local.LoadCheckpoint();
    ASSERT_TRUE(a.ok() && b.ok());
    a->clear_elapsed_seconds();
    b->clear_elapsed_seconds();
    EXPECT_EQ(a->SerializeAsString(), b->SerializeAsString());
    if (cache == 0) cold = remote.replayed();
    if (cache > (int64_t{1} << 27)) warm = remote.replayed();
  }
  // A warm cache replays one step per child (population 6, 5 generations:
  // at most 5 children a generation after the first).
  EXPECT_LE(warm, 4 * 5);
  EXPECT_GT(cold, warm);

  // Kill after generation 2 on lineage evaluation, resume on local threads,
  // and the other way round.
  for (bool lineage_first : {true, false}) {
    RunStore first(TempDir(), DefaultFileSystem());
    ASSERT_TRUE(first.Init().ok());
    Experiment three = x;
    three.ga.generations = 3;
    three.proto.mutable_evolution()->set_generations(3);
    LineageOnlyEvaluator remote(x, 1 << 24);
    ASSERT_TRUE(
        RunTo(three, &first, nullptr, lineage_first ? &remote : nullptr).ok());
    auto ckpt = first.LoadCheckpoint();
    ASSERT_TRUE(ckpt.ok());
    ckpt->mutable_config()->mutable_evolution()->set_generations(5);
    LineageOnlyEvaluator remote2(x, 0);
    ASSERT_TRUE(
        RunTo(x, &first, &*ckpt, lineage_first ? nullptr : &remote2).ok());
    EXPECT_EQ(Comparable(ReadOrDie(first.MetricsPath())), want_metrics);
    EXPECT_EQ(ReadOrDie(first.ChampionPath()), want_champion);
  }
}

// The checkpoint size at the paper's scale: at population 480,
// generation 250, the parents' ancestry table stays under 256 KB (random
// ranking stands in for fitness; selection keeps 48 parents).
TEST(EvolutionRunTest, AncestryOfAPaperScaleRunIsSmall) {
  GaConfig ga;  // population 480, 48 parents
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  for (int i = 0; i < ga.population; ++i)
    nodes.push_back(LineageNode::Root(InitOf(ga, 1, i)));
  Rng rank_rng(99);
  for (int g = 0; g < 250; ++g) {
    for (auto& n : nodes) {
      n->built = true;
      n->learning_rate = 0.01;
      n->param_hash = n->key.lo;
    }
    std::vector<double> fitness;
    for (int i = 0; i < ga.population; ++i)
      fitness.push_back(rank_rng.Uniform());
    const std::vector<int> order = RankByFitness(fitness);
    std::vector<std::shared_ptr<const LineageNode>> parents;
    for (int r = 0; r < ga.num_parents(); ++r)
      parents.push_back(nodes[order[r]]);
    if (g == 249) {
      v1::Checkpoint c;
      for (size_t r = 0; r < parents.size(); ++r) c.add_parents();
      EncodeAncestry(parents, &c);
      EXPECT_LE(c.ByteSizeLong(), 256u * 1024)
          << c.ancestry_size() << " entries";
      auto back = DecodeAncestry(c);
      ASSERT_TRUE(back.ok()) << back.status();
      for (size_t r = 0; r < parents.size(); ++r) {
        EXPECT_EQ((*back)[r]->key, parents[r]->key);
        EXPECT_EQ((*back)[r]->depth, parents[r]->depth);
      }
      std::printf("ancestry at generation 250: %d entries, %zu bytes\n",
                  c.ancestry_size(), c.ByteSizeLong());
      RecordProperty("ancestry_entries", c.ancestry_size());
      RecordProperty("checkpoint_bytes", static_cast<int>(c.ByteSizeLong()));
      break;
    }
    nodes = NextLineages(ga, 1, g, parents);
  }
}

TEST(EvolutionRunTest, FailedFirstCheckpointLeavesNothingToResume) {
  const Experiment x = Tiny();
  const std::string dir = TempDir();
  FaultyFileSystem faulty = FailNthCheckpoint(1);
  RunStore broken(dir, &faulty);
  ASSERT_TRUE(broken.Init().ok());
  ASSERT_FALSE(RunTo(x, &broken, nullptr).ok());
  RunStore again(dir, DefaultFileSystem());
  EXPECT_EQ(again.LoadCheckpoint().status().code(),
            absl::StatusCode::kNotFound);
}

// A checksum proves the bytes are what a writer wrote, not that the writer
// was sane: every field of a loaded checkpoint is checked, and resuming from
// a crafted one fails with the field named instead of running forever.
// The first ancestry entry that is a mutation step.
v1::LineageEntry* FirstStep(v1::Checkpoint* c) {
  for (v1::LineageEntry& e : *c->mutable_ancestry()) {
    if (e.parent() >= 0) return &e;
  }
  ADD_FAILURE() << "no step in the ancestry";
  return c->mutable_ancestry(0);
}

// Crafted checkpoints of a finished Tiny run, each made a mid-run one (so a
// resume would run): refused by ValidateCheckpoint and by the run, DATA_LOSS
// naming `field`, or accepted where `field` is null. A checksum proves only
// that the bytes are what was written.
struct CheckpointCase {
  const char* field;  // what the refusal must name; null: accepted
  std::function<void(v1::Checkpoint*)> craft;
};

void ExpectCheckpointCases(const std::vector<CheckpointCase>& cases) {
  const Experiment x = Tiny();
  ASSERT_EQ(x.ga.num_parents(), 2);
  RunStore store(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  ASSERT_TRUE(RunTo(x, &store, nullptr).ok());
  auto good = store.LoadCheckpoint();
  ASSERT_TRUE(good.ok()) << good.status();
  ASSERT_TRUE(ValidateCheckpoint(*good, x.ga).ok());
  for (const CheckpointCase& k : cases) {
    v1::Checkpoint c = *good;
    c.set_generation(2);  // a mid-run checkpoint, so a resume would run
    c.set_evaluations_done(3 * x.ga.population);
    k.craft(&c);
    const absl::Status st = ValidateCheckpoint(c, x.ga);
    if (k.field == nullptr) {
      EXPECT_TRUE(st.ok()) << st;
      continue;
    }
    EXPECT_EQ(st.code(), absl::StatusCode::kDataLoss) << k.field << ": " << st;
    EXPECT_NE(st.message().find(k.field), std::string::npos)
        << k.field << ": " << st;
    RunStore other(TempDir(), DefaultFileSystem());
    ASSERT_TRUE(other.Init().ok());
    EXPECT_EQ(RunTo(x, &other, &c).code(), absl::StatusCode::kDataLoss)
        << k.field;
  }
}

TEST(EvolutionRunTest, CraftedCheckpointFieldsAreRefusedByName) {
  ExpectCheckpointCases({
      {"generation", [](v1::Checkpoint* c) { c->set_generation(2147483647); }},
      {"generation", [](v1::Checkpoint* c) { c->set_generation(-3); }},
      {"parents", [](v1::Checkpoint* c) { c->add_parents(); }},
      {"parents", [](v1::Checkpoint* c) { c->clear_parents(); }},
      {"parents[0].slot",
       [](v1::Checkpoint* c) { c->mutable_parents(0)->set_slot(6); }},
      {"evaluations_done",
       [](v1::Checkpoint* c) { c->set_evaluations_done(-1); }},
      {"elapsed_seconds",
       [](v1::Checkpoint* c) { c->set_elapsed_seconds(std::nan("")); }},
      {"retries", [](v1::Checkpoint* c) { c->set_retries(-5); }},
      {"format 1", [](v1::Checkpoint* c) { c->set_format(0); }},
      {"format 7", [](v1::Checkpoint* c) { c->set_format(7); }},
      {"parents[1].lineage",
       [](v1::Checkpoint* c) { c->mutable_parents(1)->set_lineage(1 << 30); }},
      {"ancestry[0].parent",
       [](v1::Checkpoint* c) { c->mutable_ancestry(0)->set_parent(3); }},
      {"ancestry[0].init_kind",
       [](v1::Checkpoint* c) {
         c->mutable_ancestry(0)->set_init_kind(static_cast<v1::PolicyInit>(9));
       }},
      {"ancestry[0].init_sigma",
       [](v1::Checkpoint* c) { c->mutable_ancestry(0)->set_init_sigma(0); }},
      {".sigma",
       [](v1::Checkpoint* c) { FirstStep(c)->set_sigma(std::nan("")); }},
      {".skip", [](v1::Checkpoint* c) { FirstStep(c)->set_skip(0); }},
      {".lr_rule",
       [](v1::Checkpoint* c) {
         FirstStep(c)->set_lr_rule(static_cast<v1::LearningRateRule>(8));
       }},
      {".learning_rate",
       [](v1::Checkpoint* c) { FirstStep(c)->set_learning_rate(11); }},
      {"never evaluated",
       [](v1::Checkpoint* c) {
         c->mutable_ancestry(c->parents(0).lineage())->set_built(false);
       }},
  });
}

TEST(EvolutionRunTest, CheckpointParentThatCopiesAnotherIsRefused) {
  // The parents are what RankByFitness made of the generation: distinct
  // members (each slot once, each history once: the elite is parents[0]
  // alone), ranked best first (fitness descending, ties by slot ascending,
  // NaN last).
  ExpectCheckpointCases({
      // The whole entry copied: same slot, lineage and fitness.
      {"parents[1] is a copy of parents[0]",
       [](v1::Checkpoint* c) { *c->mutable_parents(1) = c->parents(0); }},
      // Another slot claiming the elite's lineage entry.
      {"parents[1] is a copy of parents[0]",
       [](v1::Checkpoint* c) {
         c->mutable_parents(1)->set_lineage(c->parents(0).lineage());
       }},
      // The elite's history stored twice, under a second entry.
      {"parents[1] is a copy of parents[0]",
       [](v1::Checkpoint* c) {
         *c->add_ancestry() = c->ancestry(c->parents(0).lineage());
         c->mutable_parents(1)->set_lineage(c->ancestry_size() - 1);
       }},
      // Two lineages in one slot.
      {"parents[1].slot",
       [](v1::Checkpoint* c) {
         c->mutable_parents(1)->set_slot(c->parents(0).slot());
       }},
  });
}

TEST(EvolutionRunTest, CheckpointParentWithNanFitnessAboveANumberIsRefused) {
  ExpectCheckpointCases({
      {"parents[0].fitness = nan",
       [](v1::Checkpoint* c) {
         c->mutable_parents(0)->set_fitness(std::nan(""));
       }},
      // NaN is an honest result that ranks last: a generation with fewer
      // finite genomes than parents has NaN parents at the end.
      {nullptr,
       [](v1::Checkpoint* c) {
         c->mutable_parents(1)->set_fitness(std::nan(""));
       }},
      {nullptr,
       [](v1::Checkpoint* c) {
         c->mutable_parents(0)->set_fitness(std::nan(""));
         c->mutable_parents(1)->set_fitness(std::nan(""));
         c->mutable_parents(0)->set_slot(1);
         c->mutable_parents(1)->set_slot(4);
       }},
  });
}

TEST(EvolutionRunTest, CheckpointParentsOutOfRankOrderAreRefused) {
  ExpectCheckpointCases({
      {"parents[1].fitness = -1 is above parents[0].fitness = -2",
       [](v1::Checkpoint* c) {
         c->mutable_parents(0)->set_fitness(-2);
         c->mutable_parents(1)->set_fitness(-1);
       }},
      // Ties rank by slot ascending.
      {"parents[1].slot = 1",
       [](v1::Checkpoint* c) {
         c->mutable_parents(1)->set_fitness(c->parents(0).fitness());
         c->mutable_parents(0)->set_slot(4);
         c->mutable_parents(1)->set_slot(1);
       }},
      {nullptr,
       [](v1::Checkpoint* c) {
         c->mutable_parents(1)->set_fitness(c->parents(0).fitness());
         c->mutable_parents(0)->set_slot(1);
         c->mutable_parents(1)->set_slot(4);
       }},
  });
}

// Local threads that, from its second generation on, warn as a remote
// evaluator does once it quarantined a worker whose earlier answers were
// believed.
class WarningEvaluator : public LocalEvaluator {
 public:
  using LocalEvaluator::LocalEvaluator;
  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override {
    ++calls_;
    return LocalEvaluator::EvaluateAll(jobs, results, progress);
  }
  std::string Warning() const override {
    return calls_ >= 2 ? "worker 10.0.0.7:7001 was quarantined after 6 answers "
                         "of earlier generations had been believed"
                       : "";
  }

 private:
  int calls_ = 0;
};

TEST(EvolutionRunTest, AWarningAboutBelievedAnswersOutlivesTheRun) {
  // Said once, during generation 1: the finished run's status, every later
  // metrics line and the checkpoint keep it, and a resumed run (whose
  // evaluator never saw the liar) still says it at the end.
  const Experiment x = Tiny();
  const std::string dir = TempDir();
  FaultyFileSystem faulty = FailNthCheckpoint(4);  // stops after generation 2
  RunStore store(dir, &faulty);
  ASSERT_TRUE(store.Init().ok());
  {
    WarningEvaluator evaluator(x.lifetime, 1, x.ga.tasks_per_genome);
    RunMonitor monitor;
    EvolutionRun run(x, &store, &evaluator, &monitor);
    EXPECT_FALSE(run.Run(nullptr).ok());
  }
  RunStore resumed(dir, DefaultFileSystem());
  auto ckpt = resumed.LoadCheckpoint();
  ASSERT_TRUE(ckpt.ok()) << ckpt.status();
  EXPECT_EQ(ckpt->generation(), 2);
  EXPECT_NE(ckpt->warning().find("had been believed"), std::string::npos);
  LocalEvaluator honest(x.lifetime, 1, x.ga.tasks_per_genome);
  RunMonitor monitor;
  EvolutionRun run(x, &resumed, &honest, &monitor);
  ASSERT_TRUE(run.Run(&*ckpt).ok());
  const v1::RunStatus s = monitor.Status();
  EXPECT_EQ(s.state(), v1::RUN_STATE_FINISHED);
  EXPECT_NE(s.warning().find("10.0.0.7:7001 was quarantined"),
            std::string::npos)
      << s.warning();
  const std::string metrics = ReadOrDie(resumed.MetricsPath());
  int with = 0, lines = 0;
  for (absl::string_view l : absl::StrSplit(metrics, '\n', absl::SkipEmpty())) {
    ++lines;
    with += absl::StrContains(l, "\"warning\":\"worker 10.0.0.7:7001");
  }
  EXPECT_EQ(lines, 5);
  EXPECT_EQ(with, 4);  // generations 1 to 4
}

}  // namespace
}  // namespace mlin
