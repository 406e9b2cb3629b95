// Bad input at the wire: garbage bytes, empty and oversized messages sent to
// a real Worker server on 127.0.0.1 (and the coordinator's champion call
// before any generation). Each gets a gRPC error, and the server keeps
// serving valid requests afterwards.
#include <memory>

#include "coordinator/coordinator_service.h"
#include "grpcpp/generic/generic_stub.h"
#include "gtest/gtest.h"
#include "proto/grpc_util.h"
#include "tests/robustness_log.h"
#include "worker/worker_service.h"

namespace mlin {
namespace {

class WorkerRpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    service_ = std::make_unique<EvaluationService>(1);
    impl_ = std::make_unique<WorkerServiceImpl>(service_.get());
    auto h = StartServer("127.0.0.1:0", {impl_.get()}, kMaxMessageBytes);
    ASSERT_TRUE(h.ok());
    handle_ = std::move(*h);
    channel_ =
        MakeChannel("127.0.0.1:" + std::to_string(handle_.port), 64 << 20);
    stub_ = v1::Worker::NewStub(channel_);
  }
  void TearDown() override { handle_.server->Shutdown(); }

  grpc::Status Raw(const std::string& bytes) {
    grpc::GenericStub generic(channel_);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(10));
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
    cv.wait_for(l, std::chrono::seconds(20), [&] { return done; });
    EXPECT_TRUE(done);
    return status;
  }

  void ExpectStillServing() {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(10));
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
