#include "coordinator/coordinator_service.h"

#include <algorithm>
#include <chrono>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "proto/grpc_util.h"

namespace mlin {

namespace {

bool Ended(const v1::RunStatus& s) {
  return s.state() == v1::RUN_STATE_FINISHED ||
         s.state() == v1::RUN_STATE_FAILED ||
         s.state() == v1::RUN_STATE_CANCELLED;
}

}  // namespace

// Writes the newest status it was given, one write at a time; finishes once
// it has written an ended run's status, when the client goes away, or at
// Stop. Deletes itself when gRPC is done with it.
class CoordinatorServiceImpl::WatchReactor
    : public grpc::ServerWriteReactor<v1::RunStatus> {
 public:
  WatchReactor(CoordinatorServiceImpl* service,
               std::shared_ptr<const v1::RunStatus> first)
      : service_(service) {
    if (first) Send(std::move(first));  // null: refused, End follows
  }

  // The newest status (the broadcast thread, or the first one).
  void Send(std::shared_ptr<const v1::RunStatus> s) {
    absl::MutexLock lock(&mu_);
    if (finished_) return;
    if (writing_) {
      pending_ = std::move(s);  // a slow reader skips what it missed
      return;
    }
    StartWriteLocked(std::move(s));
  }

  // Ends the stream with `st` (Stop, or a refusal).
  void End(const grpc::Status& st) {
    absl::MutexLock lock(&mu_);
    FinishLocked(st);
  }

  void OnWriteDone(bool ok) override {
    absl::MutexLock lock(&mu_);
    writing_ = false;
    if (!ok || last_written_) {
      FinishLocked(grpc::Status::OK);
      return;
    }
    if (pending_) StartWriteLocked(std::move(pending_));
  }

  void OnCancel() override { End(grpc::Status::OK); }

  void OnDone() override {
    if (service_) service_->Remove(this);
    delete this;
  }

 private:
  void StartWriteLocked(std::shared_ptr<const v1::RunStatus> s)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    pending_.reset();
    writing_ = true;
    last_written_ = Ended(*s);
    current_ = std::move(s);  // alive until the write completes
    StartWrite(current_.get());
  }
  void FinishLocked(const grpc::Status& st) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (finished_) return;
    finished_ = true;
    pending_.reset();
    Finish(st);
  }

  CoordinatorServiceImpl* service_;
  absl::Mutex mu_;
  std::shared_ptr<const v1::RunStatus> current_ ABSL_GUARDED_BY(mu_);
  std::shared_ptr<const v1::RunStatus> pending_ ABSL_GUARDED_BY(mu_);
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool last_written_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
};

absl::StatusOr<const RunMonitor*> SingleRunHost::Find(
    const std::string& run) const {
  if (run.empty()) return monitor_;
  const std::string name = monitor_->Status().run_name();
  if (run != name) {
    return absl::NotFoundError(absl::StrCat(
        "run: no run named '", run, "' (this coordinator runs '", name, "')"));
  }
  return monitor_;
}

absl::StatusOr<v1::SubmitRunResponse> SingleRunHost::Submit(
    const v1::SubmitRunRequest&) {
  return absl::FailedPreconditionError(
      "this coordinator runs one experiment; submit runs to one started with "
      "--serve --runs_root=DIR");
}

v1::RunList SingleRunHost::List() const {
  const v1::RunStatus s = monitor_->Status();
  v1::RunList list;
  v1::RunSummary* r = list.add_runs();
  r->set_name(s.run_name());
  r->set_state(s.state());
  r->set_generation(s.generation());
  r->set_generations_total(s.generations_total());
  r->set_has_best(s.has_last());
  r->set_best(s.last().best());
  r->set_eta_seconds(s.eta_seconds());
  r->set_weight(1);
  r->set_message(s.message());
  return list;
}

absl::Status SingleRunHost::Pause(const std::string&, bool) {
  return absl::FailedPreconditionError(
      "this coordinator runs one experiment: stop it with SIGTERM and "
      "continue with --resume");
}

absl::Status SingleRunHost::Cancel(const std::string&) {
  return absl::FailedPreconditionError(
      "this coordinator runs one experiment: stop it with SIGTERM (its last "
      "checkpoint stays; continue with --resume)");
}

