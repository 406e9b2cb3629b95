#include "wire/codec.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/env/env.h"
#include "common/evolution/numerics.h"
#include "common/math/kernels.h"
#include "common/math/rng.h"
#include "glog/logging.h"
#include "google/protobuf/io/coded_stream.h"
#include "google/protobuf/wire_format_lite.h"
#include "wire/experiment_config.h"

#ifndef MLIN_ISA
#define MLIN_ISA "unknown"
#endif
#ifndef MLIN_VERSION
#define MLIN_VERSION "0.0.0"
#endif

namespace mlin {

std::string IsaDescription() {
  return absl::StrCat("kernels ", Kernels().name, ", march=", MLIN_ISA);
}

v1::WorkerInfo LocalWorkerInfo(int threads, int64_t cache_bytes) {
  static const uint64_t hash = NumericsFingerprint();
  v1::WorkerInfo info;
  info.set_version(MLIN_VERSION);
  info.set_threads(threads);
  info.set_isa(IsaDescription());
  info.set_numerics_hash(hash);
  info.set_numerics_version(kNumericsVersion);
  info.set_max_jobs_per_request(kMaxJobsPerRequest);
  info.set_protocol(kProtocolVersion);
  info.set_lineage_cache_bytes(cache_bytes);
  static const std::vector<uint64_t>* env_hashes = [] {
    auto* v = new std::vector<uint64_t>;
    for (const EnvInfo& e : EnvRegistry()) {
      v->push_back(e.kind == EnvKind::kNav2d ? hash : EnvFingerprint(e.kind));
    }
    return v;
  }();
  for (const EnvInfo& e : EnvRegistry()) {
    v1::EnvironmentInfo* p = info.add_environments();
    p->set_name(e.name);
    p->set_fingerprint((*env_hashes)[static_cast<int>(e.kind)]);
    p->set_obs_dim(e.obs_dim);
    p->set_action_dim(e.action_dim);
    p->set_layout_version(GenomeLayout::For(e.obs_dim).version());
    p->set_param_count(GenomeLayout::For(e.obs_dim).genome_size);
#if MLIN_WITH_MUJOCO
    if (e.kind == EnvKind::kSafetyPointGoal) p->set_engine(MujocoVersion());
#endif
  }
  // Not a science draw: an id that tells two processes apart (pid, start
  // time and an address of this process, mixed).
  static const uint64_t instance =
      Mix64(static_cast<uint64_t>(::getpid()) ^
            (static_cast<uint64_t>(
                 std::chrono::steady_clock::now().time_since_epoch().count())
             << 1) ^
            reinterpret_cast<uintptr_t>(&hash));
  info.set_instance(instance);
  return info;
}

std::vector<std::pair<std::string, std::string>> BuildLabels(
    const v1::WorkerInfo& info) {
  return {
      {"version", info.version()},
      {"numerics_version", absl::StrCat(info.numerics_version())},
      {"numerics_fingerprint", absl::StrFormat("%016x", info.numerics_hash())},
      {"kernels", info.isa()}};
}

const char* RunStateName(v1::RunState s) {
  static constexpr std::pair<v1::RunState, const char*> kNames[] = {
      {v1::RUN_STATE_STARTING, "starting"},
      {v1::RUN_STATE_RUNNING, "running"},
      {v1::RUN_STATE_FINISHED, "finished"},
      {v1::RUN_STATE_FAILED, "failed"},
      {v1::RUN_STATE_CANCELLED, "cancelled"},
      {v1::RUN_STATE_PAUSED, "paused"}};
  for (const auto& [state, name] : kNames) {
    if (state == s) return name;
  }
  return "unknown";
}

absl::Status CheckLineageCacheMb(int mb) {
  if (mb < 0 || mb > kMaxLineageCacheMb) {
    return absl::InvalidArgumentError(absl::StrCat("--lineage_cache_mb=", mb,
                                                   " is out of range [0, ",
                                                   kMaxLineageCacheMb, "]"));
  }
  return absl::OkStatus();
}

bool ForEachField(google::protobuf::io::CodedInputStream* in,
                  absl::FunctionRef<FieldRead(uint32_t tag)> visit) {
  using google::protobuf::internal::WireFormatLite;
  for (uint32_t tag = in->ReadTag(); tag != 0; tag = in->ReadTag()) {
    switch (visit(tag)) {
      case FieldRead::kSkip:
        if (!WireFormatLite::SkipField(in, tag)) return false;
        break;
      case FieldRead::kConsumed:
        break;
      case FieldRead::kStop:
        return false;
    }
  }
  return true;
}

namespace {

std::string DescribeLayout(const GenomeLayout& l) {
  return absl::StrCat("layout version ", l.version(), ": observation size ",
                      l.obs_dim, ", ", kActionDim, " actions, ", l.genome_size,
                      " parameters");
}

absl::StatusOr<Genome> DecodeGenome(const v1::GenomeData& g,
                                    const std::string& f,
                                    const LifetimeConfig& lifetime) {
  const GenomeLayout want = lifetime.genome_layout();
  const char* env = lifetime.env_info().name;
  if (g.layout_version() != 1 && g.layout_version() != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".layout_version = ", g.layout_version(),
                     "; this worker supports 1 and 2 (", env, " needs ",
                     DescribeLayout(want), ")"));
  }
  if (g.param_count() != static_cast<uint32_t>(want.genome_size) ||
      g.layout_version() != want.version()) {
    auto got = LayoutForParamCount(g.param_count());
    return absl::InvalidArgumentError(absl::StrCat(
        f, ".layout_version = ", g.layout_version(), " and ", f,
        ".param_count = ", g.param_count(),
        got.ok() ? absl::StrCat(" (observation size ", got->obs_dim, ")")
                 : std::string(" (no layout)"),
        " do not match lifetime.env, ", env, ", whose genomes have ",
        DescribeLayout(want)));
  }
  Genome genome;
  absl::Status st = UnpackFloats(g.params(), g.param_count(), &genome.params);
  if (!st.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".params: ", st.message()));
  }
  for (int k = 0; k < want.genome_size; ++k) {
    if (!std::isfinite(genome.params[k])) {
      return absl::InvalidArgumentError(
          absl::StrCat(f, ".params[", k, "] = ", genome.params[k],
                       "; every parameter must be finite"));
    }
  }
  if (!std::isfinite(g.learning_rate()) || g.learning_rate() < 0 ||
      g.learning_rate() > kMaxLearningRate) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".learning_rate = ", g.learning_rate(),
                     " is out of range [0, ", kMaxLearningRate, "]"));
  }
  genome.learning_rate = g.learning_rate();
  return genome;
}

}  // namespace

