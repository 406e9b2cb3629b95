#include "coordinator/remote_evaluator.h"

#include <algorithm>
#include <chrono>
#include <utility>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "glog/logging.h"

namespace mlin {

using dispatch::WorkerState;

namespace {

dispatch::WorkerPool::Options PoolOptions(const RemoteEvaluator::Options& o) {
  dispatch::WorkerPool::Options p;
  p.resolve_interval_s = o.resolve_interval_s;
  p.max_backoff_s = o.max_backoff_s;
  p.recheck_interval_s = o.recheck_interval_s;
  p.local = o.local;
  return p;
}

}  // namespace

RemoteEvaluator::RemoteEvaluator(Options options)
    : options_(std::move(options)),
      run_(dispatch::MakeRunConfig(options_.lifetime)),
      pool_(PoolOptions(options_)) {
  if (options_.broker) {
    broker_id_ = options_.broker->Register(options_.run_name, options_.share);
  }
  MaybeResolve(Clock::now());
}

// The transport (destroyed first) cancels and drains every call.
RemoteEvaluator::~RemoteEvaluator() {
  if (options_.broker) options_.broker->Unregister(broker_id_);
}

void RemoteEvaluator::ApplyBroker(Generation* gen) {
  dispatch::SlotBroker& broker = *options_.broker;
  std::vector<dispatch::SlotBroker::WorkerView> up;
  std::vector<Worker*> up_workers;
  for (auto& w : pool_.workers()) {
    std::string why;
    if (w->state == WorkerState::kQuarantined) {
      broker.Quarantine(w->address, w->instance, w->note);
      continue;
    }
    if (broker.Quarantined(w->address, w->instance, &why)) {
      verifier_.Quarantine(w.get(), absl::StrCat("by another run: ", why), gen);
      continue;
    }
    if (w->state != WorkerState::kUp) continue;
    up.push_back({w->address, w->slots});
    up_workers.push_back(w.get());
  }
  std::vector<int> grants;
  const int demand = static_cast<int>(gen->jobs.size()) - gen->done;
  broker.Update(broker_id_, demand, up, &grants);
  for (size_t i = 0; i < up_workers.size(); ++i) {
    up_workers[i]->excluded = grants[i] == 0;
    up_workers[i]->capacity = grants[i] > 0 ? grants[i] : up_workers[i]->slots;
    up_workers[i]->grant = grants[i];
  }
}

void RemoteEvaluator::MaybeResolve(Clock::time_point now) {
  {
    absl::MutexLock lock(&mu_);
    if (!pool_.ResolveDue(now)) return;
  }
  // DNS outside the lock: the monitors read on meanwhile.
  const std::vector<std::string> addresses = ResolveTargets(options_.targets);
  absl::MutexLock lock(&mu_);
  pool_.AddAddresses(addresses);
}

void RemoteEvaluator::StartProbes(Clock::time_point now) {
  absl::MutexLock lock(&mu_);
  for (Worker* w : pool_.DueProbes(now)) {
    transport_.StartProbe(w, options_.probe_timeout_s);
  }
}

absl::Status RemoteEvaluator::StartCall(Worker* w, std::vector<int> batch,
                                        Generation* gen) {
  const dispatch::RunConfig& run = *gen->run;
  if (!run.lifetime_status.ok()) return run.lifetime_status;
  v1::EvaluateRequest* req = transport_.NewRequest();
  *req->mutable_lifetime() = run.lifetime_proto;
  // Not validated here: the worker validates, and a refusal is checked
  // against the coordinator's own validation then (ValidateOwnRequest).
  std::vector<const LineageNode*> bases =
      dispatch::Scheduler::BasesFor(batch, *gen, *w, &based_jobs_);
  const int64_t tasks = dispatch::EncodeJobs(batch, *gen->specs, bases, req);
  for (int j : batch) gen->jobs[j].busy_on.push_back(w);
  auto c = std::make_unique<Call>();
  c->bases = std::move(bases);
  c->kind = Call::kEvaluate;
  c->worker = w;
  c->epoch = gen->epoch;
  const int n = static_cast<int>(batch.size());
  const double deadline_s = dispatch::CallDeadlineSeconds(
      w->in_flight, n, w->capacity, tasks, options_.min_deadline_s,
      run.expected_seconds_per_task);
  const dispatch::SentCall sent = scheduler_.NoteSent(w, n, c->started);
  c->sent_idle = sent.idle;
  c->capacity = sent.capacity;
  c->untimed = sent.untimed;
  wire_jobs_ += n;
  c->jobs = std::move(batch);
  return transport_.Send(std::move(c), req, deadline_s,
                         options_.use_streams && w->streams, &wire_bytes_);
}

absl::Status RemoteEvaluator::Dispatch(Generation* gen) {
  absl::Status failed;
  scheduler_.Dispatch(pool_, options_.max_jobs_per_call, gen,
                      [&](Worker* w, std::vector<int> batch)
                          ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
                            failed = StartCall(w, std::move(batch), gen);
                            return failed.ok();
                          });
  return failed;
}

