// The coordinator's stream state machine against workers that get streams
// wrong: one that advertises EvaluateStream but has none (a proxy that only
// forwards unary calls) and one that answers on its stream with call ids it
// was never sent. Each run must finish with the bits an honest worker gives.
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/ga.h"
#include "common/genome.h"
#include "common/lifetime.h"
#include "common/lineage.h"
#include "coordinator/remote_evaluator.h"
#include "gtest/gtest.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"
#include "worker/worker_service.h"

namespace mlin {
namespace {

// Forwards to an honest worker; its GetInfo says it streams.
class Proxy : public v1::Worker::Service {
 public:
  // kRefuse: refuses every batch as an invalid request (a worker of another
  // version, or a broken one), on calls and on its stream alike.
  // kForgetful: says it has a lineage cache, but its backend has none, so
  // every job based on a genome it "holds" comes back base_missing.
  // kAlwaysMissing: says base_missing for every job, whole lineages too.
  enum Mode { kNoStream, kWrongCallIds, kRefuse, kForgetful, kAlwaysMissing };
  Proxy(std::shared_ptr<grpc::Channel> backend, Mode mode)
      : stub_(v1::Worker::NewStub(std::move(backend))), mode_(mode) {}

  grpc::Status GetInfo(grpc::ServerContext*, const v1::WorkerInfoRequest* req,
                       v1::WorkerInfo* info) override {
    grpc::ClientContext ctx;
    grpc::Status st = stub_->GetInfo(&ctx, *req, info);
    info->set_streams(true);
    info->set_instance(info->instance() ^ 0x5a5a);  // another process
    if (mode_ == kForgetful || mode_ == kAlwaysMissing) {
      info->set_lineage_cache_bytes(int64_t{64} << 20);
    }
    return st;
  }
  // kAlwaysMissing: every result of a good answer becomes base_missing.
  void Rewrite(v1::EvaluateResponse* resp) const {
    if (mode_ != kAlwaysMissing) return;
    for (v1::GenomeResult& r : *resp->mutable_results()) {
      const uint64_t id = r.id();
      r.Clear();
      r.set_id(id);
      r.set_base_missing(true);
    }
  }
  grpc::Status Evaluate(grpc::ServerContext*, const v1::EvaluateRequest* req,
                        v1::EvaluateResponse* resp) override {
    if (mode_ == kRefuse) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                          "jobs[0].lineage: refused by the test");
    }
    grpc::ClientContext ctx;
    grpc::Status st = stub_->Evaluate(&ctx, *req, resp);
    if (st.ok()) Rewrite(resp);
    return st;
  }
  grpc::Status EvaluateStream(
      grpc::ServerContext* ctx,
      grpc::ServerReaderWriter<v1::EvaluateResponse, v1::EvaluateRequest>*
          stream) override {
    if (mode_ == kNoStream) {
      return grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "no streams here");
    }
    v1::EvaluateRequest req;
    while (stream->Read(&req)) {
      v1::EvaluateResponse resp;
      if (mode_ == kRefuse) {
        resp.set_call_id(req.call_id());
        resp.set_error_code(grpc::StatusCode::INVALID_ARGUMENT);
        resp.set_error_message("jobs[0].lineage: refused by the test");
        if (!stream->Write(resp)) break;
        continue;
      }
      grpc::ClientContext c;
      grpc::Status st = stub_->Evaluate(&c, req, &resp);
      if (st.ok()) Rewrite(&resp);
      // kWrongCallIds: a call it was not sent.
      resp.set_call_id(req.call_id() + (mode_ == kWrongCallIds ? 1000 : 0));
      if (!st.ok()) {
        resp.set_error_code(st.error_code());
        resp.set_error_message(st.error_message());
      }
      if (!stream->Write(resp)) break;
    }
    return grpc::Status::OK;
  }

 private:
  std::unique_ptr<v1::Worker::Stub> stub_;
  Mode mode_;
};

class StreamFaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    service_ = std::make_unique<EvaluationService>(2);
    honest_ = std::make_unique<WorkerServiceImpl>(service_.get());
    auto h = StartServer("127.0.0.1:0", {honest_.get()}, kMaxMessageBytes);
    ASSERT_TRUE(h.ok());
    honest_handle_ = std::move(*h);
    lifetime_.exploration_steps = 100;
    GaConfig ga;
    for (int i = 0; i < 6; ++i) genomes_.push_back(InitialGenome(ga, 1, i));
    for (int i = 0; i < 6; ++i) {
      EvalJob j;
      j.slot = i;
      j.genome = &genomes_[i];
      j.tasks = TasksFor(ga, 1, 0, i);
      jobs_.push_back(j);
    }
    GenomeEvaluator ev(lifetime_, 4);
    for (const EvalJob& j : jobs_)
      want_.push_back(ev.Evaluate(*j.genome, j.tasks));
  }
  void TearDown() override {
    if (proxy_handle_.server) proxy_handle_.server->Shutdown();
    honest_handle_.server->Shutdown();
  }

  std::string Start(Proxy::Mode mode) {
    proxy_ = std::make_unique<Proxy>(
        MakeChannel("127.0.0.1:" + std::to_string(honest_handle_.port),
                    kMaxMessageBytes),
        mode);
    auto h = StartServer("127.0.0.1:0", {proxy_.get()}, kMaxMessageBytes);
    EXPECT_TRUE(h.ok());
    proxy_handle_ = std::move(*h);
    return "127.0.0.1:" + std::to_string(proxy_handle_.port);
  }

  RemoteEvaluator::Options Options(std::vector<std::string> targets) {
    RemoteEvaluator::Options o;
    o.targets = std::move(targets);
    o.local = LocalWorkerInfo(1);
    o.lifetime = lifetime_;
    o.min_deadline_s = 30;
    o.max_backoff_s = 0.5;
    return o;
  }

  void ExpectHonest(const std::vector<GenomeResult>& got) {
    ASSERT_EQ(got.size(), want_.size());
    for (size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got[i].fitness, want_[i].fitness) << i;  // bit for bit
      EXPECT_EQ(got[i].param_hash, want_[i].param_hash) << i;
    }
  }

  LifetimeConfig lifetime_;
  std::unique_ptr<EvaluationService> service_;
  std::unique_ptr<WorkerServiceImpl> honest_;
  ServerHandle honest_handle_, proxy_handle_;
  std::unique_ptr<Proxy> proxy_;
  std::vector<Genome> genomes_;
  std::vector<EvalJob> jobs_;
  std::vector<GenomeResult> want_;
};

TEST_F(StreamFaultTest, AdvertisedStreamThatIsUnimplementedFallsBackToCalls) {
  // Only the proxy: the run can finish only by unary calls to it.
  RemoteEvaluator ev(Options({Start(Proxy::kNoStream)}));
  std::vector<GenomeResult> got;
  for (int round = 0; round < 2; ++round) {
    ASSERT_TRUE(ev.EvaluateAll(jobs_, &got, nullptr).ok());
    ExpectHonest(got);
  }
  const v1::WorkerList list = ev.Workers();
  ASSERT_EQ(list.workers_size(), 1);
  EXPECT_FALSE(list.workers(0).streaming());  // unary from now on
  EXPECT_TRUE(list.workers(0).up());
}

TEST_F(StreamFaultTest, AnswersForCallsNeverSentBreakTheStreamAndWorkMoves) {
  // The liar and an honest worker: the liar's answers are never believed
  // (their ids match no call), its stream is broken each time, and its jobs
  // go to the honest one.
  const std::string liar = Start(Proxy::kWrongCallIds);
  const std::string honest = "127.0.0.1:" + std::to_string(honest_handle_.port);
  RemoteEvaluator ev(Options({liar, honest}));
  std::vector<GenomeResult> got;
  int64_t liar_evaluations = -1, liar_failures = 0;
  // Rounds until the liar has been sent work (the honest worker may finish a
  // round before the liar's probe is answered), bounded.
  for (int round = 0; round < 20 && liar_failures == 0; ++round) {
    ASSERT_TRUE(ev.EvaluateAll(jobs_, &got, nullptr).ok());
    ExpectHonest(got);
    const v1::WorkerList list = ev.Workers();
    for (const v1::WorkerStatus& w : list.workers()) {
      if (w.address() == liar) {
        liar_evaluations = w.evaluations();
        liar_failures = w.failures();
      }
    }
  }
  EXPECT_EQ(liar_evaluations, 0);
  EXPECT_GE(liar_failures, 1);
  EXPECT_GE(ev.Retries(), 1);
}

