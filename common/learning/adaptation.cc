#include "common/learning/adaptation.h"

#include <cmath>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace mlin {

absl::StatusOr<AdaptMethod> ParseAdaptMethod(const std::string& n) {
  if (n == "mlin") return AdaptMethod::kMlin;
  if (n == "no_instinct") return AdaptMethod::kNoInstinct;
  if (n == "instinct_removed") return AdaptMethod::kInstinctRemoved;
  if (n == "random_policy") return AdaptMethod::kRandomPolicy;
  if (n == "pure_rl") return AdaptMethod::kPureRl;
  return absl::InvalidArgumentError(
      absl::StrCat("--method=", n,
                   " is not one of mlin, no_instinct, instinct_removed, "
                   "random_policy, pure_rl"));
}

absl::StatusOr<Protocol> ParseProtocol(const std::string& n) {
  if (n == "described") return Protocol::kDescribed;
  if (n == "as_run") return Protocol::kAsRun;
  return absl::InvalidArgumentError(
      absl::StrCat("--protocol=", n, " is not one of described, as_run"));
}

const char* AdaptMethodName(AdaptMethod m) {
  switch (m) {
    case AdaptMethod::kMlin:
      return "mlin";
    case AdaptMethod::kNoInstinct:
      return "no_instinct";
    case AdaptMethod::kInstinctRemoved:
      return "instinct_removed";
    case AdaptMethod::kRandomPolicy:
      return "random_policy";
    case AdaptMethod::kPureRl:
      return "pure_rl";
  }
  return "?";
}

const char* AdaptMethodTitle(AdaptMethod m) {
  switch (m) {
    case AdaptMethod::kMlin:
      return "MLIN";
    case AdaptMethod::kNoInstinct:
      return "Meta-learning without instincts";
    case AdaptMethod::kInstinctRemoved:
      return "MLIN, instinct removed";
    case AdaptMethod::kRandomPolicy:
      return "MLIN, random policy";
    case AdaptMethod::kPureRl:
      return "Pure RL";
  }
  return "?";
}

const char* ProtocolName(Protocol p) {
  return p == Protocol::kDescribed ? "described" : "as_run";
}

bool NeedsGenome(AdaptMethod m) { return m != AdaptMethod::kPureRl; }

namespace {

// Which action each phase of a lifetime takes under `spec`'s method (SPEC §5).
void SetActionModes(const AdaptationSpec& spec, LifetimeConfig* lifetime) {
  ActionMode explore = ActionMode::kInstinct, eval = ActionMode::kInstinct;
  switch (spec.method) {
    case AdaptMethod::kMlin:
    case AdaptMethod::kRandomPolicy:
      break;
    case AdaptMethod::kNoInstinct:
      explore = eval = ActionMode::kHalfPolicy;
      break;
    case AdaptMethod::kInstinctRemoved:
      explore = eval = spec.instinct_removed_full ? ActionMode::kPolicy
                                                  : ActionMode::kHalfPolicy;
      break;
    case AdaptMethod::kPureRl:
      explore = ActionMode::kPolicy;
      eval = spec.protocol == Protocol::kAsRun ? ActionMode::kInstinct
                                               : ActionMode::kPolicy;
      break;
  }
  lifetime->explore_action = explore;
  lifetime->eval_action = eval;
}

}  // namespace

