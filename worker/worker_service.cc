#include "worker/worker_service.h"

#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "glog/logging.h"
#include "google/protobuf/io/coded_stream.h"
#include "grpcpp/support/proto_buffer_reader.h"
#include "http/prometheus.h"
#include "proto/grpc_util.h"

namespace mlin {

TaskPool::TaskPool(int threads) {
  for (int i = 0; i < threads; ++i) threads_.emplace_back([this] { Loop(); });
}

TaskPool::~TaskPool() {
  {
    absl::MutexLock lock(&mu_);
    stopping_ = true;
  }
  for (std::thread& t : threads_) t.join();
}

void TaskPool::Submit(std::function<void()> task) {
  absl::MutexLock lock(&mu_);
  queue_.push_back(std::move(task));
}

void TaskPool::Loop() {
  for (;;) {
    std::function<void()> task;
    {
      absl::MutexLock lock(&mu_);
      auto ready = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
        return stopping_ || !queue_.empty();
      };
      mu_.Await(absl::Condition(&ready));
      if (queue_.empty()) return;  // stopping, and nothing left to run
      task = std::move(queue_.front());
      queue_.pop_front();
    }
    task();
  }
}

WorkerServiceImpl::WorkerServiceImpl(EvaluationService* service, int max_queue,
                                     uint64_t numerics_hash_override)
    : service_(service),
      max_admitted_(service->threads() +
                    (max_queue < 0 ? service->threads() : max_queue)),
      hash_override_(numerics_hash_override),
      max_streams_(2 * max_admitted_),
      pool_(service->threads()) {}

void WorkerServiceImpl::set_max_streams(int n) {
  absl::MutexLock lock(&mu_);
  max_streams_ = std::max(1, n);
}

int WorkerServiceImpl::max_streams() const {
  absl::MutexLock lock(&mu_);
  return max_streams_;
}

int WorkerServiceImpl::open_streams() const {
  absl::MutexLock lock(&mu_);
  return open_streams_;
}

void WorkerServiceImpl::StreamClosed() {
  {
    absl::MutexLock lock(&mu_);
    --open_streams_;
  }
  MaybeTrim();
}

void WorkerServiceImpl::MaybeTrim() {
  {
    absl::MutexLock lock(&mu_);
    // A flood of refused batches and streams leaves freed buffers in every
    // gRPC thread's malloc arena; once the worker is idle again, give them
    // back (a trim costs about a millisecond; only after refusals).
    if (admitted_ > 0 || open_streams_ > 0 || refused_since_trim_ == 0) return;
    refused_since_trim_ = 0;
  }
  ::malloc_trim(0);
}

int WorkerServiceImpl::admitted() const {
  absl::MutexLock lock(&mu_);
  return admitted_;
}

WorkerServiceImpl::Counters WorkerServiceImpl::GetCounters() const {
  absl::MutexLock lock(&mu_);
  Counters c = counters_;
  c.admitted = admitted_;
  c.open_streams = open_streams_;
  return c;
}

void WorkerServiceImpl::Leave() {
  {
    absl::MutexLock lock(&mu_);
    --admitted_;
  }
  MaybeTrim();
}

namespace {

// EvaluateRequest.call_id (field 3, a varint) from a request's bytes, read
// slice by slice (no copy of the request) without parsing the rest; 0 when
// absent or unreadable.
uint64_t PeekCallId(const grpc::ByteBuffer& request) {
  grpc::ByteBuffer shared(request);  // the same slices, referenced
  grpc::ProtoBufferReader reader(&shared);
  google::protobuf::io::CodedInputStream in(&reader);
  uint64_t id = 0;
  const bool read = ForEachField(&in, [&](uint32_t tag) {
    if (tag != ((3u << 3) | 0u)) return FieldRead::kSkip;  // field 3, varint
    return in.ReadVarint64(&id) ? FieldRead::kConsumed : FieldRead::kStop;
  });
  return read ? id : 0;
}

}  // namespace

