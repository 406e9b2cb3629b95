#include <httplib.h>

#include <string>

#include "gtest/gtest.h"
#include "http/dashboard.h"
#include "http/http_server.h"
#include "http/prometheus.h"

namespace mlin {
namespace {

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

TEST(HttpServerTest, ServesGetRefusesTheRest) {
  HttpServer s;
  s.Get("/hello", [](const HttpRequest& r) {
    HttpResponse out;
    auto n = IntParam(r, "n", 7, 0, 100);
    if (!n.ok()) {
      out.status = 400;
      out.body = std::string(n.status().message());
      return out;
    }
    out.body = "n=" + std::to_string(*n);
    return out;
  });
  auto port = s.Start("127.0.0.1:0");
  ASSERT_TRUE(port.ok()) << port.status();
  httplib::Client c("127.0.0.1", *port);
  c.set_connection_timeout(5);
  c.set_read_timeout(5);
  auto r = c.Get("/hello");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->body, "n=7");
  EXPECT_EQ(r->get_header_value("Cache-Control"), "no-store");
  r = c.Get("/hello?n=42");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->body, "n=42");
  r = c.Get("/hello?n=101");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400);
  EXPECT_NE(r->body.find("n=101: must be an integer in [0, 100]"),
            std::string::npos)
      << r->body;
  r = c.Get("/nothing");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 404);
  r = c.Post("/hello", "x", "text/plain");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 405);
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
  port = t.Start("127.0.0.1:99999");
  EXPECT_EQ(port.status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(HttpServerTest, StopRightAfterStartReturns) {
  for (int i = 0; i < 5; ++i) {
    HttpServer s;
    ASSERT_TRUE(s.Start("127.0.0.1:0").ok());
  }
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
