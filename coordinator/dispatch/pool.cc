#include "coordinator/dispatch/pool.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <sys/socket.h>

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/evolution/lineage.h"
#include "glog/logging.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"

namespace mlin {

namespace {

// One host's addresses of one family, as host:port (IPv6 as [a]:p).
std::vector<std::string> Lookup(const std::string& host,
                                const std::string& port, int family) {
  std::vector<std::string> found;
  addrinfo hints{};
  hints.ai_family = family;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (getaddrinfo(host.c_str(), port.c_str(), &hints, &res) != 0) return found;
  for (addrinfo* p = res; p; p = p->ai_next) {
    char buf[INET6_ADDRSTRLEN] = {};
    if (family == AF_INET) {
      inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(p->ai_addr)->sin_addr,
                buf, sizeof buf);
      found.push_back(absl::StrCat(buf, ":", port));
    } else {
      inet_ntop(AF_INET6,
                &reinterpret_cast<sockaddr_in6*>(p->ai_addr)->sin6_addr, buf,
                sizeof buf);
      found.push_back(absl::StrCat("[", buf, "]:", port));
    }
  }
  freeaddrinfo(res);
  return found;
}

}  // namespace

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
      const std::vector<std::string> found = Lookup(host, port, family);
      if (found.empty()) continue;
      resolved = true;
      for (auto& a : found) {
        if (std::find(out.begin(), out.end(), a) == out.end()) out.push_back(a);
      }
      break;  // IPv4 found: do not add the same host's IPv6 twice
    }
    if (!resolved && unresolved) unresolved->push_back(t);
  }
  return out;
}