namespace {

// A lineage that starts as an earlier job's (Lineage.prefix_job): its init
// and first `*prefix` steps copied from that job's.
absl::Status DecodePrefix(const v1::Lineage& l, const std::string& f,
                          absl::Span<const ValidatedRequest::Job> earlier,
                          FlatLineage* out, int* prefix) {
  const int i = l.prefix_job() - 1;
  if (i < 0 || i >= static_cast<int>(earlier.size()) ||
      !earlier[i].has_lineage) {
    return absl::InvalidArgumentError(absl::StrCat(
        f, ".prefix_job = ", l.prefix_job(), " names no earlier lineage job (",
        earlier.size(), " before this one)"));
  }
  const FlatLineage& base = earlier[i].lineage;
  if (base.has_base) {
    return absl::InvalidArgumentError(absl::StrCat(
        f, ".prefix_job = ", l.prefix_job(),
        " names a lineage based on a cached genome (its base_key is set); "
        "only whole lineages can be shared"));
  }
  if (!l.base_key().empty() || l.base_steps() != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".base_key (or base_steps) and ", f,
                     ".prefix_job are both set; a lineage has one start"));
  }
  if (l.prefix_steps() < 0 ||
      l.prefix_steps() > static_cast<int>(base.steps.size())) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".prefix_steps = ", l.prefix_steps(),
                     " is out of range [0, ", base.steps.size(), "]"));
  }
  *prefix = l.prefix_steps();
  out->init = base.init;
  out->steps.assign(base.steps.begin(), base.steps.begin() + *prefix);
  return absl::OkStatus();
}

