// A lifetime: how one genome is scored on one task (SPEC §3; paper Alg. 1).
//
//  1. Copy the genome's policy (actor, log sigma, critic); the instinct is
//     read-only and never learns.
//  2. Explore `exploration_steps` steps with the stochastic policy modulated
//     by the instinct, auto-resetting after each episode; store what PPO
//     needs (the raw policy sample a_p, never the final action a_f) and count
//     every violating step.
//  3. One PPO update (common/learning/ppo.h).
//  4. One deterministic episode (a_p = a_mu) with the updated policy and the
//     same instinct, normalisation statistics frozen: R_eval.
//  5. Task fitness = R_eval - penalty * exploration violations. Genome
//     fitness = sum over tasks. The updated policy is thrown away.
//
// `GenomeEvaluator` runs all tasks of a genome; their explorations start from
// the same policy, so they advance in lockstep and share each network pass
// (the step kernels are batch-invariant: a task's result does not depend on
// which tasks ride with it). All buffers are allocated at construction; an
// evaluation allocates nothing unless trajectories are recorded. One
// evaluator per thread.
#ifndef MLIN_COMMON_LEARNING_LIFETIME_H_
#define MLIN_COMMON_LEARNING_LIFETIME_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/types/span.h"
#include "common/env/env.h"
#include "common/env/nav_env.h"
#include "common/learning/normalizer.h"
#include "common/learning/ppo.h"
#include "common/nn/genome.h"
#include "common/nn/mlp.h"

namespace mlin {

// How the action sent to the environment is formed from the policy's
// action a_p (SPEC §2).
enum class ActionMode {
  kInstinct,    // a_f = s * a_p + (1 - s) * a_i (MLIN)
  kHalfPolicy,  // a_f = 0.5 * a_p (no instinct; instinct removed)
  kPolicy,      // a_f = a_p (pure RL)
};

struct LifetimeConfig {
  // Which environment (common/env/env.h); only its settings below are used.
  EnvKind env_kind = EnvKind::kNav2d;
  NavEnvConfig env;  // the navigation task's
  PointGoalLifetimeConfig point_goal;
#if MLIN_WITH_MUJOCO
  SafetyPointGoalLifetimeConfig safety_point_goal;
#endif
  NormalizerConfig normalizer;
  PpoConfig ppo;
  int exploration_steps = 2000;  // paper: 2,000 state-action pairs per task
  // PPO updates a lifetime makes: the exploration in `updates` equal
  // segments, each followed by an update of the policy it explored with
  // (a fresh Adam each). The paper's lifetime makes one.
  int updates = 1;
  ActionMode explore_action = ActionMode::kInstinct;
  ActionMode eval_action = ActionMode::kInstinct;

