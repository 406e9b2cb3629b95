#include "coordinator/run_manager.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/strip.h"
#include "glog/logging.h"
#include "google/protobuf/text_format.h"
#include "wire/codec.h"

namespace mlin {
namespace {

constexpr char kStateFile[] = "state";
constexpr char kServiceFile[] = "service.textproto";

absl::Status CheckRunName(const std::string& name) {
  const bool chars_ok = std::all_of(name.begin(), name.end(), [](char c) {
    return absl::ascii_isalnum(static_cast<unsigned char>(c)) || c == '_' ||
           c == '.' || c == '-';
  });
  if (name.empty() || name.size() > 64 || !chars_ok || name[0] == '.') {
    return absl::InvalidArgumentError(absl::StrCat(
        "name: '", name,
        "' is not a run name (1-64 of A-Z a-z 0-9 _ . -, not starting with "
        "'.'; empty takes the config's name)"));
  }
  return absl::OkStatus();
}

v1::RunState StateFromFile(const std::string& text, std::string* message) {
  absl::string_view t = absl::StripAsciiWhitespace(text);
  const size_t nl = t.find('\n');
  const absl::string_view word = t.substr(0, nl);
  if (nl != absl::string_view::npos) *message = std::string(t.substr(nl + 1));
  if (word == "finished") return v1::RUN_STATE_FINISHED;
  if (word == "cancelled") return v1::RUN_STATE_CANCELLED;
  return v1::RUN_STATE_FAILED;
}

// Holds each generation while the run is paused (the monitor says so), then
// evaluates on the run's evaluator. The rest is the evaluator's.
class GatedEvaluator : public PopulationEvaluator {
 public:
  GatedEvaluator(PopulationEvaluator* inner, const std::atomic<bool>* paused,
                 const std::atomic<bool>* cancel, RunMonitor* monitor,
                 std::string name)
      : inner_(inner),
        paused_(paused),
        cancel_(cancel),
        monitor_(monitor),
        name_(std::move(name)) {}

  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override {
    if (paused_->load() && !cancel_->load()) {
      v1::RunState before = v1::RUN_STATE_RUNNING;
      monitor_->Update([&](v1::RunStatus* s) {
        before = s->state();
        s->set_state(v1::RUN_STATE_PAUSED);
        s->set_message(
            absl::StrCat("paused between generations (resume: "
                         "mlinctl resume --run=",
                         name_, ")"));
      });
      LOG(INFO) << "run " << name_ << " paused";
      while (paused_->load() && !cancel_->load()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      monitor_->Update([&](v1::RunStatus* s) {
        s->set_state(before);
        s->clear_message();
      });
      LOG(INFO) << "run " << name_ << " resumed";
    }
    if (cancel_->load()) return absl::CancelledError("the run was cancelled");
    return inner_->EvaluateAll(jobs, results, progress);
  }
  v1::WorkerList Workers() const override { return inner_->Workers(); }
  int WorkersUp() const override { return inner_->WorkersUp(); }
  int64_t Retries() const override { return inner_->Retries(); }
  int64_t Verifications() const override { return inner_->Verifications(); }
  int64_t Mismatches() const override { return inner_->Mismatches(); }
  std::string Note() const override { return inner_->Note(); }
  std::string Warning() const override { return inner_->Warning(); }
  bool NeedsGenomes() const override { return inner_->NeedsGenomes(); }
  void Counters(EvaluatorCounters* out) const override {
    inner_->Counters(out);
  }

 private:
  PopulationEvaluator* inner_;
  const std::atomic<bool>* paused_;
  const std::atomic<bool>* cancel_;
  RunMonitor* monitor_;
  const std::string name_;
};

}  // namespace

RunManager::RunManager(Options options) : options_(std::move(options)) {}

RunManager::~RunManager() {
  std::vector<Run*> runs;
  {
    absl::MutexLock lock(&mu_);
    for (auto& [name, r] : runs_) runs.push_back(r.get());
  }
  // Stopped, not cancelled: no state file is written for a run stopped
  // here (Evolve sees the manager's own stop), so it resumes next time.
  for (Run* r : runs) r->cancel = true;
  for (Run* r : runs) {
    if (r->thread.joinable()) r->thread.join();
  }
}

absl::Status RunManager::ValidateRequest(const v1::SubmitRunRequest& request,
                                         std::string* name,
                                         v1::ExperimentConfig* config) {
  auto parsed = ParseExperimentText(request.config_text());
  if (!parsed.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("config_text: ", parsed.status().message()));
  }
  *config = *std::move(parsed);
  *name = request.name().empty() ? config->name() : request.name();
  if (absl::Status st = CheckRunName(*name); !st.ok()) return st;
  if (!(request.weight() >= 0 && request.weight() <= 1000)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "weight: %g is out of range (0, 1000] (0: 1)", request.weight()));
  }
  if (request.priority() < -100 || request.priority() > 100) {
    return absl::InvalidArgumentError(absl::StrCat(
        "priority: ", request.priority(), " is out of range [-100, 100]"));
  }
  auto x = ResolveExperiment(*config);
  if (!x.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("config_text: ", x.status().message()));
  }
  return CheckRemoteDepth(*x);
}