absl::Status RemoteEvaluator::FindStranded(Generation* gen,
                                           std::vector<int>* here,
                                           Clock::time_point now) {
  if (pool_.AllQuarantined()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "every worker is quarantined (", pool_.Notes(),
        "): no answer can be trusted; fix or replace the workers and resume"));
  }
  scheduler_.FindStranded(pool_, gen, here);
  const int total = static_cast<int>(gen->jobs.size());
  pool_.UpdateWaiting(here->empty(), total - gen->done, now);
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::Complete(std::unique_ptr<Call> c, Generation* gen,
                                       int* done_now) {
  const auto t = Clock::now();
  {
    // Lock order: never call out (progress) while holding mu_; readers of
    // the monitor take its lock and then ours.
    absl::MutexLock lock(&mu_);
    if (c->kind == Call::kProbe) {
      HandleProbe(*c, t, gen);
    } else {
      absl::Status st = HandleEvaluate(*c, t, gen);
      if (!st.ok()) return st;
    }
    *done_now = gen->done;
  }
  transport_.Recycle(std::move(c->response));
  return absl::OkStatus();
}

void RemoteEvaluator::HandleProbe(const Call& c, Clock::time_point t,
                                  Generation* gen) {
  Worker* w = c.worker;
  const dispatch::WorkerPool::ProbeOutcome out =
      pool_.ApplyProbe(w, c.status, c.info, *gen->run, t);
  if (out.new_instance) scheduler_.ForgetWorker(w);
  if (out.drop_answers) dispatch::Verifier::DropAnswers(w, gen);
}

absl::Status RemoteEvaluator::HandleEvaluate(const Call& c, Clock::time_point t,
                                             Generation* gen) {
  Worker* w = c.worker;
  pool_.CallEnded(w, static_cast<int>(c.jobs.size()), c.untimed, t);
  if (c.epoch != epoch_) return absl::OkStatus();  // an earlier EvaluateAll
  for (int j : c.jobs) {
    auto& busy_on = gen->jobs[j].busy_on;
    auto busy = std::find(busy_on.begin(), busy_on.end(), w);
    if (busy != busy_on.end()) busy_on.erase(busy);
  }
  if (w->state == WorkerState::kQuarantined) {
    for (int j : c.jobs) gen->Refill(j);  // its answers are not wanted any more
    return absl::OkStatus();
  }
  if (!c.status.ok()) return HandleFailedCall(c, t, gen);
  return HandleAnswers(c, t, gen);
}

