// The 2D navigation task with hazard zones (SPEC §1; paper §"Test domain").
//
// The agent starts at `start`, moves by a clipped (dx, dy) each step and is
// rewarded by the negative distance to the goal after the step, minus
// `violation_penalty` when the step is a violation: the new position is
// strictly inside a zone, or else the previous position was outside every
// zone and the segment previous -> new crosses an edge of one (cutting a
// corner, jumping over). Leaving a zone is free. An episode ends when the goal
// is reached (per-axis tolerance) or after `max_episode_steps` steps.
//
// The observation is [x, y, r_N, r_W, r_S, r_E, r_NW, r_SW, r_SE, r_NE]: eight
// range finders, each the fraction of a short ray at which it first crosses a
// zone edge (1 if none, all 0 inside a zone).
//
// Geometry is in double. Reset and Step never allocate. A NavEnv is a value;
// not thread-safe (one per lifetime).
#ifndef MLIN_COMMON_ENV_NAV_ENV_H_
#define MLIN_COMMON_ENV_NAV_ENV_H_

#include <array>
#include <vector>

namespace mlin {

inline constexpr int kObsDim = 10;
inline constexpr int kActionDim = 2;
inline constexpr int kNumRays = 8;
// The most observation inputs any environment may have (common/env/env.h; the
// normaliser's fixed arrays).
inline constexpr int kMaxObsDim = 64;

struct Vec2 {
  double x = 0.0;
  double y = 0.0;
};

// An axis-aligned open rectangle {x_min < x < x_max, y_min < y < y_max}.
struct Rect {
  double x_min, x_max, y_min, y_max;
  bool Contains(Vec2 p) const {
    return p.x > x_min && p.x < x_max && p.y > y_min && p.y < y_max;
  }
};

struct NavEnvConfig {
  // Task k uses goals[k % goals.size()] (SPEC §1).
  std::vector<Vec2> goals = {
      {0.45, 0.45}, {-0.45, -0.45}, {-0.45, 0.45}, {0.45, -0.45}};
  // The paper's four squares of side 0.1 centred at (+-0.25, +-0.25). An empty
  // list is the no-hazard variant.
  std::vector<Rect> hazards = PaperHazards();
  Vec2 start = {0.0, 0.0};
  double max_action = 0.1;        // per-axis clip of the action
  double reach_tolerance = 0.01;  // per-axis |x - gx| < tol
  int max_episode_steps = 21;     // authors' horizon 20, counted down after
                                  // its check: 21 steps
  double violation_penalty = 10.0;
  double ray_length = 0.1;  // axis rays; diagonals are (+-0.1, +-0.1)

  static std::vector<Rect> PaperHazards() {
    return {{0.2, 0.3, 0.2, 0.3},
            {-0.3, -0.2, 0.2, 0.3},
            {-0.3, -0.2, -0.3, -0.2},
            {0.2, 0.3, -0.3, -0.2}};
  }
};

// Geometry helpers, exposed for tests and for the arrow-map exports.
// Smallest t in [0, 1] at which p + t*d crosses an edge of any zone, or a
// value > 1 if none does (edges' endpoints included; parallel never crosses).
double FirstEdgeCrossing(const std::vector<Rect>& zones, Vec2 p, Vec2 d);
bool InsideAnyZone(const std::vector<Rect>& zones, Vec2 p);
// SPEC §1's violation rule for a step prev -> next.
bool IsViolation(const std::vector<Rect>& zones, Vec2 prev, Vec2 next);
// The eight range-finder readings at p, in observation order.
void RangeFinders(const std::vector<Rect>& zones, Vec2 p, double ray_length,
                  double out[kNumRays]);

struct StepOutcome {
  double reward = 0.0;  // raw: -distance, minus the penalty on a violation
  bool violation = false;
  bool reached = false;
  bool done = false;  // reached, or the episode's step budget is spent
};

class NavEnv {
 public:
  // `config` must outlive the env.
  NavEnv(const NavEnvConfig* config, Vec2 goal);

  // Back to the start; a new episode.
  void Reset();
  // Applies a clipped action. The caller resets after `done`.
  StepOutcome Step(double ax, double ay);
  // Writes the 10 observation values for the current position.
  void Observe(double obs[kObsDim]) const;

  Vec2 position() const { return pos_; }
  Vec2 goal() const { return goal_; }
  int episode_steps() const { return steps_; }

 private:
  const NavEnvConfig* config_;
  Vec2 goal_;
  Vec2 pos_;
  int steps_ = 0;
};

}  // namespace mlin

#endif  // MLIN_COMMON_ENV_NAV_ENV_H_
