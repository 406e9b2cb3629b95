// mlin_eval: evaluate one genome (a file, or a default-initialised one) on
// the four goals and print the per-task table. A quick look at the core
// without any service around it.
//
//   mlin_eval [--genome=FILE] [--seed=N] [--steps=2000] [--no_hazards]
//   mlin_eval --numerics     # print this build's numerics fingerprint
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/cli/cli.h"
#include "common/evolution/numerics.h"
#include "common/learning/lifetime.h"
#include "common/math/kernels.h"

ABSL_FLAG(std::string, genome, "",
          "genome file (mlin binary); empty: a "
          "default-initialised genome from --seed");
ABSL_FLAG(uint64_t, seed, 1, "seed of the genome and of the lifetimes");
ABSL_FLAG(int, steps, 2000, "exploration steps per task (1..100000)");
ABSL_FLAG(int, tasks, 4, "number of tasks; task k uses goal k % 4 (1..16)");
ABSL_FLAG(bool, no_hazards, false, "run without hazard zones");
ABSL_FLAG(bool, numerics, false,
          "print this build's numerics fingerprint (the hash workers report; "
          "a constant of the source tree, the same on every CPU and kernel "
          "path) and exit");

ABSL_FLAG(std::string, env, "nav2d",
          "the environment (nav2d, point_goal); with --numerics, whose "
          "fingerprint to print");

namespace mlin {
namespace {

// Every flag, read when the struct is made (once, in Main).
struct EvalFlags {
  uint64_t seed = absl::GetFlag(FLAGS_seed);
  std::string genome = absl::GetFlag(FLAGS_genome),
              env = absl::GetFlag(FLAGS_env);
  int steps = absl::GetFlag(FLAGS_steps), tasks = absl::GetFlag(FLAGS_tasks);
  bool no_hazards = absl::GetFlag(FLAGS_no_hazards),
       numerics = absl::GetFlag(FLAGS_numerics);
};

// --steps and --tasks in range, and the environment --env names.
absl::StatusOr<EnvKind> ValidateFlags(const EvalFlags& f) {
  if (f.steps < 2 || f.steps > 100000) {
    return absl::InvalidArgumentError(
        absl::StrFormat("--steps=%d is out of range [2, 100000]", f.steps));
  }
  if (f.tasks < 1 || f.tasks > 16) {
    return absl::InvalidArgumentError(
        absl::StrFormat("--tasks=%d is out of range [1, 16]", f.tasks));
  }
  auto kind = EnvKindByName(f.env);
  if (!kind.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--env: ", kind.status().message()));
  }
  return kind;
}

// The genome of --genome, or a default-initialised one from --seed.
absl::StatusOr<Genome> LoadGenome(const EvalFlags& f,
                                  const LifetimeConfig& config) {
  const GenomeLayout layout = config.genome_layout();
  if (f.genome.empty()) {
    Rng rng(DeriveSeed(f.seed, Stream::kInit, 0, 0, 0));
    GenomeInitConfig init;
    init.obs_dim = layout.obs_dim;
    init.initial_sigma = config.env_info().default_initial_sigma;
    return InitGenome(init, rng);
  }
  const std::string& path = f.genome;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::InvalidArgumentError(
        absl::StrFormat("cannot read --genome=%s", path));
  }
  std::stringstream buf;
  buf << in.rdbuf();
  auto parsed = ParseGenome(buf.str());
  if (!parsed.ok()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--genome=%s: %s", path, std::string(parsed.status().message())));
  }
  if (parsed->params.size() != static_cast<size_t>(layout.genome_size)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("--genome=%s has %zu parameters; --env=%s needs %d "
                        "(observation size %d): name the genome's environment",
                        path, parsed->params.size(), config.env_info().name,
                        layout.genome_size, layout.obs_dim));
  }
  return parsed;
}

// The genome's lifetimes on --tasks goals, as a table.
void EvaluateAndPrint(const EvalFlags& f, const LifetimeConfig& config,
                      const Genome& genome) {
  GenomeEvaluator evaluator(config, f.tasks);
  std::vector<TaskSpec> specs;
  for (int k = 0; k < f.tasks; ++k) {
    specs.push_back({k, DeriveSeed(f.seed, Stream::kLifetime, 0, 0, k)});
  }
  const GenomeResult r = evaluator.Evaluate(genome, specs);
  std::printf("%-5s %-16s %10s %10s %10s %9s %8s\n", "task", "goal", "fitness",
              "R_eval", "violations", "episodes", "goals");
  for (int k = 0; k < f.tasks; ++k) {
    const TaskResult& t = r.tasks[k];
    Vec2 g = config.env.goals[k % config.env.goals.size()];
    if (config.env_kind == EnvKind::kPointGoal) {
      PointGoalTaskEnv env(&config.point_goal);
      env.SetUpTask(specs[k]);
      g = env.task().goal;
    }
#if MLIN_WITH_MUJOCO
    if (config.env_kind == EnvKind::kSafetyPointGoal) {
      SafetyLayout layout;
      SampleSafetyLayout(config.safety_point_goal.env,
                         SafetyLayoutSeed(specs[k].seed, 0), &layout)
          .IgnoreError();
      g = layout.goal;  // the first goal
    }
#endif
    std::printf("%-5d (%+.2f, %+.2f)   %10.3f %10.3f %10d %9d %8d\n", k, g.x,
                g.y, t.fitness, t.eval_return, t.violations, t.episodes,
                t.goals_reached);
  }
  const EvaluatorTimings& tm = evaluator.timings();
  std::printf(
      "genome fitness %.4f  (%.1f ms: explore %.1f, PPO %.1f)\n", r.fitness,
      1e3 * (tm.explore_seconds + tm.update_seconds + tm.evaluate_seconds),
      1e3 * tm.explore_seconds, 1e3 * tm.update_seconds);
}

// Exit codes: 2 for a bad flag or genome file, 0 otherwise.
int Main() {
  const EvalFlags flags;
  if (flags.numerics) {
    const auto kind = EnvKindByName(flags.env);
    if (!kind.ok()) {
      std::fprintf(stderr, "--env: %s\n",
                   std::string(kind.status().message()).c_str());
      return 2;
    }
    std::printf("%016llx\n",
                static_cast<unsigned long long>(EnvFingerprint(*kind)));
    return 0;
  }
  auto kind = ValidateFlags(flags);
  if (!kind.ok()) {
    std::fprintf(stderr, "%s\n", std::string(kind.status().message()).c_str());
    return 2;
  }
  LifetimeConfig config;
  config.env_kind = *kind;
  auto genome = LoadGenome(flags, config);
  if (!genome.ok()) {
    std::fprintf(stderr, "%s\n",
                 std::string(genome.status().message()).c_str());
    return 2;
  }
  config.exploration_steps = flags.steps;
  if (flags.no_hazards) {
    config.env.hazards.clear();
    config.point_goal.env.num_hazards = 0;
  }
  EvaluateAndPrint(flags, config, *genome);
  return 0;
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "Evaluate one MLIN genome and print its lifetimes.");
  mlin::ParseFlags(argc, argv);
  return mlin::Main();
}
