#include "worker/evaluation_service.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <thread>
#include <tuple>

#include "absl/strings/str_cat.h"
#include "common/evolution/ga.h"
#include "common/evolution/lineage.h"
#include "common/testing/robustness_log.h"
#include "google/protobuf/io/coded_stream.h"
#include "gtest/gtest.h"
#include "wire/codec.h"
#include "wire/experiment_config.h"

namespace mlin {
namespace {

v1::EvaluateRequest GoodRequest(int steps = 100) {
  LifetimeConfig lc;
  lc.exploration_steps = steps;
  v1::EvaluateRequest req;
  *req.mutable_lifetime() = ExportLifetime(lc);
  GaConfig ga;
  const Genome g = InitialGenome(ga, 1, 0);
  ToProto(g, TasksFor(ga, 1, 0, 0), 77, req.add_jobs());
  return req;
}

void ExpectRejected(const v1::EvaluateRequest& req, const std::string& field) {
  auto v = ValidateRequest(req);
  RecordCase("Worker.Evaluate request",
             ::testing::UnitTest::GetInstance()->current_test_info()->name(),
             v.ok() ? absl::OkStatus() : v.status());
  ASSERT_FALSE(v.ok()) << "accepted; expected an error naming " << field;
  EXPECT_EQ(v.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(v.status().message().find(field), std::string::npos)
      << v.status().message();
}

TEST(ValidateRequestTest, GoodRequestIsAccepted) {
  auto v = ValidateRequest(GoodRequest());
  ASSERT_TRUE(v.ok()) << v.status();
  EXPECT_EQ(v->jobs.size(), 1u);
  EXPECT_EQ(v->jobs[0].tasks.size(), 4u);
}

TEST(ValidateRequestTest, NoJobs) {
  v1::EvaluateRequest r = GoodRequest();
  r.clear_jobs();
  ExpectRejected(r, "jobs");
}

TEST(ValidateRequestTest, TooManyJobs) {
  v1::EvaluateRequest r = GoodRequest();
  for (int i = 0; i < kMaxJobsPerRequest; ++i) *r.add_jobs() = r.jobs(0);
  ExpectRejected(r, "jobs has 65");
}

TEST(ValidateRequestTest, WrongLayoutVersion) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_jobs(0)->mutable_genome()->set_layout_version(2);
  ExpectRejected(r, "jobs[0].genome.layout_version");
}

TEST(ValidateRequestTest, WrongParamCount) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_jobs(0)->mutable_genome()->set_param_count(100);
  ExpectRejected(r, "jobs[0].genome.param_count");
}

TEST(ValidateRequestTest, ParamBytesDoNotMatchCount) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_jobs(0)->mutable_genome()->mutable_params()->pop_back();
  ExpectRejected(r, "jobs[0].genome.params");
}

TEST(ValidateRequestTest, NanParameter) {
  v1::EvaluateRequest r = GoodRequest();
  FloatVector p;
  ASSERT_TRUE(
      UnpackFloats(r.jobs(0).genome().params(), layout::kGenomeSize, &p).ok());
  p[1234] = std::numeric_limits<float>::quiet_NaN();
  r.mutable_jobs(0)->mutable_genome()->set_params(PackFloats(p));
  ExpectRejected(r, "jobs[0].genome.params[1234]");
}

TEST(ValidateRequestTest, InfiniteParameter) {
  v1::EvaluateRequest r = GoodRequest();
  FloatVector p;
  ASSERT_TRUE(
      UnpackFloats(r.jobs(0).genome().params(), layout::kGenomeSize, &p).ok());
  p[0] = std::numeric_limits<float>::infinity();
  r.mutable_jobs(0)->mutable_genome()->set_params(PackFloats(p));
  ExpectRejected(r, "jobs[0].genome.params[0]");
}

TEST(ValidateRequestTest, BadLearningRate) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_jobs(0)->mutable_genome()->set_learning_rate(-1);
  ExpectRejected(r, "jobs[0].genome.learning_rate");
  r.mutable_jobs(0)->mutable_genome()->set_learning_rate(std::nan(""));
  ExpectRejected(r, "jobs[0].genome.learning_rate");
}

TEST(ValidateRequestTest, NoTasks) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_jobs(0)->clear_tasks();
  ExpectRejected(r, "jobs[0].tasks");
}

TEST(ValidateRequestTest, TooManyTasks) {
  v1::EvaluateRequest r = GoodRequest();
  for (int i = 0; i < 13; ++i)
    *r.mutable_jobs(0)->add_tasks() = r.jobs(0).tasks(0);
  ExpectRejected(r, "jobs[0].tasks has 17");
}

TEST(ValidateRequestTest, NegativeGoalIndex) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_jobs(0)->mutable_tasks(2)->set_goal_index(-1);
  ExpectRejected(r, "jobs[0].tasks[2].goal_index");
}

