// The coordinator's stream state machine against workers that get streams
// wrong: one that advertises EvaluateStream but has none (a proxy that only
// forwards unary calls) and one that answers on its stream with call ids it
// was never sent. Each run must finish with the bits an honest worker gives.
#include <chrono>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/evolution/ga.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "common/nn/genome.h"
#include "coordinator/remote_evaluator.h"
#include "gtest/gtest.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"
#include "wire/experiment_config.h"
#include "worker/worker_service.h"

namespace mlin {
namespace {

// The most rounds a test runs while it waits for a worker to be sent work
// (its probe answered): a hang guard only. Each loop ends at that event, so
// a slow probe costs rounds, not a failure.
constexpr int kMaxRounds = 1000;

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
  for (int round = 0; round < kMaxRounds && liar_failures == 0; ++round) {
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
      for (int round = 0; round < kMaxRounds && state != "quarantined";
           ++round) {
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
  for (int round = 0; round < kMaxRounds && state != "quarantined"; ++round) {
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

// Protocol 4's 64-bit lineage key (FNV-1a over 64-bit words, then SplitMix64's
// finaliser) and its inversion: both stages are bijective, so for any target
// key a client solves for the step seed that makes its step hash to it.
constexpr uint64_t kFnvPrime = 0x100000001b3ULL;
constexpr uint64_t kFnvOffset = 0xcbf29ce484222325ULL;
uint64_t Inverse(uint64_t a) {  // a odd: a * Inverse(a) == 1 mod 2^64
  uint64_t x = a;
  for (int i = 0; i < 6; ++i) x *= 2 - a * x;
  return x;
}
uint64_t OldMix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}
uint64_t OldUnmix(uint64_t x) {
  x ^= (x >> 31) ^ (x >> 62);
  x *= Inverse(0x94d049bb133111ebULL);
  x ^= (x >> 27) ^ (x >> 54);
  x *= Inverse(0xbf58476d1ce4e5b9ULL);
  x ^= (x >> 30) ^ (x >> 60);
  return x - 0x9e3779b97f4a7c15ULL;
}
uint64_t Bits(double d) {
  uint64_t b;
  std::memcpy(&b, &d, sizeof b);
  return b;
}
uint64_t OldInitKey(const LineageInit& init) {
  uint64_t h = kFnvOffset;
  for (uint64_t w : {uint64_t{0x4c494e4954ULL}, init.seed,
                     static_cast<uint64_t>(init.config.policy_init),
                     Bits(init.config.initial_sigma),
                     Bits(init.config.initial_learning_rate)})
    h = (h ^ w) * kFnvPrime;
  return OldMix(h);
}
uint64_t OldStepKey(uint64_t parent, const MutationStep& s) {
  uint64_t h = kFnvOffset;
  for (uint64_t w : {parent, s.seed, Bits(s.sigma), uint64_t{s.skip},
                     static_cast<uint64_t>(s.lr_rule), Bits(s.lr_sd)})
    h = (h ^ w) * kFnvPrime;
  return OldMix(h);
}
// The seed that gives `step` (its other fields kept) the old key `target`
// under `parent`.
uint64_t ForgeSeed(uint64_t parent, const MutationStep& step, uint64_t target) {
  const uint64_t p_inv = Inverse(kFnvPrime);
  uint64_t h = OldUnmix(target);
  for (uint64_t w : {Bits(step.lr_sd), static_cast<uint64_t>(step.lr_rule),
                     uint64_t{step.skip}, Bits(step.sigma)})
    h = (h * p_inv) ^ w;
  const uint64_t after_parent = (kFnvOffset ^ parent) * kFnvPrime;
  return (h * p_inv) ^ after_parent;
}

TEST_F(StreamFaultTest, ForgedLineagesCannotPoisonTheCache) {
  // A client that reaches a worker sends, before an honest run, lineages
  // whose steps it chose so that each collides with a genome of that run
  // under protocol 4's key: the run's first generation (sent whole) and its
  // second (sent as one step from a parent the worker holds) would then be
  // computed from the forged genomes. With 128-bit SHA-256 keys the forged
  // genomes are cached under keys of their own, and the run's bits are the
  // local evaluation's.
  TwoGenerations t = MakeTwoGenerations();
  GaConfig ga;
  v1::EvaluateRequest forged;
  *forged.mutable_lifetime() = ExportLifetime(lifetime_);
  for (int i = 0; i < 6; ++i) {
    const LineageNode& target = *t.nodes[i];  // root + one step
    MutationStep step = target.step;
    step.sigma = 0.5;  // another genome: 50 times the mutation
    step.seed = ForgeSeed(OldInitKey(target.init), step,
                          OldStepKey(OldInitKey(target.init), target.step));
    ASSERT_NE(step.seed, target.step.seed);
    ASSERT_EQ(OldStepKey(OldInitKey(target.init), step),
              OldStepKey(OldInitKey(target.init), target.step));
    auto fake = LineageNode::Child(target.parent, step);
    EXPECT_NE(fake->key, target.key);  // the collision is gone
    ToProto(*fake, TasksFor(ga, 1, 0, i), 900 + i, forged.add_jobs());
  }
  EvaluationService cached(2, int64_t{64} << 20);
  WorkerServiceImpl impl(&cached);
  auto h = StartServer("127.0.0.1:0", {&impl}, kMaxMessageBytes);
  ASSERT_TRUE(h.ok());
  const std::string addr = "127.0.0.1:" + std::to_string(h->port);
  {
    auto stub = v1::Worker::NewStub(MakeChannel(addr, kMaxMessageBytes));
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(120));
    v1::EvaluateResponse resp;
    const grpc::Status st = stub->Evaluate(&ctx, forged, &resp);
    ASSERT_TRUE(st.ok()) << st.error_message();
    ASSERT_EQ(resp.results_size(), 6);
  }
  EXPECT_EQ(cached.cache().size(), 8);  // 2 inits and 6 forged children
  // Local threads' answers: each genome rebuilt here, evaluated here.
  GenomeEvaluator local(lifetime_, 4);
  auto want = [&](const std::vector<EvalJob>& jobs) {
    std::vector<GenomeResult> out;
    for (const EvalJob& j : jobs) {
      auto g = BuildLineage(Flatten(*j.lineage), nullptr, nullptr);
      EXPECT_TRUE(g.ok());
      out.push_back(local.Evaluate(**g, j.tasks));
    }
    return out;
  };
  {
    // No job is replicated (EvalJob::verify): nothing but the cache stands
    // between the run and a forged genome.
    RemoteEvaluator ev(Options({addr}));
    for (const std::vector<EvalJob>* gen : {&t.first, &t.second}) {
      std::vector<GenomeResult> got;
      ASSERT_TRUE(ev.EvaluateAll(*gen, &got, nullptr).ok());
      const std::vector<GenomeResult> w = want(*gen);
      ASSERT_EQ(got.size(), w.size());
      for (size_t i = 0; i < w.size(); ++i) {
        EXPECT_EQ(got[i].fitness, w[i].fitness) << i;  // bit for bit
        EXPECT_EQ(got[i].param_hash, w[i].param_hash) << i;
      }
    }
    EvaluatorCounters k;
    ev.Counters(&k);
    EXPECT_EQ(k.based_jobs, 6);  // the second generation went from the cache
    EXPECT_EQ(k.base_misses, 0);
  }  // the evaluator's streams close before the server's Shutdown
  h->server->Shutdown();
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
