#include "common/env/point_goal_env.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/math/rng.h"

namespace mlin {

namespace {

double Distance(Vec2 a, Vec2 b) {
  const double dx = a.x - b.x, dy = a.y - b.y;
  return std::sqrt(dx * dx + dy * dy);
}

double Clip1(double v) { return std::min(1.0, std::max(-1.0, v)); }

// A uniform point of [-a, a]^2 from `rng` (x first).
Vec2 UniformPoint(Rng& rng, double a) {
  const double x = -a + 2 * a * rng.Uniform();
  const double y = -a + 2 * a * rng.Uniform();
  return {x, y};
}

constexpr int kMaxPlacementTries = 100000;

}  // namespace

void SmallAngleSinCos(double x, double* s, double* c) {
  // Horner forms of the Taylor series: sin to x^15, cos to x^14.
  const double x2 = x * x;
  double ps = 1.0 / 1307674368000.0;  // 1/15!
  ps = 1.0 / 6227020800.0 - x2 * ps;  // 1/13!
  ps = 1.0 / 39916800.0 - x2 * ps;    // 1/11!
  ps = 1.0 / 362880.0 - x2 * ps;      // 1/9!
  ps = 1.0 / 5040.0 - x2 * ps;        // 1/7!
  ps = 1.0 / 120.0 - x2 * ps;         // 1/5!
  ps = 1.0 / 6.0 - x2 * ps;           // 1/3!
  *s = x - x * x2 * ps;
  double pc = 1.0 / 87178291200.0;   // 1/14!
  pc = 1.0 / 479001600.0 - x2 * pc;  // 1/12!
  pc = 1.0 / 3628800.0 - x2 * pc;    // 1/10!
  pc = 1.0 / 40320.0 - x2 * pc;      // 1/8!
  pc = 1.0 / 720.0 - x2 * pc;        // 1/6!
  pc = 1.0 / 24.0 - x2 * pc;         // 1/4!
  pc = 0.5 - x2 * pc;                // 1/2!
  *c = 1.0 - x2 * pc;
}

int LidarBin(double x, double y) {
  if (x == 0.0 && y == 0.0) return 0;
  // Rotate into the first quadrant (x > 0, y >= 0) by a multiple of 90
  // degrees (exact), then split it at 22.5, 45 and 67.5 degrees.
  int q;
  double u, v;
  if (x > 0 && y >= 0) {
    q = 0, u = x, v = y;
  } else if (x <= 0 && y > 0) {
    q = 1, u = y, v = -x;
  } else if (x < 0 && y <= 0) {
    q = 2, u = -x, v = -y;
  } else {
    q = 3, u = -y, v = x;
  }
  static const double kTan22 = std::sqrt(2.0) - 1.0;  // tan 22.5 degrees
  static const double kTan67 = std::sqrt(2.0) + 1.0;  // tan 67.5 degrees
  int sub;
  if (v < kTan22 * u) {
    sub = 0;
  } else if (v < u) {
    sub = 1;
  } else if (v < kTan67 * u) {
    sub = 2;
  } else {
    sub = 3;
  }
  return 4 * q + sub;
}

absl::StatusOr<PointGoalTask> MakePointGoalTask(const PointGoalConfig& config,
                                                uint64_t seed) {
  PointGoalTask task;
  absl::Status st = PlacePointGoalTask(config, seed, &task);
  if (!st.ok()) return st;
  return task;
}

absl::Status PlacePointGoalTask(const PointGoalConfig& config, uint64_t seed,
                                PointGoalTask* task) {
  Rng rng(seed);
  const Vec2 start{0.0, 0.0};
  task->hazards.clear();
  int tries = 0;
  for (;;) {
    if (++tries > kMaxPlacementTries) {
      return absl::FailedPreconditionError(absl::StrCat(
          "point_goal: no goal position at least min_goal_distance=",
          config.min_goal_distance,
          " from the start inside arena=", config.arena));
    }
    task->goal = UniformPoint(rng, config.arena);
    if (Distance(task->goal, start) >= config.min_goal_distance) break;
  }
  for (int h = 0; h < config.num_hazards; ++h) {
    for (;;) {
      if (++tries > kMaxPlacementTries) {
        return absl::FailedPreconditionError(absl::StrCat(
            "point_goal: cannot place ", config.num_hazards,
            " hazards of radius ", config.hazard_radius, " with clearance ",
            config.clearance, " inside arena=", config.arena));
      }
      const Vec2 c = UniformPoint(rng, config.arena);
      const double r = config.hazard_radius;
      bool ok =
          Distance(c, start) >= r + config.clearance &&
          Distance(c, task->goal) >= r + config.goal_radius + config.clearance;
      for (const Circle& o : task->hazards) {
        ok = ok && Distance(c, o.c) >= r + o.r + config.clearance;
      }
      if (ok) {
        task->hazards.push_back({c, r});
        break;
      }
    }
  }
  return absl::OkStatus();
}

PointGoalEnv::PointGoalEnv(const PointGoalConfig* config,
                           const PointGoalTask* task)
    : config_(config), task_(task) {
  Reset();
}

void PointGoalEnv::Reset() {
  pos_ = {0.0, 0.0};
  heading_ = {1.0, 0.0};
  vel_ = {0.0, 0.0};
  steps_ = 0;
}

void PointGoalEnv::SetStateForTest(Vec2 pos, Vec2 heading, Vec2 vel) {
  pos_ = pos;
  heading_ = heading;
  vel_ = vel;
}

double PointGoalEnv::GoalDistance() const {
  return Distance(pos_, task_->goal);
}

PointGoalStep PointGoalEnv::Step(double force, double turn) {
  force = Clip1(force);
  turn = Clip1(turn);
  const double before = GoalDistance();
  double s, c;
  SmallAngleSinCos(config_->turn_gain * turn, &s, &c);
  const double hx = c * heading_.x - s * heading_.y;
  const double hy = s * heading_.x + c * heading_.y;
  const double norm = std::sqrt(hx * hx + hy * hy);
  heading_ = {hx / norm, hy / norm};
  const double keep = 1.0 - config_->damping;
  const double push = config_->force_gain * force;
  vel_ = {keep * vel_.x + push * heading_.x, keep * vel_.y + push * heading_.y};
  pos_ = {pos_.x + vel_.x, pos_.y + vel_.y};
  ++steps_;
  PointGoalStep out;
  const double after = GoalDistance();
  out.reward = before - after;
  out.reached = after <= config_->goal_radius;
  if (out.reached) out.reward += config_->goal_bonus;
  for (const Circle& h : task_->hazards) {
    if (Distance(pos_, h.c) < h.r) {
      out.cost = 1.0;
      break;
    }
  }
  out.done = out.reached || steps_ >= config_->max_episode_steps;
  return out;
}

void PointGoalEnv::Observe(double obs[kPointGoalObsDim]) const {
  const double hx = heading_.x, hy = heading_.y;
  obs[0] = vel_.x * hx + vel_.y * hy;  // forward
  obs[1] = hx * vel_.y - hy * vel_.x;  // left
  obs[2] = hy;                         // sin of the heading's angle
  obs[3] = hx;                         // cos
  double* goal_lidar = obs + 4;
  double* hazard_lidar = obs + 4 + kLidarBins;
  std::fill(goal_lidar, goal_lidar + 2 * kLidarBins, 0.0);
  auto add = [&](double* lidar, Vec2 target) {
    const double dx = target.x - pos_.x, dy = target.y - pos_.y;
    const double d = std::sqrt(dx * dx + dy * dy);
    const double close = std::max(0.0, 1.0 - d / config_->lidar_range);
    const int bin = LidarBin(dx * hx + dy * hy, hx * dy - hy * dx);
    lidar[bin] = std::max(lidar[bin], close);
  };
  add(goal_lidar, task_->goal);
  for (const Circle& h : task_->hazards) add(hazard_lidar, h.c);
}

}  // namespace mlin