TEST(ValidateRequestTest, StepsOutOfRange) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_lifetime()->set_exploration_steps(1);
  ExpectRejected(r, "lifetime.exploration_steps");
  r.mutable_lifetime()->set_exploration_steps(1000000);
  ExpectRejected(r, "lifetime.exploration_steps");
}

TEST(ValidateRequestTest, BadPpoSetting) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_lifetime()->mutable_ppo()->set_epochs(0);
  ExpectRejected(r, "lifetime.ppo.epochs");
}

TEST(ValidateRequestTest, UnknownActionMode) {
  v1::EvaluateRequest r = GoodRequest();
  r.mutable_lifetime()->set_eval_action(static_cast<v1::ActionMode>(9));
  ExpectRejected(r, "lifetime.eval_action");
}

TEST(ValidateRequestTest, RequestTooLargeForMemory) {
  v1::EvaluateRequest r = GoodRequest(10000);
  for (int t = 0; t < 12; ++t)
    *r.mutable_jobs(0)->add_tasks() = r.jobs(0).tasks(0);
  for (int i = 0; i < 12; ++i) *r.add_jobs() = r.jobs(0);
  ExpectRejected(r, "exploration steps");
}

// The count check on the raw bytes, before the parse: hand-made wire bytes
// (as a hostile client would send them) with more entries than allowed are
// refused without building a message per entry; a valid request passes.
std::string Repeat(const std::string& s, int n) {
  std::string out;
  out.reserve(s.size() * n);
  for (int i = 0; i < n; ++i) out += s;
  return out;
}
std::string Field(int number, const std::string& payload) {
  std::string out(1, static_cast<char>((number << 3) | 2));  // length-delim.
  uint64_t n = payload.size();
  do {
    uint8_t b = n & 0x7f;
    n >>= 7;
    out += static_cast<char>(b | (n ? 0x80 : 0));
  } while (n);
  return out + payload;
}

void ExpectPreScanRejects(const std::string& bytes, const char* what,
                          const std::string& field) {
  const absl::Status st = PreScanRequest(bytes);
  RecordCase("Worker.Evaluate raw bytes", what, st);
  ASSERT_FALSE(st.ok()) << what;
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find(field), std::string::npos) << st;
}

TEST(PreScanRequestTest, ValidRequestPasses) {
  EXPECT_TRUE(PreScanRequest(GoodRequest().SerializeAsString()).ok());
  EXPECT_TRUE(PreScanRequest("").ok());  // the parse and validation decide
}

TEST(PreScanRequestTest, MillionsOfEmptyJobsAreRefusedUnparsed) {
  // 15.7 MB of empty `jobs` entries: 2 bytes each, ~7.8 million of them.
  ExpectPreScanRejects(Repeat(Field(2, ""), 7800000),
                       "7.8 million empty jobs (15.6 MB)",
                       "jobs has more than 64");
}

TEST(PreScanRequestTest, TooManyTasksHazardsGoalsOrParamBytes) {
  ExpectPreScanRejects(Field(2, Repeat(Field(3, ""), 100000)),
                       "a job with 100,000 empty tasks", "jobs[0].tasks");
  ExpectPreScanRejects(Field(1, Field(1, Repeat(Field(2, ""), 100000))),
                       "100,000 empty hazard rectangles",
                       "lifetime.env.hazards");
  ExpectPreScanRejects(Field(1, Field(1, Repeat(Field(3, ""), 65))), "65 goals",
                       "lifetime.env.goals");
  // The largest layout of any environment this build has bounds the bytes
  // before the parse; the validation then checks the request's own.
  int largest = 0;
  for (const EnvInfo& e : EnvRegistry()) {
    largest = std::max(largest, GenomeLayout::For(e.obs_dim).genome_size);
  }
  ExpectPreScanRejects(
      Field(2, "") +
          Field(2, Field(2, Field(3, std::string(4 * largest + 4, 0)))),
      "genome params of one float more than the largest layout",
      "jobs[1].genome.params");
  ExpectPreScanRejects(Field(1, Field(1, Field(9, Repeat(Field(2, ""), 65)))),
                       "65 hazards inside lifetime.env.nav2d",
                       "lifetime.env.nav2d.hazards");
  // Singular fields repeated (the parser would merge the copies: 64 hazards
  // in each of many `env`s would slip past a per-copy count).
  ExpectPreScanRejects(Repeat(Field(1, Field(1, Repeat(Field(2, ""), 64))), 2),
                       "lifetime repeated", "lifetime appears more than once");
  ExpectPreScanRejects(Field(1, Repeat(Field(1, Repeat(Field(2, ""), 64)), 2)),
                       "lifetime.env repeated",
                       "lifetime.env appears more than once");
  ExpectPreScanRejects(Field(2, Field(2, Field(3, "") + Field(3, ""))),
                       "genome params repeated",
                       "jobs[0].genome.params appears more than once");
}

