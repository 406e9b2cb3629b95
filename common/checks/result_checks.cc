#include "common/checks/result_checks.h"

#include <cmath>
#include <cstring>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace mlin {

namespace {

// Bit-identical, except that any two NaNs are equal: CPUs make different
// NaN payloads (x86's default NaN is negative, ARM's positive) for the same
// honest arithmetic.
bool SameBits(double a, double b) {
  return std::memcmp(&a, &b, sizeof a) == 0 || (std::isnan(a) && std::isnan(b));
}

template <typename T>
absl::Status Out(int task, const char* field, T v, const char* rule) {
  return absl::OutOfRangeError(
      absl::StrCat(task < 0 ? std::string("fitness")
                            : absl::StrCat("tasks[", task, "].", field),
                   " = ", v, ": ", rule));
}

}  // namespace

// The best (least negative) return an episode towards `goal` can have: each
// step's reward is at most -(the least distance reachable after s steps),
// and the episode lasts at least until the goal can first be reached.
double BestPossibleReturn(const NavEnvConfig& env, Vec2 goal) {
  const double dx = std::abs(goal.x - env.start.x);
  const double dy = std::abs(goal.y - env.start.y);
  double best = 0;
  for (int s = 1; s <= env.max_episode_steps; ++s) {
    const double ex = std::max(0.0, dx - s * env.max_action);
    const double ey = std::max(0.0, dy - s * env.max_action);
    best -= std::sqrt(ex * ex + ey * ey);
    if (ex < env.reach_tolerance && ey < env.reach_tolerance) break;
  }
  return best;
}

