#include "worker/worker_service.h"

#include "glog/logging.h"
#include "proto/grpc_util.h"

namespace mlin {

grpc::Status WorkerServiceImpl::Evaluate(grpc::ServerContext* ctx,
                                         const v1::EvaluateRequest* req,
                                         v1::EvaluateResponse* resp) {
  auto result = service_->Evaluate(*req);
  if (!result.ok()) {
    LOG(WARNING) << "rejected request from " << ctx->peer() << ": "
                 << result.status();
    return ToGrpcStatus(result.status());
  }
  *resp = *std::move(result);
  return grpc::Status::OK;
}

grpc::Status WorkerServiceImpl::GetInfo(grpc::ServerContext*,
                                        const v1::WorkerInfoRequest*,
                                        v1::WorkerInfo* info) {
  *info = LocalWorkerInfo(service_->threads());
  if (hash_override_ != 0) info->set_numerics_hash(hash_override_);
  return grpc::Status::OK;
}

}  // namespace mlin
