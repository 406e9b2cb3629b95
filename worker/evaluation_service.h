// The worker's science, behind the wire: validation of an EvaluateRequest
// and the evaluation of its jobs on a bounded set of evaluator slots. No gRPC
// here (worker_main.cc adapts it), so it is unit-tested directly.
//
// Thread-safe: up to `threads` Evaluate calls compute at once; more wait for a
// free slot. Each slot caches one GenomeEvaluator per lifetime config, so a
// stream of requests with the same settings allocates nothing after warm-up.
#ifndef MLIN_WORKER_EVALUATION_SERVICE_H_
#define MLIN_WORKER_EVALUATION_SERVICE_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "common/learning/lifetime.h"
#include "common/nn/genome.h"
#include "mlin/v1/service.pb.h"
#include "wire/codec.h"

namespace mlin {

class EvaluationService {
 public:
  // `cache_bytes`: the bound of the cache of genomes rebuilt from lineages
  // (0: no cache; every lineage job replays from its init).
  explicit EvaluationService(int threads, int64_t cache_bytes = 0);
  ~EvaluationService();

  absl::StatusOr<v1::EvaluateResponse> Evaluate(const v1::EvaluateRequest& req);
  int threads() const { return threads_; }
  int64_t cache_bytes() const { return cache_.max_bytes(); }
  const GenomeCache& cache() const { return cache_; }

  // Evaluates job `index` of an already-validated request into `out` on a
  // free slot (waiting for one). A lineage is rebuilt first, from the cache
  // where it can be; a rebuild whose hash differs from the lineage's is
  // DATA_LOSS; one based on a genome the cache no longer holds is answered
  // base_missing (OK, nothing computed). `cancelled`, checked once a slot is
  // taken and before each mutation step a rebuild replays, lets a call the
  // client abandoned give its slot back (CANCELLED).
  absl::Status EvaluateJob(const ValidatedRequest& req, int index,
                           v1::GenomeResult* out,
                           const std::function<bool()>& cancelled = nullptr);
  // Every job of `req` in turn into `out` (the first error stops it).
  absl::Status EvaluateJobs(const ValidatedRequest& req,
                            v1::EvaluateResponse* out,
                            const std::function<bool()>& cancelled = nullptr);

  // Mutation steps replayed and lineage jobs served, over the service's life,
  // and the jobs answered base_missing (their base was not cached).
  int64_t mutations_replayed() const;
  int64_t lineage_jobs() const;
  int64_t base_misses() const;

 private:
  struct Slot;
  Slot* Acquire();
  void Release(Slot* slot);

  const int threads_;
  GenomeCache cache_;
  mutable absl::Mutex mu_;
  std::vector<std::unique_ptr<Slot>> slots_;
  std::vector<Slot*> free_ ABSL_GUARDED_BY(mu_);
  int64_t replayed_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t lineage_jobs_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t base_misses_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace mlin

#endif  // MLIN_WORKER_EVALUATION_SERVICE_H_