TEST_F(StreamFaultTest, WorkerRefusingValidRequestsIsQuarantined) {
  // The coordinator validates its own request only when a worker refuses it:
  // these pass, so the refuser is at fault, and its jobs go to the honest
  // worker. On streams and on unary calls; with genomes, and with lineages
  // whose calls share history (so the re-encoding at the refusal must be
  // the call's own).
  const std::string refuser = Start(Proxy::kRefuse);
  const std::string honest = "127.0.0.1:" + std::to_string(honest_handle_.port);
  GaConfig ga;
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  std::vector<EvalJob> lineage_jobs;
  // Two inits, three children each: jobs of one call share a root.
  const std::shared_ptr<const LineageNode> roots[] = {
      LineageNode::Root(InitOf(ga, 1, 0)), LineageNode::Root(InitOf(ga, 1, 1))};
  for (int i = 0; i < 6; ++i) {
    const auto& root = roots[i / 3];
    MutationStep step;
    step.seed = 1000 + i;
    step.sigma = 0.01;
    step.skip = 1;
    nodes.push_back(LineageNode::Child(root, step));
    EvalJob j;
    j.slot = i;
    j.lineage = nodes.back().get();
    j.tasks = TasksFor(ga, 1, 0, i);
    lineage_jobs.push_back(j);
  }
  std::vector<GenomeResult> lineage_want;
  {
    RemoteEvaluator ev(Options({honest}));
    ASSERT_TRUE(ev.EvaluateAll(lineage_jobs, &lineage_want, nullptr).ok());
  }
  for (const bool streams : {true, false}) {
    for (const bool lineage : {false, true}) {
      SCOPED_TRACE(absl::StrCat("streams ", streams, ", lineage ", lineage));
      RemoteEvaluator::Options o = Options({refuser, honest});
      o.use_streams = streams;
      RemoteEvaluator ev(o);
      const std::vector<EvalJob>& jobs = lineage ? lineage_jobs : jobs_;
      std::vector<GenomeResult> got;
      std::string state;
      // Rounds until the refuser has been sent work (the honest worker may
      // finish a round before the refuser's probe is answered), bounded.
      for (int round = 0; round < 20 && state != "quarantined"; ++round) {
        ASSERT_TRUE(ev.EvaluateAll(jobs, &got, nullptr).ok());
        if (lineage) {
          ASSERT_EQ(got.size(), lineage_want.size());
          for (size_t i = 0; i < got.size(); ++i) {
            EXPECT_EQ(got[i].fitness, lineage_want[i].fitness) << i;
            EXPECT_EQ(got[i].param_hash, lineage_want[i].param_hash) << i;
          }
        } else {
          ExpectHonest(got);
        }
        const v1::WorkerList list = ev.Workers();
        for (const v1::WorkerStatus& w : list.workers()) {
          if (w.address() == refuser) state = w.state();
        }
      }
      EXPECT_EQ(state, "quarantined");
      const v1::WorkerList list = ev.Workers();
      for (const v1::WorkerStatus& w : list.workers()) {
        if (w.address() == refuser) {
          EXPECT_EQ(w.evaluations(), 0);
          EXPECT_FALSE(w.streaming() && !streams);
          EXPECT_NE(w.note().find("passes the coordinator's validation"),
                    std::string::npos)
              << w.note();
        }
      }
    }
  }
}

// Two generations of lineage jobs: two inits with three children each,
// then a child of each of those.
struct TwoGenerations {
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  std::vector<EvalJob> first, second;
};
TwoGenerations MakeTwoGenerations() {
  GaConfig ga;
  TwoGenerations t;
  const std::shared_ptr<const LineageNode> roots[] = {
      LineageNode::Root(InitOf(ga, 1, 0)), LineageNode::Root(InitOf(ga, 1, 1))};
  auto child = [](std::shared_ptr<const LineageNode> parent, uint64_t seed) {
    MutationStep step;
    step.seed = seed;
    step.sigma = 0.01;
    step.skip = 1;
    return LineageNode::Child(std::move(parent), step);
  };
  auto job = [&](const LineageNode* n, int slot) {
    EvalJob j;
    j.slot = slot;
    j.lineage = n;
    j.tasks = TasksFor(ga, 1, 0, slot);
    return j;
  };
  for (int i = 0; i < 6; ++i) {
    t.nodes.push_back(child(roots[i / 3], 1000 + i));
    t.first.push_back(job(t.nodes.back().get(), i));
  }
  for (int i = 0; i < 6; ++i) {
    t.nodes.push_back(child(t.nodes[i], 2000 + i));
    t.second.push_back(job(t.nodes.back().get(), i));
  }
  return t;
}