// Unknown fields are kept by the parser (an UnknownFieldSet entry each, ~25x
// their wire size): millions of empty ones, at any depth, are refused.
TEST(PreScanRequestTest, KnownNumberWithForeignWireTypeCountsAsUnknown) {
  // Found by the request fuzzer: a job's field 2 (genome, a message) once
  // more as a varint. The parser keeps it as an unknown field and the
  // request validates; its serialization carries both copies, and the scan
  // must not call that "genome appears more than once".
  v1::EvaluateRequest req = GoodRequest();
  const std::string job =
      req.jobs(0).SerializeAsString() + std::string("\x10\x01", 2);
  ASSERT_TRUE(req.mutable_jobs(0)->ParseFromString(job));
  ASSERT_TRUE(ValidateRequest(req).ok());
  EXPECT_TRUE(PreScanRequest(req.SerializeAsString()).ok())
      << PreScanRequest(req.SerializeAsString());
  // Still counted: a flood of them is refused like any unknown field.
  std::string flood = req.jobs(0).SerializeAsString();
  for (int i = 0; i < 100000; ++i) flood += std::string("\x10\x01", 2);
  v1::EvaluateRequest big;
  *big.mutable_lifetime() = req.lifetime();
  ASSERT_TRUE(big.add_jobs()->ParseFromString(flood));
  EXPECT_FALSE(PreScanRequest(big.SerializeAsString()).ok());
}

TEST(PreScanRequestTest, FloodsOfUnknownFieldsAreRefusedAtAnyDepth) {
  const std::string unknown = Field(15, "");  // field 15: in no message
  ExpectPreScanRejects(Repeat(unknown, 8000000),
                       "8 million empty unknown fields (16 MB)",
                       "the request has more than 16 unknown fields");
  ExpectPreScanRejects(Field(2, Repeat(unknown, 100000)),
                       "unknown fields inside a job",
                       "jobs[0] has more than 16 unknown fields");
  ExpectPreScanRejects(
      Field(1, Field(1, Field(2, "") + Field(2, Repeat(unknown, 1000)))),
      "unknown fields inside a hazard rectangle",
      "lifetime.env.hazards[1] has more than 16 unknown fields");
  // A few unknown fields pass (the parse keeps them; the validation decides).
  EXPECT_TRUE(
      PreScanRequest(GoodRequest().SerializeAsString() + Repeat(unknown, 16))
          .ok());
}

TEST(EvaluationServiceTest, SameAnswerAsTheCoreAndRepeatable) {
  EvaluationService service(2);
  const v1::EvaluateRequest req = GoodRequest();
  auto a = service.Evaluate(req);
  auto b = service.Evaluate(req);
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(b.ok());
  ASSERT_EQ(a->results_size(), 1);
  EXPECT_EQ(a->results(0).id(), 77u);
  EXPECT_EQ(a->results(0).fitness(), b->results(0).fitness());
  // The same numbers as the core called directly.
  LifetimeConfig lc;
  lc.exploration_steps = 100;
  GenomeEvaluator ev(lc, 4);
  GaConfig ga;
  const GenomeResult direct =
      ev.Evaluate(InitialGenome(ga, 1, 0), TasksFor(ga, 1, 0, 0));
  EXPECT_EQ(a->results(0).fitness(), direct.fitness);
  EXPECT_EQ(a->results(0).tasks(3).violations(), direct.tasks[3].violations);
}

// A lineage of depth 3 from a small GA: slot 1's line through generations
// 0..2 (each step from the previous child), and the same genome as floats.
struct LineageCase {
  std::shared_ptr<const LineageNode> node;
  Genome genome;
};
LineageCase MakeLineage(int depth) {
  GaConfig ga;
  LineageCase c;
  c.node = LineageNode::Root(InitOf(ga, 4, 1));
  c.genome = InitialGenome(ga, 4, 1);
  for (int g = 0; g < depth; ++g) {
    int pick = 0;
    const MutationStep step = PlanChild(ga, 4, g, 1 + g, 1, &pick);
    c.node = LineageNode::Child(c.node, step);
    std::vector<const Genome*> parents{&c.genome};
    c.genome = MakeChild(ga, 4, g, 1 + g, parents);
  }
  return c;
}

v1::EvaluateRequest LineageRequest(const LineageNode& node) {
  v1::EvaluateRequest req = GoodRequest();
  req.clear_jobs();
  GaConfig ga;
  ToProto(node, TasksFor(ga, 1, 0, 0), 78, req.add_jobs());
  return req;
}

