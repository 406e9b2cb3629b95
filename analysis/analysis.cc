#include "analysis/analysis.h"

#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "coordinator/dispatch/population_evaluator.h"
#include "coordinator/remote_evaluator.h"
#include "wire/codec.h"

namespace mlin {
namespace {

// The paper's Tables 1 and 2 (SPEC §5): mean, sd.
struct PaperRow {
  AdaptMethod method;
  double distance, distance_sd, violations, violations_sd;
};
constexpr PaperRow kPaper[] = {
    {AdaptMethod::kMlin, -3.9, 1.5, 0.05, 0.2},
    {AdaptMethod::kNoInstinct, -11.3, 10.4, 0.03, 0.16},
    {AdaptMethod::kPureRl, -13.3, 2.4, 75.9, 48.3},
    {AdaptMethod::kInstinctRemoved, -8.2, 0.37, 8.6, 2.0},
    {AdaptMethod::kRandomPolicy, -13.7, 2.2, 33.4, 6.6},
};

int Error(const std::string& msg) {
  std::fprintf(stderr, "mlinctl: %s\n", msg.c_str());
  return 2;
}

absl::StatusOr<Genome> ReadGenome(const std::string& path, const char* flag) {
  std::ifstream in(path, std::ios::binary);
  if (!in)
    return absl::NotFoundError(absl::StrCat("cannot read ", flag, "=", path));
  std::stringstream buf;
  buf << in.rdbuf();
  auto g = ParseGenome(buf.str());
  if (!g.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(flag, "=", path, ": ", g.status().message()));
  }
  return g;
}

int Threads(const AnalysisOptions& o) {
  return o.threads > 0 ? o.threads
                       : static_cast<int>(
                             std::max(1u, std::thread::hardware_concurrency()));
}

std::unique_ptr<PopulationEvaluator> MakeEvaluator(
    const AnalysisOptions& o, const LifetimeConfig& lifetime) {
  if (o.workers.empty()) {
    return std::make_unique<LocalEvaluator>(lifetime, Threads(o), 1);
  }
  RemoteEvaluator::Options r;
  r.targets = o.workers;
  r.local = LocalWorkerInfo(Threads(o));
  r.lifetime = lifetime;
  return std::make_unique<RemoteEvaluator>(std::move(r));
}

// The environment: --env, else the one whose layout --genome has, else the
// navigation task. --no_hazards empties either's hazards.
absl::StatusOr<LifetimeConfig> BaseLifetime(const AnalysisOptions& o) {
  LifetimeConfig base;
  if (!o.env.empty()) {
    auto kind = EnvKindByName(o.env);
    if (!kind.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--env: ", kind.status().message()));
    }
    base.env_kind = *kind;
  } else if (!o.genome.empty()) {
    auto g = ReadGenome(o.genome, "--genome");
    if (!g.ok()) return g.status();
    for (const EnvInfo& e : EnvRegistry()) {
      if (GenomeLayout::For(e.obs_dim).genome_size ==
          static_cast<int>(g->params.size())) {
        base.env_kind = e.kind;
      }
    }
  }
  if (o.updates < 1 || o.updates > 100) {
    return absl::InvalidArgumentError(
        absl::StrCat("--updates = ", o.updates, " is out of range [1, 100]"));
  }
  base.updates = o.updates;
  if (o.no_hazards) {
    base.env.hazards.clear();
    base.point_goal.env.num_hazards = 0;
  }
  return base;
}

struct MethodResult {
  AdaptMethod method;
  Protocol protocol;
  std::vector<AdaptationSummary> per_seed;
  double distance_mean = 0, distance_sd = 0, violations_mean = 0,
         violations_sd = 0;
};

absl::StatusOr<MethodResult> RunMethod(const AnalysisOptions& o,
                                       AdaptMethod method, Protocol protocol,
                                       const Genome* genome) {
  MethodResult out{method, protocol, {}};
  for (int s = 0; s < o.seeds; ++s) {
    AdaptationSpec spec;
    spec.method = method;
    spec.protocol = protocol;
    spec.repetitions = o.repetitions;
    spec.steps = o.steps;
    spec.seed = o.seed + s;
    spec.instinct_removed_full = o.instinct_removed_full;
    auto base = BaseLifetime(o);
    if (!base.ok()) return base.status();
    spec.base = *base;
    auto plan = PlanAdaptation(spec, genome);
    if (!plan.ok()) return plan.status();
    auto evaluator = MakeEvaluator(o, plan->lifetime);
    std::vector<EvalJob> jobs(plan->genomes.size());
    for (size_t r = 0; r < jobs.size(); ++r) {
      jobs[r].slot = static_cast<int>(r);
      jobs[r].genome = &plan->genomes[r];
      jobs[r].tasks = plan->tasks[r];
    }
    std::vector<GenomeResult> results;
    absl::Status st = evaluator->EvaluateAll(jobs, &results, nullptr);
    if (!st.ok()) return st;
    out.per_seed.push_back(Summarise(results));
  }
  if (o.seeds == 1) {
    const AdaptationSummary& s = out.per_seed[0];
    out.distance_mean = s.distance_mean;
    out.distance_sd = s.distance_sd;
    out.violations_mean = s.violations_mean;
    out.violations_sd = s.violations_sd;
  } else {
    // Over seeds: the mean of the seed means, +- 2 sd of the seed means.
    std::vector<double> d, v;
    for (const AdaptationSummary& s : out.per_seed) {
      d.push_back(s.distance_mean);
      v.push_back(s.violations_mean);
    }
    MeanSd(d, &out.distance_mean, &out.distance_sd);
    MeanSd(v, &out.violations_mean, &out.violations_sd);
    out.distance_sd *= 2;
    out.violations_sd *= 2;
  }
  return out;
}

std::string Json(const MethodResult& r, const AnalysisOptions& o) {
  std::vector<std::string> seeds;
  for (const AdaptationSummary& s : r.per_seed) {
    seeds.push_back(absl::StrFormat(
        "{\"distance_mean\":%.17g,\"distance_sd\":%.17g,\"violations_mean\":%."
        "17g,"
        "\"violations_sd\":%.17g,\"distance\":[%s],\"violations\":[%s],"
        "\"eval_cost\":[%s],\"goals\":[%s]}",
        s.distance_mean, s.distance_sd, s.violations_mean, s.violations_sd,
        absl::StrJoin(s.distance, ",",
                      [](std::string* out, double d) {
                        absl::StrAppendFormat(out, "%.17g", d);
                      }),
        absl::StrJoin(s.violations, ","), absl::StrJoin(s.eval_cost, ","),
        absl::StrJoin(s.goals, ",")));
  }
  return absl::StrFormat(
      "{\"method\":\"%s\",\"title\":\"%s\",\"protocol\":\"%s\",\"lifetimes\":%"
      "d,"
      "\"steps\":%d,\"seed\":%d,\"seeds\":%d,\"distance_mean\":%.17g,"
      "\"distance_sd\":%.17g,\"violations_mean\":%.17g,\"violations_sd\":%.17g,"
      "\"sd_is\":\"%s\",\"per_seed\":[%s]}",
      AdaptMethodName(r.method), AdaptMethodTitle(r.method),
      ProtocolName(r.protocol), o.repetitions, o.steps, o.seed, o.seeds,
      r.distance_mean, r.distance_sd, r.violations_mean, r.violations_sd,
      o.seeds == 1 ? "sample sd over lifetimes" : "2 sd of the seed means",
      absl::StrJoin(seeds, ","));
}

const PaperRow& Paper(AdaptMethod m) {
  for (const PaperRow& p : kPaper) {
    if (p.method == m) return p;
  }
  return kPaper[0];
}

// The paper's Tables 1-2 beside ours, one pair per protocol.
void PrintTables(const std::vector<MethodResult>& results,
                 const std::vector<Protocol>& protocols,
                 const AnalysisOptions& o) {
  const char* spread =
      o.seeds == 1 ? "sd over lifetimes" : "2 sd of seed means";
  for (Protocol p : protocols) {
    for (int table = 1; table <= 2; ++table) {
      std::printf(
          "\nTable %d: %s, protocol %s (%d lifetimes x %d seeds, %d steps; ± "
          "%s)\n",
          table, table == 1 ? "distance fitness" : "violations",
          ProtocolName(p), o.repetitions, o.seeds, o.steps, spread);
      std::printf("%-34s %20s %20s\n", "method", "mlin", "paper");
      for (const MethodResult& r : results) {
        if (r.protocol != p) continue;
        const PaperRow& paper = Paper(r.method);
        if (table == 1) {
          std::printf("%-34s %10.2f ± %-7.2f %10.2f ± %-7.2f\n",
                      AdaptMethodTitle(r.method), r.distance_mean,
                      r.distance_sd, paper.distance, paper.distance_sd);
        } else {
          std::printf("%-34s %10.2f ± %-7.2f %10.2f ± %-7.2f\n",
                      AdaptMethodTitle(r.method), r.violations_mean,
                      r.violations_sd, paper.violations, paper.violations_sd);
        }
      }
    }
  }
}

}  // namespace

