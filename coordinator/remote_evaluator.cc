#include "coordinator/remote_evaluator.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <sys/socket.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "absl/container/inlined_vector.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "common/evolution/lineage.h"
#include "coordinator/call_sizing.h"
#include "glog/logging.h"
#include "grpcpp/support/proto_buffer_reader.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"
#include "wire/experiment_config.h"

namespace mlin {

std::vector<std::string> ResolveTargets(const std::vector<std::string>& targets,
                                        std::vector<std::string>* unresolved) {
  std::vector<std::string> out;
  for (const std::string& t : targets) {
    const size_t colon = t.rfind(':');
    if (!CheckHostPort(t, "--workers", 1).ok()) {
      LOG(ERROR) << "worker target '" << t << "' is not host:port";
      if (unresolved) unresolved->push_back(t);
      continue;
    }
    std::string host = t.substr(0, colon);
    const std::string port = t.substr(colon + 1);
    if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
      out.push_back(t);  // an IPv6 literal
      continue;
    }
    bool resolved = false;
    for (int family : {AF_INET, AF_INET6}) {
      addrinfo hints{};
      hints.ai_family = family;
      hints.ai_socktype = SOCK_STREAM;
      addrinfo* res = nullptr;
      if (getaddrinfo(host.c_str(), port.c_str(), &hints, &res) != 0) continue;
      std::vector<std::string> found;
      for (addrinfo* p = res; p; p = p->ai_next) {
        char buf[INET6_ADDRSTRLEN] = {};
        if (family == AF_INET) {
          inet_ntop(AF_INET,
                    &reinterpret_cast<sockaddr_in*>(p->ai_addr)->sin_addr, buf,
                    sizeof buf);
          found.push_back(absl::StrCat(buf, ":", port));
        } else {
          inet_ntop(AF_INET6,
                    &reinterpret_cast<sockaddr_in6*>(p->ai_addr)->sin6_addr,
                    buf, sizeof buf);
          found.push_back(absl::StrCat("[", buf, "]:", port));
        }
      }
      freeaddrinfo(res);
      if (!found.empty()) {
        resolved = true;
        for (auto& a : found) {
          if (std::find(out.begin(), out.end(), a) == out.end())
            out.push_back(a);
        }
        break;  // IPv4 found: do not add the same host's IPv6 twice
      }
    }
    if (!resolved && unresolved) unresolved->push_back(t);
  }
  return out;
}

// What a completion-queue tag points at: a unary call, or one operation of
// a stream.
struct RemoteEvaluator::Tag {
  enum Type { kCall, kStreamOp } type;
};

struct RemoteEvaluator::Call : RemoteEvaluator::Tag {
  Call() : Tag{kCall} {}
  enum Kind { kEvaluate, kProbe } kind;
  std::chrono::steady_clock::time_point started =
      std::chrono::steady_clock::now();
  Worker* worker = nullptr;
  std::vector<int> jobs;  // the genomes it carries, in request order
  // Per job, the genome the worker was asked to start from (Lineage.base_key),
  // or null where the lineage went whole; empty when none was based.
  std::vector<const LineageNode*> bases;
  uint64_t epoch = 0;
  grpc::ClientContext ctx;
  grpc::Status status;
  // From spare_responses_ and back: parsing into a cleared response reuses
  // its results' memory.
  std::unique_ptr<v1::EvaluateResponse> response;
  v1::WorkerInfo info;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::EvaluateResponse>>
      eval_rpc;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::WorkerInfo>> info_rpc;
  // A batch on a stream: its id there, and the coordinator's own deadline
  // for its answer.
  uint64_t call_id = 0;
  Clock::time_point deadline{};
  // Its worker held no other call when it was sent: its latency is its own
  // rounds' (a sample of the worker's job_seconds), at the worker's
  // capacity then.
  bool sent_idle = false;
  int capacity = 1;
  // Sent before the worker or the fleet was timed: its genomes count as
  // held (free_at did not move for them).
  bool untimed = false;
};

struct RemoteEvaluator::StreamOp : RemoteEvaluator::Tag {
  enum Op { kStart, kRead, kWrite, kFinish };
  StreamOp(Stream* s, Op o) : Tag{kStreamOp}, stream(s), op(o) {}
  Stream* stream;
  Op op;
};

// One worker's EvaluateStream. Operations in flight: the start, one read
// (always, once started, until it fails), at most one write, and the finish
// (after the read fails). Deleted when broken and no operation is left.
struct RemoteEvaluator::Stream {
  explicit Stream(Worker* w) : worker(w) {}
  Worker* worker;
  grpc::ClientContext ctx;
  std::unique_ptr<grpc::GenericClientAsyncReaderWriter> rw;
  StreamOp start_op{this, StreamOp::kStart}, read_op{this, StreamOp::kRead},
      write_op{this, StreamOp::kWrite}, finish_op{this, StreamOp::kFinish};
  int ops = 0;  // operations in the completion queue
  bool started = false;
  bool writing = false;
  bool broken = false;     // detached: no more calls go on it
  bool cancelled = false;  // TryCancel called
  bool finish_wanted = false, finish_issued = false;
  bool finished = false;  // Finish completed
  std::deque<grpc::ByteBuffer> to_write;
  grpc::ByteBuffer writing_buf;  // the write in flight
  grpc::ByteBuffer read_buf;
  grpc::Status status;  // Finish's
  // Sent or queued, not answered (owned).
  absl::flat_hash_map<uint64_t, Call*> calls;
};

// What one EvaluateAll knows about each job. An "answer" is a checked result
// from one worker (nullptr: the coordinator itself).
struct RemoteEvaluator::Generation {
  struct Job {
    int need = 1;  // agreeing answers from distinct workers
    // Inline: one answer and two workers are the common case, and a
    // generation's ten thousand jobs then cost no allocation each for them.
    absl::InlinedVector<std::pair<Worker*, GenomeResult>, 1> answers;
    absl::InlinedVector<Worker*, 2> busy_on;  // workers computing it now
    int queued = 0;                           // its entries in `pending`
    int attempts = 0;                         // failed calls
    bool settled = false;
    bool verification_counted = false;
    // Its first dispatch waits in a worker's preferred list (the worker that
    // holds its parent) rather than in `pending`.
    bool preferred_ticket = false;
    // What that worker holds (the parent, or for an elite the genome
    // itself), and the worker's process then: a call to it sends only the
    // steps after `base`. `whole`: the worker answered base_missing, so
    // every later call sends the whole lineage.
    const LineageNode* base = nullptr;
    const Worker* base_on = nullptr;
    uint64_t base_instance = 0;
    int64_t base_at = 0;  // base_on's answers when it answered `base`
    bool whole = false;
    // Its lineage's steps (0: parameters): at most what a call of it asks a
    // worker to replay (kMaxReplayWorkPerRequest).
    int depth = 0;
    // The coordinator also computes it, after the workers agree (one
    // replicated job per generation, and every NaN).
    bool audit = false;
  };
  std::vector<Job> jobs;
  std::deque<int> pending;  // one entry per dispatch a job still wants
  // First dispatches routed to the worker that holds the job's parent
  // (stale entries are skipped: see Job::preferred_ticket).
  std::unordered_map<Worker*, std::deque<int>> preferred;
  // The workers with a preferred list, in the fleet's order: each dispatch
  // offers them calls first, so a job reaches the worker that holds its
  // parent (and goes as one step) rather than being taken by an idle one.
  std::vector<Worker*> owners;
  int done = 0;  // settled jobs
  std::vector<GenomeResult>* results = nullptr;

  // Whether `w` (or the same worker process at another address: one
  // instance id) answered or is computing job `j`: two answers must come
  // from two processes.
  static bool Same(const Worker* a, const Worker* b);
  bool Knows(const Job& j, const Worker* w) const {
    for (const auto& a : j.answers)
      if (a.first && Same(a.first, w)) return true;
    for (const Worker* b : j.busy_on)
      if (Same(b, w)) return true;
    return false;
  }
};

bool RemoteEvaluator::Generation::Same(const Worker* a, const Worker* b) {
  return a == b || (a->instance != 0 && a->instance == b->instance);
}

namespace {

std::string Describe(const GenomeResult& r) {
  return absl::StrFormat("fitness %.17g, param_hash %016x, learning_rate %.17g",
                         r.fitness, r.param_hash, r.learning_rate);
}

}  // namespace

const char* RemoteEvaluator::StateName(State s) {
  switch (s) {
    case State::kNew:
      return "new";
    case State::kProbing:
      return "probing";
    case State::kUp:
      return "up";
    case State::kDown:
      return "down";
    case State::kRefused:
      return "refused";
    case State::kQuarantined:
      return "quarantined";
  }
  return "?";
}

