// Writes the seed corpus of the fuzzers (tests/fuzz/corpus/, committed):
//   make_seeds OUT_DIR
#include <cstdio>
#include <fstream>
#include <string>

#include "common/evolution/ga.h"
#include "common/evolution/lineage.h"
#include "coordinator/ancestry.h"
#include "coordinator/run_store.h"
#include "wire/experiment_config.h"
#include "worker/evaluation_service.h"

namespace {
void Write(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}
}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_seeds OUT_DIR\n");
    return 2;
  }
  const std::string out = argv[1];
  mlin::GaConfig ga;
  const mlin::Genome g = mlin::InitialGenome(ga, 1, 0);
  mlin::LifetimeConfig lc;
  lc.exploration_steps = 16;
  mlin::v1::EvaluateRequest req;
  *req.mutable_lifetime() = mlin::ExportLifetime(lc);
  mlin::ToProto(g, mlin::TasksFor(ga, 1, 0, 0), 0, req.add_jobs());
  Write(out + "/request/valid.bin", req.SerializeAsString());
  mlin::v1::EvaluateRequest small = req;
  small.mutable_jobs(0)->mutable_genome()->set_params("abcd");
  small.mutable_jobs(0)->mutable_genome()->set_param_count(1);
  Write(out + "/request/wrong_count.bin", small.SerializeAsString());
  Write(out + "/request/perturb.bin",
        std::string("\x01\x05\x02\x10\x00\x00\x00\x00\xff\xff\x7f\x7f", 12));
  // A lineage job of three steps, two sharing the first one's history.
  {
    auto node = mlin::LineageNode::Root(mlin::InitOf(ga, 1, 0));
    for (int gen = 0; gen < 3; ++gen) {
      int pick = 0;
      node = mlin::LineageNode::Child(node,
                                      mlin::PlanChild(ga, 1, gen, 1, 1, &pick));
    }
    mlin::v1::EvaluateRequest lin;
    *lin.mutable_lifetime() = mlin::ExportLifetime(lc);
    mlin::ToProto(*node, mlin::TasksFor(ga, 1, 0, 0), 0, lin.add_jobs());
    mlin::ToProto(*node, mlin::TasksFor(ga, 1, 0, 1), 1, lin.add_jobs(),
                  node->parent.get(), 0);
    Write(out + "/request/lineage.bin", lin.SerializeAsString());
  }
  // A format-2 checkpoint with its ancestry table.
  {
    mlin::v1::Checkpoint c2;
    c2.set_generation(1);
    c2.mutable_config()->set_name("seed");
    auto root = mlin::LineageNode::Root(mlin::InitOf(ga, 1, 0));
    root->built = true;
    int pick = 0;
    auto child =
        mlin::LineageNode::Child(root, mlin::PlanChild(ga, 1, 0, 1, 1, &pick));
    child->built = true;
    c2.add_parents()->set_fitness(-3);
    c2.add_parents()->set_fitness(-4);
    mlin::EncodeAncestry({child, root}, &c2);
    Write(out + "/checkpoint/lineage.bin", mlin::EncodeCheckpoint(c2));
  }
  mlin::v1::Checkpoint ckpt;
  ckpt.set_generation(3);
  ckpt.mutable_config()->set_name("seed");
  ckpt.mutable_config()->mutable_evolution()->set_population(8);
  mlin::v1::CheckpointGenome* p = ckpt.add_parents();
  p->set_genome(mlin::SerializeGenome(g));
  p->set_fitness(-20.5);
  Write(out + "/checkpoint/valid.bin", mlin::EncodeCheckpoint(ckpt));
  Write(out + "/checkpoint/genome.bin", mlin::SerializeGenome(g));
  return 0;
}
