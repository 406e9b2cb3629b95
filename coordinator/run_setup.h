// A run dir opened for a run: the config as given, the store and its lock,
// a resume's checkpoint read and validated. Shared by the single-run
// coordinator and the service that hosts many runs (run_manager.h).
#ifndef MLIN_COORDINATOR_RUN_SETUP_H_
#define MLIN_COORDINATOR_RUN_SETUP_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "coordinator/run_store.h"
#include "mlin/v1/service.pb.h"
#include "wire/experiment_config.h"

namespace mlin {

// --config as given: its message and its text (empty path: none).
struct GivenConfig {
  bool present = false;
  v1::ExperimentConfig proto;
  std::string text;
};

// Reads the config file at `path` into `c` (empty path: none given).
absl::Status LoadGivenConfig(const std::string& path, GivenConfig* c);

// The run dir, claimed and read: its store and lock, the experiment, and a
// resume's checkpoint (validated).
struct RunSetup {
  std::string run_dir;
  std::unique_ptr<RunStore> store;
  std::unique_ptr<RunDirLock> lock;  // one coordinator per run dir
  Experiment experiment;
  v1::Checkpoint checkpoint;
  bool resuming = false;
};

// Claims `setup->run_dir` (its store and lock) and reads it: with `resume`,
// the checkpoint it holds (if any; `given`, when present, may change only
// evolution.generations); without, a run dir that holds a run is refused.
// The experiment is resolved, a resume's checkpoint validated, and the
// run's config.textproto written when the dir has none.
absl::Status OpenRun(bool resume, GivenConfig given, RunSetup* setup);

// Remote workers replay a last-generation genome's lineage: a run whose
// lineages would be too deep for one request is refused.
absl::Status CheckRemoteDepth(const Experiment& x);

}  // namespace mlin

#endif  // MLIN_COORDINATOR_RUN_SETUP_H_