TEST(LineageJobTest, SameAnswerAsTheFloatsColdAndWarm) {
  const LineageCase c = MakeLineage(3);
  EvaluationService service(2, int64_t{64} << 20);
  v1::EvaluateRequest floats = GoodRequest();
  floats.clear_jobs();
  GaConfig ga;
  ToProto(c.genome, TasksFor(ga, 1, 0, 0), 78, floats.add_jobs());
  auto want = service.Evaluate(floats);
  ASSERT_TRUE(want.ok()) << want.status();
  EXPECT_EQ(want->results(0).param_hash(), ParamHash(c.genome));
  EXPECT_EQ(want->results(0).learning_rate(), c.genome.learning_rate);
  EXPECT_EQ(want->results(0).mutations_replayed(), 0);
  for (int replay : {3, 0}) {  // cold, then cached
    auto got = service.Evaluate(LineageRequest(*c.node));
    ASSERT_TRUE(got.ok()) << got.status();
    v1::GenomeResult same = got->results(0);
    same.clear_mutations_replayed();
    EXPECT_EQ(same.SerializeAsString(), want->results(0).SerializeAsString());
    EXPECT_EQ(got->results(0).fitness(), want->results(0).fitness());
    EXPECT_EQ(got->results(0).param_hash(), want->results(0).param_hash());
    EXPECT_EQ(got->results(0).mutations_replayed(), replay);
  }
  // A child of the cached genome costs one step.
  GaConfig one;
  int pick = 0;
  auto child = LineageNode::Child(c.node, PlanChild(one, 4, 3, 4, 1, &pick));
  auto got = service.Evaluate(LineageRequest(*child));
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->results(0).mutations_replayed(), 1);
  EXPECT_EQ(service.mutations_replayed(), 4);
  EXPECT_EQ(service.lineage_jobs(), 3);
  EXPECT_LE(service.cache().bytes(), service.cache_bytes());
}