int RunManager::ActiveRuns() const {
  int n = 0;
  for (const auto& [name, r] : runs_) n += r->active ? 1 : 0;
  return n;
}

int64_t RunManager::QueuedGenomes() const {
  int64_t n = 0;
  for (const auto& [name, r] : runs_) {
    if (r->active) n += r->setup.experiment.ga.population;
  }
  return n;
}

absl::Status RunManager::StartRun(std::unique_ptr<Run> run, GivenConfig given,
                                  bool resume) {
  Run* r = run.get();
  r->setup.run_dir = options_.runs_root + "/" + r->name;
  absl::Status opened = OpenRun(resume, std::move(given), &r->setup);
  const std::string name = r->name;
  runs_[name] = std::move(run);
  if (!opened.ok()) {
    r->active = false;
    r->monitor.Update([&](v1::RunStatus* s) {
      s->set_run_name(name);
      s->set_state(v1::RUN_STATE_FAILED);
      s->set_message(std::string(opened.message()));
    });
    return opened;
  }
  const Experiment& x = r->setup.experiment;
  RemoteEvaluator::Options o = options_.evaluator;
  o.lifetime = x.lifetime;
  o.broker = &broker_;
  o.run_name = name;
  o.share.weight = r->spec.weight() > 0 ? r->spec.weight() : 1;
  o.share.priority = r->spec.priority();
  o.cancel = &r->cancel;
  r->evaluator = std::make_unique<RemoteEvaluator>(std::move(o));
  r->paused = r->spec.paused();
  r->gate = std::make_unique<GatedEvaluator>(r->evaluator.get(), &r->paused,
                                             &r->cancel, &r->monitor, name);
  r->monitor.SetEvaluator(r->evaluator.get());
  r->monitor.Update([&](v1::RunStatus* s) {
    s->set_run_name(name);
    s->set_state(v1::RUN_STATE_STARTING);
    s->set_generations_total(x.ga.generations);
    s->set_population(x.ga.population);
  });
  LOG(INFO) << "run " << name << (r->setup.resuming ? ": resumed" : ": started")
            << " in " << r->setup.run_dir << " (weight "
            << (r->spec.weight() > 0 ? r->spec.weight() : 1) << ", priority "
            << r->spec.priority() << ")";
  r->thread = std::thread([this, r] { Evolve(r); });
  return absl::OkStatus();
}

void RunManager::Evolve(Run* r) {
  EvolutionRun run(r->setup.experiment, r->setup.store.get(), r->gate.get(),
                   &r->monitor);
  run.set_verify_fraction(options_.verify_fraction);
  run.set_unchecked_champion(options_.unchecked_champion);
  const absl::Status st =
      run.Run(r->setup.resuming ? &r->setup.checkpoint : nullptr);
  std::string state;
  v1::RunState s = v1::RUN_STATE_FINISHED;
  if (st.ok()) {
    state = "finished";
    LOG(INFO) << "run " << r->name << " finished; champion in "
              << r->setup.store->ChampionPath();
  } else if (r->cancel && absl::IsCancelled(st)) {
    // Cancelled by CancelRun, or stopped by the manager's destructor: only
    // the first writes a state (the manager's stop leaves the run to
    // resume).
    if (!r->cancelled_by_user) {
      Release(r);
      return;
    }
    state = "cancelled";
    s = v1::RUN_STATE_CANCELLED;
    LOG(INFO) << "run " << r->name << " cancelled";
  } else {
    state = absl::StrCat("failed\n", st.message());
    s = v1::RUN_STATE_FAILED;
    LOG(ERROR) << "run " << r->name << " failed: " << st;
  }
  if (absl::Status w = DefaultFileSystem()->WriteAtomic(
          r->setup.run_dir + "/" + kStateFile, state + "\n");
      !w.ok()) {
    LOG(ERROR) << "run " << r->name << ": " << w;
  }
  r->monitor.Update([&](v1::RunStatus* out) {
    out->set_state(s);
    if (!st.ok()) out->set_message(std::string(st.message()));
  });
  Release(r);
}

