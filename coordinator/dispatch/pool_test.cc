// The pool's state machine on a fake clock: probe answers and failures are
// handed to it, no GetInfo is sent (a channel is made per address, and
// connects only when used: no socket).
#include "coordinator/dispatch/pool.h"

#include <chrono>
#include <string>
#include <vector>

#include "gtest/gtest.h"

namespace mlin::dispatch {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

class PoolTest : public ::testing::Test {
 protected:
  PoolTest() : pool_(MakeOptions()) {
    run_ = MakeRunConfig(LifetimeConfig{});
    pool_.AddAddresses({"127.0.0.1:1", "127.0.0.1:2"});
  }
  static WorkerPool::Options MakeOptions() {
    WorkerPool::Options o;
    o.max_backoff_s = 1;
    o.recheck_interval_s = 30;
    o.local.set_numerics_hash(42);
    o.local.set_protocol(3);
    return o;
  }
  v1::WorkerInfo Info(int threads, uint64_t instance) const {
    v1::WorkerInfo info;
    info.set_numerics_hash(42);
    info.set_protocol(3);
    info.set_threads(threads);
    info.set_instance(instance);
    return info;
  }
  Worker* W(int i) { return pool_.workers()[i].get(); }

  const Clock::time_point t0_ = Clock::time_point{} + seconds(1000);
  WorkerPool pool_;
  RunConfig run_;
};

TEST_F(PoolTest, AddressesAreAddedOnce) {
  pool_.AddAddresses({"127.0.0.1:2", "127.0.0.1:3"});
  ASSERT_EQ(pool_.workers().size(), 3u);
  EXPECT_EQ(W(2)->address, "127.0.0.1:3");
  EXPECT_EQ(W(0)->state, WorkerState::kNew);
}

TEST_F(PoolTest, ResolutionIsDueOncePerInterval) {
  EXPECT_TRUE(pool_.ResolveDue(t0_));
  EXPECT_FALSE(pool_.ResolveDue(t0_ + seconds(9)));
  EXPECT_TRUE(pool_.ResolveDue(t0_ + seconds(10)));
}

TEST_F(PoolTest, NewWorkersAreProbedOnceAndComeUp) {
  std::vector<Worker*> due = pool_.DueProbes(t0_);
  ASSERT_EQ(due.size(), 2u);
  EXPECT_EQ(W(0)->state, WorkerState::kProbing);
  EXPECT_TRUE(pool_.DueProbes(t0_).empty());  // in flight
  EXPECT_TRUE(pool_.AnyProbing());
  pool_.ApplyProbe(W(0), grpc::Status::OK, Info(4, 9), run_, t0_);
  EXPECT_EQ(W(0)->state, WorkerState::kUp);
  EXPECT_EQ(W(0)->capacity, 4);
  EXPECT_EQ(pool_.CountUp(), 1);
  // Up: its numerics are checked again after recheck_interval_s.
  pool_.ApplyProbe(W(1), grpc::Status::OK, Info(1, 8), run_, t0_);
  EXPECT_TRUE(pool_.DueProbes(t0_ + seconds(29)).empty());
  EXPECT_EQ(pool_.DueProbes(t0_ + seconds(30)).size(), 2u);
  EXPECT_EQ(W(0)->state, WorkerState::kUp);  // usable meanwhile
}

TEST_F(PoolTest, BackoffDoublesPerIncidentUpToTheCap) {
  pool_.DueProbes(t0_);
  pool_.ApplyProbe(W(0), grpc::Status::OK, Info(1, 9), run_, t0_);
  pool_.MarkFailed(W(0), "boom", t0_);
  EXPECT_EQ(W(0)->state, WorkerState::kDown);
  EXPECT_EQ(W(0)->note, "boom");
  EXPECT_EQ(W(0)->next_probe, t0_ + milliseconds(250));
  // A second failed call of the same incident adds nothing.
  pool_.MarkFailed(W(0), "again", t0_);
  EXPECT_EQ(W(0)->failures, 2);
  EXPECT_EQ(W(0)->consecutive_failures, 1);
  EXPECT_TRUE(pool_.DueProbes(t0_ + milliseconds(249)).empty());
  std::vector<Worker*> due = pool_.DueProbes(t0_ + milliseconds(250));
  ASSERT_FALSE(due.empty());
  EXPECT_EQ(W(0)->state, WorkerState::kProbing);
  // The probe fails too: 0.5 s, then 1 s (the cap), then 1 s.
  const grpc::Status down(grpc::StatusCode::UNAVAILABLE, "gone");
  pool_.ApplyProbe(W(0), down, v1::WorkerInfo(), run_, t0_);
  EXPECT_EQ(W(0)->next_probe, t0_ + milliseconds(500));
  EXPECT_NE(W(0)->note.find("probe: gone (is it up"), std::string::npos)
      << W(0)->note;
  for (int i = 0; i < 2; ++i) {
    pool_.DueProbes(W(0)->next_probe);
    pool_.ApplyProbe(W(0), down, v1::WorkerInfo(), run_, t0_);
    EXPECT_EQ(W(0)->next_probe, t0_ + seconds(1));
  }
}

TEST_F(PoolTest, BusyWorkersAreProbedAgainShortly) {
  pool_.DueProbes(t0_);
  pool_.ApplyProbe(W(0), grpc::Status::OK, Info(1, 9), run_, t0_);
  pool_.MarkBusy(W(0), "full", t0_);
  EXPECT_EQ(W(0)->state, WorkerState::kDown);
  EXPECT_EQ(W(0)->note, "busy: full");
  EXPECT_EQ(W(0)->next_probe, t0_ + milliseconds(250));
  EXPECT_EQ(W(0)->consecutive_failures, 0);
}

TEST_F(PoolTest, OtherNumericsAreRefusedAndItsAnswersDropped) {
  pool_.DueProbes(t0_);
  v1::WorkerInfo other = Info(1, 9);
  other.set_numerics_hash(43);
  WorkerPool::ProbeOutcome out =
      pool_.ApplyProbe(W(0), grpc::Status::OK, other, run_, t0_);
  EXPECT_TRUE(out.drop_answers);
  EXPECT_EQ(W(0)->state, WorkerState::kRefused);
  EXPECT_NE(W(0)->note.find("refused: numerics fingerprint differs"),
            std::string::npos)
      << W(0)->note;
  EXPECT_TRUE(pool_.DueProbes(t0_ + seconds(59)).empty());
  pool_.DueProbes(t0_ + seconds(60));
  EXPECT_EQ(W(0)->state, WorkerState::kProbing);
}

TEST_F(PoolTest, AnotherProcessAtTheAddressForgetsItsTiming) {
  pool_.DueProbes(t0_);
  pool_.ApplyProbe(W(0), grpc::Status::OK, Info(2, 9), run_, t0_);
  W(0)->job_seconds = 0.5;
  pool_.DueProbes(t0_ + seconds(30));
  WorkerPool::ProbeOutcome out =
      pool_.ApplyProbe(W(0), grpc::Status::OK, Info(2, 10), run_, t0_);
  EXPECT_TRUE(out.new_instance);
  EXPECT_EQ(W(0)->job_seconds, 0);
  EXPECT_EQ(W(0)->instance, 10u);
}

TEST_F(PoolTest, QuarantineIsForTheRun) {
  pool_.DueProbes(t0_);
  QuarantineWorker(W(0), "lied");
  EXPECT_EQ(W(0)->note, "quarantined: lied");
  // A probe answering late changes nothing.
  pool_.ApplyProbe(W(0), grpc::Status::OK, Info(1, 9), run_, t0_);
  EXPECT_EQ(W(0)->state, WorkerState::kQuarantined);
  pool_.MarkFailed(W(0), "x", t0_);
  EXPECT_EQ(W(0)->state, WorkerState::kQuarantined);
  EXPECT_FALSE(pool_.AllQuarantined());
  QuarantineWorker(W(1), "lied too");
  EXPECT_TRUE(pool_.AllQuarantined());
  EXPECT_TRUE(pool_.DueProbes(t0_ + seconds(1000)).empty());
}

TEST_F(PoolTest, WaitingIsSaidOnlyWhenNoWorkerIsUpOrComing) {
  pool_.UpdateWaiting(true, 5, t0_);
  EXPECT_TRUE(pool_.waiting().empty());  // new workers: about to be up
  pool_.DueProbes(t0_);
  for (int i = 0; i < 2; ++i) {
    pool_.ApplyProbe(W(i), grpc::Status(grpc::StatusCode::UNAVAILABLE, "x"),
                     v1::WorkerInfo(), run_, t0_);
  }
  pool_.UpdateWaiting(true, 5, t0_);
  EXPECT_EQ(pool_.waiting(),
            "waiting for a worker: 2 known, none up (mlinctl workers says "
            "why); 5 evaluations wait");
  pool_.UpdateWaiting(false, 5, t0_);  // the coordinator computes some
  EXPECT_TRUE(pool_.waiting().empty());
}

TEST_F(PoolTest, ExportListsEveryWorker) {
  pool_.DueProbes(t0_);
  v1::WorkerInfo info = Info(3, 9);
  info.set_streams(true);
  pool_.ApplyProbe(W(0), grpc::Status::OK, info, run_, t0_);
  v1::WorkerList list;
  pool_.Export(true, &list);
  ASSERT_EQ(list.workers_size(), 2);
  EXPECT_EQ(list.workers(0).state(), "up");
  EXPECT_TRUE(list.workers(0).streaming());
  EXPECT_EQ(list.workers(0).capacity(), 3);
  EXPECT_EQ(list.workers(1).state(), "probing");
}

}  // namespace
}  // namespace mlin::dispatch