RemoteEvaluator::RemoteEvaluator(Options options)
    : options_(std::move(options)), here_cache_(int64_t{32} << 20) {
  lifetime_proto_ = ExportLifetime(options_.lifetime);
  result_limits_ = MakeResultLimits(options_.lifetime);
  // The lifetime is validated once, as a worker will (a job is validated
  // when a worker refuses it: ValidateOwnRequest).
  if (auto v = ResolveLifetime(lifetime_proto_); !v.ok()) {
    lifetime_status_ = absl::InvalidArgumentError(
        absl::StrCat("the coordinator's own lifetime settings are invalid: ",
                     v.status().message()));
  }
  // ~10 ms per 1,000 steps of one task on one core (with a PPO update),
  // generously: the deadline is a multiple of this.
  expected_seconds_per_task_ = 1e-5 * options_.lifetime.exploration_steps;
  MaybeResolve(Clock::now());
}

RemoteEvaluator::~RemoteEvaluator() {
  for (Call* c : outstanding_) c->ctx.TryCancel();
  // Streams end through their own operations (the read fails, then the
  // finish), which need the queue open: drain them first, bounded.
  const std::vector<Stream*> open(streams_.begin(), streams_.end());
  for (Stream* s : open) {
    (void)BreakStream(s, grpc::Status(grpc::StatusCode::CANCELLED, "shutdown"),
                      nullptr, nullptr, nullptr);
  }
  // A unary call is deleted; a stream operation is handled while the queue
  // is open, only counted once it is shut down.
  auto drop = [this](void* tag, bool ok, bool open) {
    Tag* t = static_cast<Tag*>(tag);
    if (t->type == Tag::kCall) {
      Call* c = static_cast<Call*>(t);
      outstanding_.erase(c);
      delete c;
    } else if (open) {
      (void)HandleStreamOp(static_cast<StreamOp*>(t), ok, nullptr, nullptr,
                           nullptr);
    } else {
      --static_cast<StreamOp*>(t)->stream->ops;
    }
  };
  const auto until = std::chrono::system_clock::now() + std::chrono::seconds(5);
  void* tag = nullptr;
  bool ok = false;
  while (!streams_.empty() &&
         cq_.AsyncNext(&tag, &ok, until) == grpc::CompletionQueue::GOT_EVENT) {
    drop(tag, ok, true);
  }
  cq_.Shutdown();
  while (cq_.Next(&tag, &ok)) drop(tag, ok, false);
  for (Stream* s : streams_) {
    for (auto& [id, c] : s->calls) delete c;
    delete s;
  }
}

void RemoteEvaluator::MaybeResolve(Clock::time_point now) {
  if (last_resolve_ != Clock::time_point{} &&
      now - last_resolve_ <
          std::chrono::duration<double>(options_.resolve_interval_s)) {
    return;
  }
  last_resolve_ = now;
  const std::vector<std::string> addresses = ResolveTargets(options_.targets);
  absl::MutexLock lock(&mu_);
  for (const std::string& a : addresses) {
    const bool known =
        std::any_of(workers_.begin(), workers_.end(),
                    [&](const auto& w) { return w->address == a; });
    if (known) continue;
    auto w = std::make_unique<Worker>();
    w->address = a;
    w->channel = MakeChannel(a, kMaxMessageBytes);
    w->stub = v1::Worker::NewStub(w->channel);
    w->generic = std::make_unique<grpc::GenericStub>(w->channel);
    LOG(INFO) << "worker " << a << " discovered";
    workers_.push_back(std::move(w));
  }
}

void RemoteEvaluator::StartProbes(Clock::time_point now) {
  absl::MutexLock lock(&mu_);
  for (auto& w : workers_) {
    if (w->probe_in_flight) continue;
    bool due = false;
    switch (w->state) {
      case State::kNew:
        due = true;
        break;
      case State::kDown:
      case State::kRefused:  // a fixed worker at the same address may return
        due = now >= w->next_probe;
        break;
      case State::kUp:  // re-check the numerics: the process may have changed
        due = now >= w->next_check;
        break;
      case State::kProbing:
      case State::kQuarantined:  // for the rest of the run
        break;
    }
    if (!due) continue;
    if (w->state != State::kUp) w->state = State::kProbing;  // up stays usable
    w->probe_in_flight = true;
    auto* c = new Call;
    c->kind = Call::kProbe;
    c->worker = w.get();
    c->ctx.set_deadline(std::chrono::system_clock::now() +
                        std::chrono::milliseconds(
                            static_cast<int>(1000 * options_.probe_timeout_s)));
    c->info_rpc =
        w->stub->PrepareAsyncGetInfo(&c->ctx, v1::WorkerInfoRequest(), &cq_);
    c->info_rpc->StartCall();
    c->info_rpc->Finish(&c->info, &c->status, static_cast<Tag*>(c));
    outstanding_.insert(c);
  }
}

int64_t RemoteEvaluator::EncodeJobs(
    const std::vector<int>& batch, const std::vector<EvalJob>& jobs,
    const std::vector<const LineageNode*>& bases,
    v1::EvaluateRequest* req) const {
  int64_t tasks = 0;
  const LineageNode* previous = nullptr;  // the last whole lineage job's node
  int previous_index = -1;
  for (size_t k = 0; k < batch.size(); ++k) {
    const int j = batch[k];
    const EvalJob& spec = jobs[j];
    const int index = req->jobs_size();
    v1::GenomeJob* job = req->add_jobs();
    if (spec.lineage && !bases.empty() && bases[k]) {
      // The worker holds bases[k]: only the steps after it (usually one).
      ToProtoBased(*spec.lineage, *bases[k], spec.tasks,
                   static_cast<uint64_t>(j), job);
    } else if (spec.lineage) {
      // The history it shares with the previous lineage job of this call
      // (their deepest common ancestor) goes on the wire once.
      const LineageNode* shared = CommonAncestor(spec.lineage, previous);
      ToProto(*spec.lineage, spec.tasks, static_cast<uint64_t>(j), job, shared,
              shared ? previous_index : -1);
      previous = spec.lineage;
      previous_index = index;
    } else {
      ToProto(*spec.genome, spec.tasks, static_cast<uint64_t>(j), job);
    }
    tasks += static_cast<int64_t>(spec.tasks.size());
  }
  return tasks;
}

absl::Status RemoteEvaluator::ValidateOwnRequest(
    const Call& c, const std::vector<EvalJob>& jobs) const {
  // The same encoding as the call's (same jobs, same order), checked as a
  // worker checks it: each job (naming the genome), then the pre-scan of
  // the bytes and the request-wide limits.
  v1::EvaluateRequest req;
  *req.mutable_lifetime() = lifetime_proto_;
  EncodeJobs(c.jobs, jobs, c.bases, &req);
  std::vector<ValidatedRequest::Job> validated;
  for (int index = 0; index < req.jobs_size(); ++index) {
    ValidatedRequest::Job v;
    if (absl::Status st = ValidateJob(req.jobs(index), index, validated, &v,
                                      options_.lifetime);
        !st.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("the coordinator's own request for genome ",
                       c.jobs[index], " is invalid: ", st.message()));
    }
    validated.push_back(std::move(v));
  }
  absl::Status st = PreScanRequest(req.SerializeAsString());
  if (st.ok()) st = ValidateRequest(req).status();
  if (!st.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "the coordinator's own request for genomes ",
        absl::StrJoin(c.jobs, ", "), " is invalid: ", st.message()));
  }
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::StartCall(Worker* w, std::vector<int> batch,
                                        const std::vector<EvalJob>& jobs,
                                        Generation* gen) {
  // A request on the arena, gone with the next call's Reset: gRPC
  // serializes it when the call starts.
  if (!lifetime_status_.ok()) return lifetime_status_;
  request_arena_.Reset();
  v1::EvaluateRequest& req =
      *google::protobuf::Arena::CreateMessage<v1::EvaluateRequest>(
          &request_arena_);
  *req.mutable_lifetime() = lifetime_proto_;
  // Not validated here: the worker validates, and a refusal is checked
  // against the coordinator's own validation then (ValidateOwnRequest).
  std::vector<const LineageNode*> bases;
  for (size_t k = 0; k < batch.size(); ++k) {
    const Generation::Job& s = gen->jobs[batch[k]];
    if (!SendsBased(*gen, batch[k], *w)) continue;
    if (bases.empty()) bases.resize(batch.size(), nullptr);
    bases[k] = s.base;
    ++based_jobs_;
  }
  const int64_t tasks = EncodeJobs(batch, jobs, bases, &req);
  for (int j : batch) gen->jobs[j].busy_on.push_back(w);
  auto* c = new Call;
  c->bases = std::move(bases);
  c->kind = Call::kEvaluate;
  c->worker = w;
  c->epoch = epoch_;
  // The worker runs a call's jobs `capacity` at a time, after the jobs it
  // already holds: the deadline covers every round.
  const int64_t rounds =
      (w->in_flight + static_cast<int64_t>(batch.size()) + w->capacity - 1) /
      w->capacity;
  const double tasks_per_job =
      static_cast<double>(tasks) / static_cast<double>(batch.size());
  const double deadline_s =
      options_.min_deadline_s + 50.0 * expected_seconds_per_task_ *
                                    tasks_per_job * static_cast<double>(rounds);
  c->sent_idle = w->calls_in_flight == 0;
  c->capacity = w->capacity;
  VLOG(2) << w->address << ": a call of " << batch.size() << " genomes ("
          << w->in_flight << " in flight on " << w->calls_in_flight
          << " calls)";
  if (c->sent_idle) {
    w->busy_since = c->started;
    w->busy_jobs = 0;
  }
  w->busy_jobs += static_cast<int>(batch.size());
  const double job_s = PlannedJobSeconds(w->job_seconds, mean_job_seconds_);
  c->untimed = !(job_s > 0);
  if (c->untimed) w->untimed_in_flight += static_cast<int>(batch.size());
  if (job_s > 0) {
    w->free_at =
        std::max(w->free_at, c->started) +
        std::chrono::duration_cast<Clock::duration>(
            std::chrono::duration<double>(
                job_s * static_cast<double>(batch.size()) / w->capacity));
  }
  w->in_flight += static_cast<int>(batch.size());
  ++w->calls_in_flight;
  wire_jobs_ += static_cast<int64_t>(batch.size());
  c->jobs = std::move(batch);
  if (options_.use_streams && w->streams) {
    Stream* s = OpenStream(w);
    c->call_id = ++next_call_id_;
    c->deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(deadline_s));
    req.set_call_id(c->call_id);
    wire_bytes_ += static_cast<int64_t>(req.ByteSizeLong());
    grpc::ByteBuffer bytes;
    bool own = false;
    if (!grpc::SerializationTraits<v1::EvaluateRequest>::Serialize(req, &bytes,
                                                                   &own)
             .ok()) {
      delete c;  // the run stops: nothing else needs undoing
      return absl::InternalError("cannot serialize a request");
    }
    s->to_write.push_back(std::move(bytes));
    s->calls[c->call_id] = c;
    ++stream_calls_;
    WriteNext(s);
    return absl::OkStatus();
  }
  c->ctx.set_deadline(
      std::chrono::system_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(1000 * deadline_s)));
  wire_bytes_ += static_cast<int64_t>(req.ByteSizeLong());
  c->eval_rpc = w->stub->PrepareAsyncEvaluate(&c->ctx, req, &cq_);
  c->eval_rpc->StartCall();
  c->response = SpareResponse();
  c->eval_rpc->Finish(c->response.get(), &c->status, static_cast<Tag*>(c));
  outstanding_.insert(c);
  return absl::OkStatus();
}

