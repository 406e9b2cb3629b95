// mlinctl's commands for a coordinator that hosts many runs
// (mlin_coordinator --serve): submit, sweep, runs, cancel.
//
//   mlinctl submit --config=F [--name=N] [--weight=W] [--priority=P] [--wait]
//   mlinctl sweep --config=F[,G...] --seeds=1-5 [--set field=v1,v2 ...]
//       [--wait]
//   mlinctl runs
//   mlinctl cancel --run=N
//   mlinctl pause --run=N     (and resume --run=N)
//
// A sweep is the grid of its configs, seeds and every --set's values; each
// run is named by its coordinates: <name>[_<field><value>...]_s<seed>
// (<name>: --name, else the config's name), where
// <field> is the last part of the field's path (evolution.population=16
// gives "_population16").
#ifndef MLIN_TOOLS_MLINCTL_RUNS_H_
#define MLIN_TOOLS_MLINCTL_RUNS_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "mlin/v1/config.pb.h"
#include "mlin/v1/service.grpc.pb.h"

namespace mlin {

struct RunsFlags {
  std::string coordinator;
  std::string config;  // submit, sweep: the config file
  std::string name;    // submit: the run's name (empty: the config's)
  std::string run;     // cancel
  double weight = 0;
  int priority = 0;
  std::string seeds;              // sweep: "1-5" or "1,3,7"
  std::vector<std::string> sets;  // sweep: "path.to.field=v1,v2"
  bool wait = false;              // submit, sweep: until the runs end
  // A context with the call deadline, for one call.
  std::function<std::unique_ptr<grpc::ClientContext>()> context;
};

// One run of a sweep: its name and config.
struct SweepRun {
  std::string name;
  v1::ExperimentConfig config;
};

// "1-5" or "1,3,7" (each in [1, 2^63)); INVALID_ARGUMENT naming --seeds.
absl::StatusOr<std::vector<uint64_t>> ParseSeeds(const std::string& spec);

// The grid of `base` over `seeds` and `sets` (each "a.b.c=v1,v2": the
// field's path in the config and its values in text format), in order: the
// first --set varies slowest, the seed fastest. Each run's config is
// checked to parse; names as above.
absl::StatusOr<std::vector<SweepRun>> ExpandSweep(
    const v1::ExperimentConfig& base, const std::string& base_name,
    const std::vector<uint64_t>& seeds, const std::vector<std::string>& sets);

// The commands; exit codes as mlinctl's (2 usage, 1 failure, 0 success).
int SubmitCommand(const RunsFlags& f, v1::Coordinator::Stub* stub);
int SweepCommand(const RunsFlags& f, v1::Coordinator::Stub* stub);
int RunsCommand(const RunsFlags& f, v1::Coordinator::Stub* stub);
int CancelCommand(const RunsFlags& f, v1::Coordinator::Stub* stub);
// pause and resume (`paused`: which).
int PauseCommand(const RunsFlags& f, v1::Coordinator::Stub* stub, bool paused);

}  // namespace mlin

#endif  // MLIN_TOOLS_MLINCTL_RUNS_H_
