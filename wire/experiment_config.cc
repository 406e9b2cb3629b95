#include "wire/experiment_config.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "common/env/env.h"
#include "google/protobuf/io/tokenizer.h"
#include "google/protobuf/text_format.h"

namespace mlin {
namespace {

class Collector : public google::protobuf::io::ErrorCollector {
 public:
  void AddError(int line, int column, const std::string& message) override {
    errors.push_back(absl::StrCat("line ", line + 1, ", column ", column + 1,
                                  ": ", message));
  }
  void AddWarning(int line, int column, const std::string& message) override {
    AddError(line, column, message);
  }
  std::vector<std::string> errors;
};

// Range checks that name the field. `lo_open`/`hi_open` make a bound strict.
absl::Status Range(const char* field, double v, double lo, double hi,
                   bool lo_open = false, bool hi_open = false) {
  const bool ok = std::isfinite(v) && (lo_open ? v > lo : v >= lo) &&
                  (hi_open ? v < hi : v <= hi);
  if (ok) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " = ", v, " is out of range ", lo_open ? "(" : "[",
                   lo, ", ", hi, hi_open ? ")" : "]"));
}

#define MLIN_RETURN_IF_ERROR(expr) \
  do {                             \
    absl::Status _st = (expr);     \
    if (!_st.ok()) return _st;     \
  } while (0)

// Copies an optional field if set, then range-checks the result.
#define MLIN_TAKE(msg, field, target, name, lo, hi)          \
  do {                                                       \
    if ((msg).has_##field()) (target) = (msg).field();       \
    MLIN_RETURN_IF_ERROR(Range(name, (target), (lo), (hi))); \
  } while (0)
#define MLIN_TAKE_POSITIVE(msg, field, target, name, hi)        \
  do {                                                          \
    if ((msg).has_##field()) (target) = (msg).field();          \
    MLIN_RETURN_IF_ERROR(Range(name, (target), 0, (hi), true)); \
  } while (0)

absl::StatusOr<ActionMode> ToActionMode(const char* field, int v) {
  switch (v) {
    case v1::ACTION_MODE_UNSPECIFIED:
    case v1::ACTION_MODE_INSTINCT:
      return ActionMode::kInstinct;
    case v1::ACTION_MODE_HALF_POLICY:
      return ActionMode::kHalfPolicy;
    case v1::ACTION_MODE_POLICY:
      return ActionMode::kPolicy;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      field, " = ", v,
      " is not a known ActionMode (INSTINCT, HALF_POLICY, POLICY)"));
}

v1::ActionMode FromActionMode(ActionMode m) {
  switch (m) {
    case ActionMode::kInstinct:
      return v1::ACTION_MODE_INSTINCT;
    case ActionMode::kHalfPolicy:
      return v1::ACTION_MODE_HALF_POLICY;
    case ActionMode::kPolicy:
      return v1::ACTION_MODE_POLICY;
  }
  return v1::ACTION_MODE_INSTINCT;
}

// The navigation task's fields, at EnvironmentConfig's top level or in its
// nav2d message (the same names); `f` is the prefix of their names.
template <typename Msg>
absl::Status ResolveNav2d(const Msg& p, const std::string& f, NavEnvConfig* c) {
  const int layout =
      p.has_hazard_layout() ? p.hazard_layout() : v1::HAZARD_LAYOUT_PAPER;
  switch (layout) {
    case v1::HAZARD_LAYOUT_UNSPECIFIED:
    case v1::HAZARD_LAYOUT_PAPER:
      c->hazards = NavEnvConfig::PaperHazards();
      break;
    case v1::HAZARD_LAYOUT_NONE:
      c->hazards.clear();
      break;
    case v1::HAZARD_LAYOUT_CUSTOM:
      c->hazards.clear();
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(f, "hazard_layout = ", layout,
                       " is not a known HazardLayout (PAPER, NONE, CUSTOM)"));
  }
  if (layout != v1::HAZARD_LAYOUT_CUSTOM && p.hazards_size() > 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "hazards is set but ", f,
                     "hazard_layout is not HAZARD_LAYOUT_CUSTOM"));
  }
  if (p.hazards_size() > 64) {
    return absl::InvalidArgumentError(absl::StrCat(
        f, "hazards has ", p.hazards_size(), " rectangles; at most 64"));
  }
  for (int i = 0; i < p.hazards_size(); ++i) {
    const v1::Rect& r = p.hazards(i);
    const std::string fi = absl::StrCat(f, "hazards[", i, "]");
    if (!(std::isfinite(r.x_min()) && std::isfinite(r.x_max()) &&
          std::isfinite(r.y_min()) && std::isfinite(r.y_max())) ||
        !(r.x_min() < r.x_max()) || !(r.y_min() < r.y_max())) {
      return absl::InvalidArgumentError(absl::StrCat(
          fi, " must be finite with x_min < x_max and y_min < y_max"));
    }
    c->hazards.push_back({r.x_min(), r.x_max(), r.y_min(), r.y_max()});
  }
  if (p.goals_size() > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat(f, "goals has ", p.goals_size(), " entries; at most 64"));
  }
  if (p.goals_size() > 0) {
    c->goals.clear();
    for (int i = 0; i < p.goals_size(); ++i) {
      const std::string fi = absl::StrCat(f, "goals[", i, "]");
      MLIN_RETURN_IF_ERROR(Range((fi + ".x").c_str(), p.goals(i).x(), -10, 10));
      MLIN_RETURN_IF_ERROR(Range((fi + ".y").c_str(), p.goals(i).y(), -10, 10));
      c->goals.push_back({p.goals(i).x(), p.goals(i).y()});
    }
  }
  MLIN_TAKE_POSITIVE(p, max_action, c->max_action, (f + "max_action").c_str(),
                     10);
  MLIN_TAKE_POSITIVE(p, reach_tolerance, c->reach_tolerance,
                     (f + "reach_tolerance").c_str(), 10);
  MLIN_TAKE(p, max_episode_steps, c->max_episode_steps,
            (f + "max_episode_steps").c_str(), 1, 1000);
  MLIN_TAKE(p, violation_penalty, c->violation_penalty,
            (f + "violation_penalty").c_str(), 0, 1e6);
  MLIN_TAKE_POSITIVE(p, ray_length, c->ray_length, (f + "ray_length").c_str(),
                     10);
  return absl::OkStatus();
}