namespace dispatch {

const char* StateName(WorkerState s) {
  switch (s) {
    case WorkerState::kNew:
      return "new";
    case WorkerState::kProbing:
      return "probing";
    case WorkerState::kUp:
      return "up";
    case WorkerState::kDown:
      return "down";
    case WorkerState::kRefused:
      return "refused";
    case WorkerState::kQuarantined:
      return "quarantined";
  }
  return "?";
}

bool SameProcess(const Worker* a, const Worker* b) {
  return a == b || (a->instance != 0 && a->instance == b->instance);
}

void QuarantineWorker(Worker* w, const std::string& why) {
  if (w->state != WorkerState::kQuarantined) {
    LOG(ERROR) << "worker " << w->address << " quarantined for the run: " << why
               << "; its answers of this generation are recomputed";
  }
  w->state = WorkerState::kQuarantined;
  w->note = absl::StrCat("quarantined: ", why);
}

WorkerPool::WorkerPool(Options options) : options_(std::move(options)) {}

bool WorkerPool::ResolveDue(Clock::time_point now) {
  if (last_resolve_ != Clock::time_point{} &&
      now - last_resolve_ <
          std::chrono::duration<double>(options_.resolve_interval_s)) {
    return false;
  }
  last_resolve_ = now;
  return true;
}

void WorkerPool::AddAddresses(const std::vector<std::string>& addresses) {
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

std::vector<Worker*> WorkerPool::DueProbes(Clock::time_point now) {
  std::vector<Worker*> due_now;
  for (auto& w : workers_) {
    if (w->probe_in_flight) continue;
    bool due = false;
    switch (w->state) {
      case WorkerState::kNew:
        due = true;
        break;
      case WorkerState::kDown:
      case WorkerState::kRefused:  // a fixed worker at the same address may
                                   // return
        due = now >= w->next_probe;
        break;
      case WorkerState::kUp:  // re-check the numerics: the process may have
                              // changed
        due = now >= w->next_check;
        break;
      case WorkerState::kProbing:
      case WorkerState::kQuarantined:  // for the rest of the run
        break;
    }
    if (!due) continue;
    if (w->state != WorkerState::kUp) w->state = WorkerState::kProbing;
    w->probe_in_flight = true;
    due_now.push_back(w.get());
  }
  return due_now;
}

WorkerPool::ProbeOutcome WorkerPool::Refuse(Worker* w, std::string note,
                                            const char* consequence,
                                            Clock::time_point t) {
  w->state = WorkerState::kRefused;
  w->next_probe = t + std::chrono::seconds(60);
  w->note = std::move(note);
  LOG(ERROR) << "worker " << w->address << " " << w->note << consequence;
  // It may have changed mid-generation: what it said is not trusted.
  ProbeOutcome out;
  out.drop_answers = true;
  return out;
}

std::string WorkerPool::EnvironmentMismatch(const v1::WorkerInfo& info,
                                            const RunConfig& run) const {
  // A run on another environment than the navigation task needs the worker
  // to have it, with the same arithmetic (common/evolution/numerics.h
  // EnvFingerprint).
  if (run.lifetime.env_kind == EnvKind::kNav2d) return "";
  const std::string name = run.lifetime.env_info().name;
  const v1::EnvironmentInfo* mine = nullptr;
  const v1::EnvironmentInfo* theirs = nullptr;
  for (const v1::EnvironmentInfo& e : options_.local.environments()) {
    if (e.name() == name) mine = &e;
  }
  for (const v1::EnvironmentInfo& e : info.environments()) {
    if (e.name() == name) theirs = &e;
  }
  if (mine != nullptr && theirs != nullptr &&
      theirs->fingerprint() == mine->fingerprint() &&
      theirs->param_count() == mine->param_count()) {
    return "";
  }
  return theirs == nullptr
             ? absl::StrCat("refused: it has no environment ", name,
                            " (an older build?)")
             : absl::StrFormat(
                   "refused: environment %s differs (worker: fingerprint "
                   "%016x, %d parameters%s; coordinator: %016x, %d%s)",
                   name, theirs->fingerprint(), theirs->param_count(),
                   theirs->engine().empty()
                       ? ""
                       : absl::StrCat(", ", theirs->engine()),
                   mine ? mine->fingerprint() : 0,
                   mine ? mine->param_count() : 0,
                   mine && !mine->engine().empty()
                       ? absl::StrCat(", ", mine->engine())
                       : "");
}

WorkerPool::ProbeOutcome WorkerPool::ApplyProbe(Worker* w,
                                                const grpc::Status& status,
                                                const v1::WorkerInfo& info,
                                                const RunConfig& run,
                                                Clock::time_point t) {
  w->probe_in_flight = false;
  ProbeOutcome out;
  if (w->state == WorkerState::kQuarantined) return out;
  if (!status.ok()) {
    const bool silent =
        status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED ||
        status.error_code() == grpc::StatusCode::UNAVAILABLE;
    MarkFailed(
        w,
        absl::StrCat("probe: ", status.error_message(),
                     silent ? (TlsEnabled() ? " (is it up, with a certificate "
                                              "from this run's CA?)"
                                            : " (is it up? if it runs with "
                                              "mutual TLS, so must the "
                                              "coordinator)")
                            : ""),
        t);
    return out;
  }
  // The numerics fingerprint is a constant of the source tree (every CPU
  // and dispatch path computes the same bits, common/evolution/numerics.h),
  // so a different one means a different numerics version: an older or
  // newer build. The ISA and kernels are reported, not compared.
  const v1::WorkerInfo& local = options_.local;
  if (info.numerics_hash() != local.numerics_hash() ||
      info.protocol() != local.protocol()) {
    return Refuse(
        w,
        absl::StrFormat(
            "refused: %s differs (worker: numerics v%d fingerprint %016x "
            "protocol %d, %s; coordinator: numerics v%d fingerprint %016x "
            "protocol %d, %s)",
            info.protocol() != local.protocol() ? "wire protocol"
                                                : "numerics fingerprint",
            info.numerics_version(), info.numerics_hash(), info.protocol(),
            info.isa(), local.numerics_version(), local.numerics_hash(),
            local.protocol(), local.isa()),
        ": another numerics version would break bit-identical results", t);
  }
  if (std::string env = EnvironmentMismatch(info, run); !env.empty()) {
    return Refuse(w, std::move(env), "", t);
  }
  // consecutive_failures is reset by a successful evaluation only: a
  // worker that answers probes but fails every call keeps backing off.
  w->capacity = std::clamp(info.threads(), 1, kMaxWorkerThreads);
  w->slots = w->capacity;
  if (w->instance != 0 && w->instance != info.instance()) {
    // Another process at the same address: its cache is not the old one's,
    // nor its speed.
    out.new_instance = true;
    w->job_seconds = 0;
  }
  w->instance = info.instance();
  w->cache_genomes =
      std::max<int64_t>(0, info.lineage_cache_bytes()) /
      GenomeCache::EntryBytes(run.lifetime.genome_layout().genome_size);
  w->streams = info.streams() && !w->stream_unimplemented;
  w->next_check =
      t + std::chrono::duration_cast<Clock::duration>(
              std::chrono::duration<double>(options_.recheck_interval_s));
  w->note.clear();
  if (w->state != WorkerState::kUp) {
    LOG(INFO) << "worker " << w->address << " up, capacity " << w->capacity;
  }
  w->state = WorkerState::kUp;
  return out;
}

void WorkerPool::MarkFailed(Worker* w, const std::string& why,
                            Clock::time_point now) {
  ++w->failures;
  if (w->state == WorkerState::kQuarantined) return;
  // Back off per incident, not per failed call: the calls still in flight
  // on a worker that is already down add nothing.
  if (w->state == WorkerState::kDown) return;
  ++w->consecutive_failures;
  const double backoff =
      std::min(options_.max_backoff_s,
               0.25 * std::pow(2.0, w->consecutive_failures - 1));
  if (w->state == WorkerState::kUp || w->state == WorkerState::kProbing) {
    LOG(WARNING) << "worker " << w->address << " failed (" << why
                 << "); retrying it in " << absl::StrFormat("%.2f", backoff)
                 << " s";
  }
  w->state = WorkerState::kDown;
  w->note = why;
  w->next_probe = now + std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double>(backoff));
}

void WorkerPool::MarkBusy(Worker* w, const std::string& message,
                          Clock::time_point t) {
  if (w->state != WorkerState::kUp) return;
  w->state = WorkerState::kDown;
  w->note = absl::StrCat("busy: ", message);
  w->next_probe = t + std::chrono::milliseconds(250);
}

void WorkerPool::CallEnded(Worker* w, int jobs, bool untimed,
                           Clock::time_point t) {
  w->in_flight -= jobs;
  if (untimed) w->untimed_in_flight -= jobs;
  --w->calls_in_flight;
  // Its queue holds what is still in flight, from now at the earliest.
  w->free_at = w->calls_in_flight == 0 ? t : std::max(w->free_at, t);
}

void WorkerPool::StartGeneration() {
  for (auto& w : workers_) w->evaluations_before = w->evaluations;
}

bool WorkerPool::AllQuarantined() const {
  return !workers_.empty() &&
         std::all_of(workers_.begin(), workers_.end(), [](const auto& w) {
           return w->state == WorkerState::kQuarantined;
         });
}

bool WorkerPool::AnyUp() const {
  return std::any_of(workers_.begin(), workers_.end(), [](const auto& w) {
    return w->state == WorkerState::kUp;
  });
}

bool WorkerPool::AnyProbing() const {
  return std::any_of(workers_.begin(), workers_.end(), [](const auto& w) {
    return w->state == WorkerState::kNew || w->state == WorkerState::kProbing;
  });
}

int WorkerPool::CountUp() const {
  return static_cast<int>(std::count_if(
      workers_.begin(), workers_.end(),
      [](const auto& w) { return w->state == WorkerState::kUp; }));
}

std::string WorkerPool::Notes() const {
  std::string why;
  for (auto& w : workers_)
    absl::StrAppend(&why, w->address, " ", w->note, "; ");
  return why;
}

void WorkerPool::UpdateWaiting(bool idle, int waiting_evaluations,
                               Clock::time_point now) {
  if (!(idle && !AnyUp() && !AnyProbing())) {
    waiting_.clear();
    return;
  }
  waiting_ = absl::StrCat("waiting for a worker: ", workers_.size(),
                          " known, none up (mlinctl workers says why); ",
                          waiting_evaluations, " evaluations wait");
  if (now - last_none_log_ > std::chrono::seconds(10)) {
    last_none_log_ = now;
    LOG(WARNING) << "no worker is alive (" << workers_.size() << " known); "
                 << waiting_evaluations << " evaluations wait for one";
  }
}

void WorkerPool::Export(bool use_streams, v1::WorkerList* list) const {
  for (const auto& w : workers_) {
    v1::WorkerStatus* s = list->add_workers();
    s->set_address(w->address);
    s->set_up(w->state == WorkerState::kUp);
    s->set_state(StateName(w->state));
    s->set_capacity(w->capacity);
    s->set_in_flight(w->in_flight);
    s->set_evaluations(w->evaluations);
    s->set_failures(w->failures);
    s->set_note(w->note);
    s->set_streaming(use_streams && w->streams);
    s->set_seconds_per_genome(w->job_seconds);
  }
}

}  // namespace dispatch
}  // namespace mlin