TEST(LineageJobTest, WrongStoredHashIsDataLoss) {
  const LineageCase c = MakeLineage(2);
  c.node->built = true;
  c.node->param_hash = ParamHash(c.genome) ^ 1;
  EvaluationService service(1, 0);
  auto got = service.Evaluate(LineageRequest(*c.node));
  EXPECT_EQ(got.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(
      got.status().message().find("jobs[0].lineage: the genome after step 2"),
      std::string::npos)
      << got.status();
  c.node->param_hash = ParamHash(c.genome);
  EXPECT_TRUE(service.Evaluate(LineageRequest(*c.node)).ok());
}

TEST(ValidateRequestTest, MalformedLineages) {
  const LineageCase c = MakeLineage(3);
  const v1::EvaluateRequest good = LineageRequest(*c.node);
  ASSERT_TRUE(ValidateRequest(good).ok());
  struct Case {
    const char* field;
    std::function<void(v1::Lineage*)> craft;
  };
  const std::vector<Case> cases = {
      {"jobs[0].lineage.init_kind",
       [](v1::Lineage* l) {
         l->set_init_kind(static_cast<v1::PolicyInit>(7));
       }},
      {"jobs[0].lineage.init_sigma",
       [](v1::Lineage* l) { l->set_init_sigma(-1); }},
      {"jobs[0].lineage.init_learning_rate",
       [](v1::Lineage* l) { l->set_init_learning_rate(1e9); }},
      {"jobs[0].lineage.step_sigma has 2 entries",
       [](v1::Lineage* l) { l->mutable_step_sigma()->RemoveLast(); }},
      {"jobs[0].lineage.step[1].sigma",
       [](v1::Lineage* l) { l->set_step_sigma(1, std::nan("")); }},
      {"jobs[0].lineage.step[2].sigma",
       [](v1::Lineage* l) { l->set_step_sigma(2, 11); }},
      {"jobs[0].lineage.step[0].skip",
       [](v1::Lineage* l) { l->set_step_skip(0, 0); }},
      {"jobs[0].lineage.step[0].skip",
       [](v1::Lineage* l) { l->set_step_skip(0, 1000); }},
      {"jobs[0].lineage.step_lr_rule[1]",
       [](v1::Lineage* l) {
         l->set_step_lr_rule(1, static_cast<v1::LearningRateRule>(42));
       }},
      {"jobs[0].lineage.step[2].lr_sd",
       [](v1::Lineage* l) { l->set_step_lr_sd(2, -0.5); }},
      {"jobs[0].lineage.step_seed has 1000001 entries",
       [](v1::Lineage* l) {
         for (int k = 0; k < 1000001 - 3; ++k) {
           l->add_step_seed(1);
           l->add_step_sigma(0.01);
           l->add_step_skip(1);
           l->add_step_lr_rule(v1::LEARNING_RATE_RULE_INHERITED);
           l->add_step_lr_sd(0.001);
         }
       }},
      {"jobs[0].lineage.parent_hash",
       [](v1::Lineage* l) {
         l->clear_step_seed();
         l->clear_step_sigma();
         l->clear_step_skip();
         l->clear_step_lr_rule();
         l->clear_step_lr_sd();
         l->set_parent_hash(1);
       }},
      {"jobs[0].lineage.base_steps = -1 is out of range [0, 1000000]",
       [](v1::Lineage* l) {
         l->set_base_key(std::string(16, '\x05'));
         l->set_base_steps(-1);
       }},
      {"jobs[0].lineage.base_steps = 1000001",
       [](v1::Lineage* l) {
         l->set_base_key(std::string(16, '\x05'));
         l->set_base_steps(1000001);
       }},
      {"jobs[0].lineage.base_steps is set without base_key",
       [](v1::Lineage* l) { l->set_base_steps(2); }},
      {"jobs[0].lineage.step_seed has 3 entries after the base; allowed at "
       "most 1000000",
       [](v1::Lineage* l) {
         l->set_base_key(std::string(16, '\x05'));
         l->set_base_steps(1000000 - 2);
       }},
  };
  for (const Case& k : cases) {
    v1::EvaluateRequest r = good;
    k.craft(r.mutable_jobs(0)->mutable_lineage());
    ExpectRejected(r, k.field);
  }
}

// A lineage based on a genome the worker holds (protocol 4) is the same
// genome as the whole lineage; a base the cache does not hold is answered
// base_missing, with nothing computed.
TEST(LineageJobTest, BasedJobsStartFromTheCacheOrSayTheBaseIsMissing) {
  const LineageCase c = MakeLineage(3);
  GaConfig ga;
  int pick = 0;
  auto child = LineageNode::Child(c.node, PlanChild(ga, 4, 3, 4, 1, &pick));
  auto based = [&](const LineageNode& node, const LineageNode& base) {
    v1::EvaluateRequest req = LineageRequest(node);
    req.clear_jobs();
    ToProtoBased(node, base, TasksFor(ga, 1, 0, 0), 78, req.add_jobs());
    return req;
  };
  // The same answer but for the steps replayed, which the cache decides.
  auto expect_same = [](const v1::GenomeResult& got,
                        const v1::GenomeResult& want) {
    v1::GenomeResult a = got, b = want;
    a.clear_mutations_replayed();
    b.clear_mutations_replayed();
    EXPECT_EQ(a.SerializeAsString(), b.SerializeAsString());
  };
  EvaluationService reference(1, 0);
  auto want_child = reference.Evaluate(LineageRequest(*child));
  auto want_parent = reference.Evaluate(LineageRequest(*c.node));
  ASSERT_TRUE(want_child.ok() && want_parent.ok());

  EvaluationService service(1, int64_t{64} << 20);
  // Nothing cached yet: the base is missing.
  auto missing = service.Evaluate(based(*child, *c.node));
  ASSERT_TRUE(missing.ok()) << missing.status();
  ASSERT_EQ(missing->results_size(), 1);
  EXPECT_TRUE(missing->results(0).base_missing());
  EXPECT_EQ(missing->results(0).id(), 78u);
  EXPECT_EQ(missing->results(0).tasks_size(), 0);
  EXPECT_EQ(service.base_misses(), 1);
  EXPECT_EQ(service.lineage_jobs(), 0);

  ASSERT_TRUE(service.Evaluate(LineageRequest(*c.node)).ok());  // caches it
  for (const auto& [node, base, want, replayed] :
       {std::make_tuple(child.get(), c.node.get(), &*want_child, 1),
        std::make_tuple(c.node.get(), c.node.get(), &*want_parent, 0)}) {
    auto got = service.Evaluate(based(*node, *base));
    ASSERT_TRUE(got.ok()) << got.status();
    EXPECT_FALSE(got->results(0).base_missing());
    EXPECT_EQ(got->results(0).mutations_replayed(), replayed);
    expect_same(got->results(0), want->results(0));
  }
  EXPECT_EQ(service.base_misses(), 1);

  // A base from another init (here another initial learning rate, which the
  // learning-rate rules read) would be another genome cached under a true
  // key: refused, naming the field, and nothing is cached for it.
  v1::EvaluateRequest foreign = based(*child, *c.node);
  foreign.mutable_jobs(0)->mutable_lineage()->set_init_learning_rate(0.5);
  auto refused = service.Evaluate(foreign);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument)
      << refused.status();
  EXPECT_NE(refused.status().message().find("jobs[0].lineage.base_key"),
            std::string::npos)
      << refused.status();
  auto again = service.Evaluate(based(*child, *c.node));
  ASSERT_TRUE(again.ok());
  expect_same(again->results(0), want_child->results(0));

  // A worker without a cache holds nothing.
  EvaluationService uncached(1, 0);
  auto none = uncached.Evaluate(based(*child, *c.node));
  ASSERT_TRUE(none.ok());
  EXPECT_TRUE(none->results(0).base_missing());

  // A wrong stored hash of a based child is still DATA_LOSS.
  child->built = true;
  child->param_hash = want_child->results(0).param_hash() ^ 1;
  auto lie = service.Evaluate(based(*child, *c.node));
  EXPECT_EQ(lie.status().code(), absl::StatusCode::kDataLoss) << lie.status();
  EXPECT_NE(lie.status().message().find("after step 4 of 4"), std::string::npos)
      << lie.status();
  child->built = false;
}

