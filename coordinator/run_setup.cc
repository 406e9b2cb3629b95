#include "coordinator/run_setup.h"

#include <fstream>
#include <sstream>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "coordinator/crash_points.h"
#include "coordinator/evolution.h"
#include "glog/logging.h"
#include "google/protobuf/text_format.h"
#include "google/protobuf/util/message_differencer.h"
#include "wire/codec.h"

namespace mlin {
namespace {

// What differs between the checkpoint's config and the one given on
// resume, except the fields a resume may change (evolution.generations: a
// run may be extended or cut short). Empty: compatible.
std::string ResumeConfigDifferences(const v1::ExperimentConfig& checkpoint,
                                    const v1::ExperimentConfig& given) {
  google::protobuf::util::MessageDifferencer d;
  d.IgnoreField(
      v1::EvolutionConfig::descriptor()->FindFieldByName("generations"));
  std::string report;
  d.ReportDifferencesToString(&report);
  if (d.Compare(checkpoint, given)) return "";
  std::vector<std::string> lines;
  for (absl::string_view l : absl::StrSplit(report, '\n', absl::SkipEmpty())) {
    if (absl::StartsWith(l, "ignored:")) continue;  // the changeable field
    lines.emplace_back(l);
  }
  return absl::StrJoin(lines, "; ");
}

// A resume's --config against the checkpoint's: the same but for
// evolution.generations, which it may raise past the completed generation
// (written into the checkpoint's config).
absl::Status ApplyResumeConfig(const v1::ExperimentConfig& given,
                               const std::string& run_dir,
                               v1::Checkpoint* checkpoint) {
  const std::string diff = ResumeConfigDifferences(checkpoint->config(), given);
  if (!diff.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--config differs from the config of the run in ", run_dir, ": ", diff,
        " (a resume may change only evolution.generations; resume "
        "without --config, or start a new --run_dir)"));
  }
  if (given.evolution().generations() !=
      checkpoint->config().evolution().generations()) {
    LOG(INFO) << "evolution.generations changes on resume: "
              << checkpoint->config().evolution().generations() << " -> "
              << given.evolution().generations();
  }
  // A --config that leaves generations unset keeps the run's.
  if (given.evolution().has_generations()) {
    if (given.evolution().generations() <= checkpoint->generation()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--config sets evolution.generations = ",
          given.evolution().generations(), ", but the run in ", run_dir,
          " has completed generation ", checkpoint->generation(),
          ": to go on, evolution.generations must be at least ",
          checkpoint->generation() + 2));
    }
    checkpoint->mutable_config()->mutable_evolution()->set_generations(
        given.evolution().generations());
  }
  return absl::OkStatus();
}

// The checkpoint to resume, when --resume finds one (its config then is the
// run's, in `given`).
absl::Status LoadResume(const std::string& run_dir, GivenConfig* given,
                        RunSetup* setup) {
  auto c = setup->store->LoadCheckpoint();
  if (c.status().code() == absl::StatusCode::kNotFound) {
    LOG(INFO) << "no checkpoint in " << run_dir << ": starting fresh";
    return absl::OkStatus();
  }
  if (!c.ok()) return c.status();
  setup->checkpoint = *std::move(c);
  setup->resuming = true;
  if (given->present) {
    if (absl::Status st =
            ApplyResumeConfig(given->proto, run_dir, &setup->checkpoint);
        !st.ok()) {
      return st;
    }
  }
  given->proto = setup->checkpoint.config();
  given->present = true;
  return absl::OkStatus();
}

}  // namespace

// The last generation's genomes are lineages of generations - 1 steps, and
// one may have to go whole: within what a worker replays for one request
// (kMaxReplayWorkPerRequest), or no worker will take it.
absl::Status CheckRemoteDepth(const Experiment& x) {
  const GenomeLayout layout = x.lifetime.genome_layout();
  if (ReplayWork(x.ga.generations - 1, layout) <= kMaxReplayWorkPerRequest) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "evolution.generations = ", x.ga.generations,
      " is too many for remote workers: a last-generation genome is a lineage "
      "of ",
      x.ga.generations - 1, " mutation steps, and a worker replays at most ",
      kMaxReplayWorkPerRequest / layout.genome_size, " steps of ",
      layout.genome_size,
      " parameters per request; run it on local threads, or as shorter runs"));
}

absl::Status LoadGivenConfig(const std::string& path, GivenConfig* c) {
  if (path.empty()) return absl::OkStatus();
  auto p = LoadExperimentFile(path);
  if (!p.ok()) return p.status();
  c->proto = *p;
  c->present = true;
  std::ifstream in(path);
  std::stringstream buf;
  buf << in.rdbuf();
  c->text = buf.str();
  return absl::OkStatus();
}

absl::Status OpenRun(bool resume, GivenConfig given, RunSetup* setup) {
  const std::string& run_dir = setup->run_dir;
  setup->store = std::make_unique<RunStore>(run_dir, DefaultFileSystem());
  RunStore& store = *setup->store;
  if (absl::Status st = store.Init(); !st.ok()) return st;
  auto lock = RunDirLock::Acquire(run_dir);
  if (!lock.ok()) return lock.status();
  setup->lock = *std::move(lock);
  if (!resume && (DefaultFileSystem()->Exists(store.CheckpointPath()) ||
                  DefaultFileSystem()->Exists(store.PrevCheckpointPath()))) {
    return absl::AlreadyExistsError(
        "run dir " + run_dir +
        " already holds a run: continue it with --resume, or choose "
        "another --run_dir");
  }
  if (resume) {
    if (absl::Status st = LoadResume(run_dir, &given, setup); !st.ok()) {
      return st;
    }
  }
  if (!given.present) {
    return absl::InvalidArgumentError(
        "--config is required (no checkpoint to resume)");
  }
  auto experiment = ResolveExperiment(given.proto);
  if (!experiment.ok()) return experiment.status();
  setup->experiment = *std::move(experiment);
  const Experiment& x = setup->experiment;
  if (absl::Status st = CheckCrashPointFits(x.ga.population); !st.ok()) {
    return st;
  }
  if (setup->resuming) {
    // Before anything serves or runs: a crafted checkpoint is refused here.
    if (absl::Status st = ValidateCheckpoint(setup->checkpoint, x.ga);
        !st.ok()) {
      return st;
    }
  }
  if (setup->resuming && store.HasConfig()) return absl::OkStatus();
  // A resumed run dir without its config.textproto (copied from a
  // checkpoint and its metrics alone, say) gets the checkpoint's config,
  // which is the run's.
  if (given.text.empty() || setup->resuming) {
    given.text.clear();
    google::protobuf::TextFormat::PrintToString(given.proto, &given.text);
  }
  return store.WriteConfig(given.text);
}

}  // namespace mlin
