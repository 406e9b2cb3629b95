// The scheduler on a simulated fleet: workers brought up through the pool
// on a fake clock, calls recorded instead of sent (no socket). The sizing
// policy's own fleet simulation is call_sizing_test.
#include "coordinator/dispatch/scheduler.h"

#include <algorithm>
#include <map>
#include <memory>
#include <vector>

#include "gtest/gtest.h"

namespace mlin::dispatch {
namespace {

class SchedulerTest : public ::testing::Test {
 protected:
  SchedulerTest() : pool_(WorkerPool::Options{}) {
    run_ = MakeRunConfig(LifetimeConfig{});
    pool_.AddAddresses({"127.0.0.1:1", "127.0.0.1:2", "127.0.0.1:3"});
    const Clock::time_point t = Clock::now();
    pool_.DueProbes(t);
    for (size_t i = 0; i < pool_.workers().size(); ++i) {
      v1::WorkerInfo info;
      info.set_threads(2);
      info.set_instance(100 + i);
      info.set_lineage_cache_bytes(int64_t{1} << 30);
      pool_.ApplyProbe(W(i), grpc::Status::OK, info, run_, t);
    }
  }
  Worker* W(size_t i) { return pool_.workers()[i].get(); }
  void Start(std::vector<EvalJob> specs) {
    specs_ = std::move(specs);
    gen_ = std::make_unique<Generation>();
    gen_->specs = &specs_;
    gen_->run = &run_;
    gen_->results = &results_;
    scheduler_.StartGeneration(pool_, gen_.get());
  }
  // Every call Dispatch starts, per worker: its batches.
  std::map<Worker*, std::vector<std::vector<int>>> DispatchAll(int max) {
    std::map<Worker*, std::vector<std::vector<int>>> calls;
    scheduler_.Dispatch(
        pool_, max, gen_.get(), [&](Worker* w, std::vector<int> batch) {
          for (int j : batch) gen_->jobs[j].busy_on.push_back(w);
          scheduler_.NoteSent(w, static_cast<int>(batch.size()), Clock::now());
          calls[w].push_back(std::move(batch));
          return true;
        });
    return calls;
  }