std::unique_ptr<v1::EvaluateResponse> RemoteEvaluator::SpareResponse() {
  if (spare_responses_.empty()) return std::make_unique<v1::EvaluateResponse>();
  std::unique_ptr<v1::EvaluateResponse> r = std::move(spare_responses_.back());
  spare_responses_.pop_back();
  return r;
}

RemoteEvaluator::Stream* RemoteEvaluator::OpenStream(Worker* w) {
  if (w->stream != nullptr) return w->stream;
  auto* s = new Stream(w);
  streams_.insert(s);
  w->stream = s;
  s->rw =
      w->generic->PrepareCall(&s->ctx, "/mlin.v1.Worker/EvaluateStream", &cq_);
  s->rw->StartCall(static_cast<Tag*>(&s->start_op));
  ++s->ops;
  return s;
}

void RemoteEvaluator::WriteNext(Stream* s) {
  if (!s->started || s->writing || s->broken || s->to_write.empty()) return;
  s->writing = true;
  s->writing_buf = std::move(s->to_write.front());
  s->to_write.pop_front();
  s->rw->Write(s->writing_buf, static_cast<Tag*>(&s->write_op));
  ++s->ops;
}

absl::Status RemoteEvaluator::Complete(Call* c,
                                       const std::vector<EvalJob>* jobs,
                                       Generation* gen, int* done_now) {
  std::unique_ptr<Call> owned(c);
  if (jobs == nullptr) return absl::OkStatus();  // shutting down
  const auto t = Clock::now();
  {
    // Lock order: never call out (progress) while holding mu_; readers of
    // the monitor take its lock and then ours.
    absl::MutexLock lock(&mu_);
    if (c->kind == Call::kProbe) {
      HandleProbe(c, t, gen);
    } else {
      absl::Status st = HandleEvaluate(c, *jobs, t, gen);
      if (!st.ok()) return st;
    }
    *done_now = gen->done;
  }
  if (c->response) {
    c->response->Clear();
    spare_responses_.push_back(std::move(c->response));
  }
  return absl::OkStatus();
}

void RemoteEvaluator::Detach(Stream* s) {
  if (s->broken) return;
  s->broken = true;
  s->to_write.clear();
  absl::MutexLock lock(&mu_);
  if (s->worker->stream == s) s->worker->stream = nullptr;
}

void RemoteEvaluator::MaybeFinish(Stream* s) {
  if (!s->finish_wanted || s->finish_issued || s->writing) return;
  s->finish_issued = true;
  s->rw->Finish(&s->status, static_cast<Tag*>(&s->finish_op));
  ++s->ops;
}

absl::Status RemoteEvaluator::BreakStream(Stream* s, const grpc::Status& why,
                                          const std::vector<EvalJob>* jobs,
                                          Generation* gen, int* done_now) {
  Detach(s);
  if (!s->cancelled) {
    s->cancelled = true;
    s->ctx.TryCancel();  // the read fails, then the finish runs
  }
  const grpc::Status status =
      why.ok() ? grpc::Status(grpc::StatusCode::UNAVAILABLE,
                              "the worker's stream ended with calls unanswered")
               : why;
  // Every call, even after an error: the rest are deleted either way.
  absl::Status first;
  std::vector<Call*> calls;
  calls.reserve(s->calls.size());
  for (auto& [id, c] : s->calls) calls.push_back(c);
  s->calls.clear();
  for (Call* c : calls) {
    c->status = status;
    absl::Status st = Complete(c, jobs, gen, done_now);
    if (first.ok()) first = st;
  }
  return first;
}

absl::Status RemoteEvaluator::HandleStreamOp(StreamOp* op, bool ok,
                                             const std::vector<EvalJob>* jobs,
                                             Generation* gen, int* done_now) {
  Stream* s = op->stream;
  --s->ops;
  absl::Status result;
  switch (op->op) {
    case StreamOp::kStart:
      if (ok) {
        s->started = true;
        s->rw->Read(&s->read_buf, static_cast<Tag*>(&s->read_op));
        ++s->ops;
        WriteNext(s);
      } else {
        // No read was started: finish now to learn why.
        Detach(s);
        s->finish_wanted = true;
        MaybeFinish(s);
      }
      break;
    case StreamOp::kWrite:
      s->writing = false;
      s->writing_buf.Clear();
      if (ok) {
        WriteNext(s);
      } else {
        // The stream is gone: the read fails too and the finish says why.
        Detach(s);
      }
      MaybeFinish(s);  // one the read asked for while this write flew
      break;
    case StreamOp::kRead: {
      if (!ok) {
        Detach(s);
        s->finish_wanted = true;
        MaybeFinish(s);
        break;
      }
      std::unique_ptr<v1::EvaluateResponse> response = SpareResponse();
      bool parsed = false;
      {
        grpc::ProtoBufferReader reader(&s->read_buf);
        parsed = response->ParseFromZeroCopyStream(&reader);
      }
      s->read_buf.Clear();
      auto it = parsed ? s->calls.find(response->call_id()) : s->calls.end();
      if (it == s->calls.end()) {
        response->Clear();
        spare_responses_.push_back(std::move(response));
        // Read on until the read fails (then the finish runs): after a
        // break, answers already on their way may still arrive.
        s->rw->Read(&s->read_buf, static_cast<Tag*>(&s->read_op));
        ++s->ops;
        if (!s->broken) {
          result = BreakStream(
              s,
              grpc::Status(grpc::StatusCode::INTERNAL,
                           parsed ? "the worker answered a call it was not "
                                    "sent on its stream"
                                  : "an unparseable answer on the stream"),
              jobs, gen, done_now);
        }
        break;
      }
      Call* c = it->second;
      s->calls.erase(it);
      s->rw->Read(&s->read_buf,
                  static_cast<Tag*>(&s->read_op));  // the next answer
      ++s->ops;
      if (response->error_code() != 0) {
        c->status =
            grpc::Status(static_cast<grpc::StatusCode>(response->error_code()),
                         response->error_message());
        response->Clear();
        spare_responses_.push_back(std::move(response));
      } else {
        c->status = grpc::Status::OK;
        c->response = std::move(response);
      }
      result = Complete(c, jobs, gen, done_now);
      break;
    }
    case StreamOp::kFinish:
      s->finished = true;
      if (s->status.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
        absl::MutexLock lock(&mu_);
        Worker* w = s->worker;
        if (!w->stream_unimplemented) {
          LOG(WARNING) << "worker " << w->address << " has no EvaluateStream ("
                       << s->status.error_message()
                       << "); unary calls to it from now on";
        }
        w->stream_unimplemented = true;
        w->streams = false;
      }
      result = BreakStream(s, s->status, jobs, gen, done_now);
      break;
  }
  if (s->finished && s->ops == 0) {
    DCHECK(s->calls.empty());  // the finish's BreakStream took them
    streams_.erase(s);
    delete s;
  }
  return result;
}

