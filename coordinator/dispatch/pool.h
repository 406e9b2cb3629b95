// The workers of a fleet: name resolution, probing (the numerics check),
// back-off after failures, each worker's state and its stats.
//
// Workers are named by `targets` ("host:port"); a DNS name that resolves to
// several addresses counts as several workers, and names are re-resolved
// every `resolve_interval_s` so workers added mid-run join. Before use, each
// worker is probed (GetInfo, sent by the transport) and refused, with a log
// line, if its numerics fingerprint differs from the coordinator's build or
// it lacks the run's environment. A failed worker is probed again with
// exponential back-off.
//
// The pool holds no run's lifetime: a probe is judged against the run it
// was made for (RunConfig). Its clock is the caller's (every method takes
// `now`), so its state machine runs on a fake clock in tests.
//
// Not thread-safe: its owner serializes every call, and Worker fields, under
// one lock (RemoteEvaluator::mu_).
#ifndef MLIN_COORDINATOR_DISPATCH_POOL_H_
#define MLIN_COORDINATOR_DISPATCH_POOL_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "coordinator/dispatch/run_config.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin {

// host:port entries -> concrete addresses (IPv4 preferred; IPv6 as [a]:p).
// Entries that do not parse (CheckHostPort) or resolve are skipped and, with
// `unresolved`, listed there.
std::vector<std::string> ResolveTargets(
    const std::vector<std::string>& targets,
    std::vector<std::string>* unresolved = nullptr);

namespace dispatch {

using Clock = std::chrono::steady_clock;

enum class WorkerState { kNew, kProbing, kUp, kDown, kRefused, kQuarantined };
const char* StateName(WorkerState s);

struct Stream;  // transport.h

struct Worker {
  std::string address;
  std::unique_ptr<v1::Worker::Stub> stub;
  WorkerState state = WorkerState::kNew;
  // Slots the run may use: what it reported (`slots`), or, when runs share
  // the fleet (slot_broker.h), the run's grant; `excluded`: a grant of none.
  int capacity = 0;
  int slots = 0;
  bool excluded = false;
  // A run sharing the fleet: its grant here (0: the fleet is the run's),
  // the most genomes it keeps on this worker at once.
  int grant = 0;
  int in_flight = 0;  // genomes in its calls
  int calls_in_flight = 0;
  // How long one of its genomes holds a slot (RecordIdleCall: a moving
  // average, leaning to the fastest, of calls sent while it held none,
  // latency over rounds); 0 until one is answered, and again when another
  // process answers at its address.
  double job_seconds = 0;
  int untimed_in_flight = 0;  // genomes in calls sent before any timing
  // When its queue is expected to drain (calls sent so far, at
  // job_seconds each over its slots); the answer of its last call sets it.
  Clock::time_point free_at{};
  Clock::time_point busy_since{};  // its first call since it held none
  int busy_jobs = 0;               // genomes sent to it since then
  int64_t evaluations = 0;
  int64_t failures = 0;
  int consecutive_failures = 0;
  Clock::time_point next_probe{};  // kDown / kRefused: when to probe again
  Clock::time_point next_check{};  // kUp: when to re-check its numerics
  bool probe_in_flight = false;
  uint64_t instance = 0;  // its process's id (WorkerInfo.instance)
  // Genomes its lineage cache holds (WorkerInfo.lineage_cache_bytes; 0:
  // lineages go whole).
  int64_t cache_genomes = 0;
  uint64_t dispatch_serial = 0;    // the Dispatch that last listed it first
  int64_t evaluations_before = 0;  // its answers before this EvaluateAll
  std::string note;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<grpc::GenericStub> generic;  // for EvaluateStream
  bool streams = false;  // WorkerInfo.streams, unless refused below
  // Its EvaluateStream ended UNIMPLEMENTED (a proxy without it, say):
  // unary calls for the rest of the run, whatever GetInfo says.
  bool stream_unimplemented = false;
  Stream* stream = nullptr;  // open, not broken; the transport's
};

// Whether `a` and `b` are one worker process (one address, or one instance
// id at two addresses): two answers must come from two processes.
bool SameProcess(const Worker* a, const Worker* b);

// Quarantines `w` for the run (logged once); its answers are the
// verifier's to drop.
void QuarantineWorker(Worker* w, const std::string& why);

class WorkerPool {
 public:
  struct Options {
    double resolve_interval_s = 10;
    double max_backoff_s = 30;
    double recheck_interval_s = 30;  // re-probe live workers (numerics)
    v1::WorkerInfo local;            // the coordinator's own fingerprint
  };
  // What a probe's answer means for the answers the worker gave.
  struct ProbeOutcome {
    bool drop_answers = false;  // refused: what it said is not trusted
    bool new_instance = false;  // another process: its cache is gone
  };

  explicit WorkerPool(Options options);

  // Whether the names are due for resolution at `now` (the first call always
  // is); a due check starts the next interval.
  bool ResolveDue(Clock::time_point now);
  // Adds a worker, with its channel, per address not yet known.
  void AddAddresses(const std::vector<std::string>& addresses);
  // The workers whose probe is due at `now`, each marked probing (one that
  // is up stays usable meanwhile); the caller sends each a GetInfo.
  std::vector<Worker*> DueProbes(Clock::time_point now);
  // A probe's answer, judged against the run `run` (its environment).
  ProbeOutcome ApplyProbe(Worker* w, const grpc::Status& status,
                          const v1::WorkerInfo& info, const RunConfig& run,
                          Clock::time_point t);
  // A failed call: down, probed again after an exponential back-off (per
  // incident, not per failed call).
  void MarkFailed(Worker* w, const std::string& why, Clock::time_point now);
  // Back-pressure (RESOURCE_EXHAUSTED): probed again shortly, without
  // growing the back-off.
  void MarkBusy(Worker* w, const std::string& message, Clock::time_point t);
  // A call of `jobs` genomes to `w` ended at `t` (answered or not).
  void CallEnded(Worker* w, int jobs, bool untimed, Clock::time_point t);
  // Every worker's answers so far count as before the generation now
  // starting.
  void StartGeneration();

  bool AllQuarantined() const;
  bool AnyUp() const;
  bool AnyProbing() const;
  int CountUp() const;
  // Every worker's address and note, for the all-quarantined error.
  std::string Notes() const;
  // Why the run waits, when no worker is up, none is being probed and
  // nothing is computed here (`idle`); logged at most every 10 s.
  void UpdateWaiting(bool idle, int waiting_evaluations, Clock::time_point now);
  void ResetNoneLog(Clock::time_point now) { last_none_log_ = now; }
  const std::string& waiting() const { return waiting_; }
  void Export(bool use_streams, v1::WorkerList* list) const;

  const std::vector<std::unique_ptr<Worker>>& workers() const {
    return workers_;
  }
  const Options& options() const { return options_; }

 private:
  // A refusal: probed again in 60 s, logged (the note, then `consequence`),
  // its answers dropped.
  ProbeOutcome Refuse(Worker* w, std::string note, const char* consequence,
                      Clock::time_point t);
  // The run's environment, when it is not the navigation task, as the
  // worker and the coordinator report it; empty when they match.
  std::string EnvironmentMismatch(const v1::WorkerInfo& info,
                                  const RunConfig& run) const;

  Options options_;
  std::vector<std::unique_ptr<Worker>> workers_;
  Clock::time_point last_resolve_{};
  std::string waiting_;  // why the run waits, if it does
  Clock::time_point last_none_log_{};
};

}  // namespace dispatch
}  // namespace mlin

#endif  // MLIN_COORDINATOR_DISPATCH_POOL_H_
