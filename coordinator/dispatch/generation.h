// The dispatch state of one EvaluateAll: what it knows about each job (its
// tickets, the workers computing it, the answers in), shared by the
// scheduler (which job goes where) and the verifier (which answers stand).
// A generation carries its run's config: nothing else in dispatch holds one.
#ifndef MLIN_COORDINATOR_DISPATCH_GENERATION_H_
#define MLIN_COORDINATOR_DISPATCH_GENERATION_H_

#include <deque>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/container/inlined_vector.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "coordinator/dispatch/pool.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "coordinator/dispatch/run_config.h"

namespace mlin::dispatch {

// An "answer" is a checked result from one worker (nullptr: the coordinator
// itself).
struct Generation {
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
  const RunConfig* run = nullptr;               // the run these jobs are of
  uint64_t epoch = 0;                           // the EvaluateAll's number
  const std::vector<EvalJob>* specs = nullptr;  // the jobs themselves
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
  bool Knows(const Job& j, const Worker* w) const {
    for (const auto& a : j.answers)
      if (a.first && SameProcess(a.first, w)) return true;
    for (const Worker* b : j.busy_on)
      if (SameProcess(b, w)) return true;
    return false;
  }
  // Queues the dispatches job j still wants: its need, less its answers,
  // its calls on workers not quarantined, and its entries already queued.
  void Refill(int j);
};

}  // namespace mlin::dispatch

#endif  // MLIN_COORDINATOR_DISPATCH_GENERATION_H_