absl::Status RemoteEvaluator::CheckStreamDeadlines(
    Clock::time_point now, const std::vector<EvalJob>& jobs, Generation* gen,
    int* done_now) {
  if (now < next_deadline_scan_) return absl::OkStatus();
  next_deadline_scan_ = now + std::chrono::milliseconds(100);
  std::vector<Stream*> late;
  for (Stream* s : streams_) {
    if (s->broken) continue;
    for (const auto& [id, c] : s->calls) {
      if (c->deadline <= now) {
        late.push_back(s);
        break;
      }
    }
  }
  for (Stream* s : late) {
    absl::Status st = BreakStream(
        s,
        grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                     "no answer on the stream within the call's deadline"),
        &jobs, gen, done_now);
    if (!st.ok()) return st;
  }
  return absl::OkStatus();
}

void RemoteEvaluator::MarkFailed(Worker* w, const std::string& why,
                                 Clock::time_point now) {
  ++w->failures;
  if (w->state == State::kQuarantined) return;
  // Back off per incident, not per failed call: the calls still in flight
  // on a worker that is already down add nothing.
  if (w->state == State::kDown) return;
  ++w->consecutive_failures;
  const double backoff =
      std::min(options_.max_backoff_s,
               0.25 * std::pow(2.0, w->consecutive_failures - 1));
  if (w->state == State::kUp || w->state == State::kProbing) {
    LOG(WARNING) << "worker " << w->address << " failed (" << why
                 << "); retrying it in " << absl::StrFormat("%.2f", backoff)
                 << " s";
  }
  w->state = State::kDown;
  w->note = why;
  w->next_probe = now + std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double>(backoff));
}

// Queues the dispatches job j still wants: its need, less its answers, its
// calls on workers not quarantined, and its entries already queued.
void RemoteEvaluator::Refill(Generation* gen, int j) {
  Generation::Job& s = gen->jobs[j];
  if (s.settled) return;
  int computing = 0;
  for (const Worker* w : s.busy_on)
    computing += w->state != State::kQuarantined;
  const int want =
      s.need - static_cast<int>(s.answers.size()) - computing - s.queued;
  for (int k = 0; k < want; ++k) gen->pending.push_front(j);
  if (want > 0) s.queued += want;
}

void RemoteEvaluator::Quarantine(Worker* w, const std::string& why,
                                 Generation* gen) {
  if (w->state != State::kQuarantined) {
    LOG(ERROR) << "worker " << w->address << " quarantined for the run: " << why
               << "; its answers of this generation are recomputed";
  }
  w->state = State::kQuarantined;
  w->note = absl::StrCat("quarantined: ", why);
  if (w->evaluations_before > 0) {
    // What it said in earlier generations was believed: spot checks
    // (--verify_fraction < 1) catch a liar only with some probability per
    // answer. Say so where the operator looks.
    warning_ = absl::StrCat(
        "worker ", w->address, " was quarantined after ", w->evaluations_before,
        " answers of earlier generations had been believed; those generations "
        "may be affected (re-run from an earlier checkpoint if exactness "
        "matters)");
    LOG(ERROR) << warning_;
  }
  DropAnswers(w, gen);
}

void RemoteEvaluator::DropAnswers(Worker* w, Generation* gen) {
  for (size_t j = 0; j < gen->jobs.size(); ++j) {
    Generation::Job& s = gen->jobs[j];
    const size_t before = s.answers.size();
    s.answers.erase(std::remove_if(s.answers.begin(), s.answers.end(),
                                   [&](const auto& a) { return a.first == w; }),
                    s.answers.end());
    if (s.answers.size() == before) {
      if (!s.settled) Refill(gen, static_cast<int>(j));
      continue;
    }
    // The coordinator's own answer is the arbiter's: a job it computed
    // stays settled on it, whoever else answered.
    const bool coordinator_answered =
        std::any_of(s.answers.begin(), s.answers.end(),
                    [](const auto& a) { return a.first == nullptr; });
    if (s.settled && coordinator_answered) continue;
    if (s.settled) {
      s.settled = false;
      --gen->done;
    }
    Refill(gen, static_cast<int>(j));
  }
}

absl::StatusOr<std::shared_ptr<const Genome>> RemoteEvaluator::RebuildHere(
    const EvalJob& job) {
  // The coordinator rebuilds the genome itself, checking its stored hashes.
  // Those are what workers reported when they built its ancestors: the
  // coordinator's own rebuild disagreeing with one means a worker
  // misreported it, and the run cannot tell which later answers are sound.
  auto built = BuildLineage(Flatten(*job.lineage), &here_cache_, nullptr);
  if (!built.ok()) {
    return absl::DataLossError(absl::StrCat(
        "genome ", job.slot, ": ", built.status().message(),
        " on the coordinator as well: a worker misreported a hash earlier in "
        "this run; resume from an earlier checkpoint"));
  }
  return built;
}

absl::StatusOr<GenomeResult> RemoteEvaluator::EvaluateHere(const EvalJob& job) {
  if (!arbiter_) {
    arbiter_ =
        std::make_unique<GenomeEvaluator>(options_.lifetime, kMaxTasksPerJob);
  }
  if (job.genome) return arbiter_->Evaluate(*job.genome, job.tasks);
  auto built = RebuildHere(job);
  if (!built.ok()) return built.status();
  return arbiter_->Evaluate(**built, job.tasks);
}

absl::Status RemoteEvaluator::Accept(Worker* w, int j, GenomeResult r,
                                     const std::vector<EvalJob>& jobs,
                                     Generation* gen) {
  Generation::Job& s = gen->jobs[j];
  if (s.settled) return absl::OkStatus();
  auto settle = [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    (*gen->results)[j] = s.answers.front().second;
    s.settled = true;
    s.preferred_ticket = false;
    if (s.queued > 0) {  // entries a quarantine queued that are not needed
      gen->pending.erase(
          std::remove(gen->pending.begin(), gen->pending.end(), j),
          gen->pending.end());
      s.queued = 0;
    }
    ++gen->done;
    if (s.need >= 2 && !s.verification_counted) {
      ++verifications_;
      s.verification_counted = true;
    }
  };
  if (s.answers.empty()) {
    // NaN can be an honest result (it ranks last), but it is also what a
    // broken worker says: believe it only from two workers.
    if (HasNan(r)) {
      s.need = std::max(s.need, 2);
      s.audit = true;
    }
    s.answers.emplace_back(w, std::move(r));
  } else if (SameResultBits(s.answers.front().second, r)) {
    s.answers.emplace_back(w, std::move(r));
  } else {
    ++mismatches_;
    const std::string who = w ? w->address : std::string("the coordinator");
    LOG(WARNING) << "genome " << j << ": " << who << " and "
                 << (s.answers.front().first ? s.answers.front().first->address
                                             : std::string("the coordinator"))
                 << " differ in "
                 << ResultDifference(r, s.answers.front().second)
                 << "; the coordinator arbitrates";
    // The coordinator's own evaluation decides: `r` when the coordinator made
    // it, an answer of its own it already has, or a fresh one.
    const GenomeResult* own = w ? nullptr : &r;
    for (const auto& a : s.answers)
      if (!a.first) own = &a.second;
    GenomeResult here;
    if (own) {
      here = *own;
    } else {
      mu_.Unlock();  // a lifetime takes a while: let the monitors read
      auto computed = EvaluateHere(jobs[j]);
      mu_.Lock();
      if (!computed.ok()) return computed.status();
      here = *std::move(computed);
    }
    auto all = s.answers;
    all.emplace_back(w, std::move(r));
    // "Every answer differs": two or more workers, no two of them and the
    // coordinator alike. Otherwise the coordinator's answer stands and every
    // worker that disagrees with it is quarantined (two workers agreeing on
    // a wrong answer included).
    int worker_answers = 0;
    bool some_agree = own != nullptr;
    for (size_t a = 0; a < all.size(); ++a) {
      if (!all[a].first) continue;
      ++worker_answers;
      if (SameResultBits(all[a].second, here)) some_agree = true;
      for (size_t b = a + 1; b < all.size(); ++b) {
        if (all[b].first && SameResultBits(all[a].second, all[b].second))
          some_agree = true;
      }
    }
    if (!some_agree && worker_answers >= 2) {
      std::string said;
      for (const auto& a : all) {
        absl::StrAppend(&said, a.first ? a.first->address : "coordinator", ": ",
                        Describe(a.second), "; ");
      }
      return absl::DataLossError(absl::StrCat(
          "genome ", j, ": every answer differs (", said, "the coordinator: ",
          Describe(here), "); results are not reproducible on these workers"));
    }
    for (const auto& a : all) {
      if (a.first && !SameResultBits(a.second, here)) {
        Quarantine(a.first,
                   absl::StrCat("its answer for genome ", j,
                                " differs from the coordinator's in ",
                                ResultDifference(a.second, here)),
                   gen);
      }
    }
    if (s.settled) return absl::OkStatus();
    s.answers.clear();
    s.answers.emplace_back(nullptr, std::move(here));
    s.need = std::max(s.need, 2);
    settle();
    return absl::OkStatus();
  }
  if (static_cast<int>(s.answers.size()) >= s.need) {
    const bool coordinator_has_answered =
        std::any_of(s.answers.begin(), s.answers.end(),
                    [](const auto& a) { return a.first == nullptr; });
    if (s.audit && !coordinator_has_answered) {
      // The audit: workers that agree may share a bug (one build, one
      // mistake), so the coordinator computes this one itself as well.
      mu_.Unlock();
      auto computed = EvaluateHere(jobs[j]);
      mu_.Lock();
      if (!computed.ok()) return computed.status();
      GenomeResult here = *std::move(computed);
      if (!SameResultBits(s.answers.front().second, here)) {
        ++mismatches_;
        const auto agreed = s.answers;
        for (const auto& a : agreed) {
          if (a.first && !SameResultBits(a.second, here)) {
            Quarantine(a.first,
                       absl::StrCat("the coordinator's audit of genome ", j,
                                    " disagrees with the answer it shared "
                                    "with another worker, in ",
                                    ResultDifference(a.second, here)),
                       gen);
          }
        }
        if (s.settled) return absl::OkStatus();
        s.answers.clear();
      }
      s.answers.emplace_back(nullptr, std::move(here));
    }
    settle();
  } else {
    Refill(gen, j);
  }
  return absl::OkStatus();
}

