#include "coordinator/remote_evaluator.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <sys/socket.h>

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/experiment_config.h"
#include "glog/logging.h"
#include "proto/grpc_util.h"
#include "worker/evaluation_service.h"

namespace mlin {

std::vector<std::string> ResolveTargets(
    const std::vector<std::string>& targets) {
  std::vector<std::string> out;
  for (const std::string& t : targets) {
    const size_t colon = t.rfind(':');
    if (colon == std::string::npos) {
      LOG(ERROR) << "worker target '" << t << "' has no port (host:port)";
      continue;
    }
    std::string host = t.substr(0, colon);
    const std::string port = t.substr(colon + 1);
    if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
      out.push_back(t);  // an IPv6 literal
      continue;
    }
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
        for (auto& a : found) {
          if (std::find(out.begin(), out.end(), a) == out.end())
            out.push_back(a);
        }
        break;  // IPv4 found: do not add the same host's IPv6 twice
      }
    }
  }
  return out;
}

struct RemoteEvaluator::Call {
  enum Kind { kEvaluate, kProbe } kind;
  std::chrono::steady_clock::time_point started =
      std::chrono::steady_clock::now();
  Worker* worker = nullptr;
  int job = -1;
  uint64_t epoch = 0;
  grpc::ClientContext ctx;
  grpc::Status status;
  v1::EvaluateResponse response;
  v1::WorkerInfo info;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::EvaluateResponse>>
      eval_rpc;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::WorkerInfo>> info_rpc;
};

RemoteEvaluator::RemoteEvaluator(Options options)
    : options_(std::move(options)) {
  ExportLifetime(options_.lifetime).SerializeToString(&lifetime_bytes_);
  // ~10 ms per 1,000 steps of one task on one core (with a PPO update),
  // generously: the deadline is a multiple of this.
  expected_seconds_per_task_ = 1e-5 * options_.lifetime.exploration_steps;
  MaybeResolve(Clock::now());
}

RemoteEvaluator::~RemoteEvaluator() {
  for (Call* c : outstanding_) c->ctx.TryCancel();
  cq_.Shutdown();
  void* tag;
  bool ok;
  while (cq_.Next(&tag, &ok)) {
    Call* c = static_cast<Call*>(tag);
    outstanding_.erase(c);
    delete c;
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
  std::lock_guard<std::mutex> lock(mu_);
  for (const std::string& a : addresses) {
    const bool known =
        std::any_of(workers_.begin(), workers_.end(),
                    [&](const auto& w) { return w->address == a; });
    if (known) continue;
    auto w = std::make_unique<Worker>();
    w->address = a;
    w->stub = v1::Worker::NewStub(MakeChannel(a, kMaxMessageBytes));
    LOG(INFO) << "worker " << a << " discovered";
    workers_.push_back(std::move(w));
  }
}

void RemoteEvaluator::StartProbes(Clock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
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
    c->info_rpc->Finish(&c->info, &c->status, c);
    outstanding_.insert(c);
  }
}

void RemoteEvaluator::StartEvaluate(Worker* w, int job, const EvalJob& spec) {
  auto* c = new Call;
  c->kind = Call::kEvaluate;
  c->worker = w;
  c->job = job;
  c->epoch = epoch_;
  v1::EvaluateRequest req;
  req.mutable_lifetime()->ParseFromString(lifetime_bytes_);
  ToProto(*spec.genome, spec.tasks, static_cast<uint64_t>(job), req.add_jobs());
  const double deadline_s =
      options_.min_deadline_s + 50.0 * expected_seconds_per_task_ *
                                    static_cast<double>(spec.tasks.size());
  c->ctx.set_deadline(
      std::chrono::system_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(1000 * deadline_s)));
  c->eval_rpc = w->stub->PrepareAsyncEvaluate(&c->ctx, req, &cq_);
  c->eval_rpc->StartCall();
  c->eval_rpc->Finish(&c->response, &c->status, c);
  outstanding_.insert(c);
  ++w->in_flight;
}