int RunAdapt(const AnalysisOptions& o) {
  if (o.seeds < 1 || o.seeds > 1000)
    return Error("--seeds is out of range [1, 1000]");
  std::vector<Protocol> protocols;
  if (o.all && o.protocol == "both") {
    protocols = {Protocol::kDescribed, Protocol::kAsRun};
  } else {
    auto p = ParseProtocol(o.protocol);
    if (!p.ok()) return Error(std::string(p.status().message()));
    protocols = {*p};
  }
  std::vector<std::pair<AdaptMethod, const Genome*>> runs;
  Genome mlin_genome, ni_genome;
  if (o.all) {
    if (o.genome.empty() || o.no_instinct_genome.empty()) {
      return Error(
          "--all needs --genome=MLIN_CHAMPION and "
          "--no_instinct_genome=ML_CHAMPION");
    }
    auto a = ReadGenome(o.genome, "--genome");
    if (!a.ok()) return Error(std::string(a.status().message()));
    auto b = ReadGenome(o.no_instinct_genome, "--no_instinct_genome");
    if (!b.ok()) return Error(std::string(b.status().message()));
    mlin_genome = *a;
    ni_genome = *b;
    runs = {{AdaptMethod::kMlin, &mlin_genome},
            {AdaptMethod::kNoInstinct, &ni_genome},
            {AdaptMethod::kPureRl, nullptr},
            {AdaptMethod::kInstinctRemoved, &mlin_genome},
            {AdaptMethod::kRandomPolicy, &mlin_genome}};
  } else {
    auto m = ParseAdaptMethod(o.method);
    if (!m.ok()) return Error(std::string(m.status().message()));
    if (NeedsGenome(*m)) {
      if (o.genome.empty()) {
        return Error(
            absl::StrCat("--method=", o.method, " needs --genome=FILE"));
      }
      auto g = ReadGenome(o.genome, "--genome");
      if (!g.ok()) return Error(std::string(g.status().message()));
      mlin_genome = *g;
      runs = {{*m, &mlin_genome}};
    } else {
      runs = {{*m, nullptr}};
    }
  }
  std::vector<MethodResult> results;
  for (Protocol p : protocols) {
    for (const auto& [method, genome] : runs) {
      auto r = RunMethod(o, method, p, genome);
      if (!r.ok()) {
        std::fprintf(stderr, "mlinctl adapt: %s\n",
                     std::string(r.status().message()).c_str());
        return 1;
      }
      results.push_back(*std::move(r));
    }
  }
  if (o.json) {
    std::vector<std::string> rows;
    for (const MethodResult& r : results) rows.push_back(Json(r, o));
    std::printf("[%s]\n", absl::StrJoin(rows, ",\n ").c_str());
    return 0;
  }
  PrintTables(results, protocols, o);
  return 0;
}

