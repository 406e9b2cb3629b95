// Small gRPC helpers shared by the servers and clients: status mapping at the
// boundary, server start-up with health checking, reflection and explicit
// message-size limits, channels with the same limits, and termination-signal
// handling for graceful shutdown.
#ifndef MLIN_PROTO_GRPC_UTIL_H_
#define MLIN_PROTO_GRPC_UTIL_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"

namespace mlin {

grpc::Status ToGrpcStatus(const absl::Status& s);
absl::Status FromGrpcStatus(const grpc::Status& s);

struct ServerHandle {
  std::unique_ptr<grpc::Server> server;
  int port = 0;  // the port actually bound (useful with :0)
};

// Starts a server on `listen` (host:port; port 0 picks a free one) with the
// given services, the default health service (SERVING) and v1alpha
// reflection. `max_message_bytes` bounds messages both ways.
absl::StatusOr<ServerHandle> StartServer(
    const std::string& listen, const std::vector<grpc::Service*>& services,
    int max_message_bytes);

// A channel to `target` with message limits and keepalive set.
std::shared_ptr<grpc::Channel> MakeChannel(const std::string& target,
                                           int max_message_bytes);

// Blocks SIGTERM and SIGINT in this thread (call first thing in main, before
// any thread starts, so all threads inherit the mask).
void BlockTerminationSignals();
// Waits for SIGTERM or SIGINT; returns the signal number.
int WaitForTerminationSignal();

// Writes `port` to `path` atomically (tests read it to find the server).
absl::Status WritePortFile(const std::string& path, int port);

}  // namespace mlin

#endif  // MLIN_PROTO_GRPC_UTIL_H_