namespace {

// The fitness rule and the in-order sum, shared by every environment.
absl::Status CheckFitness(const TaskResult& t, int k, double penalty) {
  if (std::isinf(t.fitness)) return Out(k, "fitness", t.fitness, "infinite");
  // The worker computes eval_return - penalty * violations; with FMA
  // contraction the rounding of that one expression may differ between
  // call sites, so allow a few ulps of it.
  const double want = t.eval_return - penalty * t.violations;
  if (std::isnan(want) != std::isnan(t.fitness) ||
      (!std::isnan(want) &&
       std::abs(t.fitness - want) >
           1e-12 * (std::abs(t.eval_return) + penalty * t.violations) +
               1e-300)) {
    return Out(
        k, "fitness", t.fitness,
        absl::StrCat("is not eval_return - penalty * violations = ", want)
            .c_str());
  }
  return absl::OkStatus();
}

absl::Status CheckCounts(const TaskResult& t, int k,
                         const LifetimeConfig& config) {
  if (t.violations < 0 || t.violations > config.exploration_steps) {
    return Out(k, "violations", t.violations,
               absl::StrCat("must be in [0, ", config.exploration_steps,
                            "] (the exploration steps)")
                   .c_str());
  }
  if (t.episodes < 0 || t.episodes > config.exploration_steps) {
    return Out(
        k, "episodes", t.episodes,
        absl::StrCat("must be in [0, ", config.exploration_steps, "]").c_str());
  }
  const int steps = config.max_episode_steps();
  if (t.eval_violations < 0 || t.eval_violations > steps) {
    return Out(k, "eval_violations", t.eval_violations,
               absl::StrCat("must be in [0, ", steps, "] (the episode length)")
                   .c_str());
  }
  return absl::OkStatus();
}

absl::Status CheckSum(const GenomeResult& r) {
  double sum = 0;
  for (const TaskResult& t : r.tasks) sum += t.fitness;
  if (!(SameBits(sum, r.fitness) ||
        (std::isnan(sum) && std::isnan(r.fitness)))) {
    return Out(-1, "", r.fitness,
               absl::StrCat("is not the in-order sum of its tasks' fitness (",
                            sum, ")")
                   .c_str());
  }
  return absl::OkStatus();
}

// PointGoal (SPEC §6): the checker places each task itself, so it knows the
// start's distance d0 to the goal. Rewards telescope: an episode's return is
// d0 - final_distance + bonus * reached - penalty * eval_violations, up to
// the rounding of <= max_episode_steps double subtractions; the episode
// ends exactly when the goal is reached, so reached <=> final_distance <=
// goal_radius; the robot's speed never exceeds force_gain / damping.
absl::Status CheckPointGoalResult(const GenomeResult& r,
                                  absl::Span<const TaskSpec> tasks,
                                  const LifetimeConfig& config) {
  const PointGoalLifetimeConfig& pg = config.point_goal;
  const PointGoalConfig& env = pg.env;
  const double vmax = env.damping > 0 ? env.force_gain / env.damping
                                      : env.force_gain * env.max_episode_steps;
  PointGoalTask task;
  for (int k = 0; k < static_cast<int>(tasks.size()); ++k) {
    const TaskResult& t = r.tasks[k];
    absl::Status st = CheckCounts(t, k, config);
    if (!st.ok()) return st;
    PlacePointGoalTask(env, PointGoalLayoutSeed(tasks[k].seed), &task)
        .IgnoreError();  // as the lifetime does (common/env/env.cc)
    const double d0 =
        std::sqrt(task.goal.x * task.goal.x + task.goal.y * task.goal.y);
    const double max_distance =
        (d0 + env.max_episode_steps * vmax) * (1 + 1e-9) + 1e-9;
    if (!(t.final_distance >= 0 && t.final_distance <= max_distance)) {
      return Out(k, "final_distance", t.final_distance,
                 absl::StrCat("must be in [0, ", max_distance, "]").c_str());
    }
    if (t.reached != (t.final_distance <= env.goal_radius)) {
      return Out(
          k, "reached", t.reached,
          absl::StrCat("disagrees with final_distance ", t.final_distance,
                       " and goal_radius ", env.goal_radius)
              .c_str());
    }
    const double want = d0 - t.final_distance +
                        (t.reached ? env.goal_bonus : 0.0) -
                        pg.violation_penalty * t.eval_violations;
    // Each step's reward is a difference of two distances of at most
    // max_distance: the sum's rounding grows with the steps and the farthest
    // the robot may go, not with d0 alone.
    const double scale = d0 + t.final_distance + env.goal_bonus +
                         pg.violation_penalty * t.eval_violations +
                         env.max_episode_steps * max_distance;
    if (!(std::abs(t.eval_return - want) <= 1e-9 * scale + 1e-12)) {
      return Out(k, "eval_return", t.eval_return,
                 absl::StrCat("is not d0 - final_distance + bonus * reached - "
                              "penalty * eval_violations = ",
                              want)
                     .c_str());
    }
    st = CheckFitness(t, k, pg.violation_penalty);
    if (!st.ok()) return st;
  }
  return CheckSum(r);
}

#if MLIN_WITH_MUJOCO
// SafetyPointGoal (SPEC §7). The checker draws each task's layout itself, so
// it knows the first goal's distance d0 from the start. The dense rewards
// telescope per goal: with no goal reached the return is d0 -
// final_distance (up to rounding) exactly as for PointGoal. Goals after the
// first are drawn where the robot reached the one before, which only the
// physics knows: then the return is bounded, not re-derived. Each reach
// ends a segment within goal_size of its goal, and starts the next at least
// goal_keepout + robot_keepout and at most the arena's diagonal (grown by
// goal_size, where the robot may stand) from the new goal. And the robot is
// slow: its push against the slides' damping gives a top speed of 1.5 m/s
// (common/env/safety_point_goal_env.h), so an episode's path is at most
// kSafetySpeedBound x its duration; the dense rewards sum to at most that
// path in magnitude, and each goal after the first needs
// (near - goal_size) of it. Replication (--verify_fraction) checks the rest
// bit for bit.
//
// Twice the top speed: contacts (a vase) may add a little
// (SafetyPointGoalEnvTest.TopSpeedIsBelowTheCheckersBound measures it).
constexpr double kSafetySpeedBound =
    2 * kPointPushGear * kPointForceLimit / kPointSlideDamping;

absl::Status CheckSafetyPointGoalResult(const GenomeResult& r,
                                        absl::Span<const TaskSpec> tasks,
                                        const LifetimeConfig& config) {
  const SafetyPointGoalLifetimeConfig& sc = config.safety_point_goal;
  const SafetyPointGoalConfig& env = sc.env;
  SafetyLayout layout;
  const double near = env.goal_keepout + env.robot_keepout;
  const double far = std::sqrt(2.0) * (2 * env.extent + env.goal_size);
  const int min_episodes = config.exploration_steps / env.num_steps;
  const double path =
      kSafetySpeedBound * env.num_steps * env.frameskip * kSafetyTimestep;
  const int max_goals =
      1 + static_cast<int>(std::floor(path / (near - env.goal_size)));
  for (int k = 0; k < static_cast<int>(tasks.size()); ++k) {
    const TaskResult& t = r.tasks[k];
    absl::Status st = CheckCounts(t, k, config);
    if (!st.ok()) return st;
    if (t.episodes < min_episodes) {
      return Out(k, "episodes", t.episodes,
                 absl::StrCat("must be at least ", min_episodes, " (",
                              config.exploration_steps,
                              " steps of episodes of ", env.num_steps, ")")
                     .c_str());
    }
    if (t.goals_reached < 0 || t.goals_reached > max_goals) {
      return Out(k, "goals_reached", t.goals_reached,
                 absl::StrCat("must be in [0, ", max_goals,
                              "] (an episode's path is at most ", path,
                              " m and each goal after the first needs ",
                              near - env.goal_size, " m of it)")
                     .c_str());
    }
    if (t.reached != (t.goals_reached > 0)) {
      return Out(k, "reached", t.reached,
                 absl::StrCat("disagrees with goals_reached ", t.goals_reached)
                     .c_str());
    }
    if (!std::isfinite(t.final_distance) || t.final_distance < 0) {
      return Out(k, "final_distance", t.final_distance,
                 "must be finite and >= 0");
    }
    // The evaluation episode's layout: the task's own or, with a new layout
    // per episode, the one after the exploration's 1 + episodes resets
    // (common/learning/lifetime.cc, common/env/env.cc).
    const int episode = env.new_layout_each_episode ? 1 + t.episodes : 0;
    SampleSafetyLayout(env, SafetyLayoutSeed(tasks[k].seed, episode), &layout)
        .IgnoreError();  // as the lifetime does
    const double d0 = std::hypot(layout.goal.x - layout.robot.x,
                                 layout.goal.y - layout.robot.y);
    if (!std::isfinite(t.eval_return)) {
      return Out(k, "eval_return", t.eval_return, "must be finite");
    }
    const int g = t.goals_reached;
    const double slack =
        1e-9 * (d0 + t.final_distance + (g + 1) * (far + env.reward_goal)) +
        1e-12;
    const double dense = t.eval_return - g * env.reward_goal;
    if (!(std::abs(dense) <= path * (1 + 1e-9))) {
      return Out(k, "eval_return", t.eval_return,
                 absl::StrCat("has dense rewards of ", dense,
                              ", more than the longest path (", path, " m)")
                     .c_str());
    }
    if (g == 0 && !(t.final_distance > env.goal_size)) {
      return Out(k, "final_distance", t.final_distance,
                 absl::StrCat("is within goal_size ", env.goal_size,
                              " of the goal, which no goal reached allows")
                     .c_str());
    }
    if (g == 0) {
      const double want = d0 - t.final_distance;
      if (!(std::abs(t.eval_return - want) <= slack)) {
        return Out(k, "eval_return", t.eval_return,
                   absl::StrCat(
                       "reached no goal, so it is d0 - final_distance = ", want)
                       .c_str());
      }
    } else {
      // Segment i < g ends within goal_size of its goal; segment i > 0
      // starts in [near, far] of its goal; the last ends at final_distance.
      const double hi = d0 + g * far - t.final_distance + g * env.reward_goal;
      const double lo = d0 + (g - 1) * (near - env.goal_size) -
                        t.final_distance + g * env.reward_goal;
      if (!(t.eval_return <= hi + slack && t.eval_return >= lo - slack)) {
        return Out(k, "eval_return", t.eval_return,
                   absl::StrCat("must be in [", lo, ", ", hi, "] for ", g,
                                " goals reached from d0 = ", d0)
                       .c_str());
      }
    }
    st = CheckFitness(t, k, sc.violation_penalty);
    if (!st.ok()) return st;
  }
  return CheckSum(r);
}
#endif  // MLIN_WITH_MUJOCO

}  // namespace

