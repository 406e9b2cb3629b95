#include "worker/worker_service.h"

#include <chrono>
#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "glog/logging.h"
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
      pool_(service->threads()) {}

int WorkerServiceImpl::admitted() const {
  absl::MutexLock lock(&mu_);
  return admitted_;
}

void WorkerServiceImpl::Leave() {
  absl::MutexLock lock(&mu_);
  --admitted_;
}

grpc::ServerUnaryReactor* WorkerServiceImpl::Evaluate(
    grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* request,
    grpc::ByteBuffer* response) {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  {
    absl::MutexLock lock(&mu_);
    if (admitted_ >= max_admitted_) {
      const std::string msg = absl::StrCat(
          "worker busy: ", admitted_, " calls admitted (", service_->threads(),
          " computing + ", max_admitted_ - service_->threads(),
          " queued); retry later or on another worker");
      reactor->Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, msg));
      return reactor;
    }
    ++admitted_;
  }
  auto reject = [&](const absl::Status& st) {
    LOG(WARNING) << "rejected request from " << ctx->peer() << ": " << st;
    Leave();
    reactor->Finish(ToGrpcStatus(st));
    return reactor;
  };
  std::string bytes;
  {
    std::vector<grpc::Slice> slices;
    if (!request->Dump(&slices).ok()) {
      // Our failure, not the client's: never INVALID_ARGUMENT (a coordinator
      // quarantines a worker that refuses a valid request).
      return reject(absl::InternalError("cannot read the request's bytes"));
    }
    bytes.reserve(request->Length());
    for (const grpc::Slice& s : slices) {
      bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    }
  }
  // Counts first, on the raw bytes: a request of millions of empty entries
  // is refused before it becomes millions of messages.
  if (absl::Status st = PreScanRequest(bytes); !st.ok()) return reject(st);
  v1::EvaluateRequest req;
  if (!req.ParseFromString(bytes)) {
    return reject(absl::InvalidArgumentError(
        absl::StrCat("request (", bytes.size(),
                     " bytes) is not a valid mlin.v1.EvaluateRequest")));
  }
  std::string().swap(bytes);
  auto validated = ValidateRequest(req);
  if (!validated.ok()) return reject(validated.status());
  req.Clear();
  // The call's jobs spread over the pool (one task each, so a batch uses
  // every slot); the last one to finish answers.
  struct CallState {
    ValidatedRequest req;
    std::vector<v1::GenomeResult> results;
    std::chrono::steady_clock::time_point start;
    absl::Mutex mu;
    int remaining ABSL_GUARDED_BY(mu) = 0;
    absl::Status error ABSL_GUARDED_BY(mu);
  };
  auto call = std::make_shared<CallState>();
  call->req = *std::move(validated);
  call->results.resize(call->req.jobs.size());
  call->start = std::chrono::steady_clock::now();
  const int n = static_cast<int>(call->req.jobs.size());
  {
    absl::MutexLock lock(&call->mu);
    call->remaining = n;
  }
  for (int i = 0; i < n; ++i) {
    pool_.Submit([this, ctx, reactor, response, call, i]() {
      bool failed;
      {
        absl::MutexLock lock(&call->mu);
        failed = !call->error.ok();
      }
      absl::Status st;
      if (!failed) {
        st = service_->EvaluateJob(call->req, i, &call->results[i],
                                   [ctx] { return ctx->IsCancelled(); });
      }
      absl::Status error;
      {
        absl::MutexLock lock(&call->mu);
        if (!st.ok() && call->error.ok()) call->error = st;
        if (--call->remaining > 0) return;
        error = call->error;
      }
      Leave();
      if (!error.ok()) {
        if (error.code() != absl::StatusCode::kCancelled) {
          LOG(WARNING) << "call from " << ctx->peer() << " failed: " << error;
        }
        reactor->Finish(ToGrpcStatus(error));
        return;
      }
      v1::EvaluateResponse out;
      for (v1::GenomeResult& r : call->results) out.add_results()->Swap(&r);
      out.set_seconds(std::chrono::duration<double>(
                          std::chrono::steady_clock::now() - call->start)
                          .count());
      const std::string serialized = out.SerializeAsString();
      grpc::Slice slice(serialized);
      *response = grpc::ByteBuffer(&slice, 1);
      reactor->Finish(grpc::Status::OK);
    });
  }
  return reactor;
}

grpc::Status WorkerServiceImpl::GetInfo(grpc::ServerContext*,
                                        const v1::WorkerInfoRequest*,
                                        v1::WorkerInfo* info) {
  *info = LocalWorkerInfo(service_->threads(), service_->cache_bytes());
  if (hash_override_ != 0) info->set_numerics_hash(hash_override_);
  return grpc::Status::OK;
}

}  // namespace mlin
