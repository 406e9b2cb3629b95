#include "worker/worker_service.h"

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
  auto job = std::make_shared<ValidatedRequest>(*std::move(validated));
  pool_.Submit([this, ctx, reactor, response, job]() {
    v1::EvaluateResponse out;
    const bool complete = service_->EvaluateJobs(
        *job, &out, [ctx] { return ctx->IsCancelled(); });
    Leave();
    if (!complete) {
      reactor->Finish(grpc::Status(grpc::StatusCode::CANCELLED,
                                   "the client abandoned the call"));
      return;
    }
    const std::string serialized = out.SerializeAsString();
    grpc::Slice slice(serialized);
    *response = grpc::ByteBuffer(&slice, 1);
    reactor->Finish(grpc::Status::OK);
  });
  return reactor;
}

grpc::Status WorkerServiceImpl::GetInfo(grpc::ServerContext*,
                                        const v1::WorkerInfoRequest*,
                                        v1::WorkerInfo* info) {
  *info = LocalWorkerInfo(service_->threads());
  if (hash_override_ != 0) info->set_numerics_hash(hash_override_);
  return grpc::Status::OK;
}

}  // namespace mlin
