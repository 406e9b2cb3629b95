// mlinctl's local analysis commands: the adaptation test (Tables 1-2) and
// the exports behind the figures (trajectories, instinct arrow maps).
#ifndef MLIN_ANALYSIS_ANALYSIS_H_
#define MLIN_ANALYSIS_ANALYSIS_H_

#include <string>
#include <vector>

#include "common/learning/adaptation.h"

namespace mlin {

struct AnalysisOptions {
  std::string method = "mlin";
  std::string protocol = "described";
  std::string genome;
  std::string no_instinct_genome;
  bool all = false;
  bool json = false;
  int repetitions = 20;
  int steps = 4000;
  uint64_t seed = 1;
  int seeds = 1;
  std::vector<std::string> workers;  // empty: local threads
  int threads = 0;
  bool no_hazards = false;
  int updates = 1;  // PPO updates per lifetime (LifetimeConfig::updates)
  std::string env;  // empty: the --genome's environment, else nav2d
  bool instinct_removed_full = false;
  std::string out;
  int grid = 21;
};

int RunAdapt(const AnalysisOptions& o);
int RunTrajectories(const AnalysisOptions& o);
int RunArrows(const AnalysisOptions& o);

}  // namespace mlin

#endif  // MLIN_ANALYSIS_ANALYSIS_H_
