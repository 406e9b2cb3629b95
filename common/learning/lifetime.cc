#include "common/learning/lifetime.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/math/fnv.h"
#include "common/math/fp_env.h"
#include "common/math/kernels.h"
#include "glog/logging.h"

namespace mlin {

struct GenomeEvaluator::TaskState {
  // `config` is the evaluator's own copy, which outlives this.
  explicit TaskState(const LifetimeConfig& config)
      : nav(&config.env),
        point_goal(&config.point_goal),
        normalizer(config.normalizer, config.env_info().obs_dim),
        rng(0) {
    rollout.Resize(config.exploration_steps / config.updates,
                   config.env_info().obs_dim);
#if MLIN_WITH_MUJOCO
    // The MuJoCo model is compiled only where it runs.
    if (config.env_kind == EnvKind::kSafetyPointGoal) {
      safety =
          std::make_unique<SafetyPointGoalTaskEnv>(&config.safety_point_goal);
    }
#endif
  }
  // The environment of the config's kind; only that one is used.
  template <typename Env>
  Env& env();
  Nav2dTaskEnv nav;
  PointGoalTaskEnv point_goal;
#if MLIN_WITH_MUJOCO
  std::unique_ptr<SafetyPointGoalTaskEnv> safety;
#endif
  Normalizer normalizer;
  Rng rng;
  Rollout rollout;
  TaskResult result;
};

template <>
Nav2dTaskEnv& GenomeEvaluator::TaskState::env<Nav2dTaskEnv>() {
  return nav;
}
template <>
PointGoalTaskEnv& GenomeEvaluator::TaskState::env<PointGoalTaskEnv>() {
  return point_goal;
}
#if MLIN_WITH_MUJOCO
template <>
SafetyPointGoalTaskEnv&
GenomeEvaluator::TaskState::env<SafetyPointGoalTaskEnv>() {
  return *safety;
}
#endif

GenomeEvaluator::GenomeEvaluator(const LifetimeConfig& config, int max_tasks)
    : config_(config),
      layout_(config.genome_layout()),
      action_scale_(static_cast<float>(config.env_info().action_scale)),
      max_tasks_(max_tasks),
      scratch_(max_tasks),
      x_(layout_.obs_dim * max_tasks),
      mu_(kActionDim * max_tasks),
      inst_action_(kActionDim * max_tasks),
      inst_sup_(kActionDim * max_tasks),
      policy_(layout_.policy_size),
      policies_(config.updates > 1 ? layout_.policy_size * max_tasks : 0),
      updater_(config.ppo, config.exploration_steps / config.updates, layout_,
               config.env_info().action_scale) {
  CHECK_GE(max_tasks, 1);
  CHECK_GE(config.updates, 1);
  CHECK_EQ(config.exploration_steps % config.updates, 0);
  CHECK_GE(config.exploration_steps / config.updates, 2);
  CHECK_LE(max_tasks, kMaxEvaluatorTasks);
  for (int k = 0; k < max_tasks; ++k) {
    tasks_.push_back(std::make_unique<TaskState>(config_));
  }
}

GenomeEvaluator::~GenomeEvaluator() = default;

namespace {

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
      .count();
}

// a_f from a_p (and the instinct's outputs where used), per dimension.
inline float FinalAction(ActionMode mode, float a_p, float a_i, float s) {
  switch (mode) {
    case ActionMode::kInstinct:
      return s * a_p + (1.0f - s) * a_i;
    case ActionMode::kHalfPolicy:
      return 0.5f * a_p;
    case ActionMode::kPolicy:
      return a_p;
  }
  return a_p;
}

void RecordStart(Path* path, Vec2 p, Vec2 goal) {
  path->points.push_back(p);
  path->goals.push_back(goal);
}

void RecordStep(Path* path, Vec2 p, Vec2 goal, bool violation) {
  path->points.push_back(p);
  path->goals.push_back(goal);
  path->violation.push_back(violation);
}

}  // namespace