CoordinatorServiceImpl::CoordinatorServiceImpl(const RunMonitor* monitor,
                                               int max_watchers)
    : own_host_(std::make_unique<SingleRunHost>(monitor)),
      host_(own_host_.get()),
      max_watchers_(max_watchers) {
  absl::MutexLock lock(&join_mu_);
  broadcaster_ = std::thread([this] { Broadcast(); });
}

CoordinatorServiceImpl::CoordinatorServiceImpl(RunHost* host, int max_watchers)
    : host_(host), max_watchers_(max_watchers) {
  absl::MutexLock lock(&join_mu_);
  broadcaster_ = std::thread([this] { Broadcast(); });
}

CoordinatorServiceImpl::~CoordinatorServiceImpl() { Stop(); }

void CoordinatorServiceImpl::Stop() {
  {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
    for (auto& [w, monitor] : watchers_) w->End(grpc::Status::OK);
  }
  // Joined here, not at destruction: once Stop returns nothing reads the
  // monitor (whose evaluator the caller may free next).
  absl::MutexLock lock(&join_mu_);
  if (broadcaster_.joinable()) broadcaster_.join();
}

int CoordinatorServiceImpl::watchers() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(watchers_.size());
}

void CoordinatorServiceImpl::Remove(WatchReactor* w) {
  absl::MutexLock lock(&mu_);
  watchers_.erase(w);
}

void CoordinatorServiceImpl::Broadcast() {
  // Every 50 ms (at most ~20 updates a second; Stop is seen as soon), each
  // watched run whose status changed: its status, built once, to its
  // streams.
  absl::flat_hash_map<const RunMonitor*, uint64_t> seen;
  for (;;) {
    std::vector<const RunMonitor*> watched;
    {
      absl::MutexLock lock(&mu_);
      auto stopping = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
        return stopping_;
      };
      mu_.AwaitWithTimeout(absl::Condition(&stopping), absl::Milliseconds(50));
      if (stopping_) return;
      for (const auto& [w, monitor] : watchers_) watched.push_back(monitor);
    }
    std::sort(watched.begin(), watched.end());
    watched.erase(std::unique(watched.begin(), watched.end()), watched.end());
    absl::flat_hash_map<const RunMonitor*, std::shared_ptr<const v1::RunStatus>>
        fresh;
    absl::flat_hash_map<const RunMonitor*, uint64_t> still;
    for (const RunMonitor* m : watched) {
      const uint64_t version = m->version();
      auto it = seen.find(m);
      // A run first watched now is sent too: its streams got a status when
      // they opened, and it may have changed since (a repeat is harmless).
      if (it == seen.end() || it->second != version) {
        fresh[m] = std::make_shared<const v1::RunStatus>(m->Status());
      }
      still[m] = version;
    }
    seen = std::move(still);
    if (fresh.empty()) continue;
    absl::MutexLock lock(&mu_);
    for (const auto& [w, monitor] : watchers_) {
      auto it = fresh.find(monitor);
      if (it != fresh.end()) w->Send(it->second);
    }
  }
}

namespace {

// The unary handlers' answer: `st` as gRPC's.
grpc::ServerUnaryReactor* Answer(grpc::CallbackServerContext* ctx,
                                 const absl::Status& st) {
  grpc::ServerUnaryReactor* r = ctx->DefaultReactor();
  r->Finish(ToGrpcStatus(st));
  return r;
}

}  // namespace

grpc::ServerUnaryReactor* CoordinatorServiceImpl::GetStatus(
    grpc::CallbackServerContext* ctx, const v1::StatusRequest* request,
    v1::RunStatus* out) {
  auto monitor = host_->Find(request->run());
  if (!monitor.ok()) return Answer(ctx, monitor.status());
  *out = (*monitor)->Status();
  return Answer(ctx, absl::OkStatus());
}

