#include "http/http_server.h"

#include <httplib.h>

#include <chrono>
#include <thread>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "glog/logging.h"

namespace mlin {

struct HttpServer::Impl {
  httplib::Server server;
  std::thread thread;
  bool started = false;
};

HttpServer::HttpServer() : impl_(std::make_unique<Impl>()) {
  httplib::Server& s = impl_->server;
  s.new_task_queue = [] { return new httplib::ThreadPool(kHttpThreads); };
  s.set_read_timeout(5, 0);
  s.set_write_timeout(5, 0);
  s.set_idle_interval(0, 100000);
  s.set_keep_alive_max_count(100);
  s.set_keep_alive_timeout(5);
  s.set_payload_max_length(8192);
  auto not_allowed = [](const httplib::Request&, httplib::Response& res) {
    res.status = 405;
    res.set_header("Allow", "GET");
    res.set_content("405 method not allowed: only GET is served\n",
                    "text/plain; charset=utf-8");
  };
  s.Post(".*", not_allowed);
  s.Put(".*", not_allowed);
  s.Patch(".*", not_allowed);
  s.Delete(".*", not_allowed);
  s.Options(".*", not_allowed);
  s.set_error_handler([](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return;  // a handler's own error page
    if (res.status == 404) {
      res.set_content(absl::StrCat("404 not found: ", req.path, "\n"),
                      "text/plain; charset=utf-8");
    } else {
      res.set_content(absl::StrCat(res.status, "\n"),
                      "text/plain; charset=utf-8");
    }
  });
  s.set_exception_handler(
      [](const httplib::Request&, httplib::Response& res, std::exception_ptr) {
        res.status = 500;
        res.set_content("500 internal error\n", "text/plain; charset=utf-8");
      });
}

HttpServer::~HttpServer() { Stop(); }

void HttpServer::Get(const std::string& path, Handler handler) {
  CHECK(!impl_->started) << "HttpServer::Get after Start";
  impl_->server.Get(
      path, [handler = std::move(handler)](const httplib::Request& req,
                                           httplib::Response& res) {
        HttpRequest r;
        r.path = req.path;
        for (const auto& [k, v] : req.params) r.params.emplace(k, v);
        HttpResponse out = handler(r);
        res.status = out.status;
        res.set_header("Cache-Control", "no-store");
        res.set_content(std::move(out.body), out.content_type.c_str());
      });
}

absl::StatusOr<int> HttpServer::Start(const std::string& listen,
                                      const std::string& flag) {
  CHECK(!impl_->started) << "HttpServer::Start twice";
  const size_t colon = listen.rfind(':');
  int port = -1;
  if (colon == std::string::npos || colon == 0 ||
      !absl::SimpleAtoi(listen.substr(colon + 1), &port) || port < 0 ||
      port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat(
        flag, "=", listen, ": must be host:port with a port in [0, 65535]"));
  }
  std::string host = listen.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  httplib::Server& s = impl_->server;
  int bound = port;
  if (port == 0) {
    bound = s.bind_to_any_port(host);
    if (bound < 0) bound = -1;
  } else if (!s.bind_to_port(host, port)) {
    bound = -1;
  }
  if (bound < 0) {
    return absl::UnavailableError(
        absl::StrCat(flag, "=", listen,
                     ": cannot bind (in use, or not an "
                     "address of this machine)"));
  }
  impl_->started = true;
  impl_->thread = std::thread([this] { impl_->server.listen_after_bind(); });
  // Until it serves: a Stop() before that would not reach the listener.
  for (int i = 0; i < 5000 && !s.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return bound;
}

void HttpServer::Stop() {
  if (!impl_->started) return;
  impl_->server.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
  impl_->started = false;
}

absl::StatusOr<long long> IntParam(const HttpRequest& r,
                                   const std::string& name, long long fallback,
                                   long long lo, long long hi) {
  auto it = r.params.find(name);
  if (it == r.params.end()) return fallback;
  long long v = 0;
  if (!absl::SimpleAtoi(it->second, &v) || v < lo || v > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat("query parameter ", name, "=", it->second.substr(0, 40),
                     ": must be an integer in [", lo, ", ", hi, "]"));
  }
  return v;
}

}  // namespace mlin