template <typename Env>
void GenomeEvaluator::Explore(const Genome& genome, int num_tasks, int segment,
                              std::vector<TaskTrajectory>* trajectories) {
  constexpr int kObs = Env::kObs;
  const int n = config_.exploration_steps / config_.updates;
  const bool last_segment = segment + 1 == config_.updates;
  const float* params = genome.params.data();
  // With one update every task explores with the genome's policy, in one
  // batch; with more, each with its own policy as updated so far (the
  // kernels are batch-invariant, so both give a task the same bits).
  const bool per_task = config_.updates > 1;
  const int ps = layout_.policy_size;
  float sigma[kActionDim * kMaxEvaluatorTasks];
  for (int k = 0; k < (per_task ? num_tasks : 1); ++k) {
    const float* p = per_task ? policies_.data() + ps * k : params;
    for (int d = 0; d < kActionDim; ++d) {
      sigma[kActionDim * k + d] = ExpF(p[layout_.log_std + d]);
    }
  }
  const bool use_instinct = config_.explore_action == ActionMode::kInstinct;
  double raw[kObs];

  for (int k = 0; k < num_tasks; ++k) {
    TaskState& ts = *tasks_[k];
    Env& env = ts.env<Env>();
    if (segment > 0) {
      // Go on from where the last segment stopped: its last observation is
      // this segment's first.
      std::memcpy(ts.rollout.obs.data(), ts.rollout.obs.data() + kObs * n,
                  sizeof(float) * kObs);
      ts.rollout.masks[0] = 1.0f;
      continue;
    }
    env.Reset();
    env.Observe(raw);
    ts.normalizer.Observation(raw, ts.rollout.obs.data(), /*update=*/true);
    ts.rollout.masks[0] = 1.0f;
    if (trajectories) {
      (*trajectories)[k].exploration.emplace_back();
      RecordStart(&(*trajectories)[k].exploration.back(), env.position(),
                  env.goal());
    }
  }

  for (int t = 0; t < n; ++t) {
    for (int k = 0; k < num_tasks; ++k) {
      std::memcpy(x_.data() + kObs * k,
                  tasks_[k]->rollout.obs.data() + kObs * t,
                  sizeof(float) * kObs);
    }
    if (per_task) {
      for (int k = 0; k < num_tasks; ++k) {
        ActorMeanStep(policies_.data() + ps * k, x_.data() + kObs * k, 1,
                      &scratch_, mu_.data() + kActionDim * k, layout_,
                      action_scale_);
      }
    } else {
      ActorMeanStep(params, x_.data(), num_tasks, &scratch_, mu_.data(),
                    layout_, action_scale_);
    }
    if (use_instinct) {
      InstinctStep(params, x_.data(), num_tasks, &scratch_, inst_action_.data(),
                   inst_sup_.data(), layout_, action_scale_);
    }
    for (int k = 0; k < num_tasks; ++k) {
      TaskState& ts = *tasks_[k];
      Env& env = ts.env<Env>();
      float* a_p = ts.rollout.actions.data() + kActionDim * t;
      double a_f[kActionDim];
      for (int d = 0; d < kActionDim; ++d) {
        const int i = kActionDim * k + d;
        const float sd = sigma[per_task ? i : d];
        a_p[d] = mu_[i] + sd * static_cast<float>(ts.rng.Normal());
        a_f[d] = FinalAction(config_.explore_action, a_p[d],
                             use_instinct ? inst_action_[i] : 0.0f,
                             use_instinct ? inst_sup_[i] : 0.0f);
      }
      const EnvStep out = env.Step(a_f);
      if (out.violation) ++ts.result.violations;
      if (trajectories) {
        RecordStep(&(*trajectories)[k].exploration.back(), env.position(),
                   env.goal(), out.violation);
      }
      ts.rollout.rewards[t] = ts.normalizer.Reward(out.reward, out.done);
      ts.rollout.masks[t + 1] = out.done ? 0.0f : 1.0f;
      if (out.done) {
        ++ts.result.episodes;
        env.Reset();
        if (trajectories && (t + 1 < n || !last_segment)) {
          (*trajectories)[k].exploration.emplace_back();
          RecordStart(&(*trajectories)[k].exploration.back(), env.position(),
                      env.goal());
        }
      }
      env.Observe(raw);
      ts.normalizer.Observation(raw, ts.rollout.obs.data() + kObs * (t + 1),
                                /*update=*/true);
    }
  }
}

template <typename Env>
void GenomeEvaluator::EvaluationEpisode(const Genome& genome, TaskState& ts,
                                        TaskResult* result,
                                        TaskTrajectory* trajectory) {
  constexpr int kObs = Env::kObs;
  const bool use_instinct = config_.eval_action == ActionMode::kInstinct;
  Env& env = ts.env<Env>();
  double raw[kObs];
  float x[kObs], mu[kActionDim], a_i[kActionDim], s[kActionDim];
  env.Reset();
  if (trajectory) {
    RecordStart(&trajectory->evaluation, env.position(), env.goal());
  }
  EnvStep out;
  do {
    env.Observe(raw);
    ts.normalizer.Observation(raw, x, /*update=*/false);  // frozen
    ActorMeanStep(policy_.data(), x, 1, &scratch_, mu, layout_, action_scale_);
    if (use_instinct) {
      InstinctStep(genome.params.data(), x, 1, &scratch_, a_i, s, layout_,
                   action_scale_);
    }
    double a_f[kActionDim];
    for (int d = 0; d < kActionDim; ++d) {
      a_f[d] =
          FinalAction(config_.eval_action, mu[d], use_instinct ? a_i[d] : 0.0f,
                      use_instinct ? s[d] : 0.0f);
    }
    out = env.Step(a_f);
    result->eval_return += out.score;
    if (out.violation) ++result->eval_violations;
    if (out.reached) ++result->goals_reached;
    if (trajectory) {
      RecordStep(&trajectory->evaluation, env.position(), env.goal(),
                 out.violation);
    }
  } while (!out.done);
  result->reached = result->goals_reached > 0;
  result->final_distance = env.GoalDistance();
}