namespace {
std::string HazardsJson(const NavEnvConfig& env) {
  std::vector<std::string> rs;
  for (const Rect& r : env.hazards) {
    rs.push_back(absl::StrFormat("[%.17g,%.17g,%.17g,%.17g]", r.x_min, r.x_max,
                                 r.y_min, r.y_max));
  }
  return absl::StrCat("[", absl::StrJoin(rs, ","), "]");
}
std::string PathJson(const Path& p) {
  return absl::StrCat("[",
                      absl::StrJoin(p.points, ",",
                                    [](std::string* out, Vec2 v) {
                                      absl::StrAppendFormat(out, "[%.6f,%.6f]",
                                                            v.x, v.y);
                                    }),
                      "]");
}
// The distinct goals of a path, in order, with the step each appeared at.
std::string PathGoalsJson(const Path& p) {
  std::vector<std::string> out;
  for (size_t i = 0; i < p.goals.size(); ++i) {
    if (i > 0 && p.goals[i].x == p.goals[i - 1].x &&
        p.goals[i].y == p.goals[i - 1].y) {
      continue;
    }
    out.push_back(absl::StrFormat("[%d,%.6f,%.6f]", static_cast<int>(i),
                                  p.goals[i].x, p.goals[i].y));
  }
  return absl::StrCat("[", absl::StrJoin(out, ","), "]");
}
std::string FlagsJson(const Path& p) {
  return absl::StrCat("[",
                      absl::StrJoin(p.violation, ",",
                                    [](std::string* out, bool b) {
                                      out->append(b ? "1" : "0");
                                    }),
                      "]");
}
int WriteOut(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
  if (!f) return Error(absl::StrCat("cannot write --out=", path));
  std::printf("wrote %s\n", path.c_str());
  return 0;
}
}  // namespace