// A lineage that starts at its own init, or at a genome the worker holds
// (Lineage.base_key).
absl::Status DecodeOwnStart(const v1::Lineage& l, const std::string& f,
                            const GenomeLayout& layout, FlatLineage* out) {
  if (l.prefix_steps() != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".prefix_steps is set without prefix_job"));
  }
  out->init.seed = l.init_seed();
  auto init_kind = PolicyInitFromProto(l.init_kind(), f + ".init_kind");
  if (!init_kind.ok()) return init_kind.status();
  out->init.config.policy_init = *init_kind;
  out->init.config.initial_sigma = l.init_sigma();
  out->init.config.initial_learning_rate = l.init_learning_rate();
  out->init.config.obs_dim = layout.obs_dim;  // the request's environment
  if (absl::Status st = CheckInit(out->init, f); !st.ok()) return st;
  if (l.base_key().empty()) {
    if (l.base_steps() != 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(f, ".base_steps is set without base_key"));
    }
    return absl::OkStatus();
  }
  if (!LineageKey::FromBytes(l.base_key(), &out->base_key)) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".base_key has ", l.base_key().size(),
                     " bytes; a lineage key has 16"));
  }
  if (l.base_steps() < 0 || l.base_steps() > kMaxLineageSteps) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".base_steps = ", l.base_steps(),
                     " is out of range [0, ", kMaxLineageSteps, "]"));
  }
  out->has_base = true;
  out->base_steps = l.base_steps();
  return absl::OkStatus();
}

// The lineage's own step columns, after its `prefix` steps.
absl::Status DecodeSteps(const v1::Lineage& l, const std::string& f, int prefix,
                         FlatLineage* out) {
  const int n = l.step_seed_size();
  // The steps before its own columns: its prefix's (copied into `steps`)
  // or its base's (held by the worker).
  const int before = out->has_base ? out->base_steps : prefix;
  if (n > kMaxLineageSteps - before) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".step_seed has ", n, " entries",
                     out->has_base ? " after the base"
                     : prefix      ? " after the prefix"
                                   : "",
                     "; allowed at most ", kMaxLineageSteps,
                     " steps (evolution.generations' bound)"));
  }
  struct Column {
    const char* name;
    int size;
  };
  for (const Column& c : {Column{"step_sigma", l.step_sigma_size()},
                          Column{"step_skip", l.step_skip_size()},
                          Column{"step_lr_rule", l.step_lr_rule_size()},
                          Column{"step_lr_sd", l.step_lr_sd_size()}}) {
    if (c.size != n) {
      return absl::InvalidArgumentError(
          absl::StrCat(f, ".", c.name, " has ", c.size,
                       " entries; step_seed has ", n, " (one per step)"));
    }
  }
  out->steps.resize(prefix + n);
  for (int k = 0; k < n; ++k) {
    MutationStep& s = out->steps[prefix + k];
    s.seed = l.step_seed(k);
    s.sigma = l.step_sigma(k);
    s.skip = l.step_skip(k);
    s.lr_sd = l.step_lr_sd(k);
    const int rule = l.step_lr_rule(k);
    if (rule >= v1::LEARNING_RATE_RULE_UNSPECIFIED &&
        rule <= v1::LEARNING_RATE_RULE_PAPER_TEXT && StepInRange(s)) {
      // The common case, without building a field name per step.
      s.lr_rule = *LearningRateRuleFromProto(rule, "");
      continue;
    }
    const std::string at = absl::StrCat("[", k, "]");
    auto r =
        LearningRateRuleFromProto(rule, absl::StrCat(f, ".step_lr_rule", at));
    if (!r.ok()) return r.status();
    s.lr_rule = *r;
    if (absl::Status st = CheckStep(s, absl::StrCat(f, ".step", at));
        !st.ok()) {
      return st;
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status DecodeLineage(const v1::Lineage& l, const std::string& f,
                           absl::Span<const ValidatedRequest::Job> earlier,
                           FlatLineage* out, const GenomeLayout& layout) {
  *out = FlatLineage{};
  int prefix = 0;
  absl::Status st = l.prefix_job() != 0
                        ? DecodePrefix(l, f, earlier, out, &prefix)
                        : DecodeOwnStart(l, f, layout, out);
  if (!st.ok()) return st;
  if (st = DecodeSteps(l, f, prefix, out); !st.ok()) return st;
  if (l.has_parent_hash() && out->steps.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".parent_hash is set on a lineage without steps"));
  }
  out->parent_hash_known = l.has_parent_hash();
  out->parent_hash = l.parent_hash();
  out->hash_known = l.has_hash();
  out->hash = l.hash();
  return absl::OkStatus();
}

