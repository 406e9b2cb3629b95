// A small HTTP/1.1 server for the coordinator's and the worker's read-only
// endpoints (/metrics, the dashboard, its JSON API), on cpp-httplib. Only GET
// is served; every connection is bounded in time and size, so a bad or slow
// client costs one pool thread for a few seconds, never the server:
//
//   - a request's line and headers must arrive within the read timeout of
//     each read (5 s), and fit cpp-httplib's 8 KiB header limit;
//   - a body is refused past 8 KiB (GET needs none);
//   - a keep-alive connection serves at most 100 requests, idle at most 5 s;
//   - at most kHttpThreads requests are served at once; more connections
//     queue in the kernel's accept backlog.
//
// The port is plain HTTP: bind it to loopback or a cluster-internal address
// (the gRPC ports' --tls_* settings do not cover it; docs/DEPLOY.md).
//
// httplib.h stays out of this header (it is large); handlers see the path's
// query parameters only.
#ifndef MLIN_HTTP_HTTP_SERVER_H_
#define MLIN_HTTP_HTTP_SERVER_H_

#include <functional>
#include <map>
#include <memory>
#include <string>

#include "absl/status/statusor.h"

namespace mlin {

inline constexpr int kHttpThreads = 8;

struct HttpRequest {
  std::string path;
  std::map<std::string, std::string> params;  // the query string's
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

class HttpServer {
 public:
  using Handler = std::function<HttpResponse(const HttpRequest&)>;

  HttpServer();
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Registers a GET handler for exactly `path` (before Start). Any other
  // path is 404, any other method 405.
  void Get(const std::string& path, Handler handler);

  // Binds `listen` ("host:port"; port 0 picks a free one) and serves on a
  // background thread. Returns the bound port. InvalidArgument names `flag`
  // for a malformed address; Unavailable if it cannot bind.
  absl::StatusOr<int> Start(const std::string& listen,
                            const std::string& flag = "--http_listen");
  // Stops accepting, finishes the requests in flight, joins. Idempotent.
  void Stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The path's query parameter `name` as an integer in [lo, hi], or `fallback`
// when absent. InvalidArgument names it and the range otherwise.
absl::StatusOr<long long> IntParam(const HttpRequest& r,
                                   const std::string& name, long long fallback,
                                   long long lo, long long hi);

}  // namespace mlin

#endif  // MLIN_HTTP_HTTP_SERVER_H_
