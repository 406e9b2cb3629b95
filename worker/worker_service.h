// The gRPC Worker service: a thin adapter over EvaluationService that maps
// absl::Status to gRPC codes (INVALID_ARGUMENT names the field).
//
// Evaluate takes the raw request bytes (callback API) so that bytes which do
// not parse are answered INVALID_ARGUMENT by us, not INTERNAL by gRPC's
// deserialiser; a valid request is evaluated on its own thread, off gRPC's
// callback threads (EvaluationService bounds how many compute at once).
#ifndef MLIN_WORKER_WORKER_SERVICE_H_
#define MLIN_WORKER_WORKER_SERVICE_H_

#include <cstdint>

#include "mlin/v1/service.grpc.pb.h"
#include "worker/evaluation_service.h"

namespace mlin {

class WorkerServiceImpl final
    : public v1::Worker::WithRawCallbackMethod_Evaluate<v1::Worker::Service> {
 public:
  // `numerics_hash_override` != 0 replaces the reported hash (tests only).
  explicit WorkerServiceImpl(EvaluationService* service,
                             uint64_t numerics_hash_override = 0)
      : service_(service), hash_override_(numerics_hash_override) {}

  grpc::ServerUnaryReactor* Evaluate(grpc::CallbackServerContext* ctx,
                                     const grpc::ByteBuffer* request,
                                     grpc::ByteBuffer* response) override;
  grpc::Status GetInfo(grpc::ServerContext*, const v1::WorkerInfoRequest*,
                       v1::WorkerInfo* info) override;

 private:
  EvaluationService* service_;
  uint64_t hash_override_;
};

}  // namespace mlin

#endif  // MLIN_WORKER_WORKER_SERVICE_H_
