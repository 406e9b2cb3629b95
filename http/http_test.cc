#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "http/dashboard.h"
#include "http/http_server.h"
#include "http/prometheus.h"

namespace mlin {
namespace {

using Clock = std::chrono::steady_clock;

TEST(PrometheusTest, FamiliesSamplesAndEscaping) {
  PrometheusText p;
  p.Family("mlin_things_total", "counter", "Things done.\nTwo lines \\ here.");
  p.Sample("mlin_things_total", {{"worker", "a\"b\\c\nd"}}, 3);
  p.Sample("mlin_things_total", 0.25);
  EXPECT_EQ(p.text(),
            "# HELP mlin_things_total Things done.\\nTwo lines \\\\ here.\n"
            "# TYPE mlin_things_total counter\n"
            "mlin_things_total{worker=\"a\\\"b\\\\c\\nd\"} 3\n"
            "mlin_things_total 0.25\n");
}

TEST(PrometheusTest, ValuesRoundTripAndSpellSpecials) {
  EXPECT_EQ(PromValue(0), "0");
  EXPECT_EQ(PromValue(-12), "-12");
  EXPECT_EQ(PromValue(0.025), "0.025");
  EXPECT_EQ(PromValue(1.0 / 0.0), "+Inf");
  EXPECT_EQ(PromValue(-1.0 / 0.0), "-Inf");
  EXPECT_EQ(PromValue(0.0 / 0.0), "NaN");
  for (double v : {0.1, 1.0 / 3, -57.427281592441638, 1e-300, 6.02e23}) {
    EXPECT_EQ(std::stod(PromValue(v)), v) << PromValue(v);
  }
}

TEST(PrometheusTest, HistogramBucketsAreCumulative) {
  PrometheusText p;
  p.Histogram("mlin_x_seconds", "X.", {0.1, 1}, {2, 3, 4}, 9.5);
  EXPECT_EQ(p.text(),
            "# HELP mlin_x_seconds X.\n# TYPE mlin_x_seconds histogram\n"
            "mlin_x_seconds_bucket{le=\"0.1\"} 2\n"
            "mlin_x_seconds_bucket{le=\"1\"} 5\n"
            "mlin_x_seconds_bucket{le=\"+Inf\"} 9\n"
            "mlin_x_seconds_sum 9.5\nmlin_x_seconds_count 9\n");
}

int Connect(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  EXPECT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  return fd;
}

// Everything the server sends until it closes. `limit` is a hang guard, far
// beyond any answer's need: the read ends at the close.
std::string ReadAll(int fd, Clock::duration limit = std::chrono::seconds(60)) {
  std::string out;
  char buf[4096];
  const auto end = Clock::now() + limit;
  while (Clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

std::string Exchange(int port, const std::string& request,
                     Clock::duration limit = std::chrono::seconds(60)) {
  const int fd = Connect(port);
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string r = ReadAll(fd, limit);
  ::close(fd);
  return r;
}

std::string Get(int port, const std::string& target,
                Clock::duration limit = std::chrono::seconds(60)) {
  return Exchange(port, "GET " + target + " HTTP/1.1\r\nHost: x\r\n\r\n",
                  limit);
}

int Status(const std::string& response) {
  if (response.size() < 12) return 0;
  return std::stoi(response.substr(9, 3));
}

std::string Body(const std::string& response) {
  const size_t at = response.find("\r\n\r\n");
  return at == std::string::npos ? "" : response.substr(at + 4);
}

HttpServer::Handler Echo() {
  return [](const HttpRequest& r) {
    HttpResponse out;
    auto n = IntParam(r, "n", 7, 0, 100);
    if (!n.ok()) {
      out.status = 400;
      out.body = std::string(n.status().message());
      return out;
    }
    out.body = "n=" + std::to_string(*n);
    auto w = r.params.find("w");
    if (w != r.params.end()) out.body += " w=" + w->second;
    return out;
  };
}

TEST(HttpServerTest, ServesGetRefusesTheRest) {
  HttpServer s;
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok()) << port.status();
  std::string r = Get(*port, "/hello");
  EXPECT_EQ(Status(r), 200) << r;
  EXPECT_EQ(Body(r), "n=7");
  EXPECT_NE(r.find("Cache-Control: no-store\r\n"), std::string::npos);
  EXPECT_NE(r.find("Connection: close\r\n"), std::string::npos);
  EXPECT_NE(r.find("Content-Length: 3\r\n"), std::string::npos);
  EXPECT_EQ(Body(Get(*port, "/hello?n=42&w=a%20b+c")), "n=42 w=a b c");
  r = Get(*port, "/hello?n=101");
  EXPECT_EQ(Status(r), 400);
  EXPECT_NE(Body(r).find("n=101: must be an integer in [0, 100]"),
            std::string::npos)
      << r;
  EXPECT_EQ(Status(Get(*port, "/hello?n=%zz")), 400);
  EXPECT_EQ(Status(Get(*port, "/nothing")), 404);
  r = Exchange(*port, "POST /hello HTTP/1.1\r\nContent-Length: 1\r\n\r\nx");
  EXPECT_EQ(Status(r), 405);
  EXPECT_NE(r.find("Allow: GET\r\n"), std::string::npos);
  EXPECT_EQ(Status(Exchange(*port, "nonsense\r\n\r\n")), 400);
  s.Stop();
  s.Stop();  // idempotent
}

TEST(HttpServerTest, BadListenAddressNamesTheFlag) {
  HttpServer s;
  auto port = s.Start("nonsense", "--http_listen");
  ASSERT_FALSE(port.ok());
  EXPECT_EQ(port.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(port.status().message().find("--http_listen=nonsense"),
            std::string::npos);
  HttpServer t;
  EXPECT_EQ(t.Start("127.0.0.1:99999").status().code(),
            absl::StatusCode::kInvalidArgument);
  HttpServer u;
  auto first = u.Start("127.0.0.1:0");
  ASSERT_TRUE(first.ok());
  HttpServer v;
  EXPECT_EQ(v.Start("127.0.0.1:" + std::to_string(*first)).status().code(),
            absl::StatusCode::kUnavailable);
}

TEST(HttpServerTest, StopRightAfterStartReturns) {
  for (int i = 0; i < 20; ++i) {
    HttpServer s;
    ASSERT_TRUE(s.Start("127.0.0.1:0").ok());
  }
}

TEST(HttpServerTest, OversizedOrEndlessHeadersAre431) {
  HttpServer s;
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  EXPECT_EQ(Status(Exchange(*port, "GET /hello HTTP/1.1\r\nX-Big: " +
                                       std::string(20000, 'a') + "\r\n\r\n")),
            431);
  // One line that never ends: the server stops reading at its cap.
  const int fd = Connect(*port);
  const std::string chunk(65536, 'a');
  ::send(fd, "GET /", 5, MSG_NOSIGNAL);
  for (int i = 0; i < 16; ++i) {
    if (::send(fd, chunk.data(), chunk.size(), MSG_NOSIGNAL | MSG_DONTWAIT) <=
        0)
      break;
  }
  EXPECT_EQ(Status(ReadAll(fd)), 431);
  ::close(fd);
  EXPECT_EQ(Status(Get(*port, "/hello")), 200);
}

// Nothing waiting: true when `fd` has neither data nor an end to read.
bool StillOpen(int fd) {
  pollfd p{fd, POLLIN, 0};
  return ::poll(&p, 1, 0) == 0;
}

// A connection from `source` (another loopback address: the server sees a
// second client address), or -1.
int ConnectFrom(int port, const char* source) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in from{};
  from.sin_family = AF_INET;
  ::inet_pton(AF_INET, source, &from.sin_addr);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<uint16_t>(port));
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&from), sizeof from) != 0 ||
      ::connect(fd, reinterpret_cast<sockaddr*>(&to), sizeof to) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// A connection that has sent the start of a request and no more.
int Unfinished(int port, const char* source = "127.0.0.1") {
  const int fd = ConnectFrom(port, source);
  EXPECT_GE(fd, 0) << source;
  if (fd >= 0) ::send(fd, "GET /hel", 8, MSG_NOSIGNAL);
  return fd;
}

TEST(HttpServerTest, TricklingClientIsCutOffAtTheHeaderDeadline) {
  HttpServerOptions o;
  o.header_deadline_ms = 300;
  HttpServer s(o);
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  const int fd = Connect(*port);
  // A byte every 50 ms, far inside any per-read timeout, of a request that
  // would take 10 s whole: the deadline is for the whole head, so the server
  // answers 408 part way through.
  const std::string req =
      "GET /hello HTTP/1.1\r\nX-Slow: " + std::string(170, 'a') + "\r\n\r\n";
  size_t sent = 0;
  for (char c : req) {
    if (::send(fd, &c, 1, MSG_NOSIGNAL) <= 0) break;
    ++sent;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 50) > 0) break;
  }
  const std::string got = ReadAll(fd);
  ::close(fd);
  EXPECT_EQ(Status(got), 408) << got;
  EXPECT_LT(sent, req.size());
}