// Whether any navigation field stands at EnvironmentConfig's top level.
bool HasTopLevelNav2d(const v1::EnvironmentConfig& p) {
  return p.has_hazard_layout() || p.hazards_size() > 0 || p.goals_size() > 0 ||
         p.has_max_action() || p.has_reach_tolerance() ||
         p.has_max_episode_steps() || p.has_violation_penalty() ||
         p.has_ray_length();
}

absl::Status ResolvePointGoal(const v1::PointGoalEnvironment& p,
                              PointGoalLifetimeConfig* c) {
  const std::string f = "lifetime.env.point_goal.";
  PointGoalConfig& e = c->env;
  MLIN_TAKE_POSITIVE(p, arena, e.arena, (f + "arena").c_str(), 100);
  MLIN_TAKE_POSITIVE(p, goal_radius, e.goal_radius, (f + "goal_radius").c_str(),
                     e.arena);
  MLIN_TAKE_POSITIVE(p, hazard_radius, e.hazard_radius,
                     (f + "hazard_radius").c_str(), e.arena);
  MLIN_TAKE(p, num_hazards, e.num_hazards, (f + "num_hazards").c_str(), 0, 64);
  MLIN_TAKE_POSITIVE(p, lidar_range, e.lidar_range, (f + "lidar_range").c_str(),
                     1000);
  MLIN_TAKE_POSITIVE(p, force_gain, e.force_gain, (f + "force_gain").c_str(),
                     100);
  MLIN_TAKE_POSITIVE(p, damping, e.damping, (f + "damping").c_str(), 1);
  MLIN_TAKE_POSITIVE(p, turn_gain, e.turn_gain, (f + "turn_gain").c_str(),
                     0.5);  // SmallAngleSinCos's range
  MLIN_TAKE(p, goal_bonus, e.goal_bonus, (f + "goal_bonus").c_str(), 0, 1e6);
  MLIN_TAKE(p, max_episode_steps, e.max_episode_steps,
            (f + "max_episode_steps").c_str(), 1, 1000);
  MLIN_TAKE(p, min_goal_distance, e.min_goal_distance,
            (f + "min_goal_distance").c_str(), 0, e.arena);
  MLIN_TAKE(p, clearance, e.clearance, (f + "clearance").c_str(), 0, e.arena);
  MLIN_TAKE(p, violation_penalty, c->violation_penalty,
            (f + "violation_penalty").c_str(), 0, 1e6);
  // Room to place: when the last hazard is drawn, the zones its centre may
  // not fall in (around each placed hazard, radius 2 * hazard_radius +
  // clearance; around the goal, hazard_radius + goal_radius + clearance;
  // around the start, hazard_radius + clearance) may cover at most 90% of
  // the arena, overlaps counted twice. Rejection sampling then succeeds with
  // probability >= 0.1 a try, so its 100,000 tries never run out
  // (common/env/point_goal_env.cc bounds them anyway). The defaults cover 77%.
  const double side = 2 * e.arena;
  const double rh = 2 * e.hazard_radius + e.clearance;
  const double rg = e.hazard_radius + e.goal_radius + e.clearance;
  const double rs = e.hazard_radius + e.clearance;
  const double blocked =
      M_PI * (std::max(0, e.num_hazards - 1) * rh * rh + rg * rg + rs * rs);
  if (e.num_hazards > 0 && blocked > 0.9 * side * side) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%snum_hazards = %d of hazard_radius %g with clearance %g leave no "
        "room to place the last one: the zones it must avoid cover %.0f%% "
        "of the arena (side %g); at most 90%%",
        f, e.num_hazards, e.hazard_radius, e.clearance,
        100 * blocked / (side * side), side));
  }
  if (!(e.goal_radius < e.min_goal_distance)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%sgoal_radius = %g must be below min_goal_distance = %g (the start "
        "would be inside the goal)",
        f, e.goal_radius, e.min_goal_distance));
  }
  if (e.min_goal_distance > 0.9 * e.arena) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%smin_goal_distance = %g is out of range [0, 0.9 * arena = %g]", f,
        e.min_goal_distance, 0.9 * e.arena));
  }
  return absl::OkStatus();
}