  RunConfig run_;
  WorkerPool pool_;
  Scheduler scheduler_;
  std::vector<EvalJob> specs_;
  std::vector<GenomeResult> results_;
  std::unique_ptr<Generation> gen_;
};

TEST_F(SchedulerTest, ReplicatedJobsHaveTwoTicketsAndTheFirstIsAudited) {
  std::vector<EvalJob> specs(4);
  specs[1].verify = true;
  specs[3].verify = true;
  Start(specs);
  EXPECT_EQ(gen_->pending.size(), 6u);
  EXPECT_EQ(gen_->jobs[1].need, 2);
  EXPECT_TRUE(gen_->jobs[1].audit);
  EXPECT_FALSE(gen_->jobs[3].audit);
  EXPECT_EQ(gen_->jobs[0].need, 1);
}

TEST_F(SchedulerTest, UntimedWorkersGetTwoCallsOfARoundEach) {
  Start(std::vector<EvalJob>(24));
  auto calls = DispatchAll(64);
  std::vector<int> sent;
  ASSERT_EQ(calls.size(), 3u);
  for (auto& [w, batches] : calls) {
    // By count, a quarter of its share (8) a call, two calls at most.
    EXPECT_EQ(batches.size(), 2u) << w->address;
    for (auto& b : batches) {
      EXPECT_EQ(b.size(), 2u);
      sent.insert(sent.end(), b.begin(), b.end());
    }
  }
  std::sort(sent.begin(), sent.end());
  EXPECT_TRUE(std::adjacent_find(sent.begin(), sent.end()) == sent.end());
  EXPECT_EQ(gen_->pending.size(), 12u);
  // Nothing more while every worker holds two calls.
  EXPECT_TRUE(DispatchAll(64).empty());
}

TEST_F(SchedulerTest, ASecondAnswerNeverComesFromTheSameProcess) {
  std::vector<EvalJob> specs(1);
  specs[0].verify = true;
  Start(specs);
  gen_->jobs[0].answers.emplace_back(W(0), GenomeResult{});
  W(1)->instance = W(0)->instance;  // one process at two addresses
  EXPECT_TRUE(scheduler_.TakeBatch(W(0), 4, gen_.get()).empty());
  EXPECT_TRUE(scheduler_.TakeBatch(W(1), 4, gen_.get()).empty());
  EXPECT_EQ(scheduler_.TakeBatch(W(2), 4, gen_.get()), std::vector<int>{0});
}

TEST_F(SchedulerTest, AChildGoesFirstToTheWorkerHoldingItsParent) {
  auto parent = std::make_shared<LineageNode>();
  parent->key.lo = 5;
  auto child = std::make_shared<LineageNode>();
  child->parent = parent;
  child->depth = 1;
  child->key.lo = 6;
  // W(1) answered the parent last generation.
  scheduler_.NoteHolder(parent->key, W(1));
  std::vector<EvalJob> specs(3);
  for (auto& s : specs) s.lineage = child.get();
  Start(specs);
  EXPECT_TRUE(gen_->pending.empty());
  ASSERT_EQ(gen_->preferred.count(W(1)), 1u);
  EXPECT_EQ(gen_->preferred[W(1)].size(), 3u);
  EXPECT_TRUE(Scheduler::SendsBased(*gen_, 0, *W(1)));
  EXPECT_FALSE(Scheduler::SendsBased(*gen_, 0, *W(0)));
  int64_t based = 0;
  auto bases = Scheduler::BasesFor({0, 1}, *gen_, *W(1), &based);
  EXPECT_EQ(based, 2);
  ASSERT_EQ(bases.size(), 2u);
  EXPECT_EQ(bases[0], parent.get());
  // Another worker steals from the back of the list.
  EXPECT_EQ(scheduler_.TakeBatch(W(0), 1, gen_.get()), std::vector<int>{2});
  EXPECT_EQ(scheduler_.TakeBatch(W(1), 4, gen_.get()),
            (std::vector<int>{0, 1}));
}

TEST_F(SchedulerTest, JobsNoOtherWorkerMayTakeAreStranded) {
  std::vector<EvalJob> specs(2);
  specs[0].verify = true;
  Start(specs);
  // Only W(0) is left, and it gave job 0's first answer.
  QuarantineWorker(W(1), "x");
  QuarantineWorker(W(2), "x");
  // Its first ticket went to W(0), which answered.
  gen_->pending.erase(std::find(gen_->pending.begin(), gen_->pending.end(), 0));
  --gen_->jobs[0].queued;
  gen_->jobs[0].answers.emplace_back(W(0), GenomeResult{});
  std::vector<int> here;
  scheduler_.FindStranded(pool_, gen_.get(), &here);
  EXPECT_EQ(here, std::vector<int>{0});
  EXPECT_EQ(gen_->jobs[0].queued, 0);
  EXPECT_EQ(gen_->pending.size(), 1u);  // job 1's: any worker may take it
}

TEST_F(SchedulerTest, AnIdleCallTimesItsWorker) {
  Start(std::vector<EvalJob>(1));
  SentCall sent = scheduler_.NoteSent(W(0), 4, Clock::now());
  EXPECT_TRUE(sent.idle);
  EXPECT_TRUE(sent.untimed);
  EXPECT_EQ(W(0)->untimed_in_flight, 4);
  EXPECT_FALSE(scheduler_.NoteSent(W(0), 2, Clock::now()).idle);
  // Four genomes on two slots in 2 s: 1 s per genome.
  scheduler_.NoteAnswered(W(0), sent, 4, 2.0);
  EXPECT_DOUBLE_EQ(W(0)->job_seconds, 1.0);
  EXPECT_DOUBLE_EQ(scheduler_.mean_job_seconds(), 1.0);
  SentCall busy;
  scheduler_.NoteAnswered(W(1), busy, 4, 9.0);  // not idle: not a sample
  EXPECT_EQ(W(1)->job_seconds, 0);
}

TEST(CallDeadlineTest, CoversEveryRoundAfterTheQueuedWork) {
  // 3 queued + 5 new on 2 slots: 4 rounds of 2 tasks per job.
  EXPECT_DOUBLE_EQ(CallDeadlineSeconds(3, 5, 2, 10, 10, 0.01),
                   10 + 50.0 * 0.01 * 2 * 4);
}

}  // namespace
}  // namespace mlin::dispatch