void RemoteEvaluator::MarkFailed(Worker* w, const std::string& why,
                                 Clock::time_point now) {
  ++w->failures;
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

absl::Status RemoteEvaluator::EvaluateAll(
    const std::vector<EvalJob>& jobs, std::vector<GenomeResult>* results,
    const std::function<void(int)>& progress) {
  results->assign(jobs.size(), GenomeResult{});
  std::deque<int> pending;
  for (size_t i = 0; i < jobs.size(); ++i)
    pending.push_back(static_cast<int>(i));
  std::vector<bool> have(jobs.size(), false);
  std::vector<int> attempts(jobs.size(), 0);
  int done = 0;
  ++epoch_;
  latencies_ms_.clear();
  Clock::time_point last_none_log{};
  while (done < static_cast<int>(jobs.size())) {
    const auto now = Clock::now();
    MaybeResolve(now);
    StartProbes(now);
    {
      std::lock_guard<std::mutex> lock(mu_);
      bool progressed = true;
      // Round-robin one call at a time so load spreads over workers.
      while (!pending.empty() && progressed) {
        progressed = false;
        for (auto& w : workers_) {
          if (pending.empty()) break;
          if (w->state != State::kUp || w->in_flight >= w->capacity) continue;
          const int job = pending.front();
          pending.pop_front();
          StartEvaluate(w.get(), job, jobs[job]);
          progressed = true;
        }
      }
      const bool any_up =
          std::any_of(workers_.begin(), workers_.end(),
                      [](const auto& w) { return w->state == State::kUp; });
      if (!any_up && now - last_none_log > std::chrono::seconds(10)) {
        last_none_log = now;
        LOG(WARNING) << "no worker is alive (" << workers_.size() << " known); "
                     << jobs.size() - done << " evaluations wait for one";
      }
    }
    void* tag = nullptr;
    bool ok = false;
    const auto status = cq_.AsyncNext(
        &tag, &ok,
        std::chrono::system_clock::now() + std::chrono::milliseconds(100));
    if (status == grpc::CompletionQueue::SHUTDOWN) {
      return absl::CancelledError("completion queue shut down");
    }
    if (status == grpc::CompletionQueue::TIMEOUT) continue;
    Call* c = static_cast<Call*>(tag);
    outstanding_.erase(c);
    std::unique_ptr<Call> owned(c);
    Worker* w = c->worker;
    const auto t = Clock::now();
    // Lock order: never call out (progress) while holding mu_; readers of
    // the monitor take its lock and then ours.
    std::unique_lock<std::mutex> lock(mu_);
    if (c->kind == Call::kProbe) {
      w->probe_in_flight = false;
      if (!c->status.ok()) {
        MarkFailed(w, absl::StrCat("probe: ", c->status.error_message()), t);
        continue;
      }
      if (c->info.numerics_hash() != options_.local.numerics_hash() ||
          c->info.isa() != options_.local.isa()) {
        w->state = State::kRefused;
        w->next_probe = t + std::chrono::seconds(60);
        w->note = absl::StrFormat(
            "refused: numerics fingerprint differs (worker %s hash %016x; "
            "coordinator %s hash %016x)",
            c->info.isa(), c->info.numerics_hash(), options_.local.isa(),
            options_.local.numerics_hash());
        LOG(ERROR) << "worker " << w->address << " " << w->note
                   << ": mixed builds would break bit-identical results";
        continue;
      }
      // consecutive_failures is reset by a successful evaluation only: a
      // worker that answers probes but fails every call keeps backing off.
      w->capacity = std::max(1, c->info.threads());
      w->next_check =
          t + std::chrono::duration_cast<Clock::duration>(
                  std::chrono::duration<double>(options_.recheck_interval_s));
      w->note.clear();
      if (w->state != State::kUp) {
        LOG(INFO) << "worker " << w->address << " up, capacity " << w->capacity;
      }
      w->state = State::kUp;
      continue;
    }
    --w->in_flight;
    if (c->epoch != epoch_)
      continue;  // from an earlier EvaluateAll that failed
    const bool valid =
        c->status.ok() && c->response.results_size() == 1 &&
        c->response.results(0).id() == static_cast<uint64_t>(c->job) &&
        c->response.results(0).tasks_size() ==
            static_cast<int>(jobs[c->job].tasks.size());
    if (!valid) {
      if (c->status.error_code() == grpc::StatusCode::INVALID_ARGUMENT) {
        return absl::InvalidArgumentError(
            absl::StrCat("worker ", w->address, " rejected genome ", c->job,
                         ": ", c->status.error_message()));
      }
      ++retries_;
      if (++attempts[c->job] >= options_.max_attempts) {
        return absl::UnavailableError(absl::StrCat(
            "genome ", c->job, " failed ", attempts[c->job],
            " times on the workers; last: ", c->status.error_message()));
      }
      pending.push_front(c->job);
      MarkFailed(w,
                 c->status.ok() ? "malformed response"
                                : absl::StrCat(c->status.error_code(), " ",
                                               c->status.error_message()),
                 t);
      continue;
    }
    if (have[c->job]) continue;  // never count a genome twice
    const v1::GenomeResult& r = c->response.results(0);
    GenomeResult& out = (*results)[c->job];
    out.fitness = r.fitness();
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
      q.final_distance = p.final_distance();
    }
    have[c->job] = true;
    latencies_ms_.push_back(
        std::chrono::duration<double, std::milli>(t - c->started).count());
    ++w->evaluations;
    w->consecutive_failures = 0;
    ++done;
    lock.unlock();
    if (progress) progress(done);
  }
  if (!latencies_ms_.empty()) {
    std::sort(latencies_ms_.begin(), latencies_ms_.end());
    auto pct = [&](double q) {
      return latencies_ms_[std::min(
          latencies_ms_.size() - 1,
          static_cast<size_t>(q * latencies_ms_.size()))];
    };
    VLOG(0) << absl::StrFormat(
        "dispatch latency over %d calls: p50 %.2f ms, p99 %.2f ms",
        static_cast<int>(latencies_ms_.size()), pct(0.5), pct(0.99));
  }
  return absl::OkStatus();
}

v1::WorkerList RemoteEvaluator::Workers() const {
  std::lock_guard<std::mutex> lock(mu_);
  v1::WorkerList list;
  for (const auto& w : workers_) {
    v1::WorkerStatus* s = list.add_workers();
    s->set_address(w->address);
    s->set_up(w->state == State::kUp);
    s->set_capacity(w->capacity);
    s->set_in_flight(w->in_flight);
    s->set_evaluations(w->evaluations);
    s->set_failures(w->failures);
    s->set_note(w->note);
  }
  return list;
}

int RemoteEvaluator::WorkersUp() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(
      std::count_if(workers_.begin(), workers_.end(),
                    [](const auto& w) { return w->state == State::kUp; }));
}

int64_t RemoteEvaluator::Retries() const {
  std::lock_guard<std::mutex> lock(mu_);
  return retries_;
}

}  // namespace mlin
