// The verifier's decisions on canned answers: no worker, no socket.
#include "coordinator/dispatch/verifier.h"

#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include "gtest/gtest.h"

namespace mlin::dispatch {
namespace {

GenomeResult Answer(double fitness) {
  GenomeResult r;
  r.fitness = fitness;
  r.param_hash = 7;
  r.learning_rate = 0.5;
  return r;
}

class VerifierTest : public ::testing::Test {
 protected:
  // `n` jobs; `verify`: each wants two agreeing answers.
  void Start(int n, bool verify) {
    specs_.assign(n, EvalJob{});
    gen_.specs = &specs_;
    gen_.run = &run_;
    gen_.results = &results_;
    results_.assign(n, GenomeResult{});
    gen_.jobs.assign(n, Generation::Job{});
    for (auto& s : gen_.jobs) s.need = verify ? 2 : 1;
    for (auto* w : {&a_, &b_, &c_}) w->state = WorkerState::kUp;
    a_.address = "a:1";
    b_.address = "b:1";
    c_.address = "c:1";
  }
  // The coordinator's own answer, counted.
  absl::StatusOr<GenomeResult> Here(int j) {
    ++here_calls_;
    return here_;
  }
  absl::Status Accept(Worker* w, int j, GenomeResult r) {
    return verifier_.Accept(w, j, std::move(r), &gen_,
                            [this](int k) { return Here(k); });
  }

