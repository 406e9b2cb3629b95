#include "http/http_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "glog/logging.h"

namespace mlin {

namespace {

using Clock = std::chrono::steady_clock;

const char* Reason(int status) {
  switch (status) {
    case 200:
      return "OK";
    case 400:
      return "Bad Request";
    case 404:
      return "Not Found";
    case 405:
      return "Method Not Allowed";
    case 408:
      return "Request Timeout";
    case 431:
      return "Request Header Fields Too Large";
    case 500:
      return "Internal Server Error";
    case 503:
      return "Service Unavailable";
    default:
      return "Status";
  }
}

int MsLeft(Clock::time_point deadline) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                        deadline - Clock::now())
                        .count();
  return left > 0 ? static_cast<int>(left) : 0;
}

// Writes all of `data` before `deadline` (the socket is non-blocking).
void WriteAll(int fd, absl::string_view data, Clock::time_point deadline) {
  while (!data.empty()) {
    const ssize_t n = ::send(fd, data.data(), data.size(), MSG_NOSIGNAL);
    if (n > 0) {
      data.remove_prefix(static_cast<size_t>(n));
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      const int ms = MsLeft(deadline);
      if (ms == 0) return;
      pollfd p{fd, POLLOUT, 0};
      if (::poll(&p, 1, ms) <= 0) return;
      continue;
    }
    return;  // the peer went away
  }
}

std::string Serialize(const HttpResponse& r, bool allow_header) {
  std::string out =
      absl::StrCat("HTTP/1.1 ", r.status, " ", Reason(r.status),
                   "\r\nContent-Type: ", r.content_type,
                   "\r\nContent-Length: ", r.body.size(),
                   "\r\nCache-Control: no-store\r\nConnection: close\r\n");
  if (allow_header) out += "Allow: GET\r\n";
  out += "\r\n";
  out += r.body;
  return out;
}

HttpResponse Plain(int status, std::string body) {
  HttpResponse r;
  r.status = status;
  r.body = std::move(body);
  return r;
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// Percent-decoding ('+' is a space in a query); false for a bad escape.
bool Decode(absl::string_view in, bool query, std::string* out) {
  out->clear();
  for (size_t i = 0; i < in.size(); ++i) {
    const char c = in[i];
    if (c == '%') {
      if (i + 2 >= in.size()) return false;
      const int hi = HexValue(in[i + 1]), lo = HexValue(in[i + 2]);
      if (hi < 0 || lo < 0) return false;
      out->push_back(static_cast<char>(hi * 16 + lo));
      i += 2;
    } else if (query && c == '+') {
      out->push_back(' ');
    } else {
      out->push_back(c);
    }
  }
  return true;
}

}  // namespace

struct HttpServer::Impl {
  HttpServerOptions options;
  std::map<std::string, Handler> handlers;
  int listen_fd = -1;
  int wake[2] = {-1, -1};  // a pipe: Stop() wakes the acceptor
  std::thread acceptor;
  std::vector<std::thread> workers;
  std::mutex mu;
  std::condition_variable cv;
  std::deque<std::pair<int, Clock::time_point>> queue;  // fd, accepted at
  bool stopping = false;
  bool started = false;

  void Accept();
  void Work();
  void Serve(int fd, Clock::time_point accepted);
  HttpResponse Route(absl::string_view head, bool* allow_header);
};

void HttpServer::Impl::Accept() {
  for (;;) {
    pollfd p[2] = {{listen_fd, POLLIN, 0}, {wake[0], POLLIN, 0}};
    const int n = ::poll(p, 2, -1);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 || (p[1].revents & POLLIN)) return;
    if (!(p[0].revents & POLLIN)) continue;
    const int fd =
        ::accept4(listen_fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      if (errno == EMFILE || errno == ENFILE) {
        // Out of descriptors: let the backlog wait rather than spin.
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      continue;
    }
    bool full;
    {
      std::lock_guard<std::mutex> lock(mu);
      full = static_cast<int>(queue.size()) >= options.max_queued;
      if (!full) queue.emplace_back(fd, Clock::now());
    }
    if (full) {
      WriteAll(fd,
               Serialize(Plain(503, "503 busy: too many connections\n"), false),
               Clock::now() + std::chrono::milliseconds(100));
      ::close(fd);
      continue;
    }
    cv.notify_one();
  }
}

// Closes after the response: the write side first, then whatever the peer
// still sends is read and dropped for a moment (at most 200 ms and 256 KiB),
// so a client whose request was cut short still reads the answer instead of
// a reset.
void LingeringClose(int fd) {
  ::shutdown(fd, SHUT_WR);
  const auto end = Clock::now() + std::chrono::milliseconds(200);
  char buf[4096];
  size_t drained = 0;
  while (drained < (256u << 10)) {
    const int ms = MsLeft(end);
    if (ms == 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, ms) <= 0) break;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    drained += static_cast<size_t>(n);
  }
  ::close(fd);
}

void HttpServer::Impl::Work() {
  for (;;) {
    std::pair<int, Clock::time_point> job;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait(lock, [this] { return stopping || !queue.empty(); });
      if (queue.empty()) return;  // stopping, nothing left
      job = queue.front();
      queue.pop_front();
      if (stopping) {  // not yet read: closed unanswered
        ::close(job.first);
        continue;
      }
    }
    Serve(job.first, job.second);
    LingeringClose(job.first);
  }
}

