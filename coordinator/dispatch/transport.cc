#include "coordinator/dispatch/transport.h"

#include <algorithm>
#include <cstdio>

#include "absl/strings/str_format.h"
#include "glog/logging.h"
#include "grpcpp/support/proto_buffer_reader.h"
#include "wire/codec.h"

namespace mlin::dispatch {

int64_t EncodeJobs(const std::vector<int>& batch,
                   const std::vector<EvalJob>& jobs,
                   const std::vector<const LineageNode*>& bases,
                   v1::EvaluateRequest* req) {
  int64_t tasks = 0;
  const LineageNode* previous = nullptr;  // the last whole lineage job's node
  int previous_index = -1;
  for (size_t k = 0; k < batch.size(); ++k) {
    const int j = batch[k];
    const EvalJob& spec = jobs[j];
    const int index = req->jobs_size();
    v1::GenomeJob* job = req->add_jobs();
    if (spec.lineage && !bases.empty() && bases[k]) {
      // The worker holds bases[k]: only the steps after it (usually one).
      ToProtoBased(*spec.lineage, *bases[k], spec.tasks,
                   static_cast<uint64_t>(j), job);
    } else if (spec.lineage) {
      // The history it shares with the previous lineage job of this call
      // (their deepest common ancestor) goes on the wire once.
      const LineageNode* shared = CommonAncestor(spec.lineage, previous);
      ToProto(*spec.lineage, spec.tasks, static_cast<uint64_t>(j), job, shared,
              shared ? previous_index : -1);
      previous = spec.lineage;
      previous_index = index;
    } else {
      ToProto(*spec.genome, spec.tasks, static_cast<uint64_t>(j), job);
    }
    tasks += static_cast<int64_t>(spec.tasks.size());
  }
  return tasks;
}

Transport::~Transport() {
  for (Call* c : outstanding_) c->ctx.TryCancel();
  // Nothing is handled while shutting down: a finished call is dropped.
  auto drop_call = [](std::unique_ptr<Call>) { return absl::OkStatus(); };
  // Streams end through their own operations (the read fails, then the
  // finish), which need the queue open: drain them first, bounded.
  const std::vector<Stream*> open(streams_.begin(), streams_.end());
  for (Stream* s : open) {
    (void)BreakStream(s, grpc::Status(grpc::StatusCode::CANCELLED, "shutdown"),
                      drop_call);
  }
  // A unary call is deleted; a stream operation is handled while the queue
  // is open, only counted once it is shut down.
  auto drop = [&](void* tag, bool ok, bool open) {
    Tag* t = static_cast<Tag*>(tag);
    if (t->type == Tag::kCall) {
      Call* c = static_cast<Call*>(t);
      outstanding_.erase(c);
      delete c;
    } else if (open) {
      (void)HandleStreamOp(static_cast<StreamOp*>(t), ok, drop_call);
    } else {
      --static_cast<StreamOp*>(t)->stream->ops;
    }
  };
  const auto until = std::chrono::system_clock::now() + std::chrono::seconds(5);
  void* tag = nullptr;
  bool ok = false;
  while (!streams_.empty() &&
         cq_.AsyncNext(&tag, &ok, until) == grpc::CompletionQueue::GOT_EVENT) {
    drop(tag, ok, true);
  }
  cq_.Shutdown();
  while (cq_.Next(&tag, &ok)) drop(tag, ok, false);
  for (Stream* s : streams_) {
    for (auto& [id, c] : s->calls) delete c;
    delete s;
  }
}

void Transport::StartProbe(Worker* w, double timeout_s) {
  auto* c = new Call;
  c->kind = Call::kProbe;
  c->worker = w;
  c->ctx.set_deadline(
      std::chrono::system_clock::now() +
      std::chrono::milliseconds(static_cast<int>(1000 * timeout_s)));
  c->info_rpc =
      w->stub->PrepareAsyncGetInfo(&c->ctx, v1::WorkerInfoRequest(), &cq_);
  c->info_rpc->StartCall();
  c->info_rpc->Finish(&c->info, &c->status, static_cast<Tag*>(c));
  outstanding_.insert(c);
}

v1::EvaluateRequest* Transport::NewRequest() {
  request_arena_.Reset();
  return google::protobuf::Arena::CreateMessage<v1::EvaluateRequest>(
      &request_arena_);
}

absl::Status Transport::Send(std::unique_ptr<Call> c, v1::EvaluateRequest* req,
                             double deadline_s, bool on_stream,
                             int64_t* wire_bytes) {
  if (on_stream) return SendOnStream(std::move(c), req, deadline_s, wire_bytes);
  c->ctx.set_deadline(
      std::chrono::system_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(1000 * deadline_s)));
  *wire_bytes += static_cast<int64_t>(req->ByteSizeLong());
  Worker* w = c->worker;
  c->eval_rpc = w->stub->PrepareAsyncEvaluate(&c->ctx, *req, &cq_);
  c->eval_rpc->StartCall();
  c->response = SpareResponse();
  c->eval_rpc->Finish(c->response.get(), &c->status,
                      static_cast<Tag*>(c.get()));
  outstanding_.insert(c.release());
  return absl::OkStatus();
}