namespace {

// An admitted batch's bytes read, pre-scanned (counts first, on the raw
// bytes: a request of millions of empty entries is refused before it
// becomes millions of messages), parsed and validated. On a refusal,
// `*reason` is the counter it counts under and `*call_id` the id its answer
// names (read off the raw bytes where the parse failed, when `peek`).
absl::StatusOr<ValidatedRequest> ReadBatch(
    const grpc::ByteBuffer& request, bool peek,
    int64_t WorkerServiceImpl::Counters::** reason, uint64_t* call_id) {
  using Counters = WorkerServiceImpl::Counters;
  auto refuse = [&](absl::Status st, int64_t Counters::*why) {
    *reason = why;
    *call_id = peek ? PeekCallId(request) : 0;
    return st;
  };
  std::string bytes;
  {
    std::vector<grpc::Slice> slices;
    if (!request.Dump(&slices).ok()) {
      // Our failure, not the client's: never INVALID_ARGUMENT (a coordinator
      // quarantines a worker that refuses a valid request).
      return refuse(absl::InternalError("cannot read the request's bytes"),
                    &Counters::rejected_unreadable);
    }
    bytes.reserve(request.Length());
    for (const grpc::Slice& s : slices) {
      bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    }
  }
  if (absl::Status st = PreScanRequest(bytes); !st.ok()) {
    return refuse(st, &Counters::rejected_too_large);
  }
  v1::EvaluateRequest req;
  if (!req.ParseFromString(bytes)) {
    return refuse(absl::InvalidArgumentError(absl::StrCat(
                      "request (", bytes.size(),
                      " bytes) is not a valid mlin.v1.EvaluateRequest")),
                  &Counters::rejected_unparseable);
  }
  std::string().swap(bytes);
  *call_id = req.call_id();
  auto validated = ValidateRequest(req);
  if (!validated.ok()) *reason = &Counters::rejected_invalid;
  return validated;
}

}  // namespace

// One admitted batch: its jobs spread over the pool (one task each, so a
// batch uses every slot); the last one to finish answers.
struct WorkerServiceImpl::Call {
  ValidatedRequest req;
  std::vector<v1::GenomeResult> results;
  std::chrono::steady_clock::time_point start;
  std::function<bool()> cancelled;
  BatchDone done;
  std::string peer;
  uint64_t call_id = 0;
  absl::Mutex mu;
  int remaining ABSL_GUARDED_BY(mu) = 0;
  absl::Status error ABSL_GUARDED_BY(mu);
};

std::string WorkerServiceImpl::Admit() {
  absl::MutexLock lock(&mu_);
  if (admitted_ < max_admitted_) {
    ++admitted_;
    return "";
  }
  ++counters_.rejected_busy;
  ++refused_since_trim_;
  return absl::StrCat("worker busy: ", admitted_, " calls admitted (",
                      service_->threads(), " computing + ",
                      max_admitted_ - service_->threads(),
                      " queued); retry later or on another worker");
}

void WorkerServiceImpl::RunBatch(const grpc::ByteBuffer& request,
                                 const std::string& peer,
                                 std::function<bool()> cancelled,
                                 bool needs_call_id, BatchDone done) {
  if (const std::string busy = Admit(); !busy.empty()) {
    // A stream's answer must name its batch, also when the batch is refused
    // before it is parsed: the call_id, read off the raw bytes (nothing else
    // is parsed).
    done(absl::ResourceExhaustedError(busy), std::string(),
         needs_call_id ? PeekCallId(request) : 0);
    return;
  }
  int64_t Counters::*reason = nullptr;
  uint64_t call_id = 0;
  auto validated = ReadBatch(request, needs_call_id, &reason, &call_id);
  if (!validated.ok()) {
    LOG(WARNING) << "rejected request from " << peer << ": "
                 << validated.status();
    {
      absl::MutexLock lock(&mu_);
      ++(counters_.*reason);
      ++refused_since_trim_;
    }
    Leave();
    done(validated.status(), std::string(), call_id);
    return;
  }
  auto call = std::make_shared<Call>();
  call->req = *std::move(validated);
  call->results.resize(call->req.jobs.size());
  call->start = std::chrono::steady_clock::now();
  call->cancelled = std::move(cancelled);
  call->done = std::move(done);
  call->peer = peer;
  call->call_id = call_id;
  const int n = static_cast<int>(call->req.jobs.size());
  {
    absl::MutexLock lock(&call->mu);
    call->remaining = n;
  }
  for (int i = 0; i < n; ++i) {
    pool_.Submit([this, call, i]() { RunJob(call, i); });
  }
}

void WorkerServiceImpl::RunJob(const std::shared_ptr<Call>& call, int i) {
  bool failed;
  {
    absl::MutexLock lock(&call->mu);
    failed = !call->error.ok();
  }
  absl::Status st;
  if (!failed) {
    {
      absl::MutexLock lock(&mu_);
      ++counters_.busy_slots;
    }
    st =
        service_->EvaluateJob(call->req, i, &call->results[i], call->cancelled);
    absl::MutexLock lock(&mu_);
    --counters_.busy_slots;
    if (st.ok() && !call->results[i].base_missing()) ++counters_.evaluations;
  }
  absl::Status error;
  {
    absl::MutexLock lock(&call->mu);
    if (!st.ok() && call->error.ok()) call->error = st;
    if (--call->remaining > 0) return;
    error = call->error;
  }
  {
    absl::MutexLock lock(&mu_);
    ++(error.ok() ? counters_.calls_ok : counters_.calls_failed);
  }
  Leave();
  if (!error.ok()) {
    if (error.code() != absl::StatusCode::kCancelled) {
      LOG(WARNING) << "call from " << call->peer << " failed: " << error;
    }
    call->done(error, std::string(), call->call_id);
    return;
  }
  v1::EvaluateResponse out;
  for (v1::GenomeResult& r : call->results) out.add_results()->Swap(&r);
  out.set_seconds(std::chrono::duration<double>(
                      std::chrono::steady_clock::now() - call->start)
                      .count());
  call->done(absl::OkStatus(), out.SerializeAsString(), call->call_id);
}