void HttpServer::Impl::Serve(int fd, Clock::time_point accepted) {
  const auto deadline =
      accepted + std::chrono::milliseconds(options.request_deadline_ms);
  std::string head;
  char buf[2048];
  for (;;) {
    const size_t end = head.find("\r\n\r\n");
    if (end != std::string::npos) {
      head.resize(end);
      break;
    }
    if (static_cast<int>(head.size()) >= options.max_request_bytes) {
      WriteAll(
          fd,
          Serialize(
              Plain(431, absl::StrCat("431 the request line and "
                                      "headers must fit ",
                                      options.max_request_bytes, " bytes\n")),
              false),
          Clock::now() + std::chrono::milliseconds(options.write_deadline_ms));
      return;
    }
    const int ms = MsLeft(deadline);
    if (ms == 0) {
      WriteAll(
          fd,
          Serialize(Plain(408, "408 request not complete in time\n"), false),
          Clock::now() + std::chrono::milliseconds(100));
      return;
    }
    pollfd p{fd, POLLIN, 0};
    const int r = ::poll(&p, 1, ms);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) continue;  // the deadline check above answers
    const size_t room =
        std::min(sizeof buf,
                 static_cast<size_t>(options.max_request_bytes) - head.size());
    const ssize_t n = ::recv(fd, buf, room, 0);
    if (n == 0) return;  // closed before a whole request
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK) continue;
      return;
    }
    head.append(buf, static_cast<size_t>(n));
  }
  bool allow_header = false;
  const HttpResponse resp = Route(head, &allow_header);
  WriteAll(fd, Serialize(resp, allow_header),
           Clock::now() + std::chrono::milliseconds(options.write_deadline_ms));
}

int ParseRequestHead(absl::string_view head, HttpRequest* out) {
  const absl::string_view line = head.substr(0, head.find("\r\n"));
  std::vector<absl::string_view> parts = absl::StrSplit(line, ' ');
  if (parts.size() != 3 || !absl::StartsWith(parts[2], "HTTP/1.") ||
      parts[1].empty() || parts[1][0] != '/') {
    return 400;
  }
  if (parts[0] != "GET") return 405;
  const absl::string_view target = parts[1];
  const size_t q = target.find('?');
  out->params.clear();
  if (!Decode(target.substr(0, q), false, &out->path)) return 400;
  if (q != absl::string_view::npos) {
    for (absl::string_view kv :
         absl::StrSplit(target.substr(q + 1), '&', absl::SkipEmpty())) {
      const size_t eq = kv.find('=');
      std::string k, v;
      if (!Decode(kv.substr(0, eq), true, &k) ||
          (eq != absl::string_view::npos &&
           !Decode(kv.substr(eq + 1), true, &v))) {
        return 400;
      }
      out->params.emplace(std::move(k), std::move(v));
    }
  }
  return 0;
}

HttpResponse HttpServer::Impl::Route(absl::string_view head,
                                     bool* allow_header) {
  HttpRequest req;
  switch (ParseRequestHead(head, &req)) {
    case 0:
      break;
    case 405:
      *allow_header = true;
      return Plain(405, "405 method not allowed: only GET is served\n");
    default:
      return Plain(400,
                   "400 not a GET request line with a well-formed target\n");
  }
  auto it = handlers.find(req.path);
  if (it == handlers.end()) {
    return Plain(
        404, absl::StrCat("404 not found: ", req.path.substr(0, 200), "\n"));
  }
  return it->second(req);
}

HttpServer::HttpServer(HttpServerOptions options)
    : impl_(std::make_unique<Impl>()) {
  impl_->options = options;
}

HttpServer::~HttpServer() { Stop(); }

void HttpServer::Get(const std::string& path, Handler handler) {
  CHECK(!impl_->started) << "HttpServer::Get after Start";
  impl_->handlers[path] = std::move(handler);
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
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE;
  addrinfo* res = nullptr;
  const std::string port_text = absl::StrCat(port);
  if (::getaddrinfo(host.c_str(), port_text.c_str(), &hints, &res) != 0 ||
      res == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat(
        flag, "=", listen, ": ", host, " is not an address of this machine"));
  }
  int fd = -1;
  int err = 0;
  for (addrinfo* a = res; a && fd < 0; a = a->ai_next) {
    fd = ::socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0) {
      err = errno;
      continue;
    }
    const int one = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (::bind(fd, a->ai_addr, a->ai_addrlen) != 0 || ::listen(fd, 64) != 0) {
      err = errno;
      ::close(fd);
      fd = -1;
    }
  }
  ::freeaddrinfo(res);
  if (fd < 0) {
    return absl::UnavailableError(
        absl::StrCat(flag, "=", listen, ": cannot bind: ", std::strerror(err)));
  }
  sockaddr_storage bound{};
  socklen_t len = sizeof bound;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &len);
  const int bound_port =
      bound.ss_family == AF_INET6
          ? ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port)
          : ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
  if (::pipe2(impl_->wake, O_CLOEXEC) != 0) {
    ::close(fd);
    return absl::UnavailableError("cannot create the HTTP server's pipe");
  }
  impl_->listen_fd = fd;
  impl_->started = true;
  impl_->stopping = false;
  impl_->acceptor = std::thread([this] { impl_->Accept(); });
  for (int i = 0; i < impl_->options.threads; ++i) {
    impl_->workers.emplace_back([this] { impl_->Work(); });
  }
  return bound_port;
}

void HttpServer::Stop() {
  if (!impl_->started) return;
  const char x = 1;
  while (::write(impl_->wake[1], &x, 1) < 0 && errno == EINTR) {
  }
  impl_->acceptor.join();
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->stopping = true;
  }
  impl_->cv.notify_all();
  for (std::thread& t : impl_->workers) t.join();
  impl_->workers.clear();
  ::close(impl_->listen_fd);
  ::close(impl_->wake[0]);
  ::close(impl_->wake[1]);
  impl_->listen_fd = impl_->wake[0] = impl_->wake[1] = -1;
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
