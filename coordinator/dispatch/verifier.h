// No answer is believed unchecked (the volunteer-computing stance: a worker
// may be broken or lying). The verifier decides which answers stand:
//  - CheckAnswers: every answer passes CheckGenomeResult (shape, ranges, no
//    infinity, the fitness sums), one per job of the call, and names the
//    genome it evaluated (ParamHash and learning rate) where the coordinator
//    knows it. One that does not is a fault: the worker is quarantined.
//  - ValidateOwnRequest: a worker's INVALID_ARGUMENT is its fault only if the
//    coordinator's own request passes the worker's checks.
//  - Accept: replication (a `verify` job, and any job whose first answer is
//    NaN, needs two agreeing answers from two worker processes), the audit
//    (the coordinator computes one replicated job a generation, and every
//    NaN, itself) and arbitration (on a disagreement the coordinator's own
//    answer decides; every worker that disagrees with it is quarantined;
//    when all differ the run stops).
//  - Quarantine: for the run, every answer of the worker in this generation
//    dropped (its jobs go again).
//
// It holds no run's lifetime: the Generation carries its run's, and the
// coordinator's own evaluations come from the caller (an Arbiter, made per
// run). Not thread-safe: its owner serializes every call.
#ifndef MLIN_COORDINATOR_DISPATCH_VERIFIER_H_
#define MLIN_COORDINATOR_DISPATCH_VERIFIER_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/functional/function_ref.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "coordinator/dispatch/generation.h"
#include "coordinator/dispatch/pool.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "coordinator/dispatch/run_config.h"
#include "mlin/v1/service.pb.h"

namespace mlin::dispatch {

// What CheckAnswers counts of the answers it passes.
struct AnswerCounts {
  int64_t mutations_replayed = 0;
  int64_t lineage_jobs = 0;
};

// The results of a successful call of `batch` (job indices) with `bases`
// (as sent), each checked (one per job, in order, plausible, of the genome
// asked for where it is known); DataLoss names the fault. A job sent from a
// base that the worker says it no longer holds (base_missing) is left
// default in `out`.
absl::Status CheckAnswers(const v1::EvaluateResponse& response,
                          const std::vector<int>& batch,
                          const std::vector<const LineageNode*>& bases,
                          const std::vector<EvalJob>& jobs,
                          const RunConfig& run, std::vector<GenomeResult>* out,
                          AnswerCounts* counts);

// The worker's own validation of a call's jobs, run by the coordinator
// when a worker refuses the call: a failure is the coordinator's fault
// (an error that ends the run), a pass the worker's.
absl::Status ValidateOwnRequest(const std::vector<int>& batch,
                                const std::vector<const LineageNode*>& bases,
                                const std::vector<EvalJob>& jobs,
                                const RunConfig& run);

// The coordinator's own evaluations for one run (arbitration, the audit, or
// the second evaluation when no other worker can take it): made per run,
// like a Generation, with the run's config.
class Arbiter {
 public:
  explicit Arbiter(const RunConfig* run)
      : run_(run), here_cache_(int64_t{32} << 20) {}
  // The genome of a lineage job rebuilt here, checking its stored hashes.
  // DataLoss when one disagrees with the coordinator's rebuild.
  absl::StatusOr<std::shared_ptr<const Genome>> Rebuild(const EvalJob& job);
  absl::StatusOr<GenomeResult> Evaluate(const EvalJob& job);

 private:
  const RunConfig* run_;
  GenomeCache here_cache_;  // genomes the coordinator rebuilt
  std::unique_ptr<GenomeEvaluator> evaluator_;  // lazily made
};

class Verifier {
 public:
  // The coordinator's own answer for job j (the caller may let monitors in
  // meanwhile: a lifetime takes a while).
  using EvaluateHere = absl::FunctionRef<absl::StatusOr<GenomeResult>(int)>;

  // Records a checked answer of `w` (nullptr: the coordinator) for job `j`;
  // settles the job when enough agreeing answers are in (arbitrating on a
  // disagreement). An error ends the run.
  absl::Status Accept(Worker* w, int j, GenomeResult r, Generation* gen,
                      EvaluateHere here);
  // Quarantines `w` for the run and drops every answer it gave in `gen`.
  void Quarantine(Worker* w, const std::string& why, Generation* gen);
  // Drops every answer `w` gave in `gen` (its jobs are queued again).
  static void DropAnswers(Worker* w, Generation* gen);

  int64_t verifications() const { return verifications_; }
  int64_t mismatches() const { return mismatches_; }
  const std::string& warning() const { return warning_; }

 private:
  void Settle(int j, Generation* gen);
  // Two answers differ: the coordinator's own decides.
  absl::Status Arbitrate(Worker* w, int j, GenomeResult r, Generation* gen,
                         EvaluateHere here);
  // Workers that agree may share a bug (one build, one mistake): the
  // coordinator computes the job itself as well.
  absl::Status Audit(int j, Generation* gen, EvaluateHere here);

  int64_t verifications_ = 0;
  int64_t mismatches_ = 0;
  std::string warning_;  // the latest run-level warning
};

}  // namespace mlin::dispatch

#endif  // MLIN_COORDINATOR_DISPATCH_VERIFIER_H_
