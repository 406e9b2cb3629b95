// The coordinator's progress service under a flood of Watch streams that
// never read: no thread per stream, a cap with a clear refusal, and status
// answering throughout.
#include "coordinator/coordinator_service.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"

namespace mlin {
namespace {

int ThreadsOfThisProcess() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("Threads:", 0) == 0) return std::stoi(line.substr(8));
  }
  return -1;
}

struct Watcher {
  std::unique_ptr<grpc::ClientContext> ctx;
  std::unique_ptr<grpc::ClientReader<v1::RunStatus>> reader;
};

class CoordinatorServiceTest : public ::testing::Test {
 protected:
  void Start(int max_watchers) {
    monitor_.Update([](v1::RunStatus* s) {
      s->set_run_name("flood");
      s->set_state(v1::RUN_STATE_RUNNING);
      s->set_generations_total(100);
    });
    service_ =
        std::make_unique<CoordinatorServiceImpl>(&monitor_, max_watchers);
    auto h = StartServer("127.0.0.1:0", {service_.get()}, kMaxMessageBytes);
    ASSERT_TRUE(h.ok()) << h.status();
    handle_ = std::move(*h);
    stub_ = v1::Coordinator::NewStub(MakeChannel(
        "127.0.0.1:" + std::to_string(handle_.port), kMaxMessageBytes));
  }
  void TearDown() override {
    if (service_) service_->Stop();
    for (Watcher& w : watchers_) w.ctx->TryCancel();
    if (handle_.server) {
      handle_.server->Shutdown(std::chrono::system_clock::now() +
                               std::chrono::seconds(5));
    }
  }
  void OpenWatchers(int n) {
    for (int i = 0; i < n; ++i) {
      Watcher w;
      w.ctx = std::make_unique<grpc::ClientContext>();
      w.ctx->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::seconds(300));
      w.reader = stub_->Watch(w.ctx.get(), v1::WatchRequest());
      watchers_.push_back(std::move(w));
    }
  }
  // Until the service holds `n` streams (bounded: 60 s).
  bool WaitForWatchers(int n) {
    for (int i = 0; i < 600 && service_->watchers() != n; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    return service_->watchers() == n;
  }
  grpc::Status GetStatus(v1::RunStatus* out) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(30));
    return stub_->GetStatus(&ctx, v1::StatusRequest(), out);
  }

  RunMonitor monitor_;
  std::unique_ptr<CoordinatorServiceImpl> service_;
  ServerHandle handle_;
  std::unique_ptr<v1::Coordinator::Stub> stub_;
  std::vector<Watcher> watchers_;
};

TEST_F(CoordinatorServiceTest, UnreadWatchStreamsHoldNoThreadEach) {
  Start(1000);
  const int before = ThreadsOfThisProcess();
  OpenWatchers(400);
  // One more stream, read here: it tells when each change has been
  // broadcast, whatever the machine's speed.
  OpenWatchers(1);
  Watcher& probe = watchers_.back();
  ASSERT_TRUE(WaitForWatchers(401)) << service_->watchers();
  // Changes broadcast to streams nobody reads: each holds one pending
  // status, and the broadcast thread never blocks on them. Each change is
  // made once the last has reached the probe, so none are coalesced: 20
  // broadcasts to every stream.
  v1::RunStatus seen;
  for (int g = 1; g <= 20; ++g) {
    monitor_.Update([g](v1::RunStatus* s) { s->set_generation(g); });
    do {
      ASSERT_TRUE(probe.reader->Read(&seen)) << "generation " << g;
    } while (seen.generation() < g);
  }
  // The broadcast sends to every stream under the service's lock, which
  // watchers() takes: once it answers, generation 20 went to all 401.
  ASSERT_EQ(service_->watchers(), 401);
  const int during = ThreadsOfThisProcess();
  RecordProperty("threads_before", before);
  RecordProperty("threads_with_400_watchers", during);
  std::printf("threads: %d before, %d with 400 unread Watch streams\n", before,
              during);
  // A thread per stream would be 401; gRPC's own pools may grow with the
  // machine's cores.
  const int cores = static_cast<int>(std::thread::hardware_concurrency());
  EXPECT_LT(during - before, std::min(200, std::max(50, 2 * cores)));
  for (int i = 0; i < 5; ++i) {
    v1::RunStatus s;
    const grpc::Status st = GetStatus(&s);
    ASSERT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(s.generation(), 20);
  }
  // A reader that comes back sees the newest status, not a backlog.
  v1::RunStatus first, next;
  ASSERT_TRUE(watchers_[7].reader->Read(&first));
  while (first.generation() < 20 && watchers_[7].reader->Read(&next))
    first = next;
  EXPECT_EQ(first.generation(), 20);
}

TEST_F(CoordinatorServiceTest, WatchersPastTheCapAreRefusedAndStopEndsTheRest) {
  Start(3);
  OpenWatchers(3);
  ASSERT_TRUE(WaitForWatchers(3));
  OpenWatchers(1);
  v1::RunStatus s;
  EXPECT_FALSE(watchers_[3].reader->Read(&s));
  const grpc::Status refused = watchers_[3].reader->Finish();
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(refused.error_message().find("at most 3 (--max_watchers)"),
            std::string::npos)
      << refused.error_message();
  ASSERT_TRUE(GetStatus(&s).ok());  // status still answers
  // Stop ends every open stream cleanly (the reader drains what was sent).
  service_->Stop();
  for (int i = 0; i < 3; ++i) {
    v1::RunStatus r;
    int reads = 0;
    while (watchers_[i].reader->Read(&r) && reads < 1000) ++reads;
    EXPECT_GE(reads, 1);
    EXPECT_TRUE(watchers_[i].reader->Finish().ok());
  }
  watchers_.clear();
  EXPECT_TRUE(WaitForWatchers(0));
}

TEST_F(CoordinatorServiceTest, AnEndedRunSendsItsStatusOnceAndCloses) {
  Start(10);
  monitor_.Update([](v1::RunStatus* s) {
    s->set_state(v1::RUN_STATE_FINISHED);
    s->set_generation(100);
  });
  OpenWatchers(1);
  v1::RunStatus s;
  ASSERT_TRUE(watchers_[0].reader->Read(&s));
  EXPECT_EQ(s.state(), v1::RUN_STATE_FINISHED);
  EXPECT_FALSE(watchers_[0].reader->Read(&s));
  EXPECT_TRUE(watchers_[0].reader->Finish().ok());
  watchers_.clear();
}

}  // namespace
}  // namespace mlin
