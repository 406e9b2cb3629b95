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
#include "common/genome.h"
#include "common/lifetime.h"
#include "mlin/v1/service.pb.h"

namespace mlin {

// The meaning of the wire contract (WorkerInfo.protocol): bump it whenever a
// worker of the previous release would compute something else for the same
// request (2: LifetimeConfig carries the Adam betas and advantage epsilon).
inline constexpr int kProtocolVersion = 2;
inline constexpr int kMaxJobsPerRequest = 64;
inline constexpr int kMaxTasksPerJob = 16;
// Upper bound of the work one request may ask for (jobs x tasks x steps), so
// no request can pin a worker for hours.
inline constexpr int64_t kMaxStepsPerRequest = 64LL * 16 * 2000;
// gRPC message size limit on both ends: 64 genomes of 137 KB fit.
inline constexpr int kMaxMessageBytes = 16 * 1024 * 1024;

// A request's contents, checked and converted. Errors are INVALID_ARGUMENT
// naming the field and the allowed range.
struct ValidatedRequest {
  LifetimeConfig lifetime;
  std::string lifetime_key;  // serialized lifetime proto: the cache key
  struct Job {
    uint64_t id;
    Genome genome;
    std::vector<TaskSpec> tasks;
  };
  std::vector<Job> jobs;
};
absl::StatusOr<ValidatedRequest> ValidateRequest(
    const v1::EvaluateRequest& req);

// A pass over the serialized request, guided by its descriptors, before
// anything is parsed: every repeated field within its limit (jobs, tasks,
// hazards, goals), singular message and bytes fields at most once, at most 16
// unknown fields per message, no genome's params longer than a genome, in
// every nested message. So a small message of many empty entries (known or
// unknown) cannot make a worker allocate gigabytes. Errors are
// INVALID_ARGUMENT naming the field; bytes that are not protobuf wire format
// pass (the parse rejects them).
absl::Status PreScanRequest(absl::string_view bytes);

// The build's numerics: ISA flags and the reference evaluation hash.
std::string IsaDescription();
v1::WorkerInfo LocalWorkerInfo(int threads);

class EvaluationService {
 public:
  explicit EvaluationService(int threads);
  ~EvaluationService();

  absl::StatusOr<v1::EvaluateResponse> Evaluate(const v1::EvaluateRequest& req);
  int threads() const { return threads_; }

  // Evaluates already-validated jobs into `out`. `cancelled`, checked once a
  // slot is free and between jobs, lets a call the client abandoned (deadline,
  // cancel) give its slot back; then it returns false.
  bool EvaluateJobs(const ValidatedRequest& req, v1::EvaluateResponse* out,
                    const std::function<bool()>& cancelled = nullptr);

 private:
  struct Slot;
  Slot* Acquire();
  void Release(Slot* slot);

  const int threads_;
  absl::Mutex mu_;
  std::vector<std::unique_ptr<Slot>> slots_;
  std::vector<Slot*> free_ ABSL_GUARDED_BY(mu_);
};

void ToProto(const GenomeResult& r, uint64_t id, v1::GenomeResult* out);
// The wire form back (the PPO statistics are not on the wire).
GenomeResult FromProto(const v1::GenomeResult& r);
// A genome and its tasks as one job on the wire.
void ToProto(const Genome& genome, absl::Span<const TaskSpec> tasks,
             uint64_t id, v1::GenomeJob* out);

}  // namespace mlin

#endif  // MLIN_WORKER_EVALUATION_SERVICE_H_