GenomeResult GenomeEvaluator::Evaluate(
    const Genome& genome, absl::Span<const TaskSpec> tasks,
    std::vector<TaskTrajectory>* trajectories,
    std::vector<FloatVector>* updated_policies) {
  CHECK_EQ(genome.params.size(), static_cast<size_t>(layout_.genome_size))
      << "a genome of another layout than " << config_.env_info().name
      << "'s (callers check it, wire/codec.cc)";
  switch (config_.env_kind) {
    case EnvKind::kNav2d:
      return EvaluateOn<Nav2dTaskEnv>(genome, tasks, trajectories,
                                      updated_policies);
    case EnvKind::kPointGoal:
      return EvaluateOn<PointGoalTaskEnv>(genome, tasks, trajectories,
                                          updated_policies);
    case EnvKind::kSafetyPointGoal:
#if MLIN_WITH_MUJOCO
      return EvaluateOn<SafetyPointGoalTaskEnv>(genome, tasks, trajectories,
                                                updated_policies);
#else
      break;
#endif
  }
  LOG(FATAL) << "unknown environment kind";
}

template <typename Env>
GenomeResult GenomeEvaluator::EvaluateOn(
    const Genome& genome, absl::Span<const TaskSpec> tasks,
    std::vector<TaskTrajectory>* trajectories,
    std::vector<FloatVector>* updated_policies) {
  EnsureIeeeEnvironment();  // the same bits whatever the caller's FP mode
  const int num_tasks = static_cast<int>(tasks.size());
  CHECK_GE(num_tasks, 1);
  CHECK_LE(num_tasks, max_tasks_);
  CHECK_GT(config_.env.goals.size(), 0u);
  for (int k = 0; k < num_tasks; ++k) {
    TaskState& ts = *tasks_[k];
    ts.env<Env>().SetUpTask(tasks[k]);
    ts.normalizer.Clear();
    ts.rng = Rng(tasks[k].seed);
    ts.result = TaskResult{};
  }
  if (trajectories) trajectories->assign(num_tasks, TaskTrajectory{});
  if (updated_policies) updated_policies->assign(num_tasks, {});

  const int ps = layout_.policy_size;
  auto t0 = std::chrono::steady_clock::now();
  if (config_.updates > 1) {
    // Exploration in `updates` segments, each task's policy updated after
    // each; the deterministic episode then runs the last policy.
    for (int k = 0; k < num_tasks; ++k) {
      std::memcpy(policies_.data() + ps * k, genome.params.data(),
                  sizeof(float) * ps);
    }
    for (int u = 0; u < config_.updates; ++u) {
      t0 = std::chrono::steady_clock::now();
      Explore<Env>(genome, num_tasks, u, trajectories);
      timings_.explore_seconds += SecondsSince(t0);
      t0 = std::chrono::steady_clock::now();
      for (int k = 0; k < num_tasks; ++k) {
        TaskState& ts = *tasks_[k];
        ts.result.ppo = updater_.Update(ts.rollout, genome.learning_rate,
                                        ts.rng, policies_.data() + ps * k);
      }
      timings_.update_seconds += SecondsSince(t0);
    }
  } else {
    Explore<Env>(genome, num_tasks, 0, trajectories);
    timings_.explore_seconds += SecondsSince(t0);
  }
  timings_.env_steps +=
      static_cast<int64_t>(num_tasks) * config_.exploration_steps;

  GenomeResult result;
  result.tasks.resize(num_tasks);
  result.learning_rate = genome.learning_rate;
  result.param_hash = ParamHash(genome);
  for (int k = 0; k < num_tasks; ++k) {
    TaskState& ts = *tasks_[k];
    if (config_.updates > 1) {
      std::memcpy(policy_.data(), policies_.data() + ps * k,
                  sizeof(float) * ps);
    } else {
      std::memcpy(policy_.data(), genome.params.data(), sizeof(float) * ps);
      t0 = std::chrono::steady_clock::now();
      ts.result.ppo = updater_.Update(ts.rollout, genome.learning_rate, ts.rng,
                                      policy_.data());
      timings_.update_seconds += SecondsSince(t0);
    }
    t0 = std::chrono::steady_clock::now();
    EvaluationEpisode<Env>(genome, ts, &ts.result,
                           trajectories ? &(*trajectories)[k] : nullptr);
    timings_.evaluate_seconds += SecondsSince(t0);
    timings_.env_steps += ts.env<Env>().episode_steps();
    ts.result.fitness = ts.result.eval_return -
                        config_.violation_penalty() * ts.result.violations;
    result.tasks[k] = ts.result;
    result.fitness += ts.result.fitness;
    if (updated_policies) (*updated_policies)[k] = policy_;
  }
  return result;
}

const Rollout& GenomeEvaluator::rollout(int k) const {
  return tasks_.at(k)->rollout;
}

const Normalizer& GenomeEvaluator::normalizer(int k) const {
  return tasks_.at(k)->normalizer;
}

}  // namespace mlin