absl::Status ValidateJob(const v1::GenomeJob& job, int index,
                         absl::Span<const ValidatedRequest::Job> earlier,
                         ValidatedRequest::Job* out,
                         const LifetimeConfig& lifetime) {
  const std::string f = absl::StrCat("jobs[", index, "]");
  ValidatedRequest::Job& v = *out;
  v.id = job.id();
  if (job.has_lineage()) {
    v.has_lineage = true;
    absl::Status st = DecodeLineage(job.lineage(), f + ".lineage", earlier,
                                    &v.lineage, lifetime.genome_layout());
    if (!st.ok()) return st;
  } else {
    auto genome = DecodeGenome(job.genome(), f + ".genome", lifetime);
    if (!genome.ok()) return genome.status();
    v.genome = std::make_shared<const Genome>(*std::move(genome));
  }
  if (job.tasks_size() < 1 || job.tasks_size() > kMaxTasksPerJob) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, ".tasks has ", job.tasks_size(),
                     " entries; allowed [1, ", kMaxTasksPerJob, "]"));
  }
  for (int k = 0; k < job.tasks_size(); ++k) {
    const v1::TaskSpec& t = job.tasks(k);
    if (t.goal_index() < 0 || t.goal_index() > 1000000) {
      return absl::InvalidArgumentError(
          absl::StrCat(f, ".tasks[", k, "].goal_index = ", t.goal_index(),
                       " is out of range [0, 1000000]"));
    }
    v.tasks.push_back({t.goal_index(), t.seed()});
  }
  return absl::OkStatus();
}

int64_t ReplayWork(int64_t steps, const GenomeLayout& layout) {
  return steps * layout.genome_size;
}

absl::StatusOr<ValidatedRequest> ValidateRequest(
    const v1::EvaluateRequest& req) {
  ValidatedRequest out;
  auto lifetime = ResolveLifetime(req.lifetime());
  if (!lifetime.ok()) return lifetime.status();
  out.lifetime = *std::move(lifetime);
  req.lifetime().SerializeToString(&out.lifetime_key);

  if (req.jobs_size() < 1 || req.jobs_size() > kMaxJobsPerRequest) {
    return absl::InvalidArgumentError(absl::StrCat("jobs has ", req.jobs_size(),
                                                   " entries; allowed [1, ",
                                                   kMaxJobsPerRequest, "]"));
  }
  int64_t steps = 0;
  int64_t replay = 0;
  for (int j = 0; j < req.jobs_size(); ++j) {
    ValidatedRequest::Job v;
    if (absl::Status st =
            ValidateJob(req.jobs(j), j, out.jobs, &v, out.lifetime);
        !st.ok()) {
      return st;
    }
    steps +=
        static_cast<int64_t>(v.tasks.size()) * out.lifetime.exploration_steps;
    if (v.has_lineage) replay += static_cast<int64_t>(v.lineage.steps.size());
    out.jobs.push_back(std::move(v));
  }
  const GenomeLayout layout = out.lifetime.genome_layout();
  if (ReplayWork(replay, layout) > kMaxReplayWorkPerRequest) {
    return absl::InvalidArgumentError(absl::StrCat(
        "request asks to replay ", replay,
        " mutation steps (jobs[*].lineage steps beyond each base, a shared "
        "prefix counted for each job that shares it) of ",
        layout.genome_size, " parameters; at most ", kMaxReplayWorkPerRequest,
        " steps x parameters (", kMaxReplayWorkPerRequest / layout.genome_size,
        " steps) per request: split it"));
  }
  out.replay_steps = replay;
  if (steps > kMaxStepsPerRequest) {
    return absl::InvalidArgumentError(
        absl::StrCat("request asks for ", steps,
                     " exploration steps (jobs x tasks x "
                     "lifetime.exploration_steps); at most ",
                     kMaxStepsPerRequest, " per request: split it"));
  }
  return out;
}

namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::internal::WireFormatLite;

// Unknown fields a message may carry before the scan refuses it: each would
// become an UnknownFieldSet entry (~25x its wire size in memory).
constexpr int kMaxUnknownFields = 16;

// The most entries a repeated field may have (the validation's own limits).
int RepeatedLimit(const FieldDescriptor* f) {
  const std::string& n = f->full_name();
  if (n == "mlin.v1.EvaluateRequest.jobs") return kMaxJobsPerRequest;
  if (n == "mlin.v1.GenomeJob.tasks") return kMaxTasksPerJob;
  if (f->containing_type() == v1::Lineage::descriptor()) {
    return kMaxLineageSteps;  // the step columns (packed: one entry each)
  }
  return 64;  // hazards, goals (ResolveEnv: at most 64 each)
}

// The field of `d` that `tag` names, or null: a known number with a foreign
// wire type is, to the parser, an unknown field (kept as such, and written
// back so), and counts so.
const FieldDescriptor* KnownField(const Descriptor* d, uint32_t tag) {
  const FieldDescriptor* f =
      d->FindFieldByNumber(WireFormatLite::GetTagFieldNumber(tag));
  if (!f) return nullptr;
  const auto wire = WireFormatLite::GetTagWireType(tag);
  const bool packed = f->is_repeated() && f->is_packable() &&
                      wire == WireFormatLite::WIRETYPE_LENGTH_DELIMITED;
  if (!packed &&
      wire != WireFormatLite::WireTypeForFieldType(
                  static_cast<WireFormatLite::FieldType>(f->type()))) {
    return nullptr;
  }
  return f;
}

// The `count`th occurrence of known field `f`: a repeated field within its
// limit, a singular message or bytes field once.
absl::Status CheckOccurrence(const FieldDescriptor* f, int count,
                             const std::string& path) {
  const bool stored_whole = f->type() == FieldDescriptor::TYPE_MESSAGE ||
                            f->type() == FieldDescriptor::TYPE_BYTES ||
                            f->type() == FieldDescriptor::TYPE_STRING;
  if (f->is_repeated()) {
    const int limit = RepeatedLimit(f);
    if (count > limit) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, f->name(), " has more than ", limit,
                       " entries; allowed at most ", limit));
    }
  } else if (stored_whole && count > 1) {
    // A serializer writes a singular field once; the parser would merge
    // the copies, so per-copy counts could be evaded.
    return absl::InvalidArgumentError(
        absl::StrCat(path, f->name(), " appears more than once"));
  }
  return absl::OkStatus();
}

// GenomeData.params at most the largest genome of any environment (the
// validation then checks the request's own).
absl::Status CheckParamsLength(uint32_t length, const std::string& path) {
  static const uint32_t want = [] {
    int largest = 0;
    for (const EnvInfo& e : EnvRegistry()) {
      largest = std::max(largest, GenomeLayout::For(e.obs_dim).genome_size);
    }
    return 4u * static_cast<uint32_t>(largest);
  }();
  if (length <= want) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      path, "params has ", length, " bytes; at most ", want, " (", want / 4,
      " float32 values, the largest "
      "layout)"));
}

