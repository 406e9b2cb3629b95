// Bad input at the wire: garbage bytes, empty and oversized messages sent to
// a real Worker server on 127.0.0.1 (and the coordinator's champion call
// before any generation). Each gets a gRPC error, and the server keeps
// serving valid requests afterwards.
#include <map>
#include <memory>
#include <set>

#include "common/evolution/ga.h"
#include "common/nn/genome.h"
#include "common/testing/robustness_log.h"
#include "coordinator/coordinator_service.h"
#include "grpcpp/generic/generic_stub.h"
#include "gtest/gtest.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"
#include "worker/worker_service.h"

namespace mlin {
namespace {

class WorkerRpcTest : public ::testing::Test {
 protected:
  void SetUp() override { Start(1, -1); }
  void TearDown() override { handle_.server->Shutdown(); }

  // A fresh worker of `threads` slots and `max_queue` waiting calls.
  void Restart(int threads, int max_queue) {
    handle_.server->Shutdown();
    Start(threads, max_queue);
  }
  void Start(int threads, int max_queue) {
    service_ = std::make_unique<EvaluationService>(threads);
    impl_ = std::make_unique<WorkerServiceImpl>(service_.get(), max_queue);
    auto h = StartServer("127.0.0.1:0", {impl_.get()}, kMaxMessageBytes);
    ASSERT_TRUE(h.ok());
    handle_ = std::move(*h);
    channel_ =
        MakeChannel("127.0.0.1:" + std::to_string(handle_.port), 64 << 20);
    stub_ = v1::Worker::NewStub(channel_);
  }

  // The deadlines here are hang guards, far past any answer's need: a
  // refusal that arrives late on a loaded machine is still the refusal the
  // test checks, never DEADLINE_EXCEEDED.
  grpc::Status Raw(const std::string& bytes) {
    grpc::GenericStub generic(channel_);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(120));
    grpc::Slice slice(bytes);
    grpc::ByteBuffer req(&slice, 1), resp;
    std::mutex mu;
    std::condition_variable cv;
    bool done = false;
    grpc::Status status;
    generic.UnaryCall(&ctx, "/mlin.v1.Worker/Evaluate", grpc::StubOptions(),
                      &req, &resp, [&](grpc::Status s) {
                        std::lock_guard<std::mutex> l(mu);
                        status = s;
                        done = true;
                        cv.notify_all();
                      });
    std::unique_lock<std::mutex> l(mu);
    cv.wait_for(l, std::chrono::seconds(150), [&] { return done; });
    EXPECT_TRUE(done);
    return status;
  }

  void ExpectStillServing() {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(120));
    v1::WorkerInfo info;
    EXPECT_TRUE(stub_->GetInfo(&ctx, v1::WorkerInfoRequest(), &info).ok());
  }

  std::unique_ptr<EvaluationService> service_;
  std::unique_ptr<WorkerServiceImpl> impl_;
  ServerHandle handle_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Worker::Stub> stub_;
};

TEST_F(WorkerRpcTest, EmptyRequestIsInvalidArgument) {
  grpc::ClientContext ctx;
  v1::EvaluateResponse resp;
  const grpc::Status st = stub_->Evaluate(&ctx, v1::EvaluateRequest(), &resp);
  RecordCase("Worker.Evaluate wire", "empty message", FromGrpcStatus(st));
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("jobs"), std::string::npos);
  ExpectStillServing();
}

TEST_F(WorkerRpcTest, GarbageBytesAreRefused) {
  const grpc::Status st =
      Raw(std::string("\xff\xff\xff\xff garbage \x00\x01", 18));
  RecordCase("Worker.Evaluate wire", "garbage bytes (not a protobuf)",
             FromGrpcStatus(st));
  EXPECT_FALSE(st.ok());
  ExpectStillServing();
}

TEST_F(WorkerRpcTest, TruncatedMessageIsRefused) {
  v1::EvaluateRequest req;
  req.add_jobs()->mutable_genome()->set_params(std::string(1000, 'x'));
  std::string bytes = req.SerializeAsString();
  bytes.resize(bytes.size() / 2);
  const grpc::Status st = Raw(bytes);
  RecordCase("Worker.Evaluate wire", "truncated protobuf", FromGrpcStatus(st));
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  ExpectStillServing();
}

TEST_F(WorkerRpcTest, OversizedMessageIsResourceExhausted) {
  v1::EvaluateRequest req;
  req.add_jobs()->mutable_genome()->set_params(
      std::string(kMaxMessageBytes + 1024, 'x'));
  grpc::ClientContext ctx;
  v1::EvaluateResponse resp;
  const grpc::Status st = stub_->Evaluate(&ctx, req, &resp);
  RecordCase("Worker.Evaluate wire", "message over the 16 MiB limit",
             FromGrpcStatus(st));
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  ExpectStillServing();
}