absl::Status Transport::SendOnStream(std::unique_ptr<Call> c,
                                     v1::EvaluateRequest* req,
                                     double deadline_s, int64_t* wire_bytes) {
  Stream* s = OpenStream(c->worker);
  c->call_id = ++next_call_id_;
  c->deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                   std::chrono::duration<double>(deadline_s));
  req->set_call_id(c->call_id);
  *wire_bytes += static_cast<int64_t>(req->ByteSizeLong());
  grpc::ByteBuffer bytes;
  bool own = false;
  if (!grpc::SerializationTraits<v1::EvaluateRequest>::Serialize(*req, &bytes,
                                                                 &own)
           .ok()) {
    return absl::InternalError("cannot serialize a request");
  }
  s->to_write.push_back(std::move(bytes));
  const uint64_t id = c->call_id;
  s->calls[id] = c.release();  // (the right side is evaluated first)
  ++stream_calls_;
  WriteNext(s);
  return absl::OkStatus();
}

std::unique_ptr<v1::EvaluateResponse> Transport::SpareResponse() {
  if (spare_responses_.empty()) return std::make_unique<v1::EvaluateResponse>();
  std::unique_ptr<v1::EvaluateResponse> r = std::move(spare_responses_.back());
  spare_responses_.pop_back();
  return r;
}

void Transport::Recycle(std::unique_ptr<v1::EvaluateResponse> r) {
  if (!r) return;
  r->Clear();
  spare_responses_.push_back(std::move(r));
}

Stream* Transport::OpenStream(Worker* w) {
  if (w->stream != nullptr) return w->stream;
  auto* s = new Stream(w);
  streams_.insert(s);
  w->stream = s;
  s->rw =
      w->generic->PrepareCall(&s->ctx, "/mlin.v1.Worker/EvaluateStream", &cq_);
  s->rw->StartCall(static_cast<Tag*>(&s->start_op));
  ++s->ops;
  return s;
}

void Transport::WriteNext(Stream* s) {
  if (!s->started || s->writing || s->broken || s->to_write.empty()) return;
  s->writing = true;
  s->writing_buf = std::move(s->to_write.front());
  s->to_write.pop_front();
  s->rw->Write(s->writing_buf, static_cast<Tag*>(&s->write_op));
  ++s->ops;
}

void Transport::Detach(Stream* s) {
  if (s->broken) return;
  s->broken = true;
  s->to_write.clear();
  absl::MutexLock lock(worker_mu_);
  if (s->worker->stream == s) s->worker->stream = nullptr;
}

void Transport::MaybeFinish(Stream* s) {
  if (!s->finish_wanted || s->finish_issued || s->writing) return;
  s->finish_issued = true;
  s->rw->Finish(&s->status, static_cast<Tag*>(&s->finish_op));
  ++s->ops;
}