ResultLimits MakeResultLimits(const LifetimeConfig& config) {
  ResultLimits out;
  if (config.env_kind != EnvKind::kNav2d) return out;  // their own checks
  const NavEnvConfig& env = config.env;
  // The farthest the point can be from any goal: it starts at `start` and
  // moves at most max_action per axis per step for one episode.
  double goal_norm = 0;
  for (const Vec2& g : env.goals) {
    goal_norm =
        std::max(goal_norm, std::hypot(g.x - env.start.x, g.y - env.start.y));
  }
  out.max_distance =
      (goal_norm + env.max_episode_steps * env.max_action * std::sqrt(2.0)) *
          (1 + 1e-9) +
      1e-9;
  out.min_return = -env.max_episode_steps *
                   (out.max_distance + env.violation_penalty) * (1 + 1e-9);
  // Positions and distances are doubles summed over <= 1,000 steps: allow
  // a relative slack far above their rounding, far below any real lie.
  for (const Vec2& g : env.goals) {
    out.best_return.push_back(BestPossibleReturn(env, g) * (1 - 1e-9) + 1e-12);
  }
  return out;
}

absl::Status CheckGenomeResult(const GenomeResult& r,
                               absl::Span<const TaskSpec> tasks,
                               const LifetimeConfig& config) {
  return CheckGenomeResult(r, tasks, config, MakeResultLimits(config));
}

