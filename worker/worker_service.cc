#include "worker/worker_service.h"

#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "glog/logging.h"
#include "proto/grpc_util.h"

namespace mlin {

grpc::ServerUnaryReactor* WorkerServiceImpl::Evaluate(
    grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* request,
    grpc::ByteBuffer* response) {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  std::vector<grpc::Slice> slices;
  std::string bytes;
  if (request->Dump(&slices).ok()) {
    for (const grpc::Slice& s : slices) {
      bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    }
  }
  v1::EvaluateRequest req;
  if (!req.ParseFromString(bytes)) {
    const std::string msg =
        absl::StrCat("request (", bytes.size(),
                     " bytes) is not a valid mlin.v1.EvaluateRequest");
    LOG(WARNING) << "rejected request from " << ctx->peer() << ": " << msg;
    reactor->Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, msg));
    return reactor;
  }
  auto validated = ValidateRequest(req);
  if (!validated.ok()) {
    LOG(WARNING) << "rejected request from " << ctx->peer() << ": "
                 << validated.status();
    reactor->Finish(ToGrpcStatus(validated.status()));
    return reactor;
  }
  std::thread([this, ctx, reactor, response, v = *std::move(validated)]() {
    v1::EvaluateResponse out;
    if (!service_->EvaluateJobs(v, &out,
                                [ctx] { return ctx->IsCancelled(); })) {
      reactor->Finish(grpc::Status(grpc::StatusCode::CANCELLED,
                                   "the client abandoned the call"));
      return;
    }
    const std::string serialized = out.SerializeAsString();
    grpc::Slice slice(serialized);
    *response = grpc::ByteBuffer(&slice, 1);
    reactor->Finish(grpc::Status::OK);
  }).detach();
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