absl::Status Transport::BreakStream(Stream* s, const grpc::Status& why,
                                    OnDone on_done) {
  Detach(s);
  if (!s->cancelled) {
    s->cancelled = true;
    s->ctx.TryCancel();  // the read fails, then the finish runs
  }
  const grpc::Status status =
      why.ok() ? grpc::Status(grpc::StatusCode::UNAVAILABLE,
                              "the worker's stream ended with calls unanswered")
               : why;
  // Every call, even after an error: the rest are deleted either way.
  absl::Status first;
  std::vector<Call*> calls;
  calls.reserve(s->calls.size());
  for (auto& [id, c] : s->calls) calls.push_back(c);
  s->calls.clear();
  for (Call* c : calls) {
    c->status = status;
    absl::Status st = on_done(std::unique_ptr<Call>(c));
    if (first.ok()) first = st;
  }
  return first;
}

Transport::Wait Transport::Next(std::chrono::system_clock::time_point deadline,
                                void** tag, bool* ok) {
  switch (cq_.AsyncNext(tag, ok, deadline)) {
    case grpc::CompletionQueue::GOT_EVENT:
      return Wait::kEvent;
    case grpc::CompletionQueue::SHUTDOWN:
      return Wait::kShutdown;
    case grpc::CompletionQueue::TIMEOUT:
      break;
  }
  return Wait::kTimeout;
}

absl::Status Transport::HandleEvent(void* tag, bool ok, OnDone on_done) {
  Tag* t = static_cast<Tag*>(tag);
  if (t->type == Tag::kCall) {
    Call* c = static_cast<Call*>(t);
    outstanding_.erase(c);
    return on_done(std::unique_ptr<Call>(c));
  }
  return HandleStreamOp(static_cast<StreamOp*>(t), ok, on_done);
}

absl::Status Transport::HandleStreamOp(StreamOp* op, bool ok, OnDone on_done) {
  Stream* s = op->stream;
  --s->ops;
  absl::Status result;
  switch (op->op) {
    case StreamOp::kStart:
      if (ok) {
        s->started = true;
        s->rw->Read(&s->read_buf, static_cast<Tag*>(&s->read_op));
        ++s->ops;
        WriteNext(s);
      } else {
        // No read was started: finish now to learn why.
        Detach(s);
        s->finish_wanted = true;
        MaybeFinish(s);
      }
      break;
    case StreamOp::kWrite:
      s->writing = false;
      s->writing_buf.Clear();
      if (ok) {
        WriteNext(s);
      } else {
        // The stream is gone: the read fails too and the finish says why.
        Detach(s);
      }
      MaybeFinish(s);  // one the read asked for while this write flew
      break;
    case StreamOp::kRead:
      result = OnRead(s, ok, on_done);
      break;
    case StreamOp::kFinish:
      result = OnFinish(s, on_done);
      break;
  }
  if (s->finished && s->ops == 0) {
    DCHECK(s->calls.empty());  // the finish's BreakStream took them
    streams_.erase(s);
    delete s;
  }
  return result;
}

absl::Status Transport::OnRead(Stream* s, bool ok, OnDone on_done) {
  if (!ok) {
    Detach(s);
    s->finish_wanted = true;
    MaybeFinish(s);
    return absl::OkStatus();
  }
  std::unique_ptr<v1::EvaluateResponse> response = SpareResponse();
  bool parsed = false;
  {
    grpc::ProtoBufferReader reader(&s->read_buf);
    parsed = response->ParseFromZeroCopyStream(&reader);
  }
  s->read_buf.Clear();
  auto it = parsed ? s->calls.find(response->call_id()) : s->calls.end();
  if (it == s->calls.end()) {
    Recycle(std::move(response));
    // Read on until the read fails (then the finish runs): after a break,
    // answers already on their way may still arrive.
    s->rw->Read(&s->read_buf, static_cast<Tag*>(&s->read_op));
    ++s->ops;
    if (s->broken) return absl::OkStatus();
    return BreakStream(
        s,
        grpc::Status(grpc::StatusCode::INTERNAL,
                     parsed ? "the worker answered a call it was not "
                              "sent on its stream"
                            : "an unparseable answer on the stream"),
        on_done);
  }
  std::unique_ptr<Call> c(it->second);
  s->calls.erase(it);
  s->rw->Read(&s->read_buf, static_cast<Tag*>(&s->read_op));  // the next one
  ++s->ops;
  if (response->error_code() != 0) {
    c->status =
        grpc::Status(static_cast<grpc::StatusCode>(response->error_code()),
                     response->error_message());
    Recycle(std::move(response));
  } else {
    c->status = grpc::Status::OK;
    c->response = std::move(response);
  }
  return on_done(std::move(c));
}

