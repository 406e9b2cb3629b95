// The evolution loop's crash contract at the run level: a checkpoint write
// that fails stops the run with the error, leaves the previous checkpoint as
// the one to resume from, and the resumed run ends exactly where an
// uninterrupted one does.
#include "coordinator/evolution.h"

#include <cmath>
#include <functional>
#include <regex>
#include <string>

#include "common/experiment_config.h"
#include "coordinator/faulty_file_system.h"
#include "coordinator/population_evaluator.h"
#include "coordinator/run_store.h"
#include "gtest/gtest.h"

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

absl::Status RunTo(const Experiment& x, RunStore* store,
                   const v1::Checkpoint* resume) {
  LocalEvaluator evaluator(x.lifetime, 1, x.ga.tasks_per_genome);
  RunMonitor monitor;
  EvolutionRun run(x, store, &evaluator, &monitor);
  return run.Run(resume);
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
TEST(EvolutionRunTest, CraftedCheckpointFieldsAreRefusedByName) {
  const Experiment x = Tiny();
  const std::string dir = TempDir();
  RunStore store(dir, DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  ASSERT_TRUE(RunTo(x, &store, nullptr).ok());
  auto good = store.LoadCheckpoint();
  ASSERT_TRUE(good.ok());
  ASSERT_TRUE(ValidateCheckpoint(*good, x.ga).ok());
  struct Case {
    const char* field;
    std::function<void(v1::Checkpoint*)> craft;
  };
  const std::vector<Case> cases = {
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
      {"parents[1].genome",
       [](v1::Checkpoint* c) { c->mutable_parents(1)->set_genome("junk"); }},
      {"parents[0].genome.learning_rate",
       [](v1::Checkpoint* c) {
         Genome g = *ParseGenome(c->parents(0).genome());
         g.learning_rate = 11;
         c->mutable_parents(0)->set_genome(SerializeGenome(g));
       }},
      {"parents[0].genome.params[7]",
       [](v1::Checkpoint* c) {
         Genome g = *ParseGenome(c->parents(0).genome());
         g.params[7] = std::nanf("");
         c->mutable_parents(0)->set_genome(SerializeGenome(g));
       }},
  };
  for (const Case& k : cases) {
    v1::Checkpoint c = *good;
    c.set_generation(2);  // a mid-run checkpoint, so a resume would run
    c.set_evaluations_done(3 * x.ga.population);
    k.craft(&c);
    const absl::Status st = ValidateCheckpoint(c, x.ga);
    EXPECT_EQ(st.code(), absl::StatusCode::kDataLoss) << k.field;
    EXPECT_NE(st.message().find(k.field), std::string::npos)
        << k.field << ": " << st;
    // The run refuses it too (no generation is run).
    RunStore other(TempDir(), DefaultFileSystem());
    ASSERT_TRUE(other.Init().ok());
    EXPECT_EQ(RunTo(x, &other, &c).code(), absl::StatusCode::kDataLoss)
        << k.field;
  }
}

}  // namespace
}  // namespace mlin