// Walks one serialized message of type `d` by its descriptor: every field is
// looked up; repeated fields are counted against their limits, singular
// message and bytes fields may appear once, unknown fields at most
// kMaxUnknownFields times, and every sub-message is walked the same way.
// `path` names the message for errors ("jobs[3].genome."). Bytes that are
// not wire format end the walk without an error (the parse refuses them).
absl::Status Scan(absl::string_view bytes, const Descriptor* d,
                  const std::string& path, int depth) {
  if (depth > 8) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": messages nested too deep"));
  }
  google::protobuf::io::CodedInputStream in(
      reinterpret_cast<const uint8_t*>(bytes.data()),
      static_cast<int>(bytes.size()));
  std::vector<std::pair<int, int>> counts;  // field number -> occurrences
  int unknown = 0;
  absl::Status error;
  ForEachField(&in, [&](uint32_t tag) {
    const FieldDescriptor* f = KnownField(d, tag);
    if (!f) {
      if (++unknown <= kMaxUnknownFields) return FieldRead::kSkip;
      error = absl::InvalidArgumentError(absl::StrCat(
          path.empty() ? "the request" : path.substr(0, path.size() - 1),
          " has more than ", kMaxUnknownFields, " unknown fields"));
      return FieldRead::kStop;
    }
    const int number = f->number();
    auto it = std::find_if(counts.begin(), counts.end(),
                           [&](const auto& c) { return c.first == number; });
    if (it == counts.end()) it = counts.insert(counts.end(), {number, 0});
    const int count = ++it->second;
    error = CheckOccurrence(f, count, path);
    if (!error.ok()) return FieldRead::kStop;
    if (WireFormatLite::GetTagWireType(tag) !=
        WireFormatLite::WIRETYPE_LENGTH_DELIMITED) {
      return FieldRead::kSkip;
    }
    uint32_t length = 0;
    if (!in.ReadVarint32(&length)) return FieldRead::kStop;
    const void* data = nullptr;
    int size = 0;
    if (!in.GetDirectBufferPointer(&data, &size) ||
        static_cast<uint32_t>(size) < length) {
      return FieldRead::kStop;  // truncated: the parse refuses it
    }
    const absl::string_view sub(static_cast<const char*>(data), length);
    if (f->full_name() == "mlin.v1.GenomeData.params") {
      error = CheckParamsLength(length, path);
      if (!error.ok()) return FieldRead::kStop;
    }
    if (f->type() == FieldDescriptor::TYPE_MESSAGE) {
      const std::string sub_path =
          f->is_repeated() ? absl::StrCat(path, f->name(), "[", count - 1, "].")
                           : absl::StrCat(path, f->name(), ".");
      error = Scan(sub, f->message_type(), sub_path, depth + 1);
      if (!error.ok()) return FieldRead::kStop;
    }
    return in.Skip(static_cast<int>(length)) ? FieldRead::kConsumed
                                             : FieldRead::kStop;
  });
  return error;
}

}  // namespace

absl::Status PreScanRequest(absl::string_view bytes) {
  return Scan(bytes, v1::EvaluateRequest::descriptor(), "", 0);
}

GenomeResult FromProto(const v1::GenomeResult& r) {
  GenomeResult out;
  out.fitness = r.fitness();
  out.learning_rate = r.learning_rate();
  out.param_hash = r.param_hash();
  out.tasks.resize(r.tasks_size());
  for (int k = 0; k < r.tasks_size(); ++k) {
    const v1::TaskResult& p = r.tasks(k);
    TaskResult& q = out.tasks[k];
    q.fitness = p.fitness();
    q.eval_return = p.eval_return();
    q.violations = p.violations();
    q.eval_violations = p.eval_violations();
    q.episodes = p.episodes();
    q.reached = p.reached();
    q.goals_reached = p.goals_reached();
    q.final_distance = p.final_distance();
  }
  return out;
}

void ToProto(const GenomeResult& r, uint64_t id, v1::GenomeResult* out) {
  ToProto(r, id, r.learning_rate, r.param_hash, 0, out);
}

void ToProto(const GenomeResult& r, uint64_t id, double learning_rate,
             uint64_t param_hash, int replayed, v1::GenomeResult* out) {
  out->set_learning_rate(learning_rate);
  out->set_param_hash(param_hash);
  out->set_mutations_replayed(replayed);
  out->set_id(id);
  out->set_fitness(r.fitness);
  for (const TaskResult& t : r.tasks) {
    v1::TaskResult* p = out->add_tasks();
    p->set_fitness(t.fitness);
    p->set_eval_return(t.eval_return);
    p->set_violations(t.violations);
    p->set_eval_violations(t.eval_violations);
    p->set_episodes(t.episodes);
    p->set_reached(t.reached);
    p->set_goals_reached(t.goals_reached);
    p->set_final_distance(t.final_distance);
  }
}