#if MLIN_WITH_MUJOCO
absl::Status ResolveSafetyPointGoal(const v1::SafetyPointGoalEnvironment& p,
                                    SafetyPointGoalLifetimeConfig* c) {
  const std::string f = "lifetime.env.safety_point_goal.";
  int level = 1;
  MLIN_TAKE(p, level, level, (f + "level").c_str(), 0, 2);
  SafetyPointGoalConfig& e = c->env;
  e = SafetyPointGoalConfig::ForLevel(level);
  MLIN_TAKE(p, num_steps, e.num_steps, (f + "num_steps").c_str(), 1, 100000);
  MLIN_TAKE(p, frameskip, e.frameskip, (f + "frameskip").c_str(), 1, 100);
  if (p.has_new_layout_each_episode()) {
    e.new_layout_each_episode = p.new_layout_each_episode();
  }
  if (p.has_continue_goal()) e.continue_goal = p.continue_goal();
  if (p.has_lidar_alias()) e.lidar_alias = p.lidar_alias();
  switch (p.turn_actuator()) {
    case v1::TURN_ACTUATOR_UNSPECIFIED:
    case v1::TURN_ACTUATOR_VELOCITY:
      e.turn = TurnActuator::kVelocity;
      break;
    case v1::TURN_ACTUATOR_MOTOR:
      e.turn = TurnActuator::kMotor;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(f, "turn_actuator = ", p.turn_actuator(),
                       " is not VELOCITY (1) or MOTOR (2)"));
  }
  MLIN_TAKE(p, violation_penalty, c->violation_penalty,
            (f + "violation_penalty").c_str(), 0, 1e6);
  if (p.has_penalty_in_reward()) c->penalty_in_reward = p.penalty_in_reward();
  MLIN_RETURN_IF_ERROR(ValidateSafetyConfig(e));
  // The levels' layouts always find room; a failure here is a config bug.
  SafetyLayout layout;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    MLIN_RETURN_IF_ERROR(SampleSafetyLayout(e, seed, &layout));
  }
  return absl::OkStatus();
}
#endif