grpc::ServerWriteReactor<v1::RunStatus>* CoordinatorServiceImpl::Watch(
    grpc::CallbackServerContext*, const v1::WatchRequest* request) {
  auto monitor = host_->Find(request->run());
  absl::MutexLock lock(&mu_);
  if (!monitor.ok() || stopping_ ||
      static_cast<int>(watchers_.size()) >= max_watchers_) {
    auto* refused = new WatchReactor(nullptr, nullptr);
    if (!monitor.ok()) {
      refused->End(ToGrpcStatus(monitor.status()));
      return refused;
    }
    refused->End(grpc::Status(
        stopping_ ? grpc::StatusCode::UNAVAILABLE
                  : grpc::StatusCode::RESOURCE_EXHAUSTED,
        stopping_ ? std::string("the coordinator is shutting down")
                  : absl::StrCat("too many Watch streams: ", watchers_.size(),
                                 " open, at most ", max_watchers_,
                                 " (--max_watchers); poll GetStatus "
                                 "(mlinctl status) or retry later")));
    return refused;
  }
  // The first status now, under mu_: the broadcast thread, which sends
  // under mu_ too, cannot send this stream an older one after it.
  auto* w = new WatchReactor(
      this, std::make_shared<const v1::RunStatus>((*monitor)->Status()));
  watchers_.emplace(w, *monitor);
  return w;
}

grpc::ServerUnaryReactor* CoordinatorServiceImpl::GetChampion(
    grpc::CallbackServerContext* ctx, const v1::ChampionRequest* request,
    v1::Champion* out) {
  auto monitor = host_->Find(request->run());
  if (!monitor.ok()) return Answer(ctx, monitor.status());
  if (!(*monitor)->Champion(out)) {
    return Answer(ctx,
                  absl::UnavailableError("no generation has completed yet"));
  }
  return Answer(ctx, absl::OkStatus());
}

grpc::ServerUnaryReactor* CoordinatorServiceImpl::ListWorkers(
    grpc::CallbackServerContext* ctx, const v1::WorkersRequest*,
    v1::WorkerList* out) {
  *out = host_->Workers();
  return Answer(ctx, absl::OkStatus());
}

absl::Status CoordinatorServiceImpl::CheckSubmitter(
    grpc::CallbackServerContext* ctx, const char* method) const {
  if (submit_cn_.empty()) return absl::OkStatus();
  std::string seen;
  auto auth = ctx->auth_context();
  if (auth && auth->IsPeerAuthenticated()) {
    for (const auto& v : auth->FindPropertyValues("x509_common_name")) {
      const std::string cn(v.data(), v.size());
      if (cn == submit_cn_) return absl::OkStatus();
      seen = cn;
    }
  }
  return absl::PermissionDeniedError(absl::StrCat(
      method, " needs a client's certificate (common name \"", submit_cn_,
      "\"; deploy/make_certs.sh writes client.crt): this peer's is ",
      seen.empty() ? std::string("none") : absl::StrCat("\"", seen, "\"")));
}

grpc::ServerUnaryReactor* CoordinatorServiceImpl::SubmitRun(
    grpc::CallbackServerContext* ctx, const v1::SubmitRunRequest* request,
    v1::SubmitRunResponse* out) {
  if (absl::Status st = CheckSubmitter(ctx, "SubmitRun"); !st.ok()) {
    return Answer(ctx, st);
  }
  auto submitted = host_->Submit(*request);
  if (submitted.ok()) *out = *std::move(submitted);
  return Answer(ctx, submitted.status());
}

grpc::ServerUnaryReactor* CoordinatorServiceImpl::ListRuns(
    grpc::CallbackServerContext* ctx, const v1::ListRunsRequest*,
    v1::RunList* out) {
  *out = host_->List();
  return Answer(ctx, absl::OkStatus());
}

grpc::ServerUnaryReactor* CoordinatorServiceImpl::CancelRun(
    grpc::CallbackServerContext* ctx, const v1::CancelRunRequest* request,
    v1::CancelRunResponse*) {
  if (absl::Status st = CheckSubmitter(ctx, "CancelRun"); !st.ok()) {
    return Answer(ctx, st);
  }
  return Answer(ctx, host_->Cancel(request->name()));
}

grpc::ServerUnaryReactor* CoordinatorServiceImpl::PauseRun(
    grpc::CallbackServerContext* ctx, const v1::PauseRunRequest* request,
    v1::PauseRunResponse*) {
  if (absl::Status st = CheckSubmitter(ctx, "PauseRun"); !st.ok()) {
    return Answer(ctx, st);
  }
  return Answer(ctx, host_->Pause(request->name(), request->paused()));
}

}  // namespace mlin