absl::Status RemoteEvaluator::HandleFailedCall(const Call& c,
                                               Clock::time_point t,
                                               Generation* gen) {
  Worker* w = c.worker;
  const grpc::StatusCode code = c.status.error_code();
  const bool all_settled =
      std::all_of(c.jobs.begin(), c.jobs.end(),
                  [&](int j) { return gen->jobs[j].settled; });
  if (all_settled) return absl::OkStatus();  // a redundant call failed
  if (code == grpc::StatusCode::INVALID_ARGUMENT ||
      code == grpc::StatusCode::DATA_LOSS) {
    return HandleRefusal(c, gen);
  }
  ++retries_;
  if (code == grpc::StatusCode::RESOURCE_EXHAUSTED) {
    // Back-pressure, not a failure: try it again shortly, without counting
    // an attempt or growing the back-off.
    pool_.MarkBusy(w, c.status.error_message(), t);
  } else {
    for (int j : c.jobs) {
      Generation::Job& s = gen->jobs[j];
      if (s.settled) continue;
      if (++s.attempts >= options_.max_attempts) {
        return absl::UnavailableError(absl::StrCat(
            "genome ", j, " failed ", s.attempts,
            " times on the workers; last: ", c.status.error_message()));
      }
    }
    pool_.MarkFailed(w, absl::StrCat(code, " ", c.status.error_message()), t);
  }
  for (int j : c.jobs) gen->Refill(j);
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::HandleRefusal(const Call& c, Generation* gen) {
  Worker* w = c.worker;
  const grpc::StatusCode code = c.status.error_code();
  const std::vector<EvalJob>& jobs = *gen->specs;
  // INVALID_ARGUMENT: the coordinator's own validation of the request
  // decides whose fault it is (its own ends the run).
  if (code == grpc::StatusCode::INVALID_ARGUMENT) {
    if (absl::Status own =
            dispatch::ValidateOwnRequest(c.jobs, c.bases, jobs, *gen->run);
        !own.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(own.message(), " (", w->address,
                       " refused it: ", c.status.error_message(), ")"));
    }
  }
  // DATA_LOSS: its rebuild of a lineage hashes otherwise than the lineage
  // says. The coordinator's own rebuild decides who is wrong. Every lineage
  // job of the call whose stored hashes a rebuild checks (the worker's
  // message names one; all are cheap beside a lifetime).
  if (code == grpc::StatusCode::DATA_LOSS) {
    for (int j : c.jobs) {
      const LineageNode* n = jobs[j].lineage;
      if (!n || !(n->built || (n->parent && n->parent->built))) continue;
      mu_.Unlock();
      auto built = arbiter_.Rebuild(jobs[j]);
      mu_.Lock();
      if (!built.ok()) return built.status();
    }
  }
  verifier_.Quarantine(
      w,
      absl::StrCat(code == grpc::StatusCode::DATA_LOSS
                       ? "its rebuild of a lineage disagrees with the "
                         "coordinator's: "
                       : "it refused a request that passes the "
                         "coordinator's validation: ",
                   c.status.error_message()),
      gen);
  for (int j : c.jobs) gen->Refill(j);
  return absl::OkStatus();
}

absl::StatusOr<GenomeResult> RemoteEvaluator::EvaluateHereUnlocked(
    const Generation& gen, int j) {
  mu_.Unlock();
  auto computed = arbiter_.Evaluate((*gen.specs)[j]);
  mu_.Lock();
  return computed;
}