// A request being read holds no handler thread: with one thread and one
// queue place, five unfinished requests and a whole one are all kept, and
// the whole one is answered while the others wait.
TEST(HttpServerTest, UnfinishedRequestsHoldNoHandlerThread) {
  HttpServerOptions o;
  o.threads = 1;
  o.max_queued = 1;
  o.header_deadline_ms = 60000;
  HttpServer s(o);
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  std::vector<int> slow;
  for (int i = 0; i < 5; ++i) slow.push_back(Unfinished(*port));
  EXPECT_EQ(Status(Get(*port, "/hello")), 200);
  for (int fd : slow) {
    EXPECT_TRUE(StillOpen(fd));
    ::close(fd);
  }
}

// Past max_per_address unfinished requests from one address, each new
// connection closes that address's oldest with a 503; a whole request from
// the same address is still answered, and another address is not touched.
TEST(HttpServerTest, PerAddressCapClosesTheOldestUnfinished) {
  HttpServerOptions o;
  o.max_per_address = 3;
  o.header_deadline_ms = 60000;  // only the cap closes anything here
  HttpServer s(o);
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  std::vector<int> a;
  for (int i = 0; i < 4; ++i) a.push_back(Unfinished(*port));
  std::string got = ReadAll(a[0]);
  EXPECT_EQ(Status(got), 503) << got;
  EXPECT_NE(got.find("too many unfinished requests from this address"),
            std::string::npos);
  for (int i = 1; i < 4; ++i) EXPECT_TRUE(StillOpen(a[i])) << i;
  // A whole request is admitted (closing the next oldest) and answered.
  EXPECT_EQ(Status(Get(*port, "/hello")), 200);
  EXPECT_EQ(Status(ReadAll(a[1])), 503);
  // Another address has its own count: its fourth closes its own first.
  std::vector<int> b;
  for (int i = 0; i < 4; ++i) b.push_back(Unfinished(*port, "127.0.0.2"));
  EXPECT_EQ(Status(ReadAll(b[0])), 503);
  EXPECT_TRUE(StillOpen(a[2]));
  EXPECT_TRUE(StillOpen(a[3]));
  for (int i = 1; i < 4; ++i) EXPECT_TRUE(StillOpen(b[i])) << i;
  for (int fd : a) ::close(fd);
  for (int fd : b) ::close(fd);
}