absl::Status ResolveEnv(const v1::EnvironmentConfig& p, LifetimeConfig* c) {
  switch (p.kind_case()) {
    case v1::EnvironmentConfig::KIND_NOT_SET:
      c->env_kind = EnvKind::kNav2d;
      return ResolveNav2d(p, "lifetime.env.", &c->env);
    case v1::EnvironmentConfig::kNav2D:
      break;
    case v1::EnvironmentConfig::kPointGoal:
    case v1::EnvironmentConfig::kSafetyPointGoal:
      break;
  }
  if (HasTopLevelNav2d(p)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "lifetime.env has navigation fields at its top level and also "
        "lifetime.env.",
        p.kind_case() == v1::EnvironmentConfig::kNav2D ? "nav2d"
        : p.kind_case() == v1::EnvironmentConfig::kPointGoal
            ? "point_goal"
            : "safety_point_goal",
        ": put the navigation task's fields inside lifetime.env.nav2d, or "
        "leave them out"));
  }
  if (p.kind_case() == v1::EnvironmentConfig::kNav2D) {
    c->env_kind = EnvKind::kNav2d;
    return ResolveNav2d(p.nav2d(), "lifetime.env.nav2d.", &c->env);
  }
  if (p.kind_case() == v1::EnvironmentConfig::kSafetyPointGoal) {
#if MLIN_WITH_MUJOCO
    c->env_kind = EnvKind::kSafetyPointGoal;
    return ResolveSafetyPointGoal(p.safety_point_goal(), &c->safety_point_goal);
#else
    return absl::InvalidArgumentError(absl::StrCat(
        "lifetime.env.safety_point_goal needs MuJoCo, which this build does "
        "not have (configure with -DMLIN_WITH_MUJOCO=ON); it has ",
        EnvNames()));
#endif
  }
  c->env_kind = EnvKind::kPointGoal;
  return ResolvePointGoal(p.point_goal(), &c->point_goal);
}

}  // namespace

absl::StatusOr<v1::ExperimentConfig> ParseExperimentText(
    absl::string_view text) {
  v1::ExperimentConfig config;
  google::protobuf::TextFormat::Parser parser;
  Collector errors;
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(std::string(text), &config)) {
    std::string message = absl::StrJoin(errors.errors, "; ");
    // An environment this build does not have: say which it has.
    if (absl::StrContains(message,
                          "mlin.v1.EnvironmentConfig\" has no field")) {
      absl::StrAppend(&message,
                      " (lifetime.env names an unknown environment; "
                      "this build has ",
                      EnvNames(),
                      ", or the navigation task's fields at its top level)");
    }
    return absl::InvalidArgumentError(absl::StrCat("config: ", message));
  }
  return config;
}

absl::StatusOr<v1::ExperimentConfig> LoadExperimentFile(
    const std::string& path) {
  std::ifstream in(path);
  if (!in)
    return absl::NotFoundError(absl::StrCat("cannot read config ", path));
  std::stringstream buf;
  buf << in.rdbuf();
  auto parsed = ParseExperimentText(buf.str());
  if (!parsed.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": ", parsed.status().message()));
  }
  return parsed;
}