v1::EvaluateRequest SmallRequest(uint64_t call_id, uint64_t genome,
                                 int steps = 100) {
  LifetimeConfig lc;
  lc.exploration_steps = steps;
  v1::EvaluateRequest req;
  *req.mutable_lifetime() = ExportLifetime(lc);
  GaConfig ga;
  ToProto(InitialGenome(ga, 1, genome), TasksFor(ga, 1, 0, 0), 77,
          req.add_jobs());
  req.set_call_id(call_id);
  return req;
}

// EvaluateStream: every batch is answered once, with its call_id, exactly as
// the unary Evaluate answers it; a bad batch gets its error (the field named)
// and the stream goes on; a busy worker refuses a batch, not the stream.
TEST_F(WorkerRpcTest, StreamAnswersEachBatchAsEvaluateWould) {
  Restart(1, 4);  // room for every batch: none is refused busy
  v1::EvaluateResponse unary_a, unary_b;
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(stub_->Evaluate(&ctx, SmallRequest(0, 0), &unary_a).ok());
  }
  {
    grpc::ClientContext ctx;
    ASSERT_TRUE(stub_->Evaluate(&ctx, SmallRequest(0, 1), &unary_b).ok());
  }
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = stub_->EvaluateStream(&ctx);
  v1::EvaluateRequest bad = SmallRequest(8, 0);
  bad.mutable_jobs(0)->clear_tasks();
  ASSERT_TRUE(stream->Write(SmallRequest(7, 0)));
  ASSERT_TRUE(stream->Write(bad));
  ASSERT_TRUE(stream->Write(SmallRequest(9, 1)));
  std::map<uint64_t, v1::EvaluateResponse> got;
  v1::EvaluateResponse r;
  for (int i = 0; i < 3 && stream->Read(&r); ++i) got[r.call_id()] = r;
  ASSERT_TRUE(stream->WritesDone());
  EXPECT_FALSE(stream->Read(&r));  // nothing more
  EXPECT_TRUE(stream->Finish().ok());
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[8].error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(got[8].error_message().find("tasks"), std::string::npos)
      << got[8].error_message();
  EXPECT_EQ(got[8].results_size(), 0);
  RecordCase("Worker.EvaluateStream batch", "a job without tasks",
             absl::Status(static_cast<absl::StatusCode>(got[8].error_code()),
                          got[8].error_message()));
  for (const auto& [id, want] :
       {std::pair<uint64_t, v1::EvaluateResponse*>{7, &unary_a},
        std::pair<uint64_t, v1::EvaluateResponse*>{9, &unary_b}}) {
    const v1::EvaluateResponse& a = got[id];
    EXPECT_EQ(a.error_code(), 0) << a.error_message();
    ASSERT_EQ(a.results_size(), 1);
    // Bit for bit: the same genome, tasks and arithmetic.
    EXPECT_EQ(a.results(0).SerializeAsString(),
              want->results(0).SerializeAsString());
  }
  EXPECT_NE(got[7].results(0).fitness(), got[9].results(0).fitness());
  ExpectStillServing();
}

TEST_F(WorkerRpcTest, StreamBatchesAreAdmittedAsCallsAre) {
  // One slot and no queue: of three batches sent at once, at least one is
  // refused busy (RESOURCE_EXHAUSTED, per batch) and every batch is answered.
  // (Each batch is four 10,000-step lifetimes, a second or more: the next
  // two requests are read long before the first is done.)
  Restart(1, 0);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = stub_->EvaluateStream(&ctx);
  for (uint64_t id : {1, 2, 3}) {
    ASSERT_TRUE(stream->Write(SmallRequest(id, 0, 10000)));
  }
  int ok = 0, busy = 0;
  std::set<uint64_t> ids;
  v1::EvaluateResponse r;
  for (int i = 0; i < 3 && stream->Read(&r); ++i) {
    ids.insert(r.call_id());
    if (r.error_code() == 0) ++ok;
    if (r.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED) ++busy;
  }
  ASSERT_TRUE(stream->WritesDone());
  EXPECT_TRUE(stream->Finish().ok());
  EXPECT_EQ(ids, (std::set<uint64_t>{1, 2, 3}));
  EXPECT_GE(ok, 1);
  EXPECT_GE(busy, 1);
  EXPECT_EQ(ok + busy, 3);
  ExpectStillServing();
}

TEST(CoordinatorRpcTest, ChampionBeforeAnyGenerationIsUnavailable) {
  RunMonitor monitor;
  CoordinatorServiceImpl impl(&monitor);
  auto h = StartServer("127.0.0.1:0", {&impl}, kMaxMessageBytes);
  ASSERT_TRUE(h.ok());
  auto stub = v1::Coordinator::NewStub(
      MakeChannel("127.0.0.1:" + std::to_string(h->port), kMaxMessageBytes));
  grpc::ClientContext ctx;
  v1::Champion c;
  const grpc::Status st = stub->GetChampion(&ctx, v1::ChampionRequest(), &c);
  RecordCase("Coordinator.GetChampion", "before any generation completed",
             FromGrpcStatus(st));
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAVAILABLE);
  impl.Stop();
  h->server->Shutdown();
}

}  // namespace
}  // namespace mlin
