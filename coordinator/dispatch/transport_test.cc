// The transport's socket-free parts: request encoding, response reuse and
// the call trace's format (the streams and unary calls themselves are
// exercised against real workers in tests/remote_evaluator_streams_test.cc
// and the integration tests).
#include "coordinator/dispatch/transport.h"

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "gtest/gtest.h"

namespace mlin::dispatch {
namespace {

TEST(EncodeJobsTest, SiblingsShareTheirHistoryOnTheWireOnce) {
  auto root = LineageNode::Root(LineageInit{});
  auto a = LineageNode::Child(root, MutationStep{});
  auto b = LineageNode::Child(root, MutationStep{});
  std::vector<EvalJob> jobs(3);
  jobs[0].lineage = a.get();
  jobs[1].lineage = b.get();
  jobs[2].lineage = b.get();
  for (auto& j : jobs) j.tasks.resize(2);
  v1::EvaluateRequest req;
  EXPECT_EQ(EncodeJobs({2, 0}, jobs, {}, &req), 4);
  ASSERT_EQ(req.jobs_size(), 2);
  EXPECT_EQ(req.jobs(0).id(), 2u);  // the job's index is its id
  EXPECT_EQ(req.jobs(1).id(), 0u);
  EXPECT_EQ(req.jobs(0).lineage().prefix_job(), 0);
  // The second's init and shared steps refer to the first job.
  EXPECT_EQ(req.jobs(1).lineage().prefix_job(), 1);
}

TEST(EncodeJobsTest, ABasedJobGoesAsItsBaseKey) {
  auto root = LineageNode::Root(LineageInit{});
  auto a = LineageNode::Child(root, MutationStep{});
  std::vector<EvalJob> jobs(1);
  jobs[0].lineage = a.get();
  v1::EvaluateRequest req;
  EncodeJobs({0}, jobs, {root.get()}, &req);
  ASSERT_EQ(req.jobs_size(), 1);
  EXPECT_EQ(req.jobs(0).lineage().base_key(), root->key.Bytes());
}

TEST(TransportTest, ResponsesAreReusedCleared) {
  absl::Mutex mu;
  Transport transport(&mu);
  auto r = std::make_unique<v1::EvaluateResponse>();
  r->add_results()->set_id(3);
  const v1::EvaluateResponse* kept = r.get();
  transport.Recycle(std::move(r));
  transport.Recycle(nullptr);  // a call without a response: nothing kept
  std::unique_ptr<v1::EvaluateResponse> again = transport.SpareResponse();
  EXPECT_EQ(again.get(), kept);  // the recycled one, not a new allocation
  EXPECT_EQ(again->results_size(), 0);
  std::unique_ptr<v1::EvaluateResponse> fresh = transport.SpareResponse();
  EXPECT_NE(fresh.get(), kept);  // only one was kept
  v1::EvaluateRequest* req = transport.NewRequest();
  req->set_call_id(5);
  EXPECT_EQ(transport.NewRequest()->call_id(), 0u);  // a fresh one
}

TEST(TransportTest, TheTraceIsALinePerAnsweredCall) {
  absl::Mutex mu;
  Transport transport(&mu);
  const std::string path = ::testing::TempDir() + "/transport_test_trace.txt";
  std::remove(path.c_str());
  Call c;
  c.call_id = 7;
  c.started = Clock::time_point(std::chrono::nanoseconds(1000));
  transport.StartGeneration();
  transport.NoteAnswered(
      3, c, Clock::time_point(std::chrono::nanoseconds(2500)), true);
  c.call_id = 0;  // a unary call
  transport.NoteAnswered(
      3, c, Clock::time_point(std::chrono::nanoseconds(4000)), true);
  transport.NoteAnswered(3, c,
                         Clock::time_point(std::chrono::nanoseconds(5000)),
                         false);  // not traced
  transport.FlushTrace(path);
  transport.FlushTrace(path);  // nothing new: nothing appended
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(), "3 7 1000 2500\n3 0 1000 4000\n");
  transport.LogLatencies();
}

}  // namespace
}  // namespace mlin::dispatch