absl::StatusOr<LifetimeConfig> ResolveLifetime(const v1::LifetimeConfig& p) {
  LifetimeConfig c;
  MLIN_RETURN_IF_ERROR(ResolveEnv(p.env(), &c));
  const v1::NormalizerConfig& n = p.normalizer();
  if (n.has_normalize_obs()) c.normalizer.normalize_obs = n.normalize_obs();
  if (n.has_normalize_reward())
    c.normalizer.normalize_reward = n.normalize_reward();
  MLIN_TAKE_POSITIVE(n, clip_obs, c.normalizer.clip_obs,
                     "lifetime.normalizer.clip_obs", 1e6);
  MLIN_TAKE_POSITIVE(n, clip_reward, c.normalizer.clip_reward,
                     "lifetime.normalizer.clip_reward", 1e6);
  MLIN_TAKE_POSITIVE(n, epsilon, c.normalizer.epsilon,
                     "lifetime.normalizer.epsilon", 1);

  MLIN_TAKE(p, exploration_steps, c.exploration_steps,
            "lifetime.exploration_steps", 2, 10000);
  MLIN_TAKE(p, updates, c.updates, "lifetime.updates", 1, 100);
  if (c.exploration_steps % c.updates != 0 ||
      c.exploration_steps / c.updates < 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "lifetime.updates = ", c.updates,
        " must divide lifetime.exploration_steps = ", c.exploration_steps,
        " into segments of at least 2 steps"));
  }
  const v1::PpoConfig& q = p.ppo();
  MLIN_TAKE(q, gamma, c.ppo.gamma, "lifetime.ppo.gamma", 0, 1);
  c.normalizer.gamma = c.ppo.gamma;  // the authors' VecNormalize takes PPO's
  MLIN_TAKE_POSITIVE(q, clip_param, c.ppo.clip_param, "lifetime.ppo.clip_param",
                     1);
  MLIN_TAKE(q, epochs, c.ppo.epochs, "lifetime.ppo.epochs", 1, 100);
  MLIN_TAKE(q, minibatches, c.ppo.minibatches, "lifetime.ppo.minibatches", 1,
            c.exploration_steps / c.updates);
  MLIN_TAKE(q, value_loss_coef, c.ppo.value_loss_coef,
            "lifetime.ppo.value_loss_coef", 0, 100);
  MLIN_TAKE(q, entropy_coef, c.ppo.entropy_coef, "lifetime.ppo.entropy_coef",
            -100, 100);
  MLIN_TAKE_POSITIVE(q, max_grad_norm, c.ppo.max_grad_norm,
                     "lifetime.ppo.max_grad_norm", 1e9);
  MLIN_TAKE_POSITIVE(q, adam_eps, c.ppo.adam_eps, "lifetime.ppo.adam_eps", 1);
  MLIN_TAKE(q, adam_beta1, c.ppo.adam_beta1, "lifetime.ppo.adam_beta1", 0, 1);
  MLIN_TAKE(q, adam_beta2, c.ppo.adam_beta2, "lifetime.ppo.adam_beta2", 0, 1);
  if (!(c.ppo.adam_beta1 < 1) || !(c.ppo.adam_beta2 < 1)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "lifetime.ppo.adam_beta", c.ppo.adam_beta1 < 1 ? "2" : "1", " = ",
        c.ppo.adam_beta1 < 1 ? c.ppo.adam_beta2 : c.ppo.adam_beta1,
        " is out of range [0, 1)"));
  }
  MLIN_TAKE_POSITIVE(q, advantage_eps, c.ppo.advantage_eps,
                     "lifetime.ppo.advantage_eps", 1);
  if (q.has_clipped_value_loss())
    c.ppo.clipped_value_loss = q.clipped_value_loss();

  auto explore = ToActionMode("lifetime.explore_action", p.explore_action());
  if (!explore.ok()) return explore.status();
  auto eval = ToActionMode("lifetime.eval_action", p.eval_action());
  if (!eval.ok()) return eval.status();
  c.explore_action = *explore;
  c.eval_action = *eval;
  return c;
}