// Past max_connections, a new connection is refused at once; once the idle
// ones reach their header deadline, a real request gets through. Each step
// waits for what the server does (no deadline can pass mid-flood: the
// kept connections' deadline is a minute in the first server), so the
// counts are exact on any machine.
TEST(HttpServerTest, FloodOfIdleConnectionsIsBoundedAndPasses) {
  {
    HttpServerOptions o;
    o.max_connections = 4;
    o.max_per_address = 0;  // the cap on all connections, alone
    o.header_deadline_ms = 60000;
    HttpServer s(o);
    s.Get("/hello", Echo());
    auto port = s.Start("127.0.0.1:0");
    ASSERT_TRUE(port.ok());
    std::vector<int> idle;
    for (int i = 0; i < 30; ++i) idle.push_back(Connect(*port));
    // Connections are accepted in order: the first four are kept, each
    // later one is answered 503 and closed (awaited: ReadAll ends at the
    // close).
    for (int i = 4; i < 30; ++i) {
      const std::string got = ReadAll(idle[i]);
      EXPECT_EQ(Status(got), 503) << i << ": " << got;
      EXPECT_NE(got.find("too many connections"), std::string::npos) << got;
    }
    for (int i = 0; i < 4; ++i) EXPECT_TRUE(StillOpen(idle[i])) << i;
    // Still bounded while all four wait: one more is refused too (it sends
    // nothing, so the refusal's close cannot reset unread bytes away).
    const int again = Connect(*port);
    EXPECT_EQ(Status(ReadAll(again)), 503);
    ::close(again);
    for (int fd : idle) ::close(fd);
  }
  // The idle ones run out of time (408 at the deadline, awaited); a real
  // request then gets through.
  HttpServerOptions o;
  o.max_connections = 4;
  o.max_per_address = 0;
  o.header_deadline_ms = 300;
  HttpServer s(o);
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  std::vector<int> idle;
  for (int i = 0; i < 4; ++i) idle.push_back(Connect(*port));
  for (int fd : idle) {
    EXPECT_EQ(Status(ReadAll(fd)), 408);
    ::close(fd);
  }
  // The server frees a connection's place once it has closed it; the
  // client sees the close a moment before that, so a 503 here is the
  // server still freeing. Bounded retries (a hang guard).
  int status = 0;
  for (int i = 0; i < 600 && status != 200; ++i) {
    status = Status(Get(*port, "/hello"));
    if (status != 200) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  EXPECT_EQ(status, 200);
}

// A handler that blocks its first call until Release().
class Gate {
 public:
  HttpServer::Handler Handler() {
    return [this](const HttpRequest&) {
      std::unique_lock<std::mutex> lock(mu_);
      if (calls_++ == 0) {
        cv_.notify_all();
        cv_.wait(lock, [this] { return released_; });
      }
      HttpResponse r;
      r.body = "gate";
      return r;
    };
  }
  // Until the first call is in the handler (at most 10 s).
  bool AwaitEntered() {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, std::chrono::seconds(10),
                        [this] { return calls_ > 0; });
  }
  void Release() {
    std::lock_guard<std::mutex> lock(mu_);
    released_ = true;
    cv_.notify_all();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  int calls_ = 0;
  bool released_ = false;
};

// `threads` whole requests are handled and `max_queued` wait; the next is
// answered 503 at once.
TEST(HttpServerTest, WholeRequestsPastTheQueueAre503) {
  HttpServerOptions o;
  o.threads = 1;
  o.max_queued = 1;
  HttpServer s(o);
  Gate gate;
  s.Get("/gate", gate.Handler());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  std::string first;
  std::thread t0(
      [&] { first = Get(*port, "/gate", std::chrono::seconds(20)); });
  ASSERT_TRUE(gate.AwaitEntered());
  std::string second, third;
  std::atomic<int> done{0};
  std::thread t1([&] {
    second = Get(*port, "/gate", std::chrono::seconds(20));
    ++done;
  });
  std::thread t2([&] {
    third = Get(*port, "/gate", std::chrono::seconds(20));
    ++done;
  });
  // One of the two waits in the queue, the other is refused, before the
  // handler is released.
  const auto end = Clock::now() + std::chrono::seconds(10);
  while (done.load() == 0 && Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(done.load(), 1);
  gate.Release();
  t0.join();
  t1.join();
  t2.join();
  EXPECT_EQ(Status(first), 200);
  EXPECT_EQ(Status(second) + Status(third), 200 + 503) << second << "\n"
                                                       << third;
}

// Stop() closes unfinished requests at once and answers the one in a
// handler before it returns.
TEST(HttpServerTest, StopAnswersHandledRequestsAndClosesUnfinished) {
  HttpServer s;
  Gate gate;
  s.Get("/gate", gate.Handler());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  const int slow = Unfinished(*port);
  std::string handled;
  // Connections are accepted in order, so once this one is in its handler
  // the unfinished one is open in the server.
  std::thread client(
      [&] { handled = Get(*port, "/gate", std::chrono::seconds(20)); });
  ASSERT_TRUE(gate.AwaitEntered());
  std::thread stopper([&] { s.Stop(); });
  EXPECT_EQ(ReadAll(slow), "");  // closed unanswered
  gate.Release();
  stopper.join();
  client.join();
  ::close(slow);
  EXPECT_EQ(Status(handled), 200) << handled;
  EXPECT_EQ(Body(handled), "gate");
}

// A slow client: sends `request` a byte every `interval` and reconnects
// whenever the server answers or closes (at most every 50 ms), until `stop`
// or `end`. Counts its connections.
void Trickle(int port, const std::string& request,
             std::chrono::milliseconds interval, const std::atomic<bool>* stop,
             Clock::time_point end, std::atomic<int>* connections) {
  auto over = [&] { return stop->load() || Clock::now() >= end; };
  while (!over()) {
    const auto next_connect = Clock::now() + std::chrono::milliseconds(50);
    const int fd = Connect(port);
    connections->fetch_add(1);
    for (char ch : request) {
      if (::send(fd, &ch, 1, MSG_NOSIGNAL) <= 0) break;
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(interval.count())) != 0 || over()) {
        break;
      }
    }
    ::close(fd);
    std::this_thread::sleep_until(next_connect);
  }
}

