#include "coordinator/run_store.h"

#include <unistd.h>

#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "coordinator/faulty_file_system.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

std::string TempDir() { return MakeTempDir("mlin_run_store_"); }

v1::Checkpoint MakeCheckpoint(int generation) {
  v1::Checkpoint c;
  c.set_generation(generation);
  c.set_evaluations_done(100 * (generation + 1));
  c.add_parents()->set_fitness(-1.5 * generation);
  c.mutable_config()->set_name("t");
  return c;
}

TEST(RunStoreTest, CheckpointRoundTrip) {
  RunStore store(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  EXPECT_EQ(store.LoadCheckpoint().status().code(),
            absl::StatusCode::kNotFound);
  ASSERT_TRUE(store.SaveCheckpoint(MakeCheckpoint(3)).ok());
  auto c = store.LoadCheckpoint();
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->generation(), 3);
  EXPECT_EQ(c->config().name(), "t");
}

TEST(RunStoreTest, TornNewestCheckpointFallsBackToPrevious) {
  RunStore store(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  ASSERT_TRUE(store.SaveCheckpoint(MakeCheckpoint(4)).ok());
  ASSERT_TRUE(store.SaveCheckpoint(MakeCheckpoint(5)).ok());
  auto bytes = DefaultFileSystem()->Read(store.CheckpointPath());
  ASSERT_TRUE(bytes.ok());
  ASSERT_TRUE(DefaultFileSystem()
                  ->WriteAtomic(store.CheckpointPath(),
                                bytes->substr(0, bytes->size() / 2))
                  .ok());
  auto c = store.LoadCheckpoint();
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->generation(), 4);
}

TEST(RunStoreTest, UnusableCheckpointsAreDataLossNotAFreshStart) {
  RunStore store(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  ASSERT_TRUE(store.SaveCheckpoint(MakeCheckpoint(1)).ok());
  ASSERT_TRUE(store.SaveCheckpoint(MakeCheckpoint(2)).ok());
  for (const std::string& p :
       {store.CheckpointPath(), store.PrevCheckpointPath()}) {
    ASSERT_TRUE(DefaultFileSystem()->WriteAtomic(p, "MLCK torn").ok());
  }
  auto c = store.LoadCheckpoint();
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), absl::StatusCode::kDataLoss);
}

TEST(RunStoreTest, CorruptChecksumIsDetected) {
  std::string bytes = EncodeCheckpoint(MakeCheckpoint(2));
  bytes[bytes.size() - 1] ^= 0x40;
  auto c = DecodeCheckpoint(bytes);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_FALSE(DecodeCheckpoint("garbage").ok());
}

TEST(RunStoreTest, FailedWriteLeavesPreviousCheckpointIntact) {
  FaultyFileSystem fs;
  RunStore store(TempDir(), &fs);
  ASSERT_TRUE(store.Init().ok());
  ASSERT_TRUE(store.SaveCheckpoint(MakeCheckpoint(7)).ok());
  fs.fail_substring = "checkpoint";
  const absl::Status st = store.SaveCheckpoint(MakeCheckpoint(8));
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("injected"), std::string::npos);
  fs.fail_substring.clear();
  auto c = store.LoadCheckpoint();
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->generation(), 7);
}

TEST(RunStoreTest, MetricsTruncatedToCheckpoint) {
  RunStore store(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  for (int g = 0; g < 5; ++g) {
    ASSERT_TRUE(store
                    .AppendMetrics("{\"generation\":" + std::to_string(g) +
                                   ",\"best\":1}")
                    .ok());
  }
  ASSERT_TRUE(DefaultFileSystem()
                  ->Append(store.MetricsPath(), "{\"genera")
                  .ok());  // torn
  // A line torn right after its digits ("{\"generation\":1" of 12) is dropped.
  ASSERT_TRUE(DefaultFileSystem()
                  ->Append(store.MetricsPath(), "\n{\"generation\":1")
                  .ok());
  ASSERT_TRUE(store.TruncateMetricsAfter(2).ok());
  auto text = DefaultFileSystem()->Read(store.MetricsPath());
  ASSERT_TRUE(text.ok());
  EXPECT_EQ(*text,
            "{\"generation\":0,\"best\":1}\n{\"generation\":1,\"best\":1}\n"
            "{\"generation\":2,\"best\":1}\n");
}

TEST(RunStoreTest, GenomesAreKept) {
  RunStore store(TempDir(), DefaultFileSystem());
  ASSERT_TRUE(store.Init().ok());
  Genome g;
  g.params.assign(layout::kGenomeSize, 0.5f);
  ASSERT_TRUE(store.SaveBest(12, g).ok());
  auto bytes = DefaultFileSystem()->Read(store.BestPath(12));
  ASSERT_TRUE(bytes.ok());
  auto back = ParseGenome(*bytes);
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(*back == g);
  EXPECT_NE(store.BestPath(12).find("gen_000012.mlg"), std::string::npos);
}

// One coordinator per run dir: a second lock on it (another process, or
// another open file description in this one, which flock treats alike) is
// refused with the holder's pid; the lock goes with its holder.
TEST(RunDirLockTest, SecondHolderIsRefusedWithThePid) {
  const std::string dir = TempDir();
  auto first = RunDirLock::Acquire(dir);
  ASSERT_TRUE(first.ok()) << first.status();
  auto second = RunDirLock::Acquire(dir);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find(
                absl::StrCat("pid ", static_cast<int>(getpid()))),
            std::string::npos)
      << second.status();
  first->reset();
  auto third = RunDirLock::Acquire(dir);
  EXPECT_TRUE(third.ok()) << third.status();
}

}  // namespace
}  // namespace mlin
