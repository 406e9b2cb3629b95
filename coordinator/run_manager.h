// The coordinator as a service (mlin_coordinator --serve): many runs, each
// with its own run dir under one root, sharing one fleet of workers.
//
//   <runs_root>/<name>/        the run's dir, as a single-run coordinator's
//                              (config, checkpoints, metrics, champion)
//   <runs_root>/<name>/service.textproto   its weight and priority
//   <runs_root>/<name>/state   "finished", "failed" or "cancelled" once it
//                              ended; absent while it has work left
//
// Each run evolves on its own thread, over its own RemoteEvaluator; the
// evaluators share the fleet through one SlotBroker (weighted fair share,
// priorities first, a liar quarantined for every run). A run's results are
// those of the same config run alone: its answers are placed by slot, so
// who computed them, and when, changes no bit.
//
// A run that fails, is cancelled or is paused (between generations, until
// resumed; the pause outlives a restart) leaves the others running. The service
// stops like the single-run coordinator (SIGTERM: at once, every run's last
// checkpoint intact); at start it resumes every run without a `state`.
//
// Admission: at most `max_active_runs` runs with work left, and at most
// `max_queued_genomes` genomes in their generations together (the sum of
// their populations); past either, SubmitRun is refused RESOURCE_EXHAUSTED,
// naming the flag. A config that would not validate is refused
// INVALID_ARGUMENT before anything is written.
//
// Thread-safe.
#ifndef MLIN_COORDINATOR_RUN_MANAGER_H_
#define MLIN_COORDINATOR_RUN_MANAGER_H_

#include <atomic>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "coordinator/coordinator_service.h"
#include "coordinator/dispatch/slot_broker.h"
#include "coordinator/evolution.h"
#include "coordinator/remote_evaluator.h"
#include "coordinator/run_setup.h"

namespace mlin {

class RunManager : public RunHost {
 public:
  struct Options {
    std::string runs_root;
    // What every run's evaluator shares (targets, deadlines, the local
    // fingerprint); each run sets its lifetime, name, share and cancel flag.
    RemoteEvaluator::Options evaluator;
    double verify_fraction = 0;
    bool unchecked_champion = false;  // benchmarks (stub workers) only
    int max_active_runs = 16;
    int64_t max_queued_genomes = int64_t{1} << 20;
  };
  explicit RunManager(Options options);
  // Cancels nothing on disk: every run's thread is told to stop and joined;
  // a run with work left is resumed by the next service on the same root.
  ~RunManager() override;

  // Starts every run under the root that has work left (no `state` file),
  // from its last checkpoint. Errors: the root cannot be made or read. A
  // run that cannot be reopened is listed failed, with why.
  absl::Status ResumeAll() ABSL_LOCKS_EXCLUDED(mu_);

  // Checks a SubmitRunRequest without writing anything: the name, weight,
  // priority and config (it resolves, and fits remote workers). Exposed for
  // tests.
  static absl::Status ValidateRequest(const v1::SubmitRunRequest& request,
                                      std::string* name,
                                      v1::ExperimentConfig* config);

  // RunHost.
  absl::StatusOr<const RunMonitor*> Find(const std::string& run) const override
      ABSL_LOCKS_EXCLUDED(mu_);
  v1::WorkerList Workers() const override ABSL_LOCKS_EXCLUDED(mu_);
  absl::StatusOr<v1::SubmitRunResponse> Submit(
      const v1::SubmitRunRequest& request) override ABSL_LOCKS_EXCLUDED(mu_);
  v1::RunList List() const override ABSL_LOCKS_EXCLUDED(mu_);
  absl::Status Cancel(const std::string& name) override
      ABSL_LOCKS_EXCLUDED(mu_);
  absl::Status Pause(const std::string& name, bool paused) override
      ABSL_LOCKS_EXCLUDED(mu_);
  std::string RunDir(const std::string& run) const override
      ABSL_LOCKS_EXCLUDED(mu_);
  bool Hosts() const override { return true; }
  std::vector<std::string> MetricsRuns(int max) const override
      ABSL_LOCKS_EXCLUDED(mu_);

 private:
  struct Run {
    std::string name;
    v1::SubmitRunRequest spec;  // its name, weight and priority (no config)
    RunSetup setup;
    RunMonitor monitor;
    // Freed when the run ends (guarded by the manager's mu_ from then).
    std::unique_ptr<RemoteEvaluator> evaluator;
    std::atomic<bool> cancel{false};  // stop: CancelRun, or the manager's end
    std::atomic<bool> cancelled_by_user{false};  // CancelRun
    std::atomic<bool> paused{false};             // PauseRun
    // The evaluator the evolution uses: `evaluator` behind a gate that
    // holds each generation while the run is paused.
    std::unique_ptr<PopulationEvaluator> gate;
    std::atomic<bool> active{true};  // work left, thread running
    int64_t ended_seq = 0;           // when it ended, in the service's order
    std::thread thread;
  };
  // Opens the run's dir (fresh, or resumed) and starts its thread.
  absl::Status StartRun(std::unique_ptr<Run> run, GivenConfig given,
                        bool resume) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The run's thread: the evolution, then its state written.
  void Evolve(Run* run);
  // Writes the run's service.textproto (its name, weight, priority, pause).
  absl::Status WriteSpec(const Run& run) const;
  // An ended run's evaluator freed.
  void Release(Run* run) ABSL_LOCKS_EXCLUDED(mu_);
  int ActiveRuns() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The run named `name` with work left; NOT_FOUND or FAILED_PRECONDITION.
  absl::StatusOr<Run*> ActiveRun(const std::string& name) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  int64_t QueuedGenomes() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const Options options_;
  dispatch::SlotBroker broker_;
  mutable absl::Mutex mu_;
  std::map<std::string, std::unique_ptr<Run>> runs_ ABSL_GUARDED_BY(mu_);
  int64_t ended_ ABSL_GUARDED_BY(mu_) = 0;  // runs ended so far
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_RUN_MANAGER_H_
