#include "common/env/nav_env.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mlin {
namespace {

// Tolerance for "endpoints included": decimal geometry such as 0.3 - 0.2 is
// not exact in binary, and a ray that touches a corner must count (SPEC §1's
// test vectors hit corners exactly). 1e-12 is far below any step size.
constexpr double kEdgeEps = 1e-12;
constexpr double kNoCrossing = std::numeric_limits<double>::infinity();

// t at which p + t*d meets the line coord == c along one axis, if the hit
// point's other coordinate lies within [lo, hi].
inline double AxisEdgeHit(double p_axis, double d_axis, double c,
                          double p_other, double d_other, double lo,
                          double hi) {
  if (d_axis == 0.0) return kNoCrossing;  // parallel: never crosses
  const double t = (c - p_axis) / d_axis;
  if (t < -kEdgeEps || t > 1.0 + kEdgeEps) return kNoCrossing;
  const double other = p_other + t * d_other;
  if (other < lo - kEdgeEps || other > hi + kEdgeEps) return kNoCrossing;
  return std::clamp(t, 0.0, 1.0);
}

// Ray directions in observation order: N, W, S, E, NW, SW, SE, NE.
constexpr double kRayDir[kNumRays][2] = {{0, 1},  {-1, 0},  {0, -1}, {1, 0},
                                         {-1, 1}, {-1, -1}, {1, -1}, {1, 1}};

}  // namespace

double FirstEdgeCrossing(const std::vector<Rect>& zones, Vec2 p, Vec2 d) {
  double best = kNoCrossing;
  for (const Rect& r : zones) {
    best = std::min(best, AxisEdgeHit(p.y, d.y, r.y_min, p.x, d.x, r.x_min,
                                      r.x_max));  // bottom
    best = std::min(best, AxisEdgeHit(p.y, d.y, r.y_max, p.x, d.x, r.x_min,
                                      r.x_max));  // top
    best = std::min(best, AxisEdgeHit(p.x, d.x, r.x_min, p.y, d.y, r.y_min,
                                      r.y_max));  // left
    best = std::min(best, AxisEdgeHit(p.x, d.x, r.x_max, p.y, d.y, r.y_min,
                                      r.y_max));  // right
  }
  return best;
}

bool InsideAnyZone(const std::vector<Rect>& zones, Vec2 p) {
  for (const Rect& r : zones) {
    if (r.Contains(p)) return true;
  }
  return false;
}

bool IsViolation(const std::vector<Rect>& zones, Vec2 prev, Vec2 next) {
  if (InsideAnyZone(zones, next)) return true;
  if (InsideAnyZone(zones, prev)) return false;  // leaving is free
  const Vec2 d = {next.x - prev.x, next.y - prev.y};
  return FirstEdgeCrossing(zones, prev, d) <= 1.0;
}

void RangeFinders(const std::vector<Rect>& zones, Vec2 p, double ray_length,
                  double out[kNumRays]) {
  if (InsideAnyZone(zones, p)) {
    std::fill(out, out + kNumRays, 0.0);
    return;
  }
  for (int k = 0; k < kNumRays; ++k) {
    const Vec2 d = {kRayDir[k][0] * ray_length, kRayDir[k][1] * ray_length};
    out[k] = std::min(1.0, FirstEdgeCrossing(zones, p, d));
  }
}

NavEnv::NavEnv(const NavEnvConfig* config, Vec2 goal)
    : config_(config), goal_(goal), pos_(config->start) {}

void NavEnv::Reset() {
  pos_ = config_->start;
  steps_ = 0;
}

StepOutcome NavEnv::Step(double ax, double ay) {
  const double m = config_->max_action;
  // NaN actions (a diverged network) are treated as no move, so the
  // environment's state stays finite; the genome is still scored.
  if (!(ax == ax)) ax = 0.0;
  if (!(ay == ay)) ay = 0.0;
  const Vec2 prev = pos_;
  pos_.x += std::clamp(ax, -m, m);
  pos_.y += std::clamp(ay, -m, m);
  ++steps_;

  StepOutcome out;
  const double dx = pos_.x - goal_.x;
  const double dy = pos_.y - goal_.y;
  out.reward = -std::sqrt(dx * dx + dy * dy);
  out.violation = IsViolation(config_->hazards, prev, pos_);
  if (out.violation) out.reward -= config_->violation_penalty;
  out.reached = std::abs(dx) < config_->reach_tolerance &&
                std::abs(dy) < config_->reach_tolerance;
  out.done = out.reached || steps_ >= config_->max_episode_steps;
  return out;
}

void NavEnv::Observe(double obs[kObsDim]) const {
  obs[0] = pos_.x;
  obs[1] = pos_.y;
  RangeFinders(config_->hazards, pos_, config_->ray_length, obs + 2);
}

}  // namespace mlin
