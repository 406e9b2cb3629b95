// A small HTTP/1.1 server for the coordinator's and the worker's read-only
// endpoints (/metrics, the dashboard, its JSON API). GET only, one request
// per connection (Connection: close), and every connection bounded in time
// and size, so no client, slow, malformed or many, costs more than its
// bounded share:
//
//   - the request line and headers must arrive whole within
//     `request_deadline_ms` of the accept (5 s; not per read, so trickling
//     bytes does not extend it) and fit `max_request_bytes` (8 KiB): 408 or
//     431 otherwise, then the connection is closed;
//   - any body is ignored (GET needs none), so none is buffered;
//   - `threads` connections are served at once and at most `max_queued`
//     more wait; past that a connection is answered 503 at once and closed
//     (its file descriptor never waits in the process);
//   - the response is written within `write_deadline_ms`.
//
// Debian's cpp-httplib 0.11 was the first choice; it bounds neither a
// request line's length nor its accept queue (docs/DEPLOY.md), so this
// server is mlin's own, on POSIX sockets.
//
// The port is plain HTTP: bind it to loopback or a cluster-internal address
// (the gRPC ports' --tls_* settings do not cover it; docs/DEPLOY.md).
#ifndef MLIN_HTTP_HTTP_SERVER_H_
#define MLIN_HTTP_HTTP_SERVER_H_

#include <functional>
#include <map>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mlin {

struct HttpRequest {
  std::string path;                           // percent-decoded
  std::map<std::string, std::string> params;  // the query string's, decoded
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

struct HttpServerOptions {
  int threads = 8;
  int max_queued = 16;
  int request_deadline_ms = 5000;
  int write_deadline_ms = 5000;
  int max_request_bytes = 8192;
};

class HttpServer {
 public:
  using Handler = std::function<HttpResponse(const HttpRequest&)>;

  explicit HttpServer(HttpServerOptions options = {});
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Registers a GET handler for exactly `path` (before Start). Any other
  // path is 404, any other method 405.
  void Get(const std::string& path, Handler handler);

  // Binds `listen` ("host:port", "[v6]:port"; port 0 picks a free one) and
  // serves on background threads. Returns the bound port. InvalidArgument
  // names `flag` for a malformed address; Unavailable if it cannot bind.
  absl::StatusOr<int> Start(const std::string& listen,
                            const std::string& flag = "--http_listen");
  // Stops accepting, lets the requests in flight finish (within their
  // deadlines), closes the rest, joins. Idempotent.
  void Stop();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// Parses a request head (the bytes before the blank line): the request
// line must be "GET <target> HTTP/1.x" with a target starting with '/'.
// Returns 0 and fills `out` (path and query percent-decoded), else the HTTP
// status to answer: 400 (malformed), 405 (another method).
int ParseRequestHead(absl::string_view head, HttpRequest* out);

// The path's query parameter `name` as an integer in [lo, hi], or `fallback`
// when absent. InvalidArgument names it and the range otherwise.
absl::StatusOr<long long> IntParam(const HttpRequest& r,
                                   const std::string& name, long long fallback,
                                   long long lo, long long hi);

}  // namespace mlin

#endif  // MLIN_HTTP_HTTP_SERVER_H_