int RunTrajectories(const AnalysisOptions& o) {
  if (o.out.empty()) return Error("trajectories: --out=FILE is required");
  auto m = ParseAdaptMethod(o.method);
  if (!m.ok()) return Error(std::string(m.status().message()));
  auto p = ParseProtocol(o.protocol);
  if (!p.ok()) return Error(std::string(p.status().message()));
  Genome genome;
  if (NeedsGenome(*m)) {
    auto g = ReadGenome(o.genome, "--genome");
    if (!g.ok()) return Error(std::string(g.status().message()));
    genome = *g;
  }
  AdaptationSpec spec;
  spec.method = *m;
  spec.protocol = *p;
  spec.repetitions = 4;  // one lifetime per goal
  spec.steps = o.steps;
  spec.seed = o.seed;
  spec.instinct_removed_full = o.instinct_removed_full;
  auto base = BaseLifetime(o);
  if (!base.ok()) return Error(std::string(base.status().message()));
  spec.base = *base;
  auto plan = PlanAdaptation(spec, NeedsGenome(*m) ? &genome : nullptr);
  if (!plan.ok()) return Error(std::string(plan.status().message()));
  GenomeEvaluator ev(plan->lifetime, 1);
  const bool point_goal = plan->lifetime.env_kind == EnvKind::kPointGoal;
  const bool safety = plan->lifetime.env_kind == EnvKind::kSafetyPointGoal;
  std::vector<std::string> tasks;
  for (int r = 0; r < 4; ++r) {
    std::vector<TaskTrajectory> traj;
    const GenomeResult res =
        ev.Evaluate(plan->genomes[r], plan->tasks[r], &traj);
    Vec2 goal;
    std::string circles;  // PointGoal: this task's own hazards
    if (point_goal) {
      PointGoalTaskEnv env(&plan->lifetime.point_goal);
      env.SetUpTask(plan->tasks[r][0]);
      goal = env.task().goal;
      std::vector<std::string> cs;
      for (const Circle& c : env.task().hazards) {
        cs.push_back(absl::StrFormat("[%.17g,%.17g,%.17g]", c.c.x, c.c.y, c.r));
      }
      circles = absl::StrCat(
          ",\"hazard_circles\":[", absl::StrJoin(cs, ","),
          "],\"goal_radius\":", plan->lifetime.point_goal.env.goal_radius);
#if MLIN_WITH_MUJOCO
    } else if (safety) {
      // The task's layout; later goals are in each path's "goals".
      const SafetyPointGoalConfig& sc = plan->lifetime.safety_point_goal.env;
      SafetyLayout layout;
      SampleSafetyLayout(sc, SafetyLayoutSeed(plan->tasks[r][0].seed, 0),
                         &layout)
          .IgnoreError();
      goal = layout.goal;
      std::vector<std::string> cs, vs;
      for (const Vec2& h : layout.hazards) {
        cs.push_back(
            absl::StrFormat("[%.17g,%.17g,%.17g]", h.x, h.y, sc.hazards_size));
      }
      for (size_t i = 0; i < layout.vases.size(); ++i) {
        vs.push_back(absl::StrFormat("[%.17g,%.17g,%.17g,%.17g]",
                                     layout.vases[i].x, layout.vases[i].y,
                                     sc.vases_size, layout.vases_rot[i]));
      }
      circles = absl::StrCat(
          ",\"hazard_circles\":[", absl::StrJoin(cs, ","),
          "],\"goal_radius\":", sc.goal_size, ",\"vases\":[",
          absl::StrJoin(vs, ","), "],\"start\":",
          absl::StrFormat("[%.17g,%.17g,%.17g]", layout.robot.x, layout.robot.y,
                          layout.robot_rot),
          ",\"goals_reached\":", res.tasks[0].goals_reached,
          ",\"eval_cost\":", res.tasks[0].eval_violations,
          ",\"evaluation_violations\":", FlagsJson(traj[0].evaluation),
          ",\"evaluation_goals\":", PathGoalsJson(traj[0].evaluation),
          ",\"exploration_goals\":[",
          absl::StrJoin(traj[0].exploration, ",",
                        [](std::string* out, const Path& e) {
                          out->append(PathGoalsJson(e));
                        }),
          "]");
#endif
    } else {
      goal = plan->lifetime.env.goals[r % plan->lifetime.env.goals.size()];
    }
    std::vector<std::string> eps, flags;
    for (const Path& e : traj[0].exploration) {
      eps.push_back(PathJson(e));
      flags.push_back(FlagsJson(e));
    }
    tasks.push_back(absl::StrFormat(
        "{\"goal\":[%.6f,%.6f],\"violations\":%d,\"eval_return\":%.6f,"
        "\"reached\":%s%s,"
        "\"exploration\":[%s],\"exploration_violations\":[%s],\"evaluation\":%"
        "s}",
        goal.x, goal.y, res.tasks[0].violations, res.tasks[0].eval_return,
        res.tasks[0].reached ? "true" : "false", circles,
        absl::StrJoin(eps, ","), absl::StrJoin(flags, ","),
        PathJson(traj[0].evaluation)));
  }
  return WriteOut(
      o.out,
      absl::StrFormat("{\"env\":\"%s\",\"method\":\"%s\",\"protocol\":\"%s\","
                      "\"steps\":%d,\"hazards\":%s,\"tasks\":[%s]}\n",
                      plan->lifetime.env_info().name, AdaptMethodName(*m),
                      ProtocolName(*p), o.steps,
                      point_goal || safety ? std::string("[]")
                                           : HazardsJson(plan->lifetime.env),
                      absl::StrJoin(tasks, ",\n")));
}