void RunManager::Release(Run* r) {
  // Its streams and channels closed, its broker share gone: a worker holds
  // few streams (--max_streams), and an ended run needs none.
  r->monitor.SetEvaluator(nullptr);
  {
    absl::MutexLock lock(&mu_);
    r->gate.reset();
    r->evaluator.reset();
    r->ended_seq = ++ended_;
  }
  r->active = false;
}

std::string RunManager::RunDir(const std::string& run) const {
  absl::MutexLock lock(&mu_);
  std::string name = run;
  if (name.empty() && runs_.size() == 1) name = runs_.begin()->first;
  auto it = runs_.find(name);
  return it == runs_.end() ? std::string() : it->second->setup.run_dir;
}

std::vector<std::string> RunManager::MetricsRuns(int max) const {
  absl::MutexLock lock(&mu_);
  std::vector<std::string> active;
  std::vector<std::pair<int64_t, std::string>> ended;
  for (const auto& [name, r] : runs_) {
    if (r->active) {
      active.push_back(name);
    } else {
      ended.emplace_back(r->ended_seq, name);
    }
  }
  std::sort(ended.rbegin(), ended.rend());  // most recently ended first
  for (const auto& e : ended) active.push_back(e.second);
  if (static_cast<int>(active.size()) > max) active.resize(max);
  return active;
}

absl::Status RunManager::ResumeAll() {
  namespace fs = std::filesystem;
  if (absl::Status st = DefaultFileSystem()->MakeDirs(options_.runs_root);
      !st.ok()) {
    return st;
  }
  std::error_code ec;
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(options_.runs_root, ec)) {
    if (e.is_directory()) names.push_back(e.path().filename().string());
  }
  if (ec) {
    return absl::UnavailableError(absl::StrCat(
        "--runs_root=", options_.runs_root, ": cannot list: ", ec.message()));
  }
  std::sort(names.begin(), names.end());
  absl::MutexLock lock(&mu_);
  for (const std::string& name : names) {
    const std::string dir = options_.runs_root + "/" + name;
    if (!CheckRunName(name).ok() ||
        !DefaultFileSystem()->Exists(dir + "/config.textproto")) {
      continue;  // not a run of this service
    }
    auto r = std::make_unique<Run>();
    r->name = name;
    if (auto spec = DefaultFileSystem()->Read(dir + "/" + kServiceFile);
        spec.ok()) {
      google::protobuf::TextFormat::ParseFromString(*spec, &r->spec);
    }
    r->spec.set_name(name);
    if (auto state = DefaultFileSystem()->Read(dir + "/" + kStateFile);
        state.ok()) {
      std::string message;
      const v1::RunState s = StateFromFile(*state, &message);
      r->active = false;
      r->setup.run_dir = dir;
      r->monitor.Update([&](v1::RunStatus* out) {
        out->set_run_name(name);
        out->set_state(s);
        out->set_message(message);
      });
      runs_[name] = std::move(r);
      continue;
    }
    GivenConfig given;
    absl::Status st = LoadGivenConfig(dir + "/config.textproto", &given);
    if (st.ok()) st = StartRun(std::move(r), std::move(given), true);
    if (!st.ok()) LOG(ERROR) << "run " << name << ": cannot resume: " << st;
  }
  return absl::OkStatus();
}

absl::StatusOr<v1::SubmitRunResponse> RunManager::Submit(
    const v1::SubmitRunRequest& request) {
  std::string name;
  GivenConfig given;
  if (absl::Status st = ValidateRequest(request, &name, &given.proto);
      !st.ok()) {
    return st;
  }
  given.present = true;
  given.text = request.config_text();
  absl::MutexLock lock(&mu_);
  if (runs_.count(name) ||
      DefaultFileSystem()->Exists(options_.runs_root + "/" + name)) {
    return absl::AlreadyExistsError(absl::StrCat(
        "name: a run named '", name,
        "' exists (mlinctl runs lists them); choose another name"));
  }
  if (ActiveRuns() >= options_.max_active_runs) {
    return absl::ResourceExhaustedError(absl::StrCat(
        ActiveRuns(),
        " runs are active, the most this service takes "
        "(--max_active_runs=",
        options_.max_active_runs, "); submit when one ends, or cancel one"));
  }
  const int64_t population = given.proto.evolution().population();
  auto x = ResolveExperiment(given.proto);
  const int64_t adding = x.ok() ? x->ga.population : population;
  if (QueuedGenomes() + adding > options_.max_queued_genomes) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "the active runs' generations hold ", QueuedGenomes(),
        " genomes; this run's ", adding,
        " more would pass --max_queued_genomes=", options_.max_queued_genomes));
  }
  auto r = std::make_unique<Run>();
  r->name = name;
  r->spec = request;
  r->spec.clear_config_text();
  r->spec.set_name(name);
  const std::string dir = options_.runs_root + "/" + name;
  if (absl::Status st = DefaultFileSystem()->MakeDirs(dir); !st.ok()) {
    return st;
  }
  if (absl::Status st = WriteSpec(*r); !st.ok()) return st;
  if (absl::Status st = StartRun(std::move(r), std::move(given), false);
      !st.ok()) {
    return st;
  }
  v1::SubmitRunResponse out;
  out.set_name(name);
  out.set_run_dir(dir);
  return out;
}