absl::StatusOr<AdaptationPlan> PlanAdaptation(const AdaptationSpec& spec,
                                              const Genome* genome) {
  if (NeedsGenome(spec.method) && genome == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--method=", AdaptMethodName(spec.method), " needs --genome=FILE"));
  }
  if (spec.repetitions < 1 || spec.repetitions > 10000) {
    return absl::InvalidArgumentError(
        "--repetitions is out of range [1, 10000]");
  }
  if (spec.steps < 2 || spec.steps > 10000) {
    return absl::InvalidArgumentError("--steps is out of range [2, 10000]");
  }
  if (spec.steps % spec.base.updates != 0 ||
      spec.steps / spec.base.updates < 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--steps = ", spec.steps, " must divide into the lifetime's ",
        spec.base.updates, " updates (segments of at least 2 steps)"));
  }
  AdaptationPlan plan;
  plan.lifetime = spec.base;
  plan.lifetime.exploration_steps = spec.steps;
  SetActionModes(spec, &plan.lifetime);

  // The genome must have the environment's layout (SPEC §6).
  const GenomeLayout layout = spec.base.genome_layout();
  if (genome &&
      genome->params.size() != static_cast<size_t>(layout.genome_size)) {
    auto got = LayoutForParamCount(static_cast<int64_t>(genome->params.size()));
    return absl::InvalidArgumentError(absl::StrCat(
        "--genome has ", genome->params.size(), " parameters",
        got.ok() ? absl::StrCat(" (observation size ", got->obs_dim, ")") : "",
        "; the environment ", spec.base.env_info().name, " needs ",
        layout.genome_size, " (observation size ", layout.obs_dim,
        "): pass --env to name the genome's environment"));
  }
  // sigma 0.05, lr 0.01 (paper §Adaptation); other environments' own sigma
  // (common/env/env.h).
  GenomeInitConfig fresh;
  fresh.policy_init = spec.protocol == Protocol::kAsRun
                          ? PolicyInit::kOrthogonal
                          : PolicyInit::kDefault;
  fresh.obs_dim = layout.obs_dim;
  fresh.initial_sigma = spec.base.env_info().default_initial_sigma;
  const int num_goals = static_cast<int>(spec.base.env.goals.size());
  for (int r = 0; r < spec.repetitions; ++r) {
    Genome g;
    if (genome) {
      g = *genome;
    } else {
      g.params.assign(layout.genome_size, 0.0f);
    }
    if (spec.method == AdaptMethod::kRandomPolicy ||
        spec.method == AdaptMethod::kPureRl) {
      Rng policy_rng(DeriveSeed(spec.seed, Stream::kAdapt, 1, r, 0));
      InitPolicy(fresh, policy_rng, absl::MakeSpan(g.params));
      g.learning_rate = fresh.initial_learning_rate;
    }
    if (spec.method == AdaptMethod::kPureRl) {
      Rng instinct_rng(DeriveSeed(spec.seed, Stream::kAdapt, 2, r, 0));
      InitInstinct(instinct_rng, absl::MakeSpan(g.params), layout);
    }
    plan.genomes.push_back(std::move(g));
    plan.tasks.push_back({TaskSpec{
        r % num_goals, DeriveSeed(spec.seed, Stream::kAdapt, 0, r, 0)}});
  }
  return plan;
}

void MeanSd(const std::vector<double>& v, double* mean, double* sd) {
  double s = 0;
  for (double x : v) s += x;
  *mean = v.empty() ? 0 : s / v.size();
  double q = 0;
  for (double x : v) q += (x - *mean) * (x - *mean);
  *sd = v.size() > 1 ? std::sqrt(q / (v.size() - 1)) : 0.0;
}

AdaptationSummary Summarise(const std::vector<GenomeResult>& results) {
  AdaptationSummary s;
  std::vector<double> viol;
  for (const GenomeResult& r : results) {
    double d = 0;
    int v = 0, c = 0, g = 0;
    for (const TaskResult& t : r.tasks) {
      d += t.eval_return;
      v += t.violations;
      c += t.eval_violations;
      g += t.goals_reached;
    }
    s.distance.push_back(d);
    s.violations.push_back(v);
    s.eval_cost.push_back(c);
    s.goals.push_back(g);
    viol.push_back(v);
  }
  MeanSd(s.distance, &s.distance_mean, &s.distance_sd);
  MeanSd(viol, &s.violations_mean, &s.violations_sd);
  return s;
}

}  // namespace mlin
