// Which jobs go to which worker, and how many per call: a generation's
// tickets (a child first to the worker that holds its parent), the batches
// (preferred jobs, then the queue, then stealing from other workers'
// preferred lists), call sizing and deadlines (call_sizing.h), and the
// workers' timings the sizing works from.
//
// It holds no run's lifetime: each Generation carries its run's
// (RunConfig). Not thread-safe: its owner serializes every call under the
// lock that guards the Worker fields.
#ifndef MLIN_COORDINATOR_DISPATCH_SCHEDULER_H_
#define MLIN_COORDINATOR_DISPATCH_SCHEDULER_H_

#include <cstdint>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/functional/function_ref.h"
#include "absl/status/status.h"
#include "common/evolution/lineage.h"
#include "coordinator/dispatch/generation.h"
#include "coordinator/dispatch/pool.h"

namespace mlin::dispatch {

// How a call was sent, as its answer's timing needs it.
struct SentCall {
  // Its worker held no other call when it was sent: its latency is its own
  // rounds' (a sample of the worker's job_seconds), at the worker's
  // capacity then.
  bool idle = false;
  int capacity = 1;
  // Sent before the worker or the fleet was timed: its genomes count as
  // held (free_at did not move for them).
  bool untimed = false;
};

// The deadline of a call of `jobs` genomes carrying `tasks` tasks to a
// worker with `in_flight` genomes in its calls and `capacity` slots: it runs
// a call's jobs `capacity` at a time, after the jobs it already holds, so
// the deadline covers every round.
double CallDeadlineSeconds(int in_flight, int jobs, int capacity, int64_t tasks,
                           double min_deadline_s,
                           double expected_seconds_per_task);

class Scheduler {
 public:
  // Starts a call of `batch` (job indices) to the worker: false stops the
  // dispatch (the run fails with what the callback kept).
  using StartCall = absl::FunctionRef<bool(Worker*, std::vector<int>)>;

  // The dispatch state of a new EvaluateAll (`gen` carries its run, epoch
  // and jobs): every job's tickets, first dispatches routed to the worker
  // that holds the parent.
  void StartGeneration(WorkerPool& pool, Generation* gen);
  // Whether a call to `w` now sends job `j` as the steps after its base.
  static bool SendsBased(const Generation& gen, int j, const Worker& w);
  // Per job of `batch`, the base a call to `w` sends it from (empty when
  // none is); `based` counts them.
  static std::vector<const LineageNode*> BasesFor(const std::vector<int>& batch,
                                                  const Generation& gen,
                                                  const Worker& w,
                                                  int64_t* based);
  // Up to `max` jobs for `w`: its preferred ones, then the queue's, then
  // another worker's preferred ones.
  std::vector<int> TakeBatch(Worker* w, int max, Generation* gen) const;
  // Starts calls on every worker with room; `max_jobs_per_call` as in
  // RemoteEvaluator::Options.
  void Dispatch(WorkerPool& pool, int max_jobs_per_call, Generation* gen,
                StartCall start_call);
  // Jobs no worker may take (they want a second answer, and every worker
  // that may take them gave or computes the first) into `here`.
  void FindStranded(const WorkerPool& pool, Generation* gen,
                    std::vector<int>* here) const;

  // A call of `jobs` genomes goes to `w` at `started`: its load and timing.
  SentCall NoteSent(Worker* w, int jobs, Clock::time_point started);
  // A believed answer to a call sent as `sent`, `latency_s` after it.
  void NoteAnswered(Worker* w, const SentCall& sent, int jobs,
                    double latency_s);
  // `w` answered the genome of `key`: its lineage cache holds it.
  void NoteHolder(const LineageKey& key, Worker* w) {
    holders_[key] = Holder{w, w->evaluations};
  }
  // Another process at `w`'s address: it holds nothing.
  void ForgetWorker(const Worker* w);
  // Logs what call sizing works from (the workers' seconds per genome).
  void LogTimings(const WorkerPool& pool) const;

  double mean_job_seconds() const { return mean_job_seconds_; }

 private:
  // Which worker last evaluated each lineage (by key): it caches it; and
  // its answers then (what it has cached since is counted from there).
  struct Holder {
    Worker* worker;
    int64_t evaluations;
  };
  // The worker that holds job i's parent (or, for an elite, the genome),
  // recorded as its base; null when none is up.
  Worker* FindHolder(const EvalJob& spec, Generation::Job* s) const;
  // The workers up, in dispatch order: those holding parents of jobs not
  // yet sent first, then the rest in the fleet's order.
  std::vector<Worker*> DispatchOrder(WorkerPool& pool, Generation* gen);

  absl::flat_hash_map<LineageKey, Holder> holders_;
  uint64_t dispatch_serial_ = 0;  // Dispatch calls
  // Every worker's timing samples in one moving average (RecordIdleCall; 0:
  // none yet): the time of a genome on a worker not yet measured.
  double mean_job_seconds_ = 0;
};

}  // namespace mlin::dispatch

#endif  // MLIN_COORDINATOR_DISPATCH_SCHEDULER_H_