HttpServer::Handler Fixed(std::string body) {
  return [body](const HttpRequest&) {
    HttpResponse r;
    r.body = body;
    return r;
  };
}

std::string GetFrom(int port, const char* source, const std::string& target) {
  const int fd = ConnectFrom(port, source);
  EXPECT_GE(fd, 0) << source;
  if (fd < 0) return "";
  const std::string request = "GET " + target + " HTTP/1.1\r\nHost: x\r\n\r\n";
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string r = ReadAll(fd);
  ::close(fd);
  return r;
}

// Forty clients trickle requests a byte every 200 to 1000 ms, reconnecting
// when cut off (at most every 50 ms), while 45 GETs of /metrics and /api/status
// are made, 30 from the slow clients' own address and 15 from another. All are
// answered, because a request being read holds no handler thread. (Before,
// the slow ones held every thread and queue place until the header deadline,
// and nearly every GET got 503 busy.) A GET from the shared address may be
// closed by the per-address cap before its head is read (how often depends
// on the machine's speed): that GET is made again, and no GET may ever be
// refused for any other reason.
TEST(HttpServerTest, TricklingClientsDoNotStarveNormalGets) {
  HttpServer s;  // the defaults, as deployed
  s.Get("/metrics", Fixed("metrics"));
  s.Get("/api/status", Fixed("status"));
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok()) << port.status();
  const std::string slow = "GET /api/status HTTP/1.1\r\nHost: x\r\n\r\n";
  constexpr int kSlow = 40;
  std::atomic<int> connections{0};
  std::atomic<bool> stop{false};
  const auto end = Clock::now() + std::chrono::seconds(60);  // a backstop
  std::vector<std::thread> tricklers;
  for (int i = 0; i < kSlow; ++i) {
    tricklers.emplace_back(Trickle, *port, slow,
                           std::chrono::milliseconds(200 + (i * 20) % 800),
                           &stop, end, &connections);
  }
  // The normal GETs start once every slow client is connected.
  while (connections.load() < kSlow && Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  constexpr int kEach = 15;
  constexpr int kTries = 20;  // a hang guard: the cap closes a GET rarely
  std::atomic<int> shared_answered{0}, other_answered{0}, capped{0};
  std::mutex mu;
  std::vector<std::string> refusals;  // anything but a cap's close
  auto normal = [&](const char* source, const std::string& path,
                    const std::string& body, std::atomic<int>* answered) {
    for (int i = 0; i < kEach; ++i) {
      for (int t = 0; t < kTries; ++t) {
        const std::string r = GetFrom(*port, source, path);
        if (Status(r) == 200 && Body(r) == body) {
          ++*answered;
          break;
        }
        // The cap's close (of the slow clients' address only): its 503, or
        // nothing where the close reset the request's unread bytes (and the
        // answer with them).
        const bool shared = std::string(source) == "127.0.0.1";
        if (shared &&
            (r.empty() || r.find("too many unfinished requests from this "
                                 "address") != std::string::npos)) {
          ++capped;
          continue;
        }
        std::lock_guard<std::mutex> lock(mu);
        refusals.push_back(std::string(source) + " " + path + ": " + r);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  };
  std::thread metrics(normal, "127.0.0.1", "/metrics", "metrics",
                      &shared_answered);
  std::thread status(normal, "127.0.0.1", "/api/status", "status",
                     &shared_answered);
  std::thread scraper(normal, "127.0.0.2", "/metrics", "metrics",
                      &other_answered);
  metrics.join();
  status.join();
  scraper.join();
  stop = true;
  for (std::thread& t : tricklers) t.join();
  std::printf(
      "normal GETs answered: %d of %d from the slow clients' address (%d "
      "made again after the cap closed them), %d of %d from another; slow "
      "connections made: %d\n",
      shared_answered.load(), 2 * kEach, capped.load(), other_answered.load(),
      kEach, connections.load());
  EXPECT_GE(connections.load(), kSlow);
  for (const std::string& r : refusals) ADD_FAILURE() << r;
  EXPECT_EQ(shared_answered.load(), 2 * kEach);
  EXPECT_EQ(other_answered.load(), kEach);
}

TEST(DashboardTest, PageIsSelfContained) {
  const std::string page = DashboardHtml();
  EXPECT_NE(page.find("<svg id=\"fitness-chart\""), std::string::npos);
  EXPECT_NE(page.find("/api/generations"), std::string::npos);
  // Nothing from the network: no absolute URL in a src or href.
  EXPECT_EQ(page.find("src=\"http"), std::string::npos);
  EXPECT_EQ(page.find("href=\"http"), std::string::npos);
  EXPECT_EQ(page.find("@import"), std::string::npos);
}

}  // namespace
}  // namespace mlin