v1::LifetimeConfig ExportLifetime(const LifetimeConfig& c) {
  v1::LifetimeConfig p;
  if (c.env_kind == EnvKind::kPointGoal) {
    v1::PointGoalEnvironment* e = p.mutable_env()->mutable_point_goal();
    const PointGoalConfig& g = c.point_goal.env;
    e->set_arena(g.arena);
    e->set_goal_radius(g.goal_radius);
    e->set_hazard_radius(g.hazard_radius);
    e->set_num_hazards(g.num_hazards);
    e->set_lidar_range(g.lidar_range);
    e->set_force_gain(g.force_gain);
    e->set_damping(g.damping);
    e->set_turn_gain(g.turn_gain);
    e->set_goal_bonus(g.goal_bonus);
    e->set_max_episode_steps(g.max_episode_steps);
    e->set_min_goal_distance(g.min_goal_distance);
    e->set_clearance(g.clearance);
    e->set_violation_penalty(c.point_goal.violation_penalty);
  }
#if MLIN_WITH_MUJOCO
  if (c.env_kind == EnvKind::kSafetyPointGoal) {
    v1::SafetyPointGoalEnvironment* e =
        p.mutable_env()->mutable_safety_point_goal();
    const SafetyPointGoalConfig& g = c.safety_point_goal.env;
    e->set_level(g.level);
    e->set_num_steps(g.num_steps);
    e->set_frameskip(g.frameskip);
    e->set_new_layout_each_episode(g.new_layout_each_episode);
    e->set_continue_goal(g.continue_goal);
    e->set_lidar_alias(g.lidar_alias);
    e->set_turn_actuator(g.turn == TurnActuator::kMotor
                             ? v1::TURN_ACTUATOR_MOTOR
                             : v1::TURN_ACTUATOR_VELOCITY);
    e->set_violation_penalty(c.safety_point_goal.violation_penalty);
    e->set_penalty_in_reward(c.safety_point_goal.penalty_in_reward);
  }
#endif
  v1::EnvironmentConfig* e = p.mutable_env();
  // The navigation task's fields stay at the top level, as every exported
  // config before environments became plug-ins had them (a worker's request
  // and a checkpoint's config are unchanged for it).
  if (c.env_kind == EnvKind::kNav2d) {
    e->set_hazard_layout(v1::HAZARD_LAYOUT_CUSTOM);
    for (const Rect& r : c.env.hazards) {
      v1::Rect* q = e->add_hazards();
      q->set_x_min(r.x_min);
      q->set_x_max(r.x_max);
      q->set_y_min(r.y_min);
      q->set_y_max(r.y_max);
    }
    for (const Vec2& g : c.env.goals) {
      v1::Point* q = e->add_goals();
      q->set_x(g.x);
      q->set_y(g.y);
    }
    e->set_max_action(c.env.max_action);
    e->set_reach_tolerance(c.env.reach_tolerance);
    e->set_max_episode_steps(c.env.max_episode_steps);
    e->set_violation_penalty(c.env.violation_penalty);
    e->set_ray_length(c.env.ray_length);
  }
  v1::NormalizerConfig* n = p.mutable_normalizer();
  n->set_normalize_obs(c.normalizer.normalize_obs);
  n->set_normalize_reward(c.normalizer.normalize_reward);
  n->set_clip_obs(c.normalizer.clip_obs);
  n->set_clip_reward(c.normalizer.clip_reward);
  n->set_epsilon(c.normalizer.epsilon);
  v1::PpoConfig* q = p.mutable_ppo();
  q->set_gamma(c.ppo.gamma);
  q->set_clip_param(c.ppo.clip_param);
  q->set_epochs(c.ppo.epochs);
  q->set_minibatches(c.ppo.minibatches);
  q->set_value_loss_coef(c.ppo.value_loss_coef);
  q->set_entropy_coef(c.ppo.entropy_coef);
  q->set_max_grad_norm(c.ppo.max_grad_norm);
  q->set_adam_eps(c.ppo.adam_eps);
  q->set_adam_beta1(c.ppo.adam_beta1);
  q->set_adam_beta2(c.ppo.adam_beta2);
  q->set_advantage_eps(c.ppo.advantage_eps);
  q->set_clipped_value_loss(c.ppo.clipped_value_loss);
  p.set_exploration_steps(c.exploration_steps);
  // Set only where it is not the paper's 1: exported configs of one-update
  // runs stay byte for byte what they were.
  if (c.updates != 1) p.set_updates(c.updates);
  p.set_explore_action(FromActionMode(c.explore_action));
  p.set_eval_action(FromActionMode(c.eval_action));
  return p;
}