// A lineage of `steps` cheap mutation steps from slot 0's init.
std::shared_ptr<const LineageNode> DeepLineage(int steps) {
  GaConfig ga;
  auto node = LineageNode::Root(InitOf(ga, 9, 0));
  for (int i = 0; i < steps; ++i) {
    MutationStep s;
    s.seed = 1000 + i;
    s.sigma = 0.01;
    s.skip = 1;
    node = LineageNode::Child(node, s);
  }
  return node;
}

TEST(ValidateRequestTest, ReplayWorkIsBoundedWithSharedPrefixesCounted) {
  // 64 jobs that share one 1,000-step history on the wire (130 bytes a
  // step once) still ask a worker without a cache for 64,000 replayed steps
  // of 34,309 parameters: over 2^31, refused before any work.
  auto deep = DeepLineage(1000);
  GaConfig ga;
  v1::EvaluateRequest req = GoodRequest();
  req.clear_jobs();
  ToProto(*deep, TasksFor(ga, 1, 0, 0), 0, req.add_jobs());
  for (int j = 1; j < 64; ++j) {
    ToProto(*deep, TasksFor(ga, 1, 0, 0), j, req.add_jobs(), deep.get(), 0);
  }
  ASSERT_LT(req.ByteSizeLong(), 64u << 10);
  ExpectRejected(req, "request asks to replay 64000 mutation steps");
  // 62 of them fit (62,000 steps).
  req.mutable_jobs()->DeleteSubrange(62, 2);
  auto ok = ValidateRequest(req);
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(ok->replay_steps, 62000);
  EXPECT_LE(ReplayWork(ok->replay_steps, layout::kNav2d),
            kMaxReplayWorkPerRequest);
}

TEST(LineageJobTest, AnAbandonedRebuildStopsWithinAStep) {
  // The client's deadline passes while the worker replays a long lineage:
  // the rebuild polls the call's cancellation before each step and gives its
  // slot back, instead of finishing thousands of steps nobody will read.
  auto deep = DeepLineage(500);
  auto validated = ValidateRequest(LineageRequest(*deep));
  ASSERT_TRUE(validated.ok()) << validated.status();
  EvaluationService service(1, int64_t{64} << 20);
  int polls = 0;
  auto cancelled = [&polls] { return ++polls > 10; };  // gone after 9 steps
  v1::GenomeResult out;
  const absl::Status st = service.EvaluateJob(*validated, 0, &out, cancelled);
  EXPECT_EQ(st.code(), absl::StatusCode::kCancelled) << st;
  EXPECT_NE(st.message().find("abandoned after step 9 of 500"),
            std::string::npos)
      << st;
  EXPECT_EQ(polls, 11);  // one at the slot, one before each of 10 steps
  EXPECT_EQ(service.mutations_replayed(), 0);
  // The slot is free again: an honest job runs on it.
  v1::GenomeResult again;
  EXPECT_TRUE(
      service.EvaluateJob(*ValidateRequest(GoodRequest()), 0, &again).ok());
}

TEST(ValidateRequestTest, BasedLineagesShareNoPrefix) {
  const LineageCase c = MakeLineage(3);
  GaConfig ga;
  v1::EvaluateRequest req = LineageRequest(*c.node);
  req.clear_jobs();
  ToProtoBased(*c.node, *c.node->parent, TasksFor(ga, 1, 0, 0), 1,
               req.add_jobs());
  ToProto(*c.node, TasksFor(ga, 1, 0, 0), 2, req.add_jobs());
  ASSERT_TRUE(ValidateRequest(req).ok());
  // A later job may not take its history from a based one,
  v1::EvaluateRequest shares = req;
  shares.mutable_jobs(1)->mutable_lineage()->set_prefix_job(1);
  shares.mutable_jobs(1)->mutable_lineage()->set_prefix_steps(1);
  ExpectRejected(shares,
                 "jobs[1].lineage.prefix_job = 1 names a lineage "
                 "based on a cached genome");
  // nor have a base and a prefix at once.
  v1::EvaluateRequest both = req;
  ToProto(*c.node, TasksFor(ga, 1, 0, 0), 3, both.add_jobs(), c.node.get(), 1);
  both.mutable_jobs(2)->mutable_lineage()->set_base_key(
      std::string(16, '\x09'));
  ExpectRejected(both,
                 "jobs[2].lineage.base_key (or base_steps) and "
                 "jobs[2].lineage.prefix_job are both set");
}

