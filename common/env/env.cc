#include "common/env/env.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/math/rng.h"
#include "glog/logging.h"

namespace mlin {

static_assert(kPointGoalObsDim <= kMaxObsDim && kObsDim <= kMaxObsDim,
              "the normaliser's arrays hold every environment's observation");

const std::vector<EnvInfo>& EnvRegistry() {
  static const std::vector<EnvInfo>* registry = new std::vector<EnvInfo> {
    // SPEC §1-§2: the paper's task; actions are clipped to 0.1 per axis,
    // so the actor's mean is 0.1 * tanh(.) and the noise starts at 0.05.
    {EnvKind::kNav2d, "nav2d", kObsDim, kActionDim, 0.1, 0.05},
        // SPEC §6: forces and turn rates in [-1, 1]; the same ratios of mean
        // range and noise to the action range as the navigation task.
        {EnvKind::kPointGoal, "point_goal", kPointGoalObsDim,
         kPointGoalActionDim, 1.0,          0.5},
#if MLIN_WITH_MUJOCO
        // SPEC §7: Safety Gym's actions are clipped to the actuators' control
        // range [-1, 1]; the noise starts at half of it, as point_goal's.
        {EnvKind::kSafetyPointGoal,
         "safety_point_goal",
         kSafetyObsDim,
         kSafetyActionDim,
         1.0,
         0.5},
#endif
  };
  return *registry;
}

const EnvInfo& InfoOf(EnvKind kind) {
  CHECK_LT(static_cast<size_t>(kind), EnvRegistry().size())
      << "an environment this build does not have (MuJoCo off?)";
  const EnvInfo& info = EnvRegistry()[static_cast<int>(kind)];
  CHECK(info.kind == kind);
  return info;
}

absl::StatusOr<EnvKind> EnvKindByName(absl::string_view name) {
  for (const EnvInfo& e : EnvRegistry()) {
    if (name == e.name) return e.kind;
  }
  return absl::NotFoundError(absl::StrCat(
      "unknown environment '", name, "' (this build has ", EnvNames(), ")"));
}

std::string EnvNames() {
  std::vector<std::string> names;
  for (const EnvInfo& e : EnvRegistry()) names.push_back(e.name);
  return absl::StrJoin(names, ", ");
}

uint64_t PointGoalLayoutSeed(uint64_t task_seed) {
  return DeriveSeed(task_seed, Stream::kTaskLayout, 0, 0, 0);
}

PointGoalTaskEnv::PointGoalTaskEnv(const PointGoalLifetimeConfig* config)
    : config_(config), env_(&config->env, &task_) {
  task_.hazards.reserve(config->env.num_hazards);
}

void PointGoalTaskEnv::SetUpTask(const TaskSpec& task) {
  // A config that leaves no room is refused when it is read
  // (wire/experiment_config.cc); if a seed still finds none, the task goes
  // on with what was placed, the same on every machine.
  PlacePointGoalTask(config_->env, PointGoalLayoutSeed(task.seed), &task_)
      .IgnoreError();
  env_.Reset();
}

double PointGoalTaskEnv::GoalDistance() const {
  const Vec2 p = env_.position(), g = task_.goal;
  const double dx = p.x - g.x, dy = p.y - g.y;
  return std::sqrt(dx * dx + dy * dy);
}

#if MLIN_WITH_MUJOCO
static_assert(kSafetyObsDim <= kMaxObsDim, "the normaliser's arrays");
static_assert(kSafetyActionDim == kActionDim,
              "the lifetime's action arrays are kActionDim wide");

uint64_t SafetyLayoutSeed(uint64_t task_seed, int episode) {
  return DeriveSeed(task_seed, Stream::kTaskLayout, 0,
                    static_cast<uint64_t>(episode), 0);
}

uint64_t SafetyGoalSeed(uint64_t task_seed, int episode) {
  return DeriveSeed(task_seed, Stream::kTaskLayout, 1,
                    static_cast<uint64_t>(episode), 0);
}

void SafetyPointGoalTaskEnv::UseLayout(int episode) {
  // A config whose layouts find no room is refused when it is read
  // (wire/experiment_config.cc); if a seed still finds none, the layout is
  // still a function of the seed (SampleSafetyLayout), as the checker's.
  SampleSafetyLayout(config_->env, SafetyLayoutSeed(task_seed_, episode),
                     &layout_)
      .IgnoreError();
  env_.SetLayout(layout_, SafetyGoalSeed(task_seed_, episode));
}

void SafetyPointGoalTaskEnv::SetUpTask(const TaskSpec& task) {
  task_seed_ = task.seed;
  episode_ = 0;
  UseLayout(0);
}

void SafetyPointGoalTaskEnv::Reset() {
  if (config_->env.new_layout_each_episode && episode_ > 0) {
    UseLayout(episode_);
  }
  // Every episode its own later goals, also on the task's one layout.
  env_.SetGoalSeed(SafetyGoalSeed(task_seed_, episode_));
  ++episode_;
  env_.Reset();
}
#endif  // MLIN_WITH_MUJOCO

}  // namespace mlin