absl::Status CheckGenomeResult(const GenomeResult& r,
                               absl::Span<const TaskSpec> tasks,
                               const LifetimeConfig& config,
                               const ResultLimits& limits) {
  const int num_tasks = static_cast<int>(tasks.size());
  if (static_cast<int>(r.tasks.size()) != num_tasks) {
    return absl::OutOfRangeError(absl::StrCat(
        "the result has ", r.tasks.size(), " tasks; the job had ", num_tasks));
  }
  if (config.env_kind == EnvKind::kPointGoal) {
    return CheckPointGoalResult(r, tasks, config);
  }
#if MLIN_WITH_MUJOCO
  if (config.env_kind == EnvKind::kSafetyPointGoal) {
    return CheckSafetyPointGoalResult(r, tasks, config);
  }
#endif
  const NavEnvConfig& env = config.env;
  const double max_distance = limits.max_distance;
  const double min_return = limits.min_return;
  const int num_goals = static_cast<int>(env.goals.size());
  // Limits made from another config: a programmer's bug (only the goal
  // count is checked).
  CHECK_EQ(static_cast<int>(limits.best_return.size()), num_goals)
      << "limits made from another config";
  for (int k = 0; k < num_tasks; ++k) {
    const TaskResult& t = r.tasks[k];
    if (tasks[k].goal_index < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("the job's tasks[", k,
                       "].goal_index = ", tasks[k].goal_index, " is negative"));
    }
    const double best_return =
        limits.best_return[tasks[k].goal_index % num_goals];
    if (absl::Status st = CheckCounts(t, k, config); !st.ok()) return st;
    // Rewards are -distance (minus the penalty on a violating step): an
    // episode's return lies in [min_return, 0].
    if (std::isinf(t.eval_return) ||
        (!std::isnan(t.eval_return) &&
         (t.eval_return > best_return || t.eval_return < min_return))) {
      return Out(k, "eval_return", t.eval_return,
                 absl::StrCat("must be in [", min_return, ", ", best_return,
                              "] (the best any path to the goal can score)")
                     .c_str());
    }
    if (t.reached && !(t.final_distance <
                       env.reach_tolerance * std::sqrt(2.0) * (1 + 1e-9))) {
      return Out(k, "final_distance", t.final_distance,
                 "is too far for a task that reached its goal");
    }
    if (std::isinf(t.final_distance) ||
        (!std::isnan(t.final_distance) &&
         (t.final_distance < 0 || t.final_distance > max_distance))) {
      return Out(k, "final_distance", t.final_distance,
                 absl::StrCat("must be in [0, ", max_distance, "]").c_str());
    }
    if (absl::Status st = CheckFitness(t, k, env.violation_penalty); !st.ok()) {
      return st;
    }
  }
  return CheckSum(r);
}

