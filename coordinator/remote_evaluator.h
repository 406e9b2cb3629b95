// Evaluation on gRPC workers (the design card's farm-out).
//
// Workers are named by `targets` ("host:port"); a DNS name that resolves to
// several addresses counts as several workers, and names are re-resolved
// every `resolve_interval_s` so workers added mid-run join. Before use, each
// worker is probed (GetInfo) and refused, with a log line, if its numerics
// fingerprint differs from the coordinator's build.
//
// Dispatch runs on the thread that calls EvaluateAll, over one completion
// queue. A call carries genomes (lineages where the job has one, else the
// parameters), as many as call_sizing.h says: whole rounds of the worker's
// slots up to when the generation should end, once workers are timed; a
// worker holds at most two calls; a child goes first to the worker that
// evaluated its parent (its lineage cache holds it). Every call has a
// deadline sized from the work it carries and the work queued before it. A
// call that fails or times out puts its genomes back at the front of the
// queue (another worker takes them) and the worker is probed again with
// exponential backoff. The run
// goes on while one worker is alive and logs clearly while none is.
//
// No answer is believed unchecked (the volunteer-computing stance: a worker
// may be broken or lying):
//  - Every answer passes CheckGenomeResult (shape, ranges, no infinity, the
//    fitness sums), one per job of the call, and names the genome it
//    evaluated (ParamHash and learning rate) where the coordinator knows it.
//    One that does not is a fault: the worker is quarantined for the run and
//    everything it returned in this EvaluateAll is computed again elsewhere. So
//    is an INVALID_ARGUMENT for a request that passes the coordinator's own
//    validation, run when a worker refuses a call (ValidateOwnRequest: the
//    worker's checks; a request that fails them ends the run instead).
//  - A job with `verify` set, and any job whose first answer is NaN, needs
//    two answers from different workers that agree bit for bit (fitness is
//    deterministic). When they differ, the coordinator evaluates the genome
//    itself and quarantines every worker that disagrees with it; when all
//    differ the run stops with an error. When no other worker can take the
//    second evaluation, the coordinator computes it itself.
//  - When every known worker is quarantined, EvaluateAll fails.
//
// Thread-safety: EvaluateAll runs on one thread at a time; Workers(),
// WorkersUp(), Retries(), Verifications() and Mismatches() may be called from
// any thread.
#ifndef MLIN_COORDINATOR_REMOTE_EVALUATOR_H_
#define MLIN_COORDINATOR_REMOTE_EVALUATOR_H_

#include <array>
#include <chrono>
#include <deque>
#include <memory>
#include <set>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/synchronization/mutex.h"
#include "common/checks/result_checks.h"
#include "common/evolution/lineage.h"
#include "coordinator/population_evaluator.h"
#include "google/protobuf/arena.h"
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

class RemoteEvaluator : public PopulationEvaluator {
 public:
  struct Options {
    std::vector<std::string> targets;
    double resolve_interval_s = 10;
    double min_deadline_s = 10;  // every call gets at least this
    double probe_timeout_s = 5;
    double max_backoff_s = 30;
    double recheck_interval_s = 30;  // re-probe live workers (numerics)
    int max_attempts = 100;          // per genome, before the run fails
    // Most jobs per call (<= kMaxJobsPerRequest); 0: exactly the worker's
    // capacity.
    int max_jobs_per_call = 64;
    // Batches go over one EvaluateStream per worker that serves it
    // (WorkerInfo.streams) rather than one Evaluate call each: the same
    // requests and answers, without gRPC's per-call cost. A stream call's
    // deadline is the coordinator's own timer; a call past it breaks the
    // worker's stream (its other calls fail as a unary call's would, and the
    // worker is probed again).
    bool use_streams = true;
    // Benchmarks (bench/coordinator_scale.py --trace): appends a line per
    // answered call after each EvaluateAll: its EvaluateAll's number, its
    // stream call id (0 on a unary call), and when it was sent and
    // answered, in steady-clock nanoseconds (CLOCK_MONOTONIC: comparable
    // with another process's on the same host).
    std::string call_trace_path;
    v1::WorkerInfo local;  // the coordinator's own fingerprint
    LifetimeConfig lifetime;
  };
  explicit RemoteEvaluator(Options options);
  ~RemoteEvaluator() override;

  absl::Status EvaluateAll(const std::vector<EvalJob>& jobs,
                           std::vector<GenomeResult>* results,
                           const std::function<void(int)>& progress) override;
  v1::WorkerList Workers() const override;
  int WorkersUp() const override;
  int64_t Retries() const override;
  int64_t Verifications() const override;
  int64_t Mismatches() const override;
  std::string Note() const override;
  std::string Warning() const override;
  void Counters(EvaluatorCounters* out) const override;
  bool NeedsGenomes() const override { return false; }

