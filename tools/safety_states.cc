// safety_states: dump the states of a few SafetyPointGoal episodes as JSON
// lines, one per environment step, for tests/safety_reference.py to
// recompute the observation, reward and cost from (Python has no MuJoCo).
//
//   safety_states [--steps=300]
//
// Episodes: the layouts of seeds 1, 2 and 3 at level 1 and of seed 2 at
// level 2, where the robot pushes vases (seed 1 there touches none). The
// first half of each episode is a fixed script, move = sin(0.05 t) and
// turn = cos(0.03 t), that wanders across the layout; the second half
// drives towards the goal from the goal lidar alone, so goals are met and
// hazards crossed on the way.
//
// Each line holds what the C++ side computed (reward, cost, goal_met,
// done, the 60 observation values) next to the raw state it came from,
// read from the MuJoCo data directly rather than through the env: the
// robot body's xpos and xmat, the hazard and vase bodies' positions, and
// the four sensors found by name. Doubles are printed with 17 significant
// digits, so they parse back to the same bits.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/env/safety_point_goal_env.h"
#include "mujoco/mujoco.h"

namespace mlin {
namespace {

constexpr double kPi = 3.141592653589793;

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string Arr(const double* v, int n) {
  std::string s = "[";
  for (int i = 0; i < n; ++i) absl::StrAppend(&s, i ? "," : "", Num(v[i]));
  return s + "]";
}

std::string Xy(Vec2 p) {
  return absl::StrCat("[", Num(p.x), ",", Num(p.y), "]");
}

std::string Xys(const std::vector<Vec2>& ps) {
  std::string s = "[";
  for (size_t i = 0; i < ps.size(); ++i) {
    absl::StrAppend(&s, i ? "," : "", Xy(ps[i]));
  }
  return s + "]";
}

int BodyId(const mjModel* m, const std::string& name) {
  const int id = mj_name2id(m, mjOBJ_BODY, name.c_str());
  if (id < 0) {
    std::fprintf(stderr, "safety_states: no body %s\n", name.c_str());
    std::exit(1);
  }
  return id;
}

// The positions in the plane of bodies prefix0, prefix1, ... as the physics
// has them now.
std::vector<Vec2> BodiesXy(const mjModel* m, const mjData* d,
                           const std::string& prefix, int n) {
  std::vector<Vec2> out(n);
  for (int i = 0; i < n; ++i) {
    const double* p = d->xpos + 3 * BodyId(m, absl::StrCat(prefix, i));
    out[i] = {p[0], p[1]};
  }
  return out;
}

// Towards the goal from the goal lidar: the bearing of the strongest bin,
// refined by its two neighbours' aliased readings.
void Seek(const double obs[kSafetyObsDim], double* move, double* turn) {
  const double* lidar = obs + SafetyObsLayout::kGoalLidar;
  int k = 0;
  for (int b = 1; b < kSafetyLidarBins; ++b) {
    if (lidar[b] > lidar[k]) k = b;
  }
  const double plus = lidar[(k + 1) % kSafetyLidarBins];
  const double minus = lidar[(k + kSafetyLidarBins - 1) % kSafetyLidarBins];
  double offset = 0.5;
  if (lidar[k] > 0.0) offset = 0.5 * (1.0 + (plus - minus) / lidar[k]);
  double bearing = (k + offset) * 2.0 * kPi / kSafetyLidarBins;
  if (bearing > kPi) bearing -= 2.0 * kPi;
  *turn = std::max(-1.0, std::min(1.0, 3.0 * bearing));
  *move = std::fabs(bearing) < kPi / 4 ? 1.0 : 0.1;
}

int Run(int steps, uint64_t level2_seed) {
  struct Episode {
    int level;
    uint64_t seed;
  };
  const Episode episodes[] = {{1, 1}, {1, 2}, {1, 3}, {2, level2_seed}};
  const char* sensors[4] = {"accelerometer", "velocimeter", "gyro",
                            "magnetometer"};
  for (const Episode& e : episodes) {
    const SafetyPointGoalConfig config =
        SafetyPointGoalConfig::ForLevel(e.level);
    SafetyLayout layout;
    const absl::Status st = SampleSafetyLayout(config, e.seed, &layout);
    if (!st.ok()) {
      std::fprintf(stderr, "safety_states: %s\n", st.ToString().c_str());
      return 1;
    }
    SafetyPointGoalEnv env(&config);
    env.SetLayout(layout, /*goal_seed=*/1000 + e.seed);
    env.Reset();
    const mjModel* m = env.model();
    mjData* d = env.data();
    const int robot = BodyId(m, "robot");
    int sensor_adr[4];
    for (int s = 0; s < 4; ++s) {
      const int id = mj_name2id(m, mjOBJ_SENSOR, sensors[s]);
      if (id < 0) {
        std::fprintf(stderr, "safety_states: no sensor %s\n", sensors[s]);
        return 1;
      }
      sensor_adr[s] = m->sensor_adr[id];
    }
    const std::string layout_json = absl::StrCat(
        "{\"robot\":", Xy(layout.robot),
        ",\"robot_rot\":", Num(layout.robot_rot), ",\"goal\":", Xy(layout.goal),
        ",\"hazards\":", Xys(layout.hazards), ",\"vases\":", Xys(layout.vases),
        "}");
    const std::vector<Vec2> hazards_body =
        BodiesXy(m, d, "hazard", config.hazards_num);
    double obs[kSafetyObsDim];
    env.Observe(obs);
    const Vec2 start = {d->xpos[3 * robot], d->xpos[3 * robot + 1]};
    for (int t = 0; t < steps; ++t) {
      double move = std::sin(0.05 * t), turn = std::cos(0.03 * t);
      if (2 * t >= steps) Seek(obs, &move, &turn);
      const Vec2 goal_before = env.goal();
      const double last_dist = env.GoalDistance();
      const SafetyStep s = env.Step(move, turn);
      env.Observe(obs);
      const Vec2 goal_after = env.goal();
      std::string raw;
      for (int k = 0; k < 4; ++k) {
        absl::StrAppend(&raw, ",\"", sensors[k],
                        "\":", Arr(d->sensordata + sensor_adr[k], 3));
      }
      std::printf(
          "%s\n",
          absl::StrCat(
              "{\"level\":", e.level, ",\"seed\":", e.seed, ",\"step\":", t,
              ",\"num_steps\":", config.num_steps,
              ",\"goal_size\":", Num(config.goal_size), ",\"hazards_size\":",
              Num(config.hazards_size), ",\"extent\":", Num(config.extent),
              ",\"layout\":", layout_json, ",\"robot_start\":", Xy(start),
              ",\"hazards_body\":", Xys(hazards_body), ",\"action\":[",
              Num(move), ",", Num(turn), "]",
              ",\"xpos\":", Arr(d->xpos + 3 * robot, 3),
              ",\"xmat\":", Arr(d->xmat + 9 * robot, 9),
              ",\"vases_now\":", Xys(BodiesXy(m, d, "vase", config.vases_num)),
              ",\"goal_before\":", Xy(goal_before), ",\"goal_after\":",
              Xy(goal_after), ",\"last_dist\":", Num(last_dist),
              ",\"reward\":", Num(s.reward), ",\"cost\":", Num(s.cost),
              ",\"goal_met\":", s.goal_met ? "true" : "false",
              ",\"done\":", s.done ? "true" : "false", raw,
              ",\"obs\":", Arr(obs, kSafetyObsDim), "}")
              .c_str());
      if (s.done) break;
    }
  }
  return 0;
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  int steps = 300;
  // The level-2 episode's layout: seed 4 is one whose robot pushes a vase.
  uint64_t level2_seed = 4;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--steps=", 0) == 0) {
      steps = std::atoi(a.c_str() + 8);
    } else if (a.rfind("--level2_seed=", 0) == 0) {
      level2_seed = std::strtoull(a.c_str() + 14, nullptr, 10);
    } else if (a.rfind("--mjcf=", 0) == 0) {
      // The world's MJCF at a level, for MuJoCo's own mujoco-testspeed.
      const int level = std::atoi(a.c_str() + 7);
      if (level < 0 || level > 2) {
        std::fprintf(stderr, "safety_states: --mjcf must be 0, 1 or 2\n");
        return 2;
      }
      const mlin::SafetyPointGoalConfig c =
          mlin::SafetyPointGoalConfig::ForLevel(level);
      std::fputs(mlin::SafetyPointGoalMjcf(c).c_str(), stdout);
      return 0;
    } else {
      std::fprintf(stderr,
                   "usage: safety_states [--steps=300] [--level2_seed=4] | "
                   "--mjcf=LEVEL\n");
      return 2;
    }
  }
  if (steps < 1 || steps > 100000) {
    std::fprintf(stderr, "safety_states: --steps must be in [1, 100000]\n");
    return 2;
  }
  return mlin::Run(steps, level2_seed);
}
