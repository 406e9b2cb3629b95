// The wire to the workers: unary calls (Evaluate, GetInfo) and one
// EvaluateStream per worker that serves it, over one completion queue, and
// the call trace of the benchmarks.
//
// A stream call's deadline is the transport's own timer: a call past it
// breaks the worker's stream (its other calls fail as a unary call's
// would). A stream that ends UNIMPLEMENTED (a proxy without it, say) turns
// its worker to unary calls for the rest of the run.
//
// It knows no run: a request arrives built (EncodeJobs, with the run's
// lifetime) and a finished call goes back to the caller's handler, whatever
// run it was made for. Runs on the dispatch thread only; the Worker fields
// it touches (stream, streams, stream_unimplemented) it writes under
// `worker_mu`, the lock that guards them.
#ifndef MLIN_COORDINATOR_DISPATCH_TRANSPORT_H_
#define MLIN_COORDINATOR_DISPATCH_TRANSPORT_H_

#include <array>
#include <chrono>
#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/functional/function_ref.h"
#include "absl/status/status.h"
#include "absl/synchronization/mutex.h"
#include "common/evolution/lineage.h"
#include "coordinator/dispatch/pool.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "google/protobuf/arena.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin::dispatch {

// The jobs of `batch` (job indices), in order, into `req`'s jobs (a lineage
// job's history shared with the previous one goes once; where bases[k] is
// set, only the steps after that genome, which the worker holds); returns
// their tasks. `bases`: empty, or one entry per job.
int64_t EncodeJobs(const std::vector<int>& batch,
                   const std::vector<EvalJob>& jobs,
                   const std::vector<const LineageNode*>& bases,
                   v1::EvaluateRequest* req);

// What a completion-queue tag points at: a unary call, or one operation of
// a stream.
struct Tag {
  enum Type { kCall, kStreamOp } type;
};

struct Call : Tag {
  Call() : Tag{kCall} {}
  enum Kind { kEvaluate, kProbe } kind;
  Clock::time_point started = Clock::now();
  Worker* worker = nullptr;
  std::vector<int> jobs;  // the genomes it carries, in request order
  // Per job, the genome the worker was asked to start from (Lineage.base_key),
  // or null where the lineage went whole; empty when none was based.
  std::vector<const LineageNode*> bases;
  uint64_t epoch = 0;
  grpc::ClientContext ctx;
  grpc::Status status;
  // From the transport's spare responses and back: parsing into a cleared
  // response reuses its results' memory.
  std::unique_ptr<v1::EvaluateResponse> response;
  v1::WorkerInfo info;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::EvaluateResponse>>
      eval_rpc;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::WorkerInfo>> info_rpc;
  // A batch on a stream: its id there, and the coordinator's own deadline
  // for its answer.
  uint64_t call_id = 0;
  Clock::time_point deadline{};
  // Its worker held no other call when it was sent: its latency is its own
  // rounds' (a sample of the worker's job_seconds), at the worker's
  // capacity then.
  bool sent_idle = false;
  int capacity = 1;
  // Sent before the worker or the fleet was timed: its genomes count as
  // held (free_at did not move for them).
  bool untimed = false;
};

struct StreamOp : Tag {
  enum Op { kStart, kRead, kWrite, kFinish };
  StreamOp(Stream* s, Op o) : Tag{kStreamOp}, stream(s), op(o) {}
  Stream* stream;
  Op op;
};

// One worker's EvaluateStream. Operations in flight: the start, one read
// (always, once started, until it fails), at most one write, and the finish
// (after the read fails). Deleted when broken and no operation is left.
struct Stream {
  explicit Stream(Worker* w) : worker(w) {}
  Worker* worker;
  grpc::ClientContext ctx;
  std::unique_ptr<grpc::GenericClientAsyncReaderWriter> rw;
  StreamOp start_op{this, StreamOp::kStart}, read_op{this, StreamOp::kRead},
      write_op{this, StreamOp::kWrite}, finish_op{this, StreamOp::kFinish};
  int ops = 0;  // operations in the completion queue
  bool started = false;
  bool writing = false;
  bool broken = false;     // detached: no more calls go on it
  bool cancelled = false;  // TryCancel called
  bool finish_wanted = false, finish_issued = false;
  bool finished = false;  // Finish completed
  std::deque<grpc::ByteBuffer> to_write;
  grpc::ByteBuffer writing_buf;  // the write in flight
  grpc::ByteBuffer read_buf;
  grpc::Status status;  // Finish's
  // Sent or queued, not answered (owned).
  absl::flat_hash_map<uint64_t, Call*> calls;
};