TEST_F(StreamFaultTest, BaseMissingAnswersAreSentAgainWhole) {
  // The worker says it caches lineages but holds nothing: every child sent
  // as one step from its parent comes back base_missing, and goes again as
  // the whole lineage. The bits are the honest worker's.
  TwoGenerations t = MakeTwoGenerations();
  const std::string honest = "127.0.0.1:" + std::to_string(honest_handle_.port);
  std::vector<GenomeResult> want1, want2;
  {
    RemoteEvaluator ev(Options({honest}));
    ASSERT_TRUE(ev.EvaluateAll(t.first, &want1, nullptr).ok());
    ASSERT_TRUE(ev.EvaluateAll(t.second, &want2, nullptr).ok());
    EvaluatorCounters k;
    ev.Counters(&k);
    EXPECT_EQ(k.based_jobs, 0);  // it has no cache: lineages go whole
  }
  const std::string forgetful = Start(Proxy::kForgetful);
  for (const bool streams : {true, false}) {
    SCOPED_TRACE(absl::StrCat("streams ", streams));
    RemoteEvaluator::Options o = Options({forgetful});
    o.use_streams = streams;
    RemoteEvaluator ev(o);
    std::vector<GenomeResult> got1, got2;
    ASSERT_TRUE(ev.EvaluateAll(t.first, &got1, nullptr).ok());
    ASSERT_TRUE(ev.EvaluateAll(t.second, &got2, nullptr).ok());
    for (size_t i = 0; i < want2.size(); ++i) {
      EXPECT_EQ(got1[i].fitness, want1[i].fitness) << i;
      EXPECT_EQ(got2[i].fitness, want2[i].fitness) << i;
      EXPECT_EQ(got2[i].param_hash, want2[i].param_hash) << i;
    }
    EvaluatorCounters k;
    ev.Counters(&k);
    EXPECT_EQ(k.based_jobs, 6);  // the second generation, each from its parent
    EXPECT_EQ(k.base_misses, 6);
    EXPECT_EQ(ev.Mismatches(), 0);
    const v1::WorkerList list = ev.Workers();
    ASSERT_EQ(list.workers_size(), 1);
    EXPECT_EQ(list.workers(0).state(), "up");
    EXPECT_EQ(list.workers(0).evaluations(), 12);
  }
}

TEST_F(StreamFaultTest, BaseMissingForAWholeLineageIsQuarantined) {
  // A lineage sent whole has no base to miss: a worker that says so is
  // lying (or broken), and its jobs go to the honest worker.
  TwoGenerations t = MakeTwoGenerations();
  const std::string honest = "127.0.0.1:" + std::to_string(honest_handle_.port);
  std::vector<GenomeResult> want;
  {
    RemoteEvaluator ev(Options({honest}));
    ASSERT_TRUE(ev.EvaluateAll(t.first, &want, nullptr).ok());
  }
  const std::string liar = Start(Proxy::kAlwaysMissing);
  RemoteEvaluator ev(Options({liar, honest}));
  std::string state, note;
  // Rounds until the liar has been sent work, bounded.
  for (int round = 0; round < 20 && state != "quarantined"; ++round) {
    std::vector<GenomeResult> got;
    ASSERT_TRUE(ev.EvaluateAll(t.first, &got, nullptr).ok());
    for (size_t i = 0; i < want.size(); ++i) {
      EXPECT_EQ(got[i].fitness, want[i].fitness) << i;
    }
    const v1::WorkerList list = ev.Workers();
    for (const v1::WorkerStatus& w : list.workers()) {
      if (w.address() == liar) {
        state = w.state();
        note = w.note();
      }
    }
  }
  EXPECT_EQ(state, "quarantined");
  EXPECT_NE(
      note.find("says its base is not cached, but its lineage went whole"),
      std::string::npos)
      << note;
}

TEST_F(StreamFaultTest, InvalidOwnRequestEndsTheRunNamingTheCoordinator) {
  // A job with no tasks: the honest worker refuses it, and the
  // coordinator's own validation then finds the fault is its own (not the
  // worker's, which stays up).
  jobs_[3].tasks.clear();
  const std::string honest = "127.0.0.1:" + std::to_string(honest_handle_.port);
  RemoteEvaluator ev(Options({honest}));
  std::vector<GenomeResult> got;
  const absl::Status st = ev.EvaluateAll(jobs_, &got, nullptr);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << st;
  EXPECT_NE(st.message().find("the coordinator's own request for genome 3"),
            absl::string_view::npos)
      << st;
  const v1::WorkerList list = ev.Workers();
  for (const v1::WorkerStatus& w : list.workers()) {
    EXPECT_NE(w.state(), "quarantined") << w.note();
  }
}

}  // namespace
}  // namespace mlin
