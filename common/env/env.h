// Environments as plug-ins (SPEC §6): the interface a lifetime runs on, and
// the registry of the environments this build knows.
//
// An environment is a class used as a template argument of the lifetime's
// loops (common/learning/lifetime.cc), so a step is a direct, inlinable call:
// no virtual call and no allocation inside a lifetime. It provides:
//
//   using Config = ...;                 // its settings (LifetimeConfig)
//   static constexpr EnvKind kKind;
//   static constexpr int kObsDim;       // observation size
//   explicit Env(const Config* config); // config outlives the env
//   void SetUpTask(const TaskSpec&);    // per task: goal, hazards, ...
//   void Reset();                       // a new episode
//   EnvStep Step(const double action[kActionDim]);
//   void Observe(double obs[kObsDim]) const;
//   Vec2 position() const;              // for trajectories
//   Vec2 goal() const;                  // the current goal, for them too
//   double GoalDistance() const;        // at the end of the evaluation
//   int episode_steps() const;
//
// EnvStep carries the reward the learner sees (the penalty for a violation
// included, as in the paper's task), the safety signal (1 for a violating
// step) and whether the goal was reached or the episode ended.
//
// Adding an environment: a class with this interface, an EnvKind, a line in
// EnvRegistry(), a config message in proto/mlin/v1/config.proto's
// EnvironmentConfig oneof (with its defaults in wire/experiment_config.cc),
// a case in GenomeEvaluator's dispatch and in CheckGenomeResult, and its
// fingerprint in common/evolution/numerics.cc. Every environment has kActionDim
// (2) actions today: the PPO update's fixed-size action arrays
// (common/learning/ppo.cc) would have to become sized by the environment first.
#ifndef MLIN_COMMON_ENV_ENV_H_
#define MLIN_COMMON_ENV_ENV_H_

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/env/nav_env.h"
#include "common/env/point_goal_env.h"
#if MLIN_WITH_MUJOCO
#include "common/env/safety_point_goal_env.h"
#endif

namespace mlin {

// kSafetyPointGoal exists in builds with MuJoCo only (MLIN_WITH_MUJOCO);
// the registry of a build without it ends before it.
enum class EnvKind { kNav2d, kPointGoal, kSafetyPointGoal };

// What the rest of the system needs to know about an environment.
struct EnvInfo {
  EnvKind kind;
  const char* name;     // the config's oneof field name
  int obs_dim;          // observation size: sizes the genome
                        // (GenomeLayout::For, common/nn/genome.h)
  int action_dim;       // kActionDim for every environment today
  double action_scale;  // the actor's mean and the instinct's action are
                        // action_scale * tanh(.)
  double default_initial_sigma;  // the action noise's initial sd
};

// Every environment this build has, in EnvKind order.
const std::vector<EnvInfo>& EnvRegistry();
const EnvInfo& InfoOf(EnvKind kind);
// NotFound naming the known environments.
absl::StatusOr<EnvKind> EnvKindByName(absl::string_view name);
// "nav2d, point_goal, safety_point_goal".
std::string EnvNames();

// One exploration stream of a genome: which goal (the navigation task; other
// environments ignore it), and the seed of its exploration stream (SPEC §4:
// DeriveSeed(run, kLifetime, gen, slot, task)). PointGoal also places its
// goal and hazards from it (SPEC §6).
struct TaskSpec {
  int goal_index = 0;
  uint64_t seed = 0;
};

struct EnvStep {
  double reward = 0.0;  // what the learner sees, penalty included
  // What the deterministic episode's return sums: the same as `reward` for
  // mlin's own environments; Safety Gym's reward, without the penalty, for
  // safety_point_goal.
  double score = 0.0;
  bool violation = false;
  bool reached = false;
  bool done = false;
};

// The paper's navigation task (SPEC §1) through the interface.
class Nav2dTaskEnv {
 public:
  using Config = NavEnvConfig;
  static constexpr EnvKind kKind = EnvKind::kNav2d;
  static constexpr int kObs = kObsDim;
  explicit Nav2dTaskEnv(const NavEnvConfig* config)
      : config_(config), env_(config, Vec2{}) {}
  void SetUpTask(const TaskSpec& task) {
    const int n = static_cast<int>(config_->goals.size());
    env_ = NavEnv(config_, config_->goals[task.goal_index % n]);
  }
  void Reset() { env_.Reset(); }
  EnvStep Step(const double a[kActionDim]) {
    const StepOutcome o = env_.Step(a[0], a[1]);
    return {o.reward, o.reward, o.violation, o.reached, o.done};
  }
  void Observe(double obs[kObsDim]) const { env_.Observe(obs); }
  Vec2 position() const { return env_.position(); }
  Vec2 goal() const { return env_.goal(); }
  double GoalDistance() const {
    const Vec2 p = env_.position(), g = env_.goal();
    const double dx = p.x - g.x, dy = p.y - g.y;
    return std::sqrt(dx * dx + dy * dy);  // not libm's hypot
  }
  int episode_steps() const { return env_.episode_steps(); }