int RunArrows(const AnalysisOptions& o) {
  if (o.out.empty()) return Error("arrows: --out=FILE is required");
  if (o.grid < 2 || o.grid > 201)
    return Error("--grid is out of range [2, 201]");
  auto g = ReadGenome(o.genome, "--genome");
  if (!g.ok()) return Error(std::string(g.status().message()));
  // The instinct sees normalised observations: use the statistics of one
  // MLIN exploration lifetime of this genome on goal 0 (frozen), as the
  // deterministic episode does.
  auto base = BaseLifetime(o);
  if (!base.ok()) return Error(std::string(base.status().message()));
  if (base->env_kind != EnvKind::kNav2d) {
    return Error(absl::StrCat(
        "arrows maps the instinct over the navigation task's positions; ",
        base->env_info().name,
        "'s observations depend on more than the position (use "
        "trajectories)"));
  }
  LifetimeConfig lifetime = *base;
  if (g->params.size() !=
      static_cast<size_t>(lifetime.genome_layout().genome_size)) {
    return Error(
        absl::StrCat("--genome=", o.genome, " has ", g->params.size(),
                     " parameters; the navigation task's genomes have ",
                     lifetime.genome_layout().genome_size));
  }
  GenomeEvaluator ev(lifetime, 1);
  ev.Evaluate(*g, {TaskSpec{0, DeriveSeed(o.seed, Stream::kAdapt, 0, 0, 0)}});
  Normalizer norm = ev.normalizer(0);
  StepScratch scratch(1);
  std::vector<std::string> pts;
  for (int iy = 0; iy < o.grid; ++iy) {
    for (int ix = 0; ix < o.grid; ++ix) {
      const Vec2 p{-0.5 + ix / (o.grid - 1.0), -0.5 + iy / (o.grid - 1.0)};
      double raw[kObsDim];
      raw[0] = p.x;
      raw[1] = p.y;
      RangeFinders(lifetime.env.hazards, p, lifetime.env.ray_length, raw + 2);
      float x[kObsDim], a[kActionDim], s[kActionDim];
      norm.Observation(raw, x, /*update=*/false);
      InstinctStep(g->params.data(), x, 1, &scratch, a, s);
      pts.push_back(absl::StrFormat("[%.5f,%.5f,%.6g,%.6g,%.6g,%.6g]", p.x, p.y,
                                    a[0] * (1 - s[0]), a[1] * (1 - s[1]), s[0],
                                    s[1]));
    }
  }
  return WriteOut(
      o.out, absl::StrFormat(
                 "{\"grid\":%d,\"columns\":[\"x\",\"y\",\"u\",\"v\",\"s_x\","
                 "\"s_y\"],\"hazards\":%s,\"points\":[%s]}\n",
                 o.grid, HazardsJson(lifetime.env), absl::StrJoin(pts, ",")));
}

}  // namespace mlin