grpc::ServerUnaryReactor* WorkerServiceImpl::Evaluate(
    grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* request,
    grpc::ByteBuffer* response) {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  RunBatch(
      *request, ctx->peer(), [ctx] { return ctx->IsCancelled(); },
      /*needs_call_id=*/false,
      [reactor, response](const absl::Status& st, std::string bytes, uint64_t) {
        if (!st.ok()) {
          reactor->Finish(ToGrpcStatus(st));
          return;
        }
        grpc::Slice slice(bytes);
        *response = grpc::ByteBuffer(&slice, 1);
        reactor->Finish(grpc::Status::OK);
      });
  return reactor;
}

namespace {

// One EvaluateStream: each request read is a batch run as an Evaluate call
// would be (RunBatch); each batch's answer (or error) is written back with its
// call_id, one write at a time, in the order they finish. The stream ends
// when the client is done writing (or cancels) and every batch it sent is
// answered.
class EvaluateStreamReactor
    : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  EvaluateStreamReactor(WorkerServiceImpl* service,
                        grpc::CallbackServerContext* ctx)
      : service_(service), ctx_(ctx), peer_(ctx->peer()) {
    StartRead(&in_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      bool finish;
      {
        absl::MutexLock lock(&mu_);
        reads_done_ = true;
        finish = ShouldFinish();
      }
      if (finish) Finish(grpc::Status::OK);
      return;
    }
    grpc::ByteBuffer request;
    request.Swap(&in_);
    bool read_on;
    {
      absl::MutexLock lock(&mu_);
      ++batches_;
      // A client that sends but does not read: stop reading while its
      // answers pile up (the writes resume the reads).
      read_on = batches_ + static_cast<int>(out_.size()) < kMaxUnanswered;
      read_paused_ = !read_on;
    }
    if (read_on) StartRead(&in_);
    grpc::CallbackServerContext* ctx = ctx_;
    service_->RunBatch(
        request, peer_, [ctx] { return ctx->IsCancelled(); },
        /*needs_call_id=*/true,
        [this](const absl::Status& st, std::string bytes, uint64_t call_id) {
          Answer(st, std::move(bytes), call_id);
        });
  }

  void OnWriteDone(bool ok) override {
    grpc::ByteBuffer* next = nullptr;
    bool finish = false;
    bool resume = false;
    {
      absl::MutexLock lock(&mu_);
      out_.pop_front();
      if (!ok) {
        broken_ = true;  // the client went away: nobody reads the rest
        out_.clear();
      }
      if (read_paused_ &&
          batches_ + static_cast<int>(out_.size()) < kMaxUnanswered) {
        read_paused_ = false;
        resume = true;
      }
      if (!out_.empty()) {
        next = &out_.front();  // stays put: a deque grows at its ends
      } else {
        writing_ = false;
        finish = ShouldFinish();
      }
    }
    if (resume) StartRead(&in_);
    if (next) StartWrite(next);
    if (finish) Finish(grpc::Status::OK);
  }

  void OnDone() override {
    service_->StreamClosed();
    delete this;
  }

 private:
  void Answer(const absl::Status& st, std::string bytes, uint64_t call_id) {
    v1::EvaluateResponse tail;  // appended: protobuf merges the fields
    tail.set_call_id(call_id);
    if (!st.ok()) {
      tail.set_error_code(static_cast<int>(ToGrpcStatus(st).error_code()));
      tail.set_error_message(std::string(st.message()));
    }
    bytes.append(tail.SerializeAsString());
    grpc::ByteBuffer* next = nullptr;
    bool finish = false;
    {
      absl::MutexLock lock(&mu_);
      --batches_;
      if (broken_) {
        finish = ShouldFinish();
      } else {
        grpc::Slice slice(bytes);
        out_.emplace_back(&slice, 1);
        if (!writing_) {
          writing_ = true;
          next = &out_.front();
        }
      }
    }
    if (next) StartWrite(next);
    if (finish) Finish(grpc::Status::OK);
  }