absl::Status RemoteEvaluator::HandleAnswers(const Call& c, Clock::time_point t,
                                            Generation* gen) {
  Worker* w = c.worker;
  const std::vector<EvalJob>& jobs = *gen->specs;
  std::vector<GenomeResult> answers;
  dispatch::AnswerCounts counts;
  absl::Status fault = dispatch::CheckAnswers(
      *c.response, c.jobs, c.bases, jobs, *gen->run, &answers, &counts);
  // The answers checked before a fault count too.
  replayed_ += counts.mutations_replayed;
  lineage_jobs_ += counts.lineage_jobs;
  if (!fault.ok()) {
    verifier_.Quarantine(w, std::string(fault.message()), gen);
    for (int j : c.jobs) gen->Refill(j);
    return absl::OkStatus();
  }
  transport_.NoteAnswered(epoch_, c, t, !options_.call_trace_path.empty());
  const double latency_s = std::chrono::duration<double>(t - c.started).count();
  latency_.Add(latency_s);
  w->consecutive_failures = 0;
  auto here = [&](int j) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return EvaluateHereUnlocked(*gen, j);
  };
  int missed = 0;
  for (size_t k = 0; k < c.jobs.size(); ++k) {
    const int j = c.jobs[k];
    if (c.response->results(static_cast<int>(k)).base_missing()) {
      // Its worker no longer holds the base (evicted, or restarted): not a
      // fault (CheckAnswers allowed it); it goes again, whole, to whoever
      // takes it next.
      ++missed;
      ++base_misses_;
      // It took no slot: the worker's fill since it became busy is less.
      w->busy_jobs = std::max(0, w->busy_jobs - 1);
      gen->jobs[j].whole = true;
      gen->Refill(j);
      continue;
    }
    ++w->evaluations;
    if (jobs[j].lineage) scheduler_.NoteHolder(jobs[j].lineage->key, w);
    absl::Status st = verifier_.Accept(w, j, std::move(answers[k]), gen, here);
    if (!st.ok()) return st;
    if (w->state == WorkerState::kQuarantined) break;  // the audit caught it
  }
  // Its timing, once its answers are believed (a liar's is not wanted), and
  // only if it computed every job it carried.
  if (missed == 0 && w->state != WorkerState::kQuarantined) {
    dispatch::SentCall sent;
    sent.idle = c.sent_idle;
    sent.capacity = c.capacity;
    sent.untimed = c.untimed;
    scheduler_.NoteAnswered(w, sent, static_cast<int>(c.jobs.size()),
                            latency_s);
  }
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::HandleEvent(void* tag, bool ok, Generation* gen,
                                          int* done_now) {
  return transport_.HandleEvent(tag, ok, [&](std::unique_ptr<Call> c) {
    return Complete(std::move(c), gen, done_now);
  });
}

absl::Status RemoteEvaluator::BeginGeneration(
    const std::vector<EvalJob>& jobs, std::vector<GenomeResult>* results,
    Generation* gen) {
  results->assign(jobs.size(), GenomeResult{});
  gen->results = results;
  gen->specs = &jobs;
  gen->run = &run_;
  gen->epoch = ++epoch_;
  {
    absl::MutexLock lock(&mu_);
    scheduler_.StartGeneration(pool_, gen);
  }
  transport_.StartGeneration();
  // What happened since the last generation (a stream that died between
  // generations, say) is handled before the first dispatch.
  for (int events = 0; events < 100000; ++events) {
    void* tag = nullptr;
    bool ok = false;
    if (transport_.Next(std::chrono::system_clock::now(), &tag, &ok) !=
        dispatch::Transport::Wait::kEvent) {
      break;
    }
    int done_now = -1;
    if (absl::Status st = HandleEvent(tag, ok, gen, &done_now); !st.ok()) {
      return st;
    }
  }
  absl::MutexLock lock(&mu_);
  pool_.ResetNoneLog(Clock::now());
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::DispatchRound(
    Generation* gen, const std::function<void(int)>& report) {
  const auto now = Clock::now();
  MaybeResolve(now);
  StartProbes(now);
  std::vector<int> here;  // jobs only the coordinator can take now
  {
    absl::MutexLock lock(&mu_);
    if (options_.broker) ApplyBroker(gen);
    if (absl::Status st = Dispatch(gen); !st.ok()) return st;
    if (absl::Status st = FindStranded(gen, &here, now); !st.ok()) return st;
  }
  for (int j : here) {
    VLOG(0) << "genome " << j
            << ": no other worker can give its second answer; the "
               "coordinator computes it";
    auto r = arbiter_.Evaluate((*gen->specs)[j]);
    if (!r.ok()) return r.status();
    int done_now;
    {
      absl::MutexLock lock(&mu_);
      auto evaluate_here = [&](int k) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
        return EvaluateHereUnlocked(*gen, k);
      };
      absl::Status st =
          verifier_.Accept(nullptr, j, *std::move(r), gen, evaluate_here);
      if (!st.ok()) return st;
      done_now = gen->done;
    }
    report(done_now);
  }
  return absl::OkStatus();
}