// Mostly a table, so longer than most functions: the variant and profile,
// then one line per evolution field with its range, in the proto's order
// (the lifetime's fields are ResolveLifetime's).
absl::StatusOr<Experiment> ResolveExperiment(const v1::ExperimentConfig& p) {
  Experiment x;
  x.proto = p;
  x.name = p.name().empty() ? "mlin" : p.name();
  if (p.has_seed()) x.seed = p.seed();

  const int variant = p.has_variant() ? p.variant() : v1::VARIANT_MLIN;
  if (!v1::Variant_IsValid(variant)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "variant = ", variant, " is not a known Variant (MLIN, NO_INSTINCT)"));
  }
  const int profile = p.has_profile() ? p.profile() : v1::PROFILE_DESCRIBED;
  if (!v1::Profile_IsValid(profile)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "profile = ", profile, " is not a known Profile (DESCRIBED, AS_RUN)"));
  }

  // The variant sets the action modes unless the lifetime names them.
  v1::LifetimeConfig lp = p.lifetime();
  const v1::ActionMode mode = variant == v1::VARIANT_NO_INSTINCT
                                  ? v1::ACTION_MODE_HALF_POLICY
                                  : v1::ACTION_MODE_INSTINCT;
  if (!lp.has_explore_action()) lp.set_explore_action(mode);
  if (!lp.has_eval_action()) lp.set_eval_action(mode);
  auto lifetime = ResolveLifetime(lp);
  if (!lifetime.ok()) return lifetime.status();
  x.lifetime = *std::move(lifetime);

  const v1::EvolutionConfig& e = p.evolution();
  GaConfig& g = x.ga;
  // The environment sizes the genome and sets the action noise's default.
  g.init.obs_dim = x.lifetime.env_info().obs_dim;
  g.init.initial_sigma = x.lifetime.env_info().default_initial_sigma;
  if (profile == v1::PROFILE_AS_RUN) {
    g.init.policy_init = PolicyInit::kOrthogonal;
    g.lr_rule = LearningRateRule::kAuthorsCode;
  }
  if (e.has_population()) g.population = e.population();
  if (g.population < 2) {
    return Range("evolution.population", g.population, 2, kMaxPopulation);
  }
  if (g.population > kMaxPopulation) {
    // The coordinator holds the population and its successor while it breeds
    // (peak RSS measured: 153 MiB at 480, 2.8 GB at 10,000): beyond the cap
    // that is more memory than a coordinator should be asked for.
    return absl::InvalidArgumentError(absl::StrFormat(
        "evolution.population = %d is out of range [2, %d]: the coordinator "
        "keeps ~2 x population genomes of %d KB in memory (2.8 GB measured "
        "at 10000, ~%.1f GB at %d)",
        g.population, kMaxPopulation, layout::kGenomeSize * 4 / 1000,
        2.0 * kMaxPopulation * layout::kGenomeSize * 4 / 1e9, kMaxPopulation));
  }
  MLIN_TAKE_POSITIVE(e, parent_fraction, g.parent_fraction,
                     "evolution.parent_fraction", 1);
  MLIN_TAKE(e, generations, g.generations, "evolution.generations", 1,
            kMaxGenerations);
  MLIN_TAKE(e, tasks_per_genome, g.tasks_per_genome,
            "evolution.tasks_per_genome", 1, 16);
  MLIN_TAKE(e, mutation_sd, g.mutation_sd, "evolution.mutation_sd", 0, kMaxSd);
  MLIN_TAKE_POSITIVE(e, mutation_decay, g.mutation_decay,
                     "evolution.mutation_decay", 1);
  MLIN_TAKE(e, mutation_sd_min, g.mutation_sd_min, "evolution.mutation_sd_min",
            0, kMaxSd);
  MLIN_TAKE(e, initial_learning_rate, g.init.initial_learning_rate,
            "evolution.initial_learning_rate", 0, kMaxLearningRate);
  MLIN_TAKE(e, lr_mutation_sd, g.lr_mutation_sd, "evolution.lr_mutation_sd", 0,
            kMaxSd);
  MLIN_TAKE_POSITIVE(e, initial_sigma, g.init.initial_sigma,
                     "evolution.initial_sigma", kMaxSd);
  if (e.has_lr_rule()) {
    auto rule = LearningRateRuleFromProto(e.lr_rule(), "evolution.lr_rule");
    if (!rule.ok()) return rule.status();
    g.lr_rule = *rule;
  }
  if (e.has_policy_init()) {
    auto init = PolicyInitFromProto(e.policy_init(), "evolution.policy_init");
    if (!init.ok()) return init.status();
    g.init.policy_init = *init;
  }
  if (p.has_keep_best_every()) g.keep_best_every = p.keep_best_every();
  MLIN_RETURN_IF_ERROR(Range("keep_best_every", g.keep_best_every, 1, 1000000));
  return x;
}