  // Whether to end the stream now: the client stopped and every batch it
  // sent is answered (true once).
  bool ShouldFinish() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (!reads_done_ || batches_ > 0 || writing_ || finished_) return false;
    finished_ = true;
    return true;
  }

  WorkerServiceImpl* const service_;
  grpc::CallbackServerContext* const ctx_;
  const std::string peer_;
  // Batches read and not yet answered, plus answers not yet written, past
  // which the stream stops reading (admission bounds the computing ones).
  static constexpr int kMaxUnanswered = 64;
  grpc::ByteBuffer in_;  // the read in flight
  absl::Mutex mu_;
  std::deque<grpc::ByteBuffer> out_ ABSL_GUARDED_BY(mu_);  // front: writing
  int batches_ ABSL_GUARDED_BY(mu_) = 0;  // read, not yet answered
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool reads_done_ ABSL_GUARDED_BY(mu_) = false;
  bool broken_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  bool read_paused_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace

namespace {

// A stream past max_streams: finished at once, nothing read.
class RefusedStreamReactor
    : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  explicit RefusedStreamReactor(const grpc::Status& st) { Finish(st); }
  void OnDone() override { delete this; }
};

}  // namespace

grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer>*
WorkerServiceImpl::EvaluateStream(grpc::CallbackServerContext* ctx) {
  std::string refused;
  {
    absl::MutexLock lock(&mu_);
    if (open_streams_ >= max_streams_) {
      ++counters_.rejected_streams;
      ++refused_since_trim_;
      refused =
          absl::StrCat("worker busy: ", open_streams_,
                       " EvaluateStream calls open, at most ", max_streams_,
                       " (--max_streams); send Evaluate calls or retry later");
    } else {
      ++open_streams_;
    }
  }
  if (!refused.empty()) {
    LOG(WARNING) << "refused a stream from " << ctx->peer() << ": " << refused;
    return new RefusedStreamReactor(
        grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, refused));
  }
  return new EvaluateStreamReactor(this, ctx);
}

grpc::Status WorkerServiceImpl::GetInfo(grpc::ServerContext*,
                                        const v1::WorkerInfoRequest*,
                                        v1::WorkerInfo* info) {
  *info = LocalWorkerInfo(service_->threads(), service_->cache_bytes());
  info->set_streams(true);
  if (hash_override_ != 0) info->set_numerics_hash(hash_override_);
  return grpc::Status::OK;
}

std::string WorkerMetrics(const WorkerServiceImpl::Counters& c,
                          const v1::WorkerInfo& info,
                          int64_t mutations_replayed, int64_t base_misses) {
  PrometheusText p;
  p.Family("mlin_build_info", "gauge",
           "The worker's build: version, numerics version and fingerprint, "
           "kernels (value 1).");
  p.Sample("mlin_build_info", BuildLabels(info), 1);
  p.Metric("mlin_worker_slots", "gauge", "Evaluations run at once (--threads).",
           info.threads());
  p.Metric("mlin_worker_busy_slots", "gauge", "Slots computing a genome now.",
           c.busy_slots);
  p.Metric("mlin_worker_calls_admitted", "gauge",
           "Evaluate calls computing or waiting.", c.admitted);
  p.Metric("mlin_worker_evaluations_total", "counter",
           "Genomes evaluated and answered.",
           static_cast<double>(c.evaluations));
  p.ByLabel("mlin_worker_calls_total", "counter",
            "Evaluate calls admitted, by outcome.", "result",
            {{"ok", static_cast<double>(c.calls_ok)},
             {"failed", static_cast<double>(c.calls_failed)}});
  p.ByLabel("mlin_worker_request_rejections_total", "counter",
            "Evaluate calls refused before any work, by reason.", "reason",
            {{"busy", static_cast<double>(c.rejected_busy)},
             {"unreadable", static_cast<double>(c.rejected_unreadable)},
             {"too_large", static_cast<double>(c.rejected_too_large)},
             {"unparseable", static_cast<double>(c.rejected_unparseable)},
             {"invalid", static_cast<double>(c.rejected_invalid)}});
  p.Metric("mlin_worker_streams_open", "gauge",
           "EvaluateStream calls open (at most --max_streams).",
           c.open_streams);
  p.Metric("mlin_worker_streams_refused_total", "counter",
           "EvaluateStream calls refused past --max_streams.",
           static_cast<double>(c.rejected_streams));
  p.Metric("mlin_worker_lineage_cache_bytes", "gauge",
           "The bound of the cache of rebuilt genomes (--lineage_cache_mb).",
           static_cast<double>(info.lineage_cache_bytes()));
  p.Metric("mlin_worker_mutations_replayed_total", "counter",
           "Mutation steps replayed to rebuild lineage jobs.",
           static_cast<double>(mutations_replayed));
  p.Metric("mlin_worker_base_misses_total", "counter",
           "Lineage jobs based on a genome the cache no longer held (answered "
           "base_missing; the coordinator resends them whole).",
           static_cast<double>(base_misses));
  return p.text();
}

}  // namespace mlin
