// Writes the seed corpus of the fuzzers (tests/fuzz/corpus/, committed):
//   make_seeds OUT_DIR
#include <cstdio>
#include <fstream>
#include <string>

#include "common/experiment_config.h"
#include "common/ga.h"
#include "coordinator/run_store.h"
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