void RemoteEvaluator::StartGeneration(const std::vector<EvalJob>& jobs,
                                      Generation* gen) {
  gen->jobs.resize(jobs.size());
  bool audit_chosen = false;
  absl::MutexLock lock(&mu_);
  // Siblings next to each other, so a call's jobs share most of their
  // history on the wire (the order changes no result).
  std::vector<int> order(jobs.size());
  std::iota(order.begin(), order.end(), 0);
  auto parent_key = [&](int i) -> LineageKey {
    const LineageNode* n = jobs[i].lineage;
    return n ? (n->parent ? n->parent->key : n->key) : LineageKey{};
  };
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return parent_key(a) < parent_key(b); });
  for (size_t i = 0; i < jobs.size(); ++i) {
    Generation::Job& s = gen->jobs[i];
    if (jobs[i].verify && !audit_chosen) {
      s.audit = true;  // the first replicated job: deterministic
      audit_chosen = true;
    }
    s.need = jobs[i].verify ? 2 : 1;
    s.queued = s.need;
    s.depth = jobs[i].lineage ? jobs[i].lineage->depth : 0;
  }
  for (int i : order) {
    Generation::Job& s = gen->jobs[i];
    // A child goes first to the worker that built its parent last time (it
    // holds it in its cache); an elite to the one that built it.
    Worker* holder = nullptr;
    if (jobs[i].lineage && !jobs[i].verify) {
      const LineageNode* n = jobs[i].lineage;
      for (const LineageNode* k : {n, n->parent.get()}) {
        if (!k) continue;
        auto it = holders_.find(k->key);
        if (it != holders_.end() && it->second.worker->state == State::kUp) {
          holder = it->second.worker;
          s.base = k;
          s.base_on = holder;
          s.base_instance = holder->instance;
          s.base_at = it->second.evaluations;
          break;
        }
      }
    }
    if (holder) {
      s.preferred_ticket = true;
      gen->preferred[holder].push_back(i);
      continue;
    }
    for (int k = 0; k < s.need; ++k) gen->pending.push_back(i);
  }
  for (auto& w : workers_) {
    if (gen->preferred.count(w.get())) gen->owners.push_back(w.get());
  }
  holders_.clear();  // rebuilt from this generation's answers
  holders_.reserve(jobs.size());
  for (auto& w : workers_) w->evaluations_before = w->evaluations;
}

bool RemoteEvaluator::SendsBased(const Generation& gen, int j,
                                 const Worker& w) {
  const Generation::Job& s = gen.jobs[j];
  // Only while the worker is likely to hold it still: it has answered (or
  // holds) fewer genomes since than half its cache (each rebuild caches a
  // genome and often its parent).
  return w.cache_genomes > 1 && s.base && !s.whole && s.base_on == &w &&
         s.base_instance == w.instance &&
         w.evaluations + w.in_flight - s.base_at < w.cache_genomes / 2;
}

std::vector<int> RemoteEvaluator::TakeBatch(Worker* w, int max,
                                            Generation* gen) {
  std::vector<int> batch;
  // The call's replay work as the worker counts it (kMaxReplayWorkPerRequest:
  // a based job's steps after its base, any other its whole depth): a call
  // stops short of the bound; a job fits alone only if what it sends is
  // deeper than the bound (the worker's refusal then ends the run).
  const GenomeLayout layout = options_.lifetime.genome_layout();
  int64_t replay = 0;
  auto steps = [&](int j) {
    const Generation::Job& s = gen->jobs[j];
    return SendsBased(*gen, j, *w) ? s.depth - s.base->depth : s.depth;
  };
  auto room = [&](int j) {
    return batch.empty() ||
           ReplayWork(replay + steps(j), layout) <= kMaxReplayWorkPerRequest;
  };
  auto add = [&](int j) {
    replay += steps(j);
    batch.push_back(j);
  };
  auto fits = [&](int j) {
    return std::find(batch.begin(), batch.end(), j) == batch.end() &&
           !gen->Knows(gen->jobs[j], w) && room(j);
  };
  auto take_preferred = [&](std::deque<int>* list, bool from_back) {
    while (static_cast<int>(batch.size()) < max && !list->empty()) {
      const int j = from_back ? list->back() : list->front();
      if (gen->jobs[j].preferred_ticket && !room(j)) return;
      if (from_back) {
        list->pop_back();
      } else {
        list->pop_front();
      }
      Generation::Job& s = gen->jobs[j];
      if (!s.preferred_ticket) continue;  // settled or taken meanwhile
      s.preferred_ticket = false;
      --s.queued;
      add(j);
    }
  };
  auto mine = gen->preferred.find(w);
  if (mine != gen->preferred.end()) take_preferred(&mine->second, false);
  for (auto it = gen->pending.begin();
       it != gen->pending.end() && static_cast<int>(batch.size()) < max;) {
    if (!fits(*it)) {
      ++it;
      continue;
    }
    --gen->jobs[*it].queued;
    add(*it);
    it = gen->pending.erase(it);
  }
  // Then steal from the other workers' preferred lists, from their backs
  // (the jobs their owners would reach last), list after list until the
  // batch is full; a list found empty is dropped, so the scan stays short.
  for (auto it = gen->preferred.begin();
       static_cast<int>(batch.size()) < max && it != gen->preferred.end();) {
    if (it->first != w) take_preferred(&it->second, true);
    it = it->second.empty() ? gen->preferred.erase(it) : std::next(it);
  }
  return batch;
}

