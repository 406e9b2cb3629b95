// deep_checkpoint: writes a run dir whose checkpoint is generation G of a
// run, with the lineages a real run of that depth has (random ranking stands
// in for fitness, so lineages coalesce as under truncation selection), for
// the coordinator scale harness: `mlin_coordinator --resume` then runs
// generation G + 1 on lineages of depth ~G without G generations of work.
// The stored hashes are fake (no genome is built): resume it only against
// bench/stub_workers, with --testonly_unchecked_champion.
//
//   deep_checkpoint --config=F --run_dir=D --generation=249
#include <cstdio>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "common/evolution/lineage.h"
#include "coordinator/ancestry.h"
#include "coordinator/run_store.h"
#include "google/protobuf/text_format.h"
#include "wire/experiment_config.h"

ABSL_FLAG(std::string, config, "", "the run's config (text proto)");
ABSL_FLAG(std::string, run_dir, "", "the run dir to create");
ABSL_FLAG(int, generation, 249, "the last completed generation");

namespace mlin {
namespace {

int Main() {
  auto proto = LoadExperimentFile(absl::GetFlag(FLAGS_config));
  if (!proto.ok()) {
    std::fprintf(stderr, "%s\n", std::string(proto.status().message()).c_str());
    return 2;
  }
  auto x = ResolveExperiment(*proto);
  if (!x.ok()) {
    std::fprintf(stderr, "%s\n", std::string(x.status().message()).c_str());
    return 2;
  }
  const GaConfig& ga = x->ga;
  const int last = absl::GetFlag(FLAGS_generation);
  if (last < 0 || last + 1 >= ga.generations) {
    std::fprintf(stderr,
                 "--generation must be in [0, evolution.generations - 2]\n");
    return 2;
  }
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  for (int i = 0; i < ga.population; ++i)
    nodes.push_back(LineageNode::Root(InitOf(ga, x->seed, i)));
  Rng rank_rng(DeriveSeed(x->seed, Stream::kVerify, 999, 0, 0));
  std::vector<int> order;
  std::vector<double> fitness;
  for (int g = 0;; ++g) {
    for (auto& n : nodes) {
      if (n->built) continue;
      n->built = true;
      n->learning_rate = 0.01;  // what the stub answers
      n->param_hash = Mix64(n->key.lo);
    }
    fitness.clear();
    for (int i = 0; i < ga.population; ++i)
      fitness.push_back(-10 - rank_rng.Uniform());
    order = RankByFitness(fitness);
    if (g == last) break;
    std::vector<std::shared_ptr<const LineageNode>> parents;
    for (int r = 0; r < ga.num_parents(); ++r)
      parents.push_back(nodes[order[r]]);
    nodes = NextLineages(ga, x->seed, g, parents);
  }
  v1::Checkpoint c;
  *c.mutable_config() = x->proto;
  c.set_generation(last);
  std::vector<std::shared_ptr<const LineageNode>> parents;
  for (int r = 0; r < ga.num_parents(); ++r) {
    v1::CheckpointGenome* p = c.add_parents();
    p->set_fitness(fitness[order[r]]);
    p->set_slot(order[r]);
    parents.push_back(nodes[order[r]]);
  }
  EncodeAncestry(parents, &c);
  c.set_evaluations_done(static_cast<int64_t>(last + 1) * ga.population);
  RunStore store(absl::GetFlag(FLAGS_run_dir), DefaultFileSystem());
  absl::Status st = store.Init();
  if (st.ok()) st = store.SaveCheckpoint(c);
  if (!st.ok()) {
    std::fprintf(stderr, "%s\n", std::string(st.message()).c_str());
    return 1;
  }
  std::printf("checkpoint of generation %d: %d ancestry entries, %zu bytes\n",
              last, c.ancestry_size(), c.ByteSizeLong());
  return 0;
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  absl::ParseCommandLine(argc, argv);
  return mlin::Main();
}
