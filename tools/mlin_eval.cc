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

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "Evaluate one MLIN genome and print its lifetimes.");
  mlin::ParseFlags(argc, argv);
  if (absl::GetFlag(FLAGS_numerics)) {
    const auto kind = mlin::EnvKindByName(absl::GetFlag(FLAGS_env));
    if (!kind.ok()) {
      std::fprintf(stderr, "--env: %s\n",
                   std::string(kind.status().message()).c_str());
      return 2;
    }
    std::printf("%016llx\n",
                static_cast<unsigned long long>(mlin::EnvFingerprint(*kind)));
    return 0;
  }
  const int steps = absl::GetFlag(FLAGS_steps);
  const int tasks = absl::GetFlag(FLAGS_tasks);
  if (steps < 2 || steps > 100000) {
    std::fprintf(stderr, "--steps=%d is out of range [2, 100000]\n", steps);
    return 2;
  }
  if (tasks < 1 || tasks > 16) {
    std::fprintf(stderr, "--tasks=%d is out of range [1, 16]\n", tasks);
    return 2;
  }
  const uint64_t seed = absl::GetFlag(FLAGS_seed);
  const auto kind = mlin::EnvKindByName(absl::GetFlag(FLAGS_env));
  if (!kind.ok()) {
    std::fprintf(stderr, "--env: %s\n",
                 std::string(kind.status().message()).c_str());
    return 2;
  }
  mlin::LifetimeConfig config;
  config.env_kind = *kind;
  const mlin::GenomeLayout layout = config.genome_layout();
  mlin::Genome genome;
  if (const std::string path = absl::GetFlag(FLAGS_genome); !path.empty()) {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      std::fprintf(stderr, "cannot read --genome=%s\n", path.c_str());
      return 2;
    }
    std::stringstream buf;
    buf << in.rdbuf();
    auto parsed = mlin::ParseGenome(buf.str());
    if (!parsed.ok()) {
      std::fprintf(stderr, "--genome=%s: %s\n", path.c_str(),
                   std::string(parsed.status().message()).c_str());
      return 2;
    }
    genome = *std::move(parsed);
    if (genome.params.size() != static_cast<size_t>(layout.genome_size)) {
      std::fprintf(stderr,
                   "--genome=%s has %zu parameters; --env=%s needs %d "
                   "(observation size %d): name the genome's environment\n",
                   path.c_str(), genome.params.size(), config.env_info().name,
                   layout.genome_size, layout.obs_dim);
      return 2;
    }
  } else {
    mlin::Rng rng(mlin::DeriveSeed(seed, mlin::Stream::kInit, 0, 0, 0));
    mlin::GenomeInitConfig init;
    init.obs_dim = layout.obs_dim;
    init.initial_sigma = config.env_info().default_initial_sigma;
    genome = mlin::InitGenome(init, rng);
  }

  config.exploration_steps = steps;
  if (absl::GetFlag(FLAGS_no_hazards)) {
    config.env.hazards.clear();
    config.point_goal.env.num_hazards = 0;
  }
  mlin::GenomeEvaluator evaluator(config, tasks);
  std::vector<mlin::TaskSpec> specs;
  for (int k = 0; k < tasks; ++k) {
    specs.push_back(
        {k, mlin::DeriveSeed(seed, mlin::Stream::kLifetime, 0, 0, k)});
  }
  const mlin::GenomeResult r = evaluator.Evaluate(genome, specs);
  std::printf("%-5s %-16s %10s %10s %10s %9s %8s\n", "task", "goal", "fitness",
              "R_eval", "violations", "episodes", "reached");
  for (int k = 0; k < tasks; ++k) {
    const mlin::TaskResult& t = r.tasks[k];
    mlin::Vec2 g = config.env.goals[k % config.env.goals.size()];
    if (config.env_kind == mlin::EnvKind::kPointGoal) {
      mlin::PointGoalTaskEnv env(&config.point_goal);
      env.SetUpTask(specs[k]);
      g = env.task().goal;
    }
    std::printf("%-5d (%+.2f, %+.2f)   %10.3f %10.3f %10d %9d %8s\n", k, g.x,
                g.y, t.fitness, t.eval_return, t.violations, t.episodes,
                t.reached ? "yes" : "no");
  }
  const mlin::EvaluatorTimings& tm = evaluator.timings();
  std::printf(
      "genome fitness %.4f  (%.1f ms: explore %.1f, PPO %.1f)\n", r.fitness,
      1e3 * (tm.explore_seconds + tm.update_seconds + tm.evaluate_seconds),
      1e3 * tm.explore_seconds, 1e3 * tm.update_seconds);
  return 0;
}