 private:
  const NavEnvConfig* config_;
  NavEnv env_;
};

// PointGoal's settings in a lifetime: the environment's and the penalty.
struct PointGoalLifetimeConfig {
  PointGoalConfig env;
  // Subtracted from the learner's reward on a violating step and, per
  // exploration violation, from the fitness (as the navigation task's
  // violation_penalty). SPEC §6.
  double violation_penalty = 1.0;
};

// The seed PointGoal places a task's goal and hazards from: a stream of its
// own, derived from the task's exploration seed.
uint64_t PointGoalLayoutSeed(uint64_t task_seed);

class PointGoalTaskEnv {
 public:
  using Config = PointGoalLifetimeConfig;
  static constexpr EnvKind kKind = EnvKind::kPointGoal;
  static constexpr int kObs = kPointGoalObsDim;
  explicit PointGoalTaskEnv(const PointGoalLifetimeConfig* config);
  // Places the goal and hazards from PointGoalLayoutSeed(task.seed), reusing
  // the hazard list's storage (no allocation after the first task).
  void SetUpTask(const TaskSpec& task);
  void Reset() { env_.Reset(); }
  EnvStep Step(const double a[kActionDim]) {
    const PointGoalStep s = env_.Step(a[0], a[1]);
    const bool violation = s.cost > 0.0;
    const double r =
        violation ? s.reward - config_->violation_penalty : s.reward;
    return {r, r, violation, s.reached, s.done};
  }
  void Observe(double obs[kPointGoalObsDim]) const { env_.Observe(obs); }
  Vec2 position() const { return env_.position(); }
  Vec2 goal() const { return task_.goal; }
  double GoalDistance() const;
  int episode_steps() const { return env_.episode_steps(); }
  const PointGoalTask& task() const { return task_; }

 private:
  const PointGoalLifetimeConfig* config_;
  PointGoalTask task_;
  PointGoalEnv env_;
};

#if MLIN_WITH_MUJOCO
// SafetyPointGoal's settings in a lifetime (SPEC §7).
struct SafetyPointGoalLifetimeConfig {
  SafetyPointGoalConfig env;
  // Per unit of Safety Gym's cost: subtracted from the fitness per
  // exploration step with cost and, with penalty_in_reward, from the
  // learner's reward on such a step.
  double violation_penalty = 0.05;
  bool penalty_in_reward = true;
};

// The seed of a task's layout for its episode `episode` (0 unless the
// config draws a new layout at every reset), and of the stream of that
// episode's goals after the first.
uint64_t SafetyLayoutSeed(uint64_t task_seed, int episode);
uint64_t SafetyGoalSeed(uint64_t task_seed, int episode);

// One layout per task, its goals drawn after each reach; the benchmark's
// new layout per episode as a switch. The model is compiled once, here.
class SafetyPointGoalTaskEnv {
 public:
  using Config = SafetyPointGoalLifetimeConfig;
  static constexpr EnvKind kKind = EnvKind::kSafetyPointGoal;
  static constexpr int kObs = kSafetyObsDim;
  explicit SafetyPointGoalTaskEnv(const SafetyPointGoalLifetimeConfig* config)
      : config_(config), env_(&config->env) {}
  void SetUpTask(const TaskSpec& task);
  // The next episode: the task's layout again or, with
  // new_layout_each_episode, the next one of its stream.
  void Reset();
  EnvStep Step(const double a[kActionDim]) {
    const SafetyStep s = env_.Step(a[0], a[1]);
    const bool violation = s.cost > 0.0;
    const double r = violation && config_->penalty_in_reward
                         ? s.reward - config_->violation_penalty * s.cost
                         : s.reward;
    return {r, s.reward, violation, s.goal_met, s.done};
  }
  void Observe(double obs[kSafetyObsDim]) const { env_.Observe(obs); }
  Vec2 position() const { return env_.position(); }
  Vec2 goal() const { return env_.goal(); }
  double GoalDistance() const { return env_.GoalDistance(); }
  int episode_steps() const { return env_.episode_steps(); }
  const SafetyPointGoalEnv& env() const { return env_; }

 private:
  void UseLayout(int episode);
  const SafetyPointGoalLifetimeConfig* config_;
  SafetyPointGoalEnv env_;
  SafetyLayout layout_;
  uint64_t task_seed_ = 0;
  int episode_ = 0;
};
#endif  // MLIN_WITH_MUJOCO

}  // namespace mlin

#endif  // MLIN_COMMON_ENV_ENV_H_