class Transport {
 public:
  // A finished call (answered, failed or timed out), handed over.
  using OnDone = absl::FunctionRef<absl::Status(std::unique_ptr<Call>)>;
  enum class Wait { kEvent, kTimeout, kShutdown };

  explicit Transport(absl::Mutex* worker_mu) : worker_mu_(worker_mu) {}
  // Cancels every call and drains the streams (bounded), dropping what
  // finishes.
  ~Transport();

  // A GetInfo to `w`, answered as a kProbe call.
  void StartProbe(Worker* w, double timeout_s);
  // The next request, on an arena reset for every call (gRPC serializes it
  // when the call starts): its lineages, tasks and lifetime cost no malloc
  // and free each. Valid until the next NewRequest.
  v1::EvaluateRequest* NewRequest();
  // Sends `req` as call `c` to its worker, on its stream where `on_stream`
  // (opened now if it has none), else as a unary call; `wire_bytes` counts
  // the request's bytes.
  absl::Status Send(std::unique_ptr<Call> c, v1::EvaluateRequest* req,
                    double deadline_s, bool on_stream, int64_t* wire_bytes);

  // One completion-queue event by `deadline`.
  Wait Next(std::chrono::system_clock::time_point deadline, void** tag,
            bool* ok);
  // One event (a unary call done, or a stream operation); finished calls go
  // to `on_done`.
  absl::Status HandleEvent(void* tag, bool ok, OnDone on_done);
  // Streams whose calls are past their deadline broken (at most every
  // 100 ms).
  absl::Status CheckStreamDeadlines(Clock::time_point now, OnDone on_done);
  // A response kept for reuse.
  void Recycle(std::unique_ptr<v1::EvaluateResponse> r);
  // A response to read an answer into: a recycled one, cleared, if any.
  std::unique_ptr<v1::EvaluateResponse> SpareResponse();

  // Call tracing: the latencies of one EvaluateAll's answered calls, and
  // (benchmarks) a line per answered call: its EvaluateAll's number, its
  // stream call id (0 on a unary call), and when it was sent and answered,
  // in steady-clock nanoseconds.
  void StartGeneration() { latencies_ms_.clear(); }
  void NoteAnswered(uint64_t epoch, const Call& c, Clock::time_point t,
                    bool trace);
  // Appends the trace lines kept so far to `path` (a write error costs the
  // trace, never the run).
  void FlushTrace(const std::string& path);
  // Logs the latency percentiles of the calls since StartGeneration.
  void LogLatencies();

  int64_t stream_calls() const { return stream_calls_; }

 private:
  absl::Status SendOnStream(std::unique_ptr<Call> c, v1::EvaluateRequest* req,
                            double deadline_s, int64_t* wire_bytes);
  // The worker's open stream (started now if it has none); one queued write
  // sent when the stream is free.
  Stream* OpenStream(Worker* w);
  void WriteNext(Stream* s);
  // No more calls go on `s` (the worker opens another); its unanswered ones
  // fail when its finish says why (or at once, in BreakStream).
  void Detach(Stream* s);
  // The finish, once it is wanted (the read or the start failed) and no
  // write is in flight.
  void MaybeFinish(Stream* s);
  // Every unanswered call of `s` failed with `why` and the stream cancelled.
  absl::Status BreakStream(Stream* s, const grpc::Status& why, OnDone on_done);
  absl::Status HandleStreamOp(StreamOp* op, bool ok, OnDone on_done);
  absl::Status OnRead(Stream* s, bool ok, OnDone on_done);
  absl::Status OnFinish(Stream* s, OnDone on_done);

  absl::Mutex* worker_mu_;
  std::vector<char> request_block_ = std::vector<char>(1 << 20);
  // The first block is ours and is kept.
  google::protobuf::Arena request_arena_{request_block_.data(),
                                         request_block_.size()};
  grpc::CompletionQueue cq_;
  absl::flat_hash_set<Call*> outstanding_;  // owned
  // Every stream not yet deleted (owned), open or draining its operations
  // after a break.
  absl::flat_hash_set<Stream*> streams_;
  uint64_t next_call_id_ = 0;
  Clock::time_point next_deadline_scan_{};
  int64_t stream_calls_ = 0;  // calls sent on streams
  // Parsed-into responses kept for reuse.
  std::vector<std::unique_ptr<v1::EvaluateResponse>> spare_responses_;
  // Latencies of the successful calls since StartGeneration.
  std::vector<double> latencies_ms_;
  std::vector<std::array<int64_t, 4>> call_trace_;
};

}  // namespace mlin::dispatch

#endif  // MLIN_COORDINATOR_DISPATCH_TRANSPORT_H_
