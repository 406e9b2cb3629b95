#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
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

// Everything the server sends until it closes (at most 5 s).
std::string ReadAll(int fd) {
  std::string out;
  char buf[4096];
  const auto end = Clock::now() + std::chrono::seconds(5);
  while (Clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

std::string Exchange(int port, const std::string& request) {
  const int fd = Connect(port);
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string r = ReadAll(fd);
  ::close(fd);
  return r;
}

std::string Get(int port, const std::string& target) {
  return Exchange(port, "GET " + target + " HTTP/1.1\r\nHost: x\r\n\r\n");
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

TEST(HttpServerTest, TricklingClientHitsTheWholeRequestDeadline) {
  HttpServerOptions o;
  o.request_deadline_ms = 300;
  HttpServer s(o);
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  const int fd = Connect(*port);
  const auto t0 = Clock::now();
  std::string got;
  // A byte every 50 ms, far inside any per-read timeout: the deadline is
  // for the whole request, so the server answers 408 after ~300 ms.
  const std::string req = "GET /hello HTTP/1.1\r\nX-Slow: abcdefghijklmnop";
  for (char c : req) {
    if (::send(fd, &c, 1, MSG_NOSIGNAL) <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 50) > 0) break;
  }
  got = ReadAll(fd);
  ::close(fd);
  EXPECT_EQ(Status(got), 408) << got;
  EXPECT_LT(Clock::now() - t0, std::chrono::seconds(3));
}

TEST(HttpServerTest, FloodOfIdleConnectionsIsBoundedAndPasses) {
  HttpServerOptions o;
  o.threads = 2;
  o.max_queued = 2;
  o.request_deadline_ms = 300;
  HttpServer s(o);
  s.Get("/hello", Echo());
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok());
  std::vector<int> idle;
  for (int i = 0; i < 30; ++i) idle.push_back(Connect(*port));
  // Past the two served and two queued, connections are refused at once
  // (the others get 408 at their deadline); each first answer is awaited,
  // bounded, whatever the machine's speed.
  int refused = 0;
  const auto wait_end = Clock::now() + std::chrono::seconds(5);
  for (int fd : idle) {
    pollfd p{fd, POLLIN, 0};
    const int ms = static_cast<int>(std::max<int64_t>(
        0, std::chrono::duration_cast<std::chrono::milliseconds>(wait_end -
                                                                 Clock::now())
               .count()));
    if (::poll(&p, 1, ms) > 0) {
      char buf[64];
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n >= 12 && std::string(buf, 12) == "HTTP/1.1 503") ++refused;
    }
  }
  EXPECT_GE(refused, 20);
  // The idle ones run out of time; a real request then gets through.
  int status = 0;
  for (int i = 0; i < 40 && status != 200; ++i) {
    status = Status(Get(*port, "/hello"));
    if (status != 200) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  EXPECT_EQ(status, 200);
  for (int fd : idle) ::close(fd);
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