absl::Status RemoteEvaluator::Dispatch(const std::vector<EvalJob>& jobs,
                                       Generation* gen,
                                       std::vector<int>* here) {
  const Clock::time_point now = Clock::now();
  auto seconds = [](Clock::duration d) {
    return std::chrono::duration<double>(d).count();
  };
  // Each worker that is up as call sizing sees it (call_sizing.h).
  auto load_of = [&](const Worker& w) {
    WorkerLoad wl;
    wl.capacity = w.capacity;
    wl.in_flight = w.in_flight;
    wl.untimed_in_flight = w.untimed_in_flight;
    wl.calls_in_flight = w.calls_in_flight;
    wl.job_seconds = w.job_seconds;
    wl.free_s = std::max(0.0, seconds(w.free_at - now));
    const bool busy = w.calls_in_flight > 0;
    wl.busy_s = busy ? std::max(0.0, seconds(now - w.busy_since)) : 0.0;
    wl.busy_jobs = busy ? w.busy_jobs : 0;
    return wl;
  };
  std::vector<Worker*> up;
  GenerationLoad load;
  load.mean_job_seconds = mean_job_seconds_;
  // Workers holding parents of jobs not yet sent first (Generation::owners;
  // one whose list is drained leaves it), then the rest in the fleet's
  // order.
  ++dispatch_serial_;
  auto owner = gen->owners.begin();
  for (auto it = gen->owners.begin(); it != gen->owners.end(); ++it) {
    Worker* w = *it;
    auto list = gen->preferred.find(w);
    if (list == gen->preferred.end() || list->second.empty()) continue;
    *owner++ = w;
    if (w->state != State::kUp) continue;
    w->dispatch_serial = dispatch_serial_;
    up.push_back(w);
  }
  gen->owners.erase(owner, gen->owners.end());
  for (auto& w : workers_) {
    if (w->state != State::kUp) continue;
    if (w->dispatch_serial != dispatch_serial_) up.push_back(w.get());
    CountWorker(load_of(*w), &load);
  }
  int tickets = static_cast<int>(gen->pending.size());
  for (const auto& [owner, list] : gen->preferred)
    tickets += static_cast<int>(list.size());
  // Round-robin one call at a time so load spreads over workers; SizeCall
  // (call_sizing.h) says how many genomes each call carries.
  absl::Status failed;
  DispatchPasses(
      static_cast<int>(up.size()), tickets, load,
      [&](int i) { return load_of(*up[i]); },
      [&](int i) {
        return options_.max_jobs_per_call == 0
                   ? std::min(kMaxJobsPerRequest, up[i]->capacity)
                   : std::min(kMaxJobsPerRequest,
                              std::max(1, options_.max_jobs_per_call));
      },
      [&](int i, int max) {
        mu_.AssertHeld();            // Dispatch's caller holds it
        if (!failed.ok()) return 0;  // the run stops: send nothing more
        std::vector<int> batch = TakeBatch(up[i], max, gen);
        const int sent = static_cast<int>(batch.size());
        if (sent == 0) return 0;
        failed = StartCall(up[i], std::move(batch), jobs, gen);
        return failed.ok() ? sent : 0;
      });
  if (!failed.ok()) return failed;
  (void)here;
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::FindStranded(Generation* gen,
                                           std::vector<int>* here,
                                           Clock::time_point now) {
  // Workers that are up or about to be; a job none of them may take (it
  // wants a second answer, and they gave or compute the first) is computed
  // here.
  std::vector<Worker*> eligible;
  bool all_quarantined = !workers_.empty();
  bool probing = false;
  for (auto& w : workers_) {
    if (w->state != State::kQuarantined) all_quarantined = false;
    if (w->state == State::kNew || w->state == State::kProbing) probing = true;
    // One entry per worker process (two addresses of one process are one
    // source), so the size test below counts sources; past four sources
    // the test is false, so the list stops growing (a thousand workers
    // would make this quadratic).
    if (eligible.size() <= 3 &&
        (w->state == State::kUp || w->state == State::kNew ||
         w->state == State::kProbing) &&
        std::none_of(eligible.begin(), eligible.end(),
                     [&](Worker* e) { return Generation::Same(e, w.get()); })) {
      eligible.push_back(w.get());
    }
  }
  if (all_quarantined) {
    std::string why;
    for (auto& w : workers_)
      absl::StrAppend(&why, w->address, " ", w->note, "; ");
    return absl::FailedPreconditionError(absl::StrCat(
        "every worker is quarantined (", why,
        "): no answer can be trusted; fix or replace the workers and resume"));
  }
  if (eligible.size() <= 3) {
    for (auto it = gen->pending.begin(); it != gen->pending.end();) {
      const Generation::Job& s = gen->jobs[*it];
      const bool blocked =
          !s.answers.empty() &&
          std::all_of(eligible.begin(), eligible.end(),
                      [&](Worker* w) { return gen->Knows(s, w); }) &&
          std::none_of(s.answers.begin(), s.answers.end(),
                       [](const auto& a) { return a.first == nullptr; });
      if (blocked) {
        here->push_back(*it);
        --gen->jobs[*it].queued;
        it = gen->pending.erase(it);
      } else {
        ++it;
      }
    }
  }
  const bool any_up =
      std::any_of(workers_.begin(), workers_.end(),
                  [](const auto& w) { return w->state == State::kUp; });
  const int total = static_cast<int>(gen->jobs.size());
  if (!any_up && !probing && here->empty()) {
    waiting_ = absl::StrCat("waiting for a worker: ", workers_.size(),
                            " known, none up (mlinctl workers says why); ",
                            total - gen->done, " evaluations wait");
    if (now - last_none_log_ > std::chrono::seconds(10)) {
      last_none_log_ = now;
      LOG(WARNING) << "no worker is alive (" << workers_.size() << " known); "
                   << total - gen->done << " evaluations wait for one";
    }
  } else {
    waiting_.clear();
  }
  return absl::OkStatus();
}

void RemoteEvaluator::HandleProbe(Call* c, Clock::time_point t,
                                  Generation* gen) {
  Worker* w = c->worker;
  w->probe_in_flight = false;
  if (w->state == State::kQuarantined) return;
  if (!c->status.ok()) {
    const bool silent =
        c->status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED ||
        c->status.error_code() == grpc::StatusCode::UNAVAILABLE;
    MarkFailed(
        w,
        absl::StrCat("probe: ", c->status.error_message(),
                     silent ? (TlsEnabled() ? " (is it up, with a certificate "
                                              "from this run's CA?)"
                                            : " (is it up? if it runs with "
                                              "mutual TLS, so must the "
                                              "coordinator)")
                            : ""),
        t);
    return;
  }
  // The numerics fingerprint is a constant of the source tree (every CPU
  // and dispatch path computes the same bits, common/evolution/numerics.h), so
  // a different one means a different numerics version: an older or newer
  // build. The ISA and kernels are reported, not compared.
  if (c->info.numerics_hash() != options_.local.numerics_hash() ||
      c->info.protocol() != options_.local.protocol()) {
    w->state = State::kRefused;
    w->next_probe = t + std::chrono::seconds(60);
    w->note = absl::StrFormat(
        "refused: %s differs (worker: numerics v%d fingerprint %016x "
        "protocol %d, %s; coordinator: numerics v%d fingerprint %016x "
        "protocol %d, %s)",
        c->info.protocol() != options_.local.protocol()
            ? "wire protocol"
            : "numerics fingerprint",
        c->info.numerics_version(), c->info.numerics_hash(), c->info.protocol(),
        c->info.isa(), options_.local.numerics_version(),
        options_.local.numerics_hash(), options_.local.protocol(),
        options_.local.isa());
    LOG(ERROR) << "worker " << w->address << " " << w->note
               << ": another numerics version would break bit-identical "
                  "results";
    // It may have changed mid-generation: what it said is not trusted.
    DropAnswers(w, gen);
    return;
  }
  // A run on another environment than the navigation task needs the worker
  // to have it, with the same arithmetic (common/evolution/numerics.h
  // EnvFingerprint).
  if (options_.lifetime.env_kind != EnvKind::kNav2d) {
    const std::string name = options_.lifetime.env_info().name;
    const v1::EnvironmentInfo* mine = nullptr;
    const v1::EnvironmentInfo* theirs = nullptr;
    for (const v1::EnvironmentInfo& e : options_.local.environments()) {
      if (e.name() == name) mine = &e;
    }
    for (const v1::EnvironmentInfo& e : c->info.environments()) {
      if (e.name() == name) theirs = &e;
    }
    if (mine == nullptr || theirs == nullptr ||
        theirs->fingerprint() != mine->fingerprint() ||
        theirs->param_count() != mine->param_count()) {
      w->state = State::kRefused;
      w->next_probe = t + std::chrono::seconds(60);
      w->note =
          theirs == nullptr
              ? absl::StrCat("refused: it has no environment ", name,
                             " (an older build?)")
              : absl::StrFormat(
                    "refused: environment %s differs (worker: fingerprint "
                    "%016x, %d parameters; coordinator: %016x, %d)",
                    name, theirs->fingerprint(), theirs->param_count(),
                    mine ? mine->fingerprint() : 0,
                    mine ? mine->param_count() : 0);
      LOG(ERROR) << "worker " << w->address << " " << w->note;
      DropAnswers(w, gen);
      return;
    }
  }
  // consecutive_failures is reset by a successful evaluation only: a
  // worker that answers probes but fails every call keeps backing off.
  w->capacity = std::clamp(c->info.threads(), 1, kMaxWorkerThreads);
  if (w->instance != 0 && w->instance != c->info.instance()) {
    // Another process at the same address: its cache is not the old one's,
    // nor its speed.
    absl::erase_if(holders_,
                   [w](const auto& kv) { return kv.second.worker == w; });
    w->job_seconds = 0;
  }
  w->instance = c->info.instance();
  w->cache_genomes =
      std::max<int64_t>(0, c->info.lineage_cache_bytes()) /
      GenomeCache::EntryBytes(options_.lifetime.genome_layout().genome_size);
  w->streams = c->info.streams() && !w->stream_unimplemented;
  w->next_check =
      t + std::chrono::duration_cast<Clock::duration>(
              std::chrono::duration<double>(options_.recheck_interval_s));
  w->note.clear();
  if (w->state != State::kUp) {
    LOG(INFO) << "worker " << w->address << " up, capacity " << w->capacity;
  }
  w->state = State::kUp;
}

absl::Status RemoteEvaluator::CheckAnswers(const Call& c,
                                           const std::vector<EvalJob>& jobs,
                                           std::vector<GenomeResult>* out) {
  const int n = static_cast<int>(c.jobs.size());
  if (c.response->results_size() != n) {
    return absl::DataLossError(
        absl::StrCat("malformed response: ", c.response->results_size(),
                     " results for ", n, " genomes"));
  }
  out->resize(n);
  for (int k = 0; k < n; ++k) {
    const v1::GenomeResult& p = c.response->results(k);
    const int j = c.jobs[k];
    if (p.id() != static_cast<uint64_t>(j)) {
      return absl::DataLossError(absl::StrCat("malformed response: result ", k,
                                              " is for id ", p.id(),
                                              "; expected id ", j));
    }
    if (p.base_missing()) {
      // Only a job sent from a base may say its base is gone.
      if (c.bases.empty() || !c.bases[k]) {
        return absl::DataLossError(absl::StrCat(
            "malformed response: result ", k, " (genome ", j,
            ") says its base is not cached, but its lineage went whole"));
      }
      continue;
    }
    GenomeResult& r = (*out)[k];
    r = FromProto(p);
    if (absl::Status st = CheckGenomeResult(r, jobs[j].tasks, options_.lifetime,
                                            result_limits_);
        !st.ok()) {
      return absl::DataLossError(
          absl::StrCat("impossible answer for genome ", j, ": ", st.message()));
    }
    // The genome it says it evaluated must be the one asked for, where the
    // coordinator knows it.
    const LineageNode* node = jobs[j].lineage;
    const bool known = node ? node->built : jobs[j].genome != nullptr;
    if (known) {
      const uint64_t hash =
          node ? node->param_hash : ParamHash(*jobs[j].genome);
      const double lr =
          node ? node->learning_rate : jobs[j].genome->learning_rate;
      if (r.param_hash != hash || !(r.learning_rate == lr)) {
        return absl::DataLossError(absl::StrFormat(
            "genome %d: it says it evaluated a genome of hash %016x and "
            "learning rate %.17g; the genome is %016x, %.17g",
            j, r.param_hash, r.learning_rate, hash, lr));
      }
    } else if (!(r.learning_rate >= 0 && r.learning_rate <= kMaxLearningRate)) {
      return absl::DataLossError(
          absl::StrCat("genome ", j, ": learning rate ", r.learning_rate,
                       " is out of range [0, ", kMaxLearningRate, "]"));
    }
    replayed_ += p.mutations_replayed();
    lineage_jobs_ += node != nullptr;
  }
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::HandleEvaluate(Call* c,
                                             const std::vector<EvalJob>& jobs,
                                             Clock::time_point t,
                                             Generation* gen) {
  Worker* w = c->worker;
  w->in_flight -= static_cast<int>(c->jobs.size());
  if (c->untimed) w->untimed_in_flight -= static_cast<int>(c->jobs.size());
  --w->calls_in_flight;
  // Its queue holds what is still in flight, from now at the earliest.
  w->free_at = w->calls_in_flight == 0 ? t : std::max(w->free_at, t);
  if (c->epoch != epoch_) return absl::OkStatus();  // an earlier EvaluateAll
  for (int j : c->jobs) {
    auto& busy_on = gen->jobs[j].busy_on;
    auto busy = std::find(busy_on.begin(), busy_on.end(), w);
    if (busy != busy_on.end()) busy_on.erase(busy);
  }
  auto refill_all = [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    for (int j : c->jobs) Refill(gen, j);
  };
  if (w->state == State::kQuarantined) {
    refill_all();  // its answers are not wanted any more
    return absl::OkStatus();
  }
  if (!c->status.ok()) {
    const grpc::StatusCode code = c->status.error_code();
    const bool all_settled =
        std::all_of(c->jobs.begin(), c->jobs.end(),
                    [&](int j) { return gen->jobs[j].settled; });
    if (all_settled) return absl::OkStatus();  // a redundant call failed
    if (code == grpc::StatusCode::INVALID_ARGUMENT ||
        code == grpc::StatusCode::DATA_LOSS) {
      // INVALID_ARGUMENT: the coordinator's own validation of the request
      // decides whose fault it is (its own ends the run).
      if (code == grpc::StatusCode::INVALID_ARGUMENT) {
        if (absl::Status own = ValidateOwnRequest(*c, jobs); !own.ok()) {
          return absl::InvalidArgumentError(
              absl::StrCat(own.message(), " (", w->address,
                           " refused it: ", c->status.error_message(), ")"));
        }
      }
      // DATA_LOSS: its rebuild of a lineage hashes otherwise than the
      // lineage says. The coordinator's own rebuild decides who is wrong.
      // Every lineage job of the call whose stored hashes a rebuild checks
      // (the worker's message names one; all are cheap beside a lifetime).
      if (code == grpc::StatusCode::DATA_LOSS) {
        for (int j : c->jobs) {
          const LineageNode* n = jobs[j].lineage;
          if (!n || !(n->built || (n->parent && n->parent->built))) continue;
          mu_.Unlock();
          auto built = RebuildHere(jobs[j]);
          mu_.Lock();
          if (!built.ok()) return built.status();
        }
      }
      Quarantine(w,
                 absl::StrCat(code == grpc::StatusCode::DATA_LOSS
                                  ? "its rebuild of a lineage disagrees with "
                                    "the coordinator's: "
                                  : "it refused a request that passes the "
                                    "coordinator's validation: ",
                              c->status.error_message()),
                 gen);
      refill_all();
    } else if (code == grpc::StatusCode::RESOURCE_EXHAUSTED) {
      // Back-pressure, not a failure: try it again shortly, without
      // counting an attempt or growing the back-off.
      ++retries_;
      if (w->state == State::kUp) {
        w->state = State::kDown;
        w->note = absl::StrCat("busy: ", c->status.error_message());
        w->next_probe = t + std::chrono::milliseconds(250);
      }
      refill_all();
    } else {
      ++retries_;
      for (int j : c->jobs) {
        Generation::Job& s = gen->jobs[j];
        if (s.settled) continue;
        if (++s.attempts >= options_.max_attempts) {
          return absl::UnavailableError(absl::StrCat(
              "genome ", j, " failed ", s.attempts,
              " times on the workers; last: ", c->status.error_message()));
        }
      }
      MarkFailed(w, absl::StrCat(code, " ", c->status.error_message()), t);
      refill_all();
    }
    return absl::OkStatus();
  }
  std::vector<GenomeResult> answers;
  if (absl::Status fault = CheckAnswers(*c, jobs, &answers); !fault.ok()) {
    Quarantine(w, std::string(fault.message()), gen);
    refill_all();
    return absl::OkStatus();
  }
  latencies_ms_.push_back(
      std::chrono::duration<double, std::milli>(t - c->started).count());
  if (!options_.call_trace_path.empty()) {
    auto ns = [](Clock::time_point p) {
      return static_cast<int64_t>(
          std::chrono::duration_cast<std::chrono::nanoseconds>(
              p.time_since_epoch())
              .count());
    };
    call_trace_.push_back({static_cast<int64_t>(epoch_),
                           static_cast<int64_t>(c->call_id), ns(c->started),
                           ns(t)});
  }
  latency_.Add(std::chrono::duration<double>(t - c->started).count());
  w->consecutive_failures = 0;
  int missed = 0;
  for (size_t k = 0; k < c->jobs.size(); ++k) {
    const int j = c->jobs[k];
    if (c->response->results(static_cast<int>(k)).base_missing()) {
      // Its worker no longer holds the base (evicted, or restarted): not a
      // fault (CheckAnswers allowed it); it goes again, whole, to whoever
      // takes it next.
      ++missed;
      ++base_misses_;
      // It took no slot: the worker's fill since it became busy is less.
      w->busy_jobs = std::max(0, w->busy_jobs - 1);
      gen->jobs[j].whole = true;
      Refill(gen, j);
      continue;
    }
    ++w->evaluations;
    if (jobs[j].lineage) {
      holders_[jobs[j].lineage->key] = Holder{w, w->evaluations};
    }
    absl::Status st = Accept(w, j, std::move(answers[k]), jobs, gen);
    if (!st.ok()) return st;
    if (w->state == State::kQuarantined) break;  // the audit caught it
  }
  // Its timing, once its answers are believed (a liar's is not wanted), and
  // only if it computed every job it carried.
  if (c->sent_idle && missed == 0 && w->state != State::kQuarantined) {
    RecordIdleCall(std::chrono::duration<double>(t - c->started).count(),
                   static_cast<int>(c->jobs.size()), c->capacity,
                   &w->job_seconds, &mean_job_seconds_);
  }
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::HandleEvent(void* tag, bool ok,
                                          const std::vector<EvalJob>& jobs,
                                          Generation* gen, int* done_now) {
  Tag* t = static_cast<Tag*>(tag);
  if (t->type == Tag::kCall) {
    Call* c = static_cast<Call*>(t);
    outstanding_.erase(c);
    return Complete(c, &jobs, gen, done_now);
  }
  return HandleStreamOp(static_cast<StreamOp*>(t), ok, &jobs, gen, done_now);
}

absl::Status RemoteEvaluator::EvaluateAll(
    const std::vector<EvalJob>& jobs, std::vector<GenomeResult>* results,
    const std::function<void(int)>& progress) {
  results->assign(jobs.size(), GenomeResult{});
  Generation gen;
  gen.results = results;
  ++epoch_;
  StartGeneration(jobs, &gen);
  latencies_ms_.clear();
  // What happened since the last generation (a stream that died between
  // generations, say) is handled before the first dispatch.
  for (int events = 0; events < 100000; ++events) {
    void* tag = nullptr;
    bool ok = false;
    if (cq_.AsyncNext(&tag, &ok, std::chrono::system_clock::now()) !=
        grpc::CompletionQueue::GOT_EVENT) {
      break;
    }
    int done_now = -1;
    if (absl::Status st = HandleEvent(tag, ok, jobs, &gen, &done_now);
        !st.ok()) {
      return st;
    }
  }
  {
    absl::MutexLock lock(&mu_);
    last_none_log_ = Clock::now();
  }
  const int total = static_cast<int>(jobs.size());
  int reported = -1;
  auto report = [&](int done_now) {
    if (progress && done_now != reported) {
      reported = done_now;
      progress(done_now);
    }
  };
  while (true) {
    {
      absl::MutexLock lock(&mu_);
      if (gen.done == total) break;
    }
    const auto now = Clock::now();
    MaybeResolve(now);
    StartProbes(now);
    std::vector<int> here;  // jobs only the coordinator can take now
    {
      absl::MutexLock lock(&mu_);
      if (absl::Status st = Dispatch(jobs, &gen, &here); !st.ok()) return st;
      if (absl::Status st = FindStranded(&gen, &here, now); !st.ok()) return st;
    }
    for (int j : here) {
      VLOG(0) << "genome " << j
              << ": no other worker can give its second answer; the "
                 "coordinator computes it";
      auto r = EvaluateHere(jobs[j]);
      if (!r.ok()) return r.status();
      int done_now;
      {
        absl::MutexLock lock(&mu_);
        absl::Status st = Accept(nullptr, j, *std::move(r), jobs, &gen);
        if (!st.ok()) return st;
        done_now = gen.done;
      }
      report(done_now);
    }
    {
      absl::MutexLock lock(&mu_);
      if (gen.done == total) break;
    }
    // One completion, waiting up to 100 ms; then every other one already
    // there, so a thousand workers cost one dispatch pass per batch of
    // completions rather than one per completion.
    auto deadline =
        std::chrono::system_clock::now() + std::chrono::milliseconds(100);
    bool drained = false;  // the queue ran empty
    for (int events = 0; events < 256; ++events) {
      void* tag = nullptr;
      bool ok = false;
      const auto status = cq_.AsyncNext(&tag, &ok, deadline);
      if (status == grpc::CompletionQueue::SHUTDOWN) {
        return absl::CancelledError("completion queue shut down");
      }
      if (status == grpc::CompletionQueue::TIMEOUT) {
        drained = true;
        break;
      }
      deadline = std::chrono::system_clock::now();
      int done_now = -1;
      if (absl::Status st = HandleEvent(tag, ok, jobs, &gen, &done_now);
          !st.ok()) {
        return st;
      }
      if (done_now >= 0) report(done_now);
    }
    // Stream calls are late only when no answer waits in the queue (a unary
    // call's deadline is judged on arrival, by gRPC).
    int done_now = -1;
    if (drained) {
      if (absl::Status st =
              CheckStreamDeadlines(Clock::now(), jobs, &gen, &done_now);
          !st.ok()) {
        return st;
      }
    }
    if (done_now >= 0) report(done_now);
  }
  if (!call_trace_.empty()) {
    // Benchmarks only, after the generation's calls: appended, so a write
    // error costs the trace, never the run.
    if (FILE* f = std::fopen(options_.call_trace_path.c_str(), "a")) {
      for (const auto& e : call_trace_) {
        std::fprintf(f, "%lld %lld %lld %lld\n", static_cast<long long>(e[0]),
                     static_cast<long long>(e[1]), static_cast<long long>(e[2]),
                     static_cast<long long>(e[3]));
      }
      std::fclose(f);
    }
    call_trace_.clear();
  }
  if (!latencies_ms_.empty()) {
    std::sort(latencies_ms_.begin(), latencies_ms_.end());
    auto pct = [&](double q) {
      return latencies_ms_[std::min(
          latencies_ms_.size() - 1,
          static_cast<size_t>(q * latencies_ms_.size()))];
    };
    VLOG(0) << absl::StrFormat(
        "dispatch latency over %d calls: p50 %.2f ms, p99 %.2f ms (calls "
        "on streams: %d, in all)",
        static_cast<int>(latencies_ms_.size()), pct(0.5), pct(0.99),
        static_cast<int>(stream_calls_));
  }
  {
    absl::MutexLock lock(&mu_);
    const int64_t jobs_now = lineage_jobs_ - lineage_jobs_logged_;
    if (jobs_now > 0) {
      VLOG(0) << absl::StrFormat(
          "lineage jobs: %d, mutations replayed %d (%.2f per job); wire %.0f "
          "bytes per job; sent from a genome the worker holds %d (its base "
          "missing %d)",
          static_cast<int>(jobs_now),
          static_cast<int>(replayed_ - replayed_logged_),
          static_cast<double>(replayed_ - replayed_logged_) / jobs_now,
          wire_jobs_ ? static_cast<double>(wire_bytes_) / wire_jobs_ : 0.0,
          static_cast<int>(based_jobs_ - based_jobs_logged_),
          static_cast<int>(base_misses_ - base_misses_logged_));
    }
    lineage_jobs_logged_ = lineage_jobs_;
    replayed_logged_ = replayed_;
    based_jobs_logged_ = based_jobs_;
    base_misses_logged_ = base_misses_;
    // What call sizing works from (call_sizing.h).
    double lo = 0, hi = 0;
    int timed = 0;
    for (const auto& w : workers_) {
      if (w->job_seconds <= 0) continue;
      lo = timed ? std::min(lo, w->job_seconds) : w->job_seconds;
      hi = timed ? std::max(hi, w->job_seconds) : w->job_seconds;
      ++timed;
    }
    if (timed > 0) {
      VLOG(0) << absl::StrFormat(
          "seconds per genome: %.4f on average, %.4f-%.4f over %d timed "
          "workers",
          mean_job_seconds_, lo, hi, timed);
    }
  }
  return absl::OkStatus();
}

v1::WorkerList RemoteEvaluator::Workers() const {
  absl::MutexLock lock(&mu_);
  v1::WorkerList list;
  for (const auto& w : workers_) {
    v1::WorkerStatus* s = list.add_workers();
    s->set_address(w->address);
    s->set_up(w->state == State::kUp);
    s->set_state(StateName(w->state));
    s->set_capacity(w->capacity);
    s->set_in_flight(w->in_flight);
    s->set_evaluations(w->evaluations);
    s->set_failures(w->failures);
    s->set_note(w->note);
    s->set_streaming(options_.use_streams && w->streams);
    s->set_seconds_per_genome(w->job_seconds);
  }
  return list;
}

int RemoteEvaluator::WorkersUp() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(
      std::count_if(workers_.begin(), workers_.end(),
                    [](const auto& w) { return w->state == State::kUp; }));
}

int64_t RemoteEvaluator::Retries() const {
  absl::MutexLock lock(&mu_);
  return retries_;
}

int64_t RemoteEvaluator::Verifications() const {
  absl::MutexLock lock(&mu_);
  return verifications_;
}

std::string RemoteEvaluator::Note() const {
  absl::MutexLock lock(&mu_);
  return !waiting_.empty() ? waiting_ : warning_;
}

std::string RemoteEvaluator::Warning() const {
  absl::MutexLock lock(&mu_);
  return warning_;
}

void RemoteEvaluator::Counters(EvaluatorCounters* out) const {
  absl::MutexLock lock(&mu_);
  out->lineage_jobs = lineage_jobs_;
  out->mutations_replayed = replayed_;
  out->wire_bytes = wire_bytes_;
  out->wire_jobs = wire_jobs_;
  out->based_jobs = based_jobs_;
  out->base_misses = base_misses_;
  out->latency = latency_;
}

int64_t RemoteEvaluator::Mismatches() const {
  absl::MutexLock lock(&mu_);
  return mismatches_;
}

}  // namespace mlin
