// The gRPC Worker service: a thin adapter over EvaluationService that maps
// absl::Status to gRPC codes (INVALID_ARGUMENT names the field).
//
// Evaluate takes the raw request bytes (callback API) so that bytes which do
// not parse are answered INVALID_ARGUMENT by us, not INTERNAL by gRPC's
// deserialiser. Memory and threads are bounded: at most `threads` calls
// compute and `max_queue` wait (more are answered RESOURCE_EXHAUSTED at
// once, before their bytes are parsed); counts are checked on the raw bytes
// before the parse (PreScanRequest), and the work runs on a fixed pool of
// `threads` threads, never a thread per call. At most `max_streams`
// EvaluateStream calls are open at once (default twice the admitted calls):
// a stream reads one batch at a time, so this bounds the batches gRPC
// assembles for streams; more are refused RESOURCE_EXHAUSTED before any byte
// is read. After a burst of refusals, once nothing is admitted, the heap is
// trimmed (malloc_trim), so the memory a flood touched goes back to the
// system. Thread-safe.
#ifndef MLIN_WORKER_WORKER_SERVICE_H_
#define MLIN_WORKER_WORKER_SERVICE_H_

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "mlin/v1/service.grpc.pb.h"
#include "worker/evaluation_service.h"

namespace mlin {

// A fixed set of threads running queued tasks in order. The queue is not
// bounded here: callers admit work before they submit it.
class TaskPool {
 public:
  explicit TaskPool(int threads);
  ~TaskPool();  // runs what is queued, then joins
  void Submit(std::function<void()> task);

 private:
  void Loop();
  absl::Mutex mu_;
  std::deque<std::function<void()>> queue_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> threads_;
};

class WorkerServiceImpl final
    : public v1::Worker::WithRawCallbackMethod_Evaluate<
          v1::Worker::WithRawCallbackMethod_EvaluateStream<
              v1::Worker::Service>> {
 public:
  // `numerics_hash_override` != 0 replaces the reported hash (tests only).
  // `max_queue` < 0: as many waiting calls as threads.
  explicit WorkerServiceImpl(EvaluationService* service, int max_queue = -1,
                             uint64_t numerics_hash_override = 0);
  // At most this many open EvaluateStream calls (>= 1; the default is twice
  // the admitted calls). Call before serving.
  void set_max_streams(int n);
  int max_streams() const;
  int open_streams() const;
  // The reactor of a stream that ends (its slot freed).
  void StreamClosed();

  grpc::ServerUnaryReactor* Evaluate(grpc::CallbackServerContext* ctx,
                                     const grpc::ByteBuffer* request,
                                     grpc::ByteBuffer* response) override;
  grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>* EvaluateStream(
      grpc::CallbackServerContext* ctx) override;
  grpc::Status GetInfo(grpc::ServerContext*, const v1::WorkerInfoRequest*,
                       v1::WorkerInfo* info) override;

  int admitted() const;

  // One batch (an Evaluate call, or one request of an EvaluateStream):
  // admitted, pre-scanned, parsed, validated, then its jobs spread over the
  // slots. `done` runs once, on some thread, with the batch's status and,
  // when it is ok, the serialized EvaluateResponse; `call_id` is the
  // request's (0 when it could not be parsed, or when !needs_call_id and the
  // batch was refused busy: a unary call needs none). `cancelled` is polled
  // while the jobs run.
  using BatchDone =
      std::function<void(const absl::Status&, std::string, uint64_t call_id)>;
  void RunBatch(const grpc::ByteBuffer& request, const std::string& peer,
                std::function<bool()> cancelled, bool needs_call_id,
                BatchDone done);

  // What /metrics reports (a snapshot).
  struct Counters {
    int64_t evaluations = 0;   // jobs answered
    int64_t calls_ok = 0;      // Evaluate calls answered
    int64_t calls_failed = 0;  // failed after admission (cancelled, ...)
    int busy_slots = 0;        // jobs computing now
    int admitted = 0;          // calls computing or waiting
    // Calls refused before any work, by reason: busy (the queue is full),
    // unreadable, too_large (counts over the limits), unparseable, invalid
    // (a field out of range; the message names it).
    int64_t rejected_busy = 0, rejected_unreadable = 0, rejected_too_large = 0,
            rejected_unparseable = 0, rejected_invalid = 0;
    int64_t rejected_streams = 0;  // EvaluateStream calls past max_streams
    int open_streams = 0;
  };
  Counters GetCounters() const;

 private:
  struct Call;  // one admitted batch (worker_service.cc)
  // Admits one batch, or says why it is refused busy (empty: admitted).
  std::string Admit();
  // Job `i` of an admitted batch, on the pool; the last job answers.
  void RunJob(const std::shared_ptr<Call>& call, int i);
  void Leave();
  // malloc_trim once nothing is admitted or open after refusals.
  void MaybeTrim() ABSL_LOCKS_EXCLUDED(mu_);

  EvaluationService* service_;
  const int max_admitted_;
  uint64_t hash_override_;
  mutable absl::Mutex mu_;
  int admitted_ ABSL_GUARDED_BY(mu_) = 0;  // computing + waiting calls
  int max_streams_ ABSL_GUARDED_BY(mu_);
  int open_streams_ ABSL_GUARDED_BY(mu_) = 0;
  // Refusals since the heap was last trimmed.
  int64_t refused_since_trim_ ABSL_GUARDED_BY(mu_) = 0;
  Counters counters_ ABSL_GUARDED_BY(mu_);
  TaskPool pool_;  // last: joined first, while the rest is alive
};

// The worker's /metrics page (Prometheus text format): build info, slots,
// busy slots, admitted calls, evaluations, calls, refusals by reason, the
// lineage cache's bound and the mutations replayed.
std::string WorkerMetrics(const WorkerServiceImpl::Counters& c,
                          const v1::WorkerInfo& info,
                          int64_t mutations_replayed, int64_t base_misses = 0);

}  // namespace mlin

#endif  // MLIN_WORKER_WORKER_SERVICE_H_