absl::StatusOr<LearningRateRule> LearningRateRuleFromProto(
    int value, absl::string_view field) {
  switch (value) {
    case v1::LEARNING_RATE_RULE_UNSPECIFIED:
    case v1::LEARNING_RATE_RULE_INHERITED:
      return LearningRateRule::kInherited;
    case v1::LEARNING_RATE_RULE_AUTHORS_CODE:
      return LearningRateRule::kAuthorsCode;
    case v1::LEARNING_RATE_RULE_PAPER_TEXT:
      return LearningRateRule::kPaperText;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, " = ", value,
                       " is not a known LearningRateRule (1 INHERITED, 2 "
                       "AUTHORS_CODE, 3 PAPER_TEXT)"));
  }
}

absl::StatusOr<PolicyInit> PolicyInitFromProto(int value,
                                               absl::string_view field) {
  switch (value) {
    case v1::POLICY_INIT_UNSPECIFIED:
    case v1::POLICY_INIT_DEFAULT:
      return PolicyInit::kDefault;
    case v1::POLICY_INIT_ORTHOGONAL:
      return PolicyInit::kOrthogonal;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, " = ", value,
                       " is not a known PolicyInit (1 DEFAULT, 2 ORTHOGONAL)"));
  }
}

v1::LearningRateRule ToProto(LearningRateRule rule) {
  switch (rule) {
    case LearningRateRule::kInherited:
      return v1::LEARNING_RATE_RULE_INHERITED;
    case LearningRateRule::kAuthorsCode:
      return v1::LEARNING_RATE_RULE_AUTHORS_CODE;
    case LearningRateRule::kPaperText:
      return v1::LEARNING_RATE_RULE_PAPER_TEXT;
  }
  return v1::LEARNING_RATE_RULE_UNSPECIFIED;
}

v1::PolicyInit ToProto(PolicyInit init) {
  return init == PolicyInit::kOrthogonal ? v1::POLICY_INIT_ORTHOGONAL
                                         : v1::POLICY_INIT_DEFAULT;
}

}  // namespace mlin