 private:
  using Clock = std::chrono::steady_clock;
  enum class State { kNew, kProbing, kUp, kDown, kRefused, kQuarantined };
  struct Stream;
  static const char* StateName(State s);
  struct Worker {
    std::string address;
    std::unique_ptr<v1::Worker::Stub> stub;
    State state = State::kNew;
    int capacity = 0;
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
    Stream* stream = nullptr;  // open, not broken; in streams_
  };
  struct Tag;
  struct Call;
  friend struct Call;
  struct StreamOp;
  struct Generation;  // the dispatch state of one EvaluateAll

  void MaybeResolve(Clock::time_point now) ABSL_LOCKS_EXCLUDED(mu_);
  void StartProbes(Clock::time_point now) ABSL_LOCKS_EXCLUDED(mu_);
  // The jobs of `batch` (job indices), in order, into `req`'s jobs (a lineage
  // job's history shared with the previous one goes once; where bases[k] is
  // set, only the steps after that genome, which the worker holds); returns
  // their tasks. `bases`: empty, or one entry per job.
  int64_t EncodeJobs(const std::vector<int>& batch,
                     const std::vector<EvalJob>& jobs,
                     const std::vector<const LineageNode*>& bases,
                     v1::EvaluateRequest* req) const;
  // The worker's own validation of a call's jobs, run by the coordinator
  // when a worker refuses the call: a failure is the coordinator's fault
  // (an error that ends the run), a pass the worker's.
  absl::Status ValidateOwnRequest(const Call& c,
                                  const std::vector<EvalJob>& jobs) const;
  // Sends `batch` (job indices) to `w` as one call.
  absl::Status StartCall(Worker* w, std::vector<int> batch,
                         const std::vector<EvalJob>& jobs, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The dispatch state of a new EvaluateAll: every job's tickets, first
  // dispatches routed to the worker that holds the parent.
  void StartGeneration(const std::vector<EvalJob>& jobs, Generation* gen)
      ABSL_LOCKS_EXCLUDED(mu_);
  // Up to `max` jobs for `w`: its preferred ones, then the queue's, then
  // another worker's preferred ones.
  std::vector<int> TakeBatch(Worker* w, int max, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Whether a call to `w` now sends job `j` as the steps after its base.
  static bool SendsBased(const Generation& gen, int j, const Worker& w);
  // Starts calls on every worker with room.
  absl::Status Dispatch(const std::vector<EvalJob>& jobs, Generation* gen,
                        std::vector<int>* here)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Jobs no worker may take (into `here`), every worker quarantined (an
  // error), or no worker up (a note and a log line).
  absl::Status FindStranded(Generation* gen, std::vector<int>* here,
                            Clock::time_point now)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void HandleProbe(Call* c, Clock::time_point t, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status HandleEvaluate(Call* c, const std::vector<EvalJob>& jobs,
                              Clock::time_point t, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The results of a successful call, each checked (one per job, in order,
  // plausible, of the genome asked for where it is known); DataLoss names
  // the fault. A job sent from a base that the worker says it no longer
  // holds (base_missing) is left default in `out`.
  absl::Status CheckAnswers(const Call& c, const std::vector<EvalJob>& jobs,
                            std::vector<GenomeResult>* out)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void MarkFailed(Worker* w, const std::string& why, Clock::time_point now)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Quarantines `w` for the run and drops every answer it gave in `gen`.
  void Quarantine(Worker* w, const std::string& why, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void Refill(Generation* gen, int job) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Drops every answer `w` gave in `gen` (its jobs are queued again).
  void DropAnswers(Worker* w, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Records a checked answer of `w` for `job`; settles the job when enough
  // agreeing answers are in (arbitrating on a disagreement).
  absl::Status Accept(Worker* w, int job, GenomeResult r,
                      const std::vector<EvalJob>& jobs, Generation* gen)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The coordinator's own evaluation of a job (arbitration, or the second
  // evaluation when no other worker can take it).
  // DataLoss when a stored hash disagrees with the coordinator's rebuild.
  absl::StatusOr<GenomeResult> EvaluateHere(const EvalJob& job);
  // A finished call (answered, failed or timed out): handled, its response
  // kept for reuse, deleted. `jobs` and `gen` null: the evaluator is being
  // destroyed, nothing is handled. `done_now`: the generation's settled jobs.
  absl::Status Complete(Call* c, const std::vector<EvalJob>* jobs,
                        Generation* gen, int* done_now)
      ABSL_LOCKS_EXCLUDED(mu_);
  // Streams: the worker's open stream (started now if it has none); one
  // queued write sent when the stream is free; a completed stream operation;
  // every unanswered call of a stream failed with `why` and the stream
  // cancelled; streams whose calls are past their deadline broken.
  Stream* OpenStream(Worker* w) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void WriteNext(Stream* s);
  // No more calls go on `s` (the worker opens another); its unanswered ones
  // fail when its finish says why (or at once, in BreakStream).
  void Detach(Stream* s) ABSL_LOCKS_EXCLUDED(mu_);
  // The finish, once it is wanted (the read or the start failed) and no
  // write is in flight.
  void MaybeFinish(Stream* s);
  // One completion-queue event (a unary call done, or a stream operation).
  absl::Status HandleEvent(void* tag, bool ok, const std::vector<EvalJob>& jobs,
                           Generation* gen, int* done_now)
      ABSL_LOCKS_EXCLUDED(mu_);
  absl::Status HandleStreamOp(StreamOp* op, bool ok,
                              const std::vector<EvalJob>* jobs, Generation* gen,
                              int* done_now) ABSL_LOCKS_EXCLUDED(mu_);
  absl::Status BreakStream(Stream* s, const grpc::Status& why,
                           const std::vector<EvalJob>* jobs, Generation* gen,
                           int* done_now) ABSL_LOCKS_EXCLUDED(mu_);
  absl::Status CheckStreamDeadlines(Clock::time_point now,
                                    const std::vector<EvalJob>& jobs,
                                    Generation* gen, int* done_now)
      ABSL_LOCKS_EXCLUDED(mu_);
  std::unique_ptr<v1::EvaluateResponse> SpareResponse();
  absl::StatusOr<std::shared_ptr<const Genome>> RebuildHere(const EvalJob& job);

  Options options_;
  v1::LifetimeConfig lifetime_proto_;  // the exported lifetime
  ResultLimits result_limits_;         // CheckAnswers' bounds, made once
  // StartCall's request lives on an arena reset for every call (gRPC
  // serializes it when the call starts): its lineages, tasks and lifetime
  // cost no malloc and free each. The first block is ours and is kept.
  std::vector<char> request_block_ = std::vector<char>(1 << 20);
  google::protobuf::Arena request_arena_{request_block_.data(),
                                         request_block_.size()};
  absl::Status lifetime_status_;
  GenomeCache here_cache_;  // genomes the coordinator rebuilt (arbitration)
  double expected_seconds_per_task_;
  grpc::CompletionQueue cq_;
  absl::flat_hash_set<Call*> outstanding_;  // owned; the dispatch thread's
  // Every stream not yet deleted (owned; the dispatch thread's), open or
  // draining its operations after a break.
  absl::flat_hash_set<Stream*> streams_;
  uint64_t next_call_id_ = 0;
  Clock::time_point next_deadline_scan_{};
  int64_t stream_calls_ = 0;  // calls sent on streams (dispatch thread)
  // Parsed-into responses kept for reuse (the dispatch thread's).
  std::vector<std::unique_ptr<v1::EvaluateResponse>> spare_responses_;
  Clock::time_point last_resolve_{};
  std::unique_ptr<GenomeEvaluator> arbiter_;  // dispatch thread; lazily made
  mutable absl::Mutex mu_;
  // The Worker objects' fields are guarded by mu_ too (read by Workers()).
  std::vector<std::unique_ptr<Worker>> workers_ ABSL_GUARDED_BY(mu_);
  int64_t retries_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t verifications_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t mismatches_ ABSL_GUARDED_BY(mu_) = 0;
  std::string waiting_ ABSL_GUARDED_BY(mu_);  // why the run waits, if it does
  std::string warning_ ABSL_GUARDED_BY(mu_);  // the latest run-level warning
  Clock::time_point last_none_log_ ABSL_GUARDED_BY(mu_){};
  // Which worker last evaluated each lineage (by key): it caches it.
  // and its answers then (what it has cached since is counted from there).
  struct Holder {
    Worker* worker;
    int64_t evaluations;
  };
  absl::flat_hash_map<LineageKey, Holder> holders_ ABSL_GUARDED_BY(mu_);
  int64_t replayed_ ABSL_GUARDED_BY(mu_) = 0;      // mutations, all jobs
  int64_t lineage_jobs_ ABSL_GUARDED_BY(mu_) = 0;  // answers to lineage jobs
  int64_t replayed_logged_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t lineage_jobs_logged_ ABSL_GUARDED_BY(mu_) = 0;
  // Lineage jobs sent from a genome their worker holds, and the answers
  // that said it no longer did (the job then went whole).
  int64_t based_jobs_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t dispatch_serial_ ABSL_GUARDED_BY(mu_) = 0;  // Dispatch calls
  int64_t base_misses_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t based_jobs_logged_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t base_misses_logged_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t wire_bytes_ ABSL_GUARDED_BY(mu_) = 0;    // request bytes sent
  int64_t wire_jobs_ ABSL_GUARDED_BY(mu_) = 0;     // genomes in them
  LatencyHistogram latency_ ABSL_GUARDED_BY(mu_);  // answered calls
  // Every worker's timing samples in one moving average (RecordIdleCall; 0:
  // none yet): the time of a genome on a worker not yet measured.
  double mean_job_seconds_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t epoch_ = 0;  // one per EvaluateAll; stale completions are dropped
  // Latencies of the successful calls of the last EvaluateAll.
  std::vector<double> latencies_ms_;
  std::vector<std::array<int64_t, 4>> call_trace_;  // Options::call_trace_path
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_REMOTE_EVALUATOR_H_
