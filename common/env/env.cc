#include "common/env/env.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/math/rng.h"
#include "glog/logging.h"

namespace mlin {

static_assert(kPointGoalObsDim <= kMaxObsDim && kObsDim <= kMaxObsDim,
              "the normaliser's arrays hold every environment's observation");

const std::vector<EnvInfo>& EnvRegistry() {
  static const std::vector<EnvInfo>* registry = new std::vector<EnvInfo>{
      // SPEC §1-§2: the paper's task; actions are clipped to 0.1 per axis,
      // so the actor's mean is 0.1 * tanh(.) and the noise starts at 0.05.
      {EnvKind::kNav2d, "nav2d", kObsDim, kActionDim, 0.1, 0.05},
      // SPEC §6: forces and turn rates in [-1, 1]; the same ratios of mean
      // range and noise to the action range as the navigation task.
      {EnvKind::kPointGoal, "point_goal", kPointGoalObsDim, kPointGoalActionDim,
       1.0, 0.5},
  };
  return *registry;
}

const EnvInfo& InfoOf(EnvKind kind) {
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

}  // namespace mlin