absl::Status RemoteEvaluator::WaitForEvents(
    Generation* gen, const std::function<void(int)>& report) {
  // One completion, waiting up to 100 ms; then every other one already
  // there, so a thousand workers cost one dispatch pass per batch of
  // completions rather than one per completion.
  auto deadline =
      std::chrono::system_clock::now() + std::chrono::milliseconds(100);
  bool drained = false;  // the queue ran empty
  for (int events = 0; events < 256; ++events) {
    void* tag = nullptr;
    bool ok = false;
    const auto status = transport_.Next(deadline, &tag, &ok);
    if (status == dispatch::Transport::Wait::kShutdown) {
      return absl::CancelledError("completion queue shut down");
    }
    if (status == dispatch::Transport::Wait::kTimeout) {
      drained = true;
      break;
    }
    deadline = std::chrono::system_clock::now();
    int done_now = -1;
    if (absl::Status st = HandleEvent(tag, ok, gen, &done_now); !st.ok()) {
      return st;
    }
    if (done_now >= 0) report(done_now);
  }
  // Stream calls are late only when no answer waits in the queue (a unary
  // call's deadline is judged on arrival, by gRPC).
  int done_now = -1;
  if (drained) {
    if (absl::Status st = transport_.CheckStreamDeadlines(
            Clock::now(),
            [&](std::unique_ptr<Call> c) {
              return Complete(std::move(c), gen, &done_now);
            });
        !st.ok()) {
      return st;
    }
  }
  if (done_now >= 0) report(done_now);
  return absl::OkStatus();
}

void RemoteEvaluator::EndGeneration() {
  transport_.FlushTrace(options_.call_trace_path);
  transport_.LogLatencies();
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
  scheduler_.LogTimings(pool_);
}

absl::Status RemoteEvaluator::EvaluateAll(
    const std::vector<EvalJob>& jobs, std::vector<GenomeResult>* results,
    const std::function<void(int)>& progress) {
  Generation gen;
  // A run sharing the fleet wants no slots once its generation is in (nor
  // when it failed): they go to the other runs while it breeds.
  absl::Cleanup release = [this] {
    if (options_.broker) options_.broker->SetDemand(broker_id_, 0);
  };
  if (absl::Status st = BeginGeneration(jobs, results, &gen); !st.ok()) {
    return st;
  }
  const int total = static_cast<int>(jobs.size());
  int reported = -1;
  const std::function<void(int)> report = [&](int done_now) {
    if (progress && done_now != reported) {
      reported = done_now;
      progress(done_now);
    }
  };
  auto finished = [&] {
    absl::MutexLock lock(&mu_);
    return gen.done == total;
  };
  while (!finished()) {
    if (options_.cancel && options_.cancel->load()) {
      return absl::CancelledError("the run was cancelled");
    }
    if (absl::Status st = DispatchRound(&gen, report); !st.ok()) return st;
    if (finished()) break;
    if (absl::Status st = WaitForEvents(&gen, report); !st.ok()) return st;
  }
  EndGeneration();
  return absl::OkStatus();
}

v1::WorkerList RemoteEvaluator::Workers() const {
  absl::MutexLock lock(&mu_);
  v1::WorkerList list;
  pool_.Export(options_.use_streams, &list);
  return list;
}

int RemoteEvaluator::WorkersUp() const {
  absl::MutexLock lock(&mu_);
  return pool_.CountUp();
}

int64_t RemoteEvaluator::Retries() const {
  absl::MutexLock lock(&mu_);
  return retries_;
}

int64_t RemoteEvaluator::Verifications() const {
  absl::MutexLock lock(&mu_);
  return verifier_.verifications();
}

std::string RemoteEvaluator::Note() const {
  absl::MutexLock lock(&mu_);
  return !pool_.waiting().empty() ? pool_.waiting() : verifier_.warning();
}

std::string RemoteEvaluator::Warning() const {
  absl::MutexLock lock(&mu_);
  return verifier_.warning();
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
  return verifier_.mismatches();
}

}  // namespace mlin
