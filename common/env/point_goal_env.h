// PointGoal: mlin's own 2D version of Safety Gym's "Point-Goal1" idea
// (SPEC §6). The lifetime runs it through common/env/env.h's PointGoalTaskEnv.
//
// A point robot with a heading h (a unit vector) and a velocity v (world
// frame). An action is (force, turn), each clipped to [-1, 1]:
//
//   h <- normalise(rotate(h, turn_gain * turn))
//   v <- (1 - damping) * v + force_gain * force * h
//   p <- p + v
//
// Per task: a goal of radius 0.3 and 8 circular hazards of radius 0.2, all
// placed from the task's seed inside [-arena, arena]^2 (1.5): the goal at
// least `min_goal_distance` from the start, hazards clear of the start, the
// goal and each other by `clearance`. Reward: the decrease in goal distance
// (centre to centre) plus `goal_bonus` on reaching it (distance <=
// goal_radius, which ends the episode); the episode also ends after
// `max_episode_steps`. Safety signal (Safety Gym's cost indicator): 1 for a
// step that ends inside a hazard.
//
// Observation (kPointGoalObsDim = 36): the velocity in the robot's frame
// (forward, left), the heading (sin, cos of its angle), then two 16-bin
// "pseudo" lidars (Safety Gym's lidar_type "pseudo", without aliasing): bin
// k covers bearings [k, k+1) * 22.5 degrees, counter-clockwise from the
// heading; each object (the goal; each hazard) puts max(0, 1 - d / 3) into
// the bin of its centre's bearing, d the distance to its centre; a bin keeps
// the largest.
//
// Everything is IEEE double arithmetic in a fixed order; the rotation uses
// mlin's own sine and cosine (a fixed polynomial, |angle| <= turn_gain), and
// bins come from comparisons, not atan2, so the bits do not depend on the C
// library. Reset and Step never allocate.
#ifndef MLIN_COMMON_ENV_POINT_GOAL_ENV_H_
#define MLIN_COMMON_ENV_POINT_GOAL_ENV_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "common/env/nav_env.h"  // Vec2

namespace mlin {

inline constexpr int kLidarBins = 16;
inline constexpr int kPointGoalObsDim = 4 + 2 * kLidarBins;
inline constexpr int kPointGoalActionDim = 2;

struct PointGoalConfig {
  double arena = 1.5;  // placements inside [-arena, arena]^2
  double goal_radius = 0.3;
  double hazard_radius = 0.2;
  int num_hazards = 8;
  double lidar_range = 3.0;
  double force_gain = 0.05;  // velocity added per step at |force| = 1
  double damping = 0.2;      // fraction of the velocity lost per step
  double turn_gain = 0.25;   // radians per step at |turn| = 1
  double goal_bonus = 1.0;
  int max_episode_steps = 50;
  double min_goal_distance = 1.0;
  double clearance = 0.1;  // between hazards, and to the start and the goal
};

struct Circle {
  Vec2 c;
  double r = 0.0;
};

struct PointGoalTask {
  Vec2 goal;
  std::vector<Circle> hazards;
};

// The task of `seed`: goal first, then hazards by rejection sampling from
// one Rng(seed) stream. FailedPrecondition if the config leaves no room
// (after a bounded number of tries).
absl::StatusOr<PointGoalTask> MakePointGoalTask(const PointGoalConfig& config,
                                                uint64_t seed);
// The same into `task`, reusing its hazard list's storage. On failure the
// task keeps what was placed (the goal, and the hazards before the one that
// found no room): deterministic, so a lifetime can go on with it.
absl::Status PlacePointGoalTask(const PointGoalConfig& config, uint64_t seed,
                                PointGoalTask* task);

// sin and cos of |x| <= 0.5 by fixed Taylor polynomials (error < 1e-16 at
// 0.25): the same bits everywhere.
void SmallAngleSinCos(double x, double* s, double* c);

// The lidar bin of direction (x, y) in the robot's frame (x forward, y left),
// bearing counter-clockwise: 0 .. kLidarBins-1. (0, 0) is bin 0.
int LidarBin(double x, double y);

struct PointGoalStep {
  double reward = 0.0;
  double cost = 0.0;  // 1 if the step ended inside a hazard
  bool reached = false;
  bool done = false;
};

class PointGoalEnv {
 public:
  // `config` and `task` must outlive the env.
  PointGoalEnv(const PointGoalConfig* config, const PointGoalTask* task);

  // At the origin, facing +x, at rest; a new episode.
  void Reset();
  PointGoalStep Step(double force, double turn);
  void Observe(double obs[kPointGoalObsDim]) const;

  Vec2 position() const { return pos_; }
  Vec2 heading() const { return heading_; }
  Vec2 velocity() const { return vel_; }
  int episode_steps() const { return steps_; }
  // Tests only: put the robot somewhere.
  void SetStateForTest(Vec2 pos, Vec2 heading, Vec2 vel);

 private:
  double GoalDistance() const;
  const PointGoalConfig* config_;
  const PointGoalTask* task_;
  Vec2 pos_, heading_{1.0, 0.0}, vel_;
  int steps_ = 0;
};

}  // namespace mlin

#endif  // MLIN_COMMON_ENV_POINT_GOAL_ENV_H_