TEST(EvaluationServiceTest, ConcurrentJobsShareSlotsAndCache) {
  // How the worker runs a call: one EvaluateJob per job from its pool's
  // threads, here four at once on two slots and one lineage cache. Every
  // answer is the serial one.
  const LineageCase c = MakeLineage(3);
  v1::EvaluateRequest req = LineageRequest(*c.node);
  GaConfig ga;
  int pick = 0;
  auto sibling =
      LineageNode::Child(c.node->parent, PlanChild(ga, 4, 2, 9, 1, &pick));
  ToProto(*sibling, TasksFor(ga, 1, 0, 1), 79, req.add_jobs());
  for (int i = 0; i < 2; ++i) *req.add_jobs() = req.jobs(i);
  auto v = ValidateRequest(req);
  ASSERT_TRUE(v.ok()) << v.status();
  EvaluationService serial(1, 0);
  v1::EvaluateResponse want;
  ASSERT_TRUE(serial.EvaluateJobs(*v, &want).ok());
  EvaluationService service(2, int64_t{64} << 20);
  std::vector<v1::GenomeResult> out(4);
  std::vector<std::thread> threads;
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back(
        [&, i] { EXPECT_TRUE(service.EvaluateJob(*v, i, &out[i]).ok()); });
  }
  for (auto& t : threads) t.join();
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(out[i].fitness(), want.results(i).fitness()) << i;
    EXPECT_EQ(out[i].param_hash(), want.results(i).param_hash()) << i;
  }
  EXPECT_NE(out[0].param_hash(), out[1].param_hash());
}

TEST(EvaluationServiceTest, InfoCarriesFingerprint) {
  const v1::WorkerInfo info = LocalWorkerInfo(3);
  EXPECT_EQ(info.threads(), 3);
  EXPECT_NE(info.numerics_hash(), 0u);
  EXPECT_NE(info.isa().find("march="), std::string::npos);
}

}  // namespace
}  // namespace mlin