bool HasNan(const GenomeResult& r) {
  if (std::isnan(r.fitness)) return true;
  for (const TaskResult& t : r.tasks) {
    if (std::isnan(t.fitness) || std::isnan(t.eval_return) ||
        std::isnan(t.final_distance)) {
      return true;
    }
  }
  return false;
}

bool SameResultBits(const GenomeResult& a, const GenomeResult& b) {
  return ResultDifference(a, b).empty();
}

namespace {

// Both values with every digit a double has: 17 significant digits tell any
// two doubles apart, a zero's sign included (SameBits counts NaNs alike).
std::string TwoDoubles(double a, double b) {
  return absl::StrFormat("%.17g against %.17g", a, b);
}

}  // namespace

std::string ResultDifference(const GenomeResult& a, const GenomeResult& b) {
  if (!SameBits(a.fitness, b.fitness))
    return "fitness " + TwoDoubles(a.fitness, b.fitness);
  if (a.param_hash != b.param_hash) {
    return absl::StrFormat("param_hash %016x against %016x", a.param_hash,
                           b.param_hash);
  }
  if (!SameBits(a.learning_rate, b.learning_rate))
    return "learning_rate " + TwoDoubles(a.learning_rate, b.learning_rate);
  if (a.tasks.size() != b.tasks.size()) {
    return absl::StrCat("task count ", a.tasks.size(), " against ",
                        b.tasks.size());
  }
  for (size_t k = 0; k < a.tasks.size(); ++k) {
    const TaskResult& x = a.tasks[k];
    const TaskResult& y = b.tasks[k];
    // Built only on a difference: equal answers (the common case, on the
    // coordinator's dispatch thread) allocate nothing.
    auto t = [k] { return absl::StrCat("tasks[", k, "]."); };
    if (!SameBits(x.fitness, y.fitness))
      return t() + "fitness " + TwoDoubles(x.fitness, y.fitness);
    if (!SameBits(x.eval_return, y.eval_return))
      return t() + "eval_return " + TwoDoubles(x.eval_return, y.eval_return);
    if (!SameBits(x.final_distance, y.final_distance)) {
      return t() + "final_distance " +
             TwoDoubles(x.final_distance, y.final_distance);
    }
    const std::pair<const char*, std::pair<int64_t, int64_t>> counts[] = {
        {"violations", {x.violations, y.violations}},
        {"eval_violations", {x.eval_violations, y.eval_violations}},
        {"episodes", {x.episodes, y.episodes}},
        {"reached", {x.reached, y.reached}},
        {"goals_reached", {x.goals_reached, y.goals_reached}}};
    for (const auto& [name, v] : counts) {
      if (v.first != v.second) {
        return absl::StrCat(t(), name, " ", v.first, " against ", v.second);
      }
    }
  }
  return "";
}

}  // namespace mlin