absl::Status Transport::OnFinish(Stream* s, OnDone on_done) {
  s->finished = true;
  if (s->status.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
    absl::MutexLock lock(worker_mu_);
    Worker* w = s->worker;
    if (!w->stream_unimplemented) {
      LOG(WARNING) << "worker " << w->address << " has no EvaluateStream ("
                   << s->status.error_message()
                   << "); unary calls to it from now on";
    }
    w->stream_unimplemented = true;
    w->streams = false;
  }
  return BreakStream(s, s->status, on_done);
}

absl::Status Transport::CheckStreamDeadlines(Clock::time_point now,
                                             OnDone on_done) {
  if (now < next_deadline_scan_) return absl::OkStatus();
  next_deadline_scan_ = now + std::chrono::milliseconds(100);
  std::vector<Stream*> late;
  for (Stream* s : streams_) {
    if (s->broken) continue;
    for (const auto& [id, c] : s->calls) {
      if (c->deadline <= now) {
        late.push_back(s);
        break;
      }
    }
  }
  for (Stream* s : late) {
    absl::Status st = BreakStream(
        s,
        grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                     "no answer on the stream within the call's deadline"),
        on_done);
    if (!st.ok()) return st;
  }
  return absl::OkStatus();
}

void Transport::NoteAnswered(uint64_t epoch, const Call& c, Clock::time_point t,
                             bool trace) {
  latencies_ms_.push_back(
      std::chrono::duration<double, std::milli>(t - c.started).count());
  if (!trace) return;
  auto ns = [](Clock::time_point p) {
    return static_cast<int64_t>(
        std::chrono::duration_cast<std::chrono::nanoseconds>(
            p.time_since_epoch())
            .count());
  };
  call_trace_.push_back({static_cast<int64_t>(epoch),
                         static_cast<int64_t>(c.call_id), ns(c.started),
                         ns(t)});
}

void Transport::FlushTrace(const std::string& path) {
  if (call_trace_.empty()) return;
  // Benchmarks only, after the generation's calls: appended, so a write
  // error costs the trace, never the run.
  if (FILE* f = std::fopen(path.c_str(), "a")) {
    for (const auto& e : call_trace_) {
      std::fprintf(f, "%lld %lld %lld %lld\n", static_cast<long long>(e[0]),
                   static_cast<long long>(e[1]), static_cast<long long>(e[2]),
                   static_cast<long long>(e[3]));
    }
    std::fclose(f);
  }
  call_trace_.clear();
}

void Transport::LogLatencies() {
  if (latencies_ms_.empty()) return;
  std::sort(latencies_ms_.begin(), latencies_ms_.end());
  auto pct = [&](double q) {
    return latencies_ms_[std::min(
        latencies_ms_.size() - 1,
        static_cast<size_t>(q * latencies_ms_.size()))];
  };
  VLOG(0) << absl::StrFormat(
      "dispatch latency over %d calls: p50 %.2f ms, p99 %.2f ms (calls "
      "on streams: %d, in all)",
      static_cast<int>(latencies_ms_.size()), pct(0.5), pct(0.99),
      static_cast<int>(stream_calls_));
}

}  // namespace mlin::dispatch