absl::StatusOr<const RunMonitor*> RunManager::Find(
    const std::string& run) const {
  absl::MutexLock lock(&mu_);
  if (run.empty()) {
    if (runs_.size() == 1) return &runs_.begin()->second->monitor;
    return absl::InvalidArgumentError(
        absl::StrCat("run: this service hosts ", runs_.size(),
                     " runs; name one (mlinctl runs lists them)"));
  }
  auto it = runs_.find(run);
  if (it == runs_.end()) {
    return absl::NotFoundError(absl::StrCat("run: no run named '", run,
                                            "' (mlinctl runs lists them)"));
  }
  return &it->second->monitor;
}

v1::WorkerList RunManager::Workers() const {
  absl::MutexLock lock(&mu_);
  // The fleet as the active runs see it: the first active run's view (each
  // run's pool holds every worker), with each worker's capacity its slots.
  for (const auto& [name, r] : runs_) {
    if (r->active && r->evaluator) return r->evaluator->Workers();
  }
  for (const auto& [name, r] : runs_) {
    if (r->evaluator) return r->evaluator->Workers();
  }
  return v1::WorkerList();
}

v1::RunList RunManager::List() const {
  const std::map<std::string, int> slots = broker_.SlotsByRun();
  absl::MutexLock lock(&mu_);
  v1::RunList list;
  for (const auto& [name, r] : runs_) {
    const v1::RunStatus s = r->monitor.Status();
    v1::RunSummary* out = list.add_runs();
    out->set_name(name);
    out->set_state(s.state());
    out->set_generation(s.generation());
    out->set_generations_total(s.generations_total());
    out->set_has_best(s.has_last());
    out->set_best(s.last().best());
    out->set_eta_seconds(s.eta_seconds());
    out->set_weight(r->spec.weight() > 0 ? r->spec.weight() : 1);
    out->set_priority(r->spec.priority());
    auto it = slots.find(name);
    out->set_slots(it != slots.end() && r->active ? it->second : 0);
    out->set_message(s.message());
  }
  return list;
}

absl::StatusOr<RunManager::Run*> RunManager::ActiveRun(
    const std::string& name) const {
  auto it = runs_.find(name);
  if (it == runs_.end()) {
    return absl::NotFoundError(absl::StrCat("name: no run named '", name,
                                            "' (mlinctl runs lists them)"));
  }
  Run* r = it->second.get();
  if (!r->active) {
    return absl::FailedPreconditionError(
        absl::StrCat("run '", name, "' has ended (",
                     RunStateName(r->monitor.Status().state()), ")"));
  }
  return r;
}

absl::Status RunManager::Cancel(const std::string& name) {
  absl::MutexLock lock(&mu_);
  auto r = ActiveRun(name);
  if (!r.ok()) return r.status();
  (*r)->cancelled_by_user = true;
  (*r)->cancel = true;
  return absl::OkStatus();
}

absl::Status RunManager::WriteSpec(const Run& r) const {
  std::string text;
  google::protobuf::TextFormat::PrintToString(r.spec, &text);
  return DefaultFileSystem()->WriteAtomic(
      options_.runs_root + "/" + r.name + "/" + kServiceFile, text);
}

absl::Status RunManager::Pause(const std::string& name, bool paused) {
  absl::MutexLock lock(&mu_);
  auto r = ActiveRun(name);
  if (!r.ok()) return r.status();
  // Kept for a restart first: a pause the service forgot would be worse
  // than one it could not make.
  (*r)->spec.set_paused(paused);
  if (absl::Status st = WriteSpec(**r); !st.ok()) return st;
  (*r)->paused = paused;
  return absl::OkStatus();
}

}  // namespace mlin