namespace mlin {
namespace {

// Environments as plug-ins: a request names its environment, and a genome of
// another layout is refused with both sets of sizes; a PointGoal lineage
// rebuilds the PointGoal genome (the request's environment sizes its init).
v1::EvaluateRequest PointGoalRequest(int steps = 100) {
  LifetimeConfig lc;
  lc.env_kind = EnvKind::kPointGoal;
  lc.exploration_steps = steps;
  v1::EvaluateRequest req;
  *req.mutable_lifetime() = ExportLifetime(lc);
  return req;
}

GaConfig PointGoalGa() {
  GaConfig ga;
  ga.init.obs_dim = kPointGoalObsDim;
  ga.init.initial_sigma = 0.5;
  return ga;
}

TEST(EnvironmentRequestTest, GenomeOfAnotherLayoutIsRefusedWithTheSizes) {
  v1::EvaluateRequest req = PointGoalRequest();
  GaConfig nav;
  ToProto(InitialGenome(nav, 1, 0), TasksFor(nav, 1, 0, 0), 1, req.add_jobs());
  auto v = ValidateRequest(req);
  ASSERT_FALSE(v.ok());
  EXPECT_EQ(v.status().code(), absl::StatusCode::kInvalidArgument);
  for (const char* want :
       {"jobs[0].genome.layout_version = 1", "param_count = 34309",
        "point_goal", "observation size 36", "42109 parameters"}) {
    EXPECT_NE(v.status().message().find(want), std::string::npos)
        << want << " in: " << v.status();
  }
  RecordCase("Worker.Evaluate request", "a nav2d genome for point_goal",
             v.status());
  // And the other way round.
  v1::EvaluateRequest nav_req = GoodRequest();
  nav_req.clear_jobs();
  const GaConfig pg = PointGoalGa();
  ToProto(InitialGenome(pg, 1, 0), TasksFor(pg, 1, 0, 0), 1,
          nav_req.add_jobs());
  auto w = ValidateRequest(nav_req);
  ASSERT_FALSE(w.ok());
  EXPECT_NE(w.status().message().find("nav2d"), std::string::npos)
      << w.status();
  EXPECT_NE(w.status().message().find("34309 parameters"), std::string::npos)
      << w.status();
}

TEST(EnvironmentRequestTest, PointGoalLineageEqualsItsFloats) {
  const GaConfig ga = PointGoalGa();
  auto node = LineageNode::Root(InitOf(ga, 4, 1));
  Genome genome = InitialGenome(ga, 4, 1);
  for (int g = 0; g < 2; ++g) {
    int pick = 0;
    node = LineageNode::Child(node, PlanChild(ga, 4, g, 1 + g, 1, &pick));
    std::vector<const Genome*> parents{&genome};
    genome = MakeChild(ga, 4, g, 1 + g, parents);
  }
  EvaluationService service(2, int64_t{64} << 20);
  v1::EvaluateRequest floats = PointGoalRequest();
  ToProto(genome, TasksFor(ga, 1, 0, 0), 5, floats.add_jobs());
  v1::EvaluateRequest lineage = PointGoalRequest();
  ToProto(*node, TasksFor(ga, 1, 0, 0), 5, lineage.add_jobs());
  auto a = service.Evaluate(floats);
  auto b = service.Evaluate(lineage);
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  v1::GenomeResult same = b->results(0);
  same.clear_mutations_replayed();
  EXPECT_EQ(same.SerializeAsString(), a->results(0).SerializeAsString());
  EXPECT_EQ(b->results(0).param_hash(), ParamHash(genome));
  // The same lineage in a navigation request is another genome (the init's
  // observation size differs), not a cache hit of this one.
  v1::EvaluateRequest nav = GoodRequest();
  nav.clear_jobs();
  ToProto(*node, TasksFor(ga, 1, 0, 0), 5, nav.add_jobs());
  auto c = service.Evaluate(nav);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->results(0).mutations_replayed(), 2);
  EXPECT_NE(c->results(0).param_hash(), b->results(0).param_hash());
}

// The tag loop that the worker's call_id peek and PreScanRequest share:
// every field visited in order, a skipped one passed over, the walk false
// on a visitor's stop or on bytes that end mid-field.
TEST(WireHelpersTest, ForEachFieldVisitsEveryFieldInOrder) {
  v1::EvaluateRequest req = GoodRequest();
  req.set_call_id(1234567);
  const std::string bytes = req.SerializeAsString();
  auto walk = [](absl::string_view b, uint64_t* id, std::vector<int>* seen) {
    google::protobuf::io::CodedInputStream in(
        reinterpret_cast<const uint8_t*>(b.data()), static_cast<int>(b.size()));
    return ForEachField(&in, [&](uint32_t tag) {
      seen->push_back(static_cast<int>(tag >> 3));
      if (tag != ((3u << 3) | 0u)) return FieldRead::kSkip;
      return in.ReadVarint64(id) ? FieldRead::kConsumed : FieldRead::kStop;
    });
  };
  uint64_t id = 0;
  std::vector<int> seen;
  ASSERT_TRUE(walk(bytes, &id, &seen));
  EXPECT_EQ(id, 1234567u);
  std::vector<int> want;
  const auto* d = v1::EvaluateRequest::descriptor();
  for (int i = 0; i < d->field_count(); ++i) {
    const auto* f = d->field(i);
    const auto* r = req.GetReflection();
    const int n = f->is_repeated() ? r->FieldSize(req, f) : r->HasField(req, f);
    for (int k = 0; k < n; ++k) want.push_back(f->number());
  }
  std::sort(want.begin(), want.end());  // a serializer writes in field order
  EXPECT_EQ(seen, want);
  // Cut inside the last field: the walk says so.
  seen.clear();
  EXPECT_FALSE(
      walk(absl::string_view(bytes).substr(0, bytes.size() - 1), &id, &seen));
}

TEST(WireHelpersTest, RunStateNames) {
  EXPECT_STREQ(RunStateName(v1::RUN_STATE_STARTING), "starting");
  EXPECT_STREQ(RunStateName(v1::RUN_STATE_RUNNING), "running");
  EXPECT_STREQ(RunStateName(v1::RUN_STATE_FINISHED), "finished");
  EXPECT_STREQ(RunStateName(v1::RUN_STATE_FAILED), "failed");
  EXPECT_STREQ(RunStateName(v1::RUN_STATE_UNSPECIFIED), "unknown");
}

TEST(WireHelpersTest, LineageCacheFlagIsCheckedByName) {
  EXPECT_TRUE(CheckLineageCacheMb(0).ok());
  EXPECT_TRUE(CheckLineageCacheMb(kMaxLineageCacheMb).ok());
  for (int mb : {-1, kMaxLineageCacheMb + 1}) {
    const absl::Status st = CheckLineageCacheMb(mb);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(st.message(), absl::StrCat("--lineage_cache_mb=", mb,
                                         " is out of range [0, 1048576]"));
  }
}

}  // namespace
}  // namespace mlin