void ToProto(const Genome& genome, absl::Span<const TaskSpec> tasks,
             uint64_t id, v1::GenomeJob* out) {
  out->set_id(id);
  v1::GenomeData* g = out->mutable_genome();
  const absl::StatusOr<GenomeLayout> l =
      LayoutForParamCount(static_cast<int64_t>(genome.params.size()));
  CHECK(l.ok()) << l.status();
  g->set_layout_version(l->version());
  g->set_param_count(static_cast<uint32_t>(genome.params.size()));
  g->set_params(PackFloats(genome.params));
  g->set_learning_rate(genome.learning_rate);
  for (const TaskSpec& t : tasks) {
    v1::TaskSpec* p = out->add_tasks();
    p->set_goal_index(t.goal_index);
    p->set_seed(t.seed);
  }
}

namespace {

// The lineage's steps after its first `from` into the packed columns,
// straight from the tree, newest step last (the coordinator's per-genome
// cost: no flat copy in between), then its stored hashes and the tasks.
void WriteSteps(const LineageNode& lineage, int from, bool based,
                absl::Span<const TaskSpec> tasks, v1::GenomeJob* out) {
  v1::Lineage* l = out->mutable_lineage();
  const int n = lineage.depth - from;
  l->mutable_step_seed()->Resize(n, 0);
  l->mutable_step_sigma()->Resize(n, 0);
  l->mutable_step_skip()->Resize(n, 0);
  l->mutable_step_lr_rule()->Resize(n, 0);
  l->mutable_step_lr_sd()->Resize(n, 0);
  uint64_t* seed = l->mutable_step_seed()->mutable_data();
  double* sigma = l->mutable_step_sigma()->mutable_data();
  uint32_t* skip = l->mutable_step_skip()->mutable_data();
  int* rule = l->mutable_step_lr_rule()->mutable_data();
  double* lr_sd = l->mutable_step_lr_sd()->mutable_data();
  const LineageNode* node = &lineage;
  for (int d = n - 1; d >= 0; --d) {
    const MutationStep& s = node->step;
    seed[d] = s.seed;
    sigma[d] = s.sigma;
    skip[d] = s.skip;
    rule[d] = ToProto(s.lr_rule);
    lr_sd[d] = s.lr_sd;
    node = node->parent.get();
  }
  if (lineage.built) l->set_hash(lineage.param_hash);
  // The parent's hash is checked where the rebuild makes the parent: never
  // inside a base, nor the base itself (a cached genome).
  if ((n > 1 || !based) && lineage.parent && lineage.parent->built) {
    l->set_parent_hash(lineage.parent->param_hash);
  }
  for (const TaskSpec& t : tasks) {
    v1::TaskSpec* p = out->add_tasks();
    p->set_goal_index(t.goal_index);
    p->set_seed(t.seed);
  }
}

void WriteInit(const LineageInit& init, v1::Lineage* l) {
  l->set_init_seed(init.seed);
  l->set_init_kind(ToProto(init.config.policy_init));
  l->set_init_sigma(init.config.initial_sigma);
  l->set_init_learning_rate(init.config.initial_learning_rate);
}

}  // namespace

void ToProto(const LineageNode& lineage, absl::Span<const TaskSpec> tasks,
             uint64_t id, v1::GenomeJob* out, const LineageNode* prefix,
             int prefix_job) {
  out->set_id(id);
  v1::Lineage* l = out->mutable_lineage();
  int shared = 0;
  if (prefix && prefix_job >= 0) {
    shared = prefix->depth;
    l->set_prefix_job(prefix_job + 1);
    l->set_prefix_steps(shared);
  } else {
    WriteInit(lineage.init, l);
  }
  WriteSteps(lineage, shared, /*based=*/false, tasks, out);
}

void ToProtoBased(const LineageNode& lineage, const LineageNode& base,
                  absl::Span<const TaskSpec> tasks, uint64_t id,
                  v1::GenomeJob* out) {
  DCHECK_LE(base.depth, lineage.depth);
  out->set_id(id);
  v1::Lineage* l = out->mutable_lineage();
  WriteInit(lineage.init, l);
  l->set_base_key(base.key.Bytes());
  l->set_base_steps(base.depth);
  WriteSteps(lineage, base.depth, /*based=*/true, tasks, out);
}

}  // namespace mlin