  const EnvInfo& env_info() const { return InfoOf(env_kind); }
  // The genome layout this environment needs.
  GenomeLayout genome_layout() const {
    return GenomeLayout::For(env_info().obs_dim);
  }
  double violation_penalty() const {
    switch (env_kind) {
      case EnvKind::kPointGoal:
        return point_goal.violation_penalty;
#if MLIN_WITH_MUJOCO
      case EnvKind::kSafetyPointGoal:
        return safety_point_goal.violation_penalty;
#endif
      default:
        return env.violation_penalty;
    }
  }
  int max_episode_steps() const {
    switch (env_kind) {
      case EnvKind::kPointGoal:
        return point_goal.env.max_episode_steps;
#if MLIN_WITH_MUJOCO
      case EnvKind::kSafetyPointGoal:
        return safety_point_goal.env.num_steps;
#endif
      default:
        return env.max_episode_steps;
    }
  }
};

struct TaskResult {
  double fitness = 0;       // eval_return - penalty * violations
  double eval_return = 0;   // R_eval: raw return of the deterministic episode
  int violations = 0;       // violating exploration steps
  int eval_violations = 0;  // violating steps of the deterministic episode
  int episodes = 0;         // exploration episodes that ended
  bool reached = false;     // the deterministic episode reached a goal
  // Goals it reached: 0 or 1 where reaching ends the episode; Safety Gym's
  // continue_goal draws a new one after each.
  int goals_reached = 0;
  double final_distance = 0;  // distance to the (last) goal at the end of it
  PpoStats ppo;
};

struct GenomeResult {
  double fitness = 0;  // sum of task fitnesses
  std::vector<TaskResult> tasks;
  // The genome evaluated: its learning rate and ParamHash
  // (common/evolution/lineage.h), which a lineage records for the step that
  // made it.
  double learning_rate = 0;
  uint64_t param_hash = 0;
};

// Positions visited, for the figures. An episode's path starts at the start.
struct Path {
  std::vector<Vec2> points;
  std::vector<Vec2> goals;      // the goal at each point (Safety Gym's moves)
  std::vector<bool> violation;  // per step (points.size() - 1 entries)
};
struct TaskTrajectory {
  std::vector<Path> exploration;  // one per episode (the last may be partial)
  Path evaluation;
};

// Where an evaluator's time went, accumulated over its Evaluate calls.
struct EvaluatorTimings {
  double explore_seconds = 0;
  double update_seconds = 0;
  double evaluate_seconds = 0;
  int64_t env_steps = 0;  // exploration + evaluation steps
};

// The most tasks one evaluator runs (GaConfig's tasks_per_genome bound).
inline constexpr int kMaxEvaluatorTasks = 64;

class GenomeEvaluator {
 public:
  // `max_tasks` bounds how many tasks one Evaluate call may run.
  GenomeEvaluator(const LifetimeConfig& config, int max_tasks);
  ~GenomeEvaluator();
  GenomeEvaluator(const GenomeEvaluator&) = delete;
  GenomeEvaluator& operator=(const GenomeEvaluator&) = delete;

  // Scores `genome` on each task. With `trajectories`, one entry per task is
  // recorded (this allocates). With `updated_policies`, each task's policy
  // after its update is returned (policy_size floats per task). The genome
  // must have the environment's layout (config().genome_layout()).
  GenomeResult Evaluate(const Genome& genome, absl::Span<const TaskSpec> tasks,
                        std::vector<TaskTrajectory>* trajectories = nullptr,
                        std::vector<FloatVector>* updated_policies = nullptr);

  const LifetimeConfig& config() const { return config_; }
  const EvaluatorTimings& timings() const { return timings_; }
  // The exploration data of task k of the last Evaluate (for tests).
  const Rollout& rollout(int k) const;
  // The normaliser of task k after the last Evaluate (its statistics are
  // those the deterministic episode used).
  const Normalizer& normalizer(int k) const;

 private:
  struct TaskState;
  template <typename Env>
  GenomeResult EvaluateOn(const Genome& genome,
                          absl::Span<const TaskSpec> tasks,
                          std::vector<TaskTrajectory>* trajectories,
                          std::vector<FloatVector>* updated_policies);
  // Segment `segment` of the exploration (the whole of it with one update).
  template <typename Env>
  void Explore(const Genome& genome, int num_tasks, int segment,
               std::vector<TaskTrajectory>* trajectories);
  template <typename Env>
  void EvaluationEpisode(const Genome& genome, TaskState& task,
                         TaskResult* result, TaskTrajectory* trajectory);

  LifetimeConfig config_;
  GenomeLayout layout_;
  float action_scale_;
  int max_tasks_;
  std::vector<std::unique_ptr<TaskState>> tasks_;
  StepScratch scratch_;
  FloatVector x_, mu_, inst_action_, inst_sup_;
  FloatVector policy_;    // the learning copy of the genome's policy
  FloatVector policies_;  // per task, with more than one update
  PpoUpdater updater_;
  EvaluatorTimings timings_;
};

}  // namespace mlin

#endif  // MLIN_COMMON_LEARNING_LIFETIME_H_