  RunConfig run_;
  std::vector<EvalJob> specs_;
  std::vector<GenomeResult> results_;
  Generation gen_;
  Verifier verifier_;
  Worker a_, b_, c_;
  GenomeResult here_ = Answer(1);
  int here_calls_ = 0;
};

TEST_F(VerifierTest, OneAnswerSettlesAnUnreplicatedJob) {
  Start(1, false);
  ASSERT_TRUE(Accept(&a_, 0, Answer(1)).ok());
  EXPECT_TRUE(gen_.jobs[0].settled);
  EXPECT_EQ(gen_.done, 1);
  EXPECT_EQ(results_[0].fitness, 1);
  EXPECT_EQ(verifier_.verifications(), 0);
  EXPECT_EQ(here_calls_, 0);
}

TEST_F(VerifierTest, ReplicatedJobWaitsForASecondAgreeingAnswer) {
  Start(1, true);
  ASSERT_TRUE(Accept(&a_, 0, Answer(1)).ok());
  EXPECT_FALSE(gen_.jobs[0].settled);
  ASSERT_TRUE(Accept(&b_, 0, Answer(1)).ok());
  EXPECT_TRUE(gen_.jobs[0].settled);
  EXPECT_EQ(verifier_.verifications(), 1);
  EXPECT_EQ(verifier_.mismatches(), 0);
}

TEST_F(VerifierTest, TheAuditedJobIsComputedHereAfterTheWorkersAgree) {
  Start(1, true);
  gen_.jobs[0].audit = true;
  here_ = Answer(2);  // the two workers share a wrong answer
  ASSERT_TRUE(Accept(&a_, 0, Answer(1)).ok());
  ASSERT_TRUE(Accept(&b_, 0, Answer(1)).ok());
  EXPECT_EQ(here_calls_, 1);
  EXPECT_EQ(a_.state, WorkerState::kQuarantined);
  EXPECT_EQ(b_.state, WorkerState::kQuarantined);
  EXPECT_TRUE(gen_.jobs[0].settled);
  EXPECT_EQ(results_[0].fitness, 2);
  EXPECT_EQ(verifier_.mismatches(), 1);
}

TEST_F(VerifierTest, NanFirstAnswerNeedsASecondAndTheAudit) {
  Start(1, false);
  ASSERT_TRUE(
      Accept(&a_, 0, Answer(std::numeric_limits<double>::quiet_NaN())).ok());
  EXPECT_FALSE(gen_.jobs[0].settled);
  EXPECT_EQ(gen_.jobs[0].need, 2);
  EXPECT_TRUE(gen_.jobs[0].audit);
}

TEST_F(VerifierTest, ADisagreementIsArbitratedAndTheLiarQuarantined) {
  Start(1, true);
  a_.evaluations_before = 3;  // believed in earlier generations
  ASSERT_TRUE(Accept(&a_, 0, Answer(5)).ok());
  ASSERT_TRUE(Accept(&b_, 0, Answer(1)).ok());
  EXPECT_EQ(here_calls_, 1);
  EXPECT_EQ(a_.state, WorkerState::kQuarantined);
  EXPECT_EQ(b_.state, WorkerState::kUp);
  EXPECT_TRUE(gen_.jobs[0].settled);
  EXPECT_EQ(results_[0].fitness, 1);
  EXPECT_EQ(verifier_.mismatches(), 1);
  EXPECT_EQ(verifier_.verifications(), 1);
  EXPECT_NE(verifier_.warning().find("a:1 was quarantined after 3 answers"),
            std::string::npos)
      << verifier_.warning();
}

TEST_F(VerifierTest, EveryAnswerDifferingStopsTheRun) {
  Start(1, true);
  here_ = Answer(3);
  ASSERT_TRUE(Accept(&a_, 0, Answer(1)).ok());
  absl::Status st = Accept(&b_, 0, Answer(2));
  EXPECT_EQ(st.code(), absl::StatusCode::kDataLoss) << st;
  EXPECT_NE(st.message().find("every answer differs"), std::string::npos);
}

TEST_F(VerifierTest, QuarantineDropsASettledAnswerAndQueuesItAgain) {
  Start(2, false);
  ASSERT_TRUE(Accept(&a_, 0, Answer(1)).ok());
  ASSERT_TRUE(Accept(&b_, 1, Answer(1)).ok());
  for (auto& s : gen_.jobs) s.queued = 0;
  ASSERT_EQ(gen_.done, 2);
  verifier_.Quarantine(&a_, "a test", &gen_);
  EXPECT_EQ(a_.state, WorkerState::kQuarantined);
  EXPECT_EQ(a_.note, "quarantined: a test");
  EXPECT_FALSE(gen_.jobs[0].settled);
  EXPECT_TRUE(gen_.jobs[1].settled);
  EXPECT_EQ(gen_.done, 1);
  ASSERT_EQ(gen_.pending.size(), 1u);
  EXPECT_EQ(gen_.pending.front(), 0);
  EXPECT_TRUE(verifier_.warning().empty());  // nothing believed earlier
}

TEST_F(VerifierTest, TheCoordinatorsOwnAnswerStaysSettled) {
  Start(1, true);
  ASSERT_TRUE(Accept(&a_, 0, Answer(1)).ok());
  ASSERT_TRUE(Accept(nullptr, 0, Answer(1)).ok());
  ASSERT_TRUE(gen_.jobs[0].settled);
  Verifier::DropAnswers(&a_, &gen_);
  EXPECT_TRUE(gen_.jobs[0].settled);
  EXPECT_EQ(gen_.done, 1);
}

TEST(CheckAnswersTest, MalformedResponsesAreDataLoss) {
  const RunConfig run = MakeRunConfig(LifetimeConfig{});
  std::vector<EvalJob> jobs(2);
  std::vector<GenomeResult> out;
  AnswerCounts counts;
  v1::EvaluateResponse response;
  response.add_results()->set_id(0);
  absl::Status st =
      CheckAnswers(response, {0, 1}, {}, jobs, run, &out, &counts);
  EXPECT_EQ(st.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(st.message().find("1 results for 2 genomes"), std::string::npos)
      << st;
  response.add_results()->set_id(0);
  response.mutable_results(0)->set_id(1);
  st = CheckAnswers(response, {0, 1}, {}, jobs, run, &out, &counts);
  EXPECT_NE(st.message().find("result 0 is for id 1; expected id 0"),
            std::string::npos)
      << st;
}

TEST(CheckAnswersTest, BaseMissingOnlyForABasedJob) {
  const RunConfig run = MakeRunConfig(LifetimeConfig{});
  std::vector<EvalJob> jobs(1);
  std::vector<GenomeResult> out;
  AnswerCounts counts;
  v1::EvaluateResponse response;
  v1::GenomeResult* r = response.add_results();
  r->set_id(0);
  r->set_base_missing(true);
  absl::Status st = CheckAnswers(response, {0}, {}, jobs, run, &out, &counts);
  EXPECT_EQ(st.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(st.message().find("its lineage went whole"), std::string::npos);
  LineageNode base;
  st = CheckAnswers(response, {0}, {&base}, jobs, run, &out, &counts);
  EXPECT_TRUE(st.ok()) << st;
  EXPECT_EQ(counts.lineage_jobs, 0);
}

}  // namespace
}  // namespace mlin::dispatch
