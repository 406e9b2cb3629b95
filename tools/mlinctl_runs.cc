#include "tools/mlinctl_runs.h"

#include <chrono>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "google/protobuf/text_format.h"
#include "wire/codec.h"
#include "wire/experiment_config.h"

namespace mlin {
namespace {

int Failed(const std::string& what, const grpc::Status& st) {
  std::fprintf(stderr, "mlinctl: %s: %s\n", what.c_str(),
               st.error_message().c_str());
  return 1;
}

int Usage(const std::string& msg) {
  std::fprintf(stderr, "mlinctl: %s\n", msg.c_str());
  return 2;
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path);
  if (!in)
    return absl::NotFoundError(absl::StrCat("--config: cannot read ", path));
  std::stringstream buf;
  buf << in.rdbuf();
  return buf.str();
}

bool Ended(v1::RunState s) {
  return s == v1::RUN_STATE_FINISHED || s == v1::RUN_STATE_FAILED ||
         s == v1::RUN_STATE_CANCELLED;
}

// Polls ListRuns until every run of `names` has ended; 1 if any did not
// finish (failed or cancelled), or the service went away.
int WaitForRuns(const RunsFlags& f, v1::Coordinator::Stub* stub,
                const std::set<std::string>& names) {
  std::string last_line;
  for (;;) {
    v1::RunList list;
    grpc::Status st =
        stub->ListRuns(f.context().get(), v1::ListRunsRequest(), &list);
    if (!st.ok()) return Failed("ListRuns", st);
    int ended = 0, finished = 0;
    for (const v1::RunSummary& r : list.runs()) {
      if (!names.count(r.name())) continue;
      ended += Ended(r.state()) ? 1 : 0;
      finished += r.state() == v1::RUN_STATE_FINISHED ? 1 : 0;
    }
    const std::string line = absl::StrFormat(
        "%d of %d runs ended (%d finished)", ended, names.size(), finished);
    if (line != last_line) {
      std::printf("%s\n", line.c_str());
      std::fflush(stdout);
      last_line = line;
    }
    if (ended == static_cast<int>(names.size())) {
      return finished == ended ? 0 : 1;
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
}

// The value's characters that may go in a run name.
std::string NamePart(absl::string_view value) {
  std::string out;
  for (char c : value) {
    if (absl::ascii_isalnum(static_cast<unsigned char>(c)) || c == '.' ||
        c == '-' || c == '_') {
      out.push_back(c);
    }
  }
  return out;
}

int Submit(const RunsFlags& f, v1::Coordinator::Stub* stub,
           const std::string& name, const std::string& config_text,
           std::string* submitted) {
  v1::SubmitRunRequest req;
  req.set_name(name);
  req.set_config_text(config_text);
  req.set_weight(f.weight);
  req.set_priority(f.priority);
  v1::SubmitRunResponse resp;
  grpc::Status st = stub->SubmitRun(f.context().get(), req, &resp);
  if (!st.ok()) {
    return Failed(absl::StrCat("SubmitRun", name.empty() ? "" : " ", name), st);
  }
  std::printf("submitted %s (run dir %s)\n", resp.name().c_str(),
              resp.run_dir().c_str());
  *submitted = resp.name();
  return 0;
}

}  // namespace

absl::StatusOr<std::vector<uint64_t>> ParseSeeds(const std::string& spec) {
  std::vector<uint64_t> seeds;
  auto bad = [&] {
    return absl::InvalidArgumentError(absl::StrCat(
        "--seeds='", spec, "' is not a seed list (e.g. 1-5 or 1,3,7)"));
  };
  if (spec.empty()) return bad();
  for (absl::string_view part : absl::StrSplit(spec, ',')) {
    part = absl::StripAsciiWhitespace(part);
    std::vector<absl::string_view> range = absl::StrSplit(part, '-');
    uint64_t lo = 0, hi = 0;
    if (range.size() == 1 && absl::SimpleAtoi(range[0], &lo)) {
      hi = lo;
    } else if (range.size() != 2 || !absl::SimpleAtoi(range[0], &lo) ||
               !absl::SimpleAtoi(range[1], &hi)) {
      return bad();
    }
    if (lo < 1 || hi < lo || hi - lo >= 10000) return bad();
    for (uint64_t s = lo; s <= hi; ++s) seeds.push_back(s);
  }
  return seeds;
}

absl::StatusOr<std::vector<SweepRun>> ExpandSweep(
    const v1::ExperimentConfig& base, const std::string& base_name,
    const std::vector<uint64_t>& seeds, const std::vector<std::string>& sets) {
  std::vector<SweepRun> runs = {{base_name, base}};
  for (const std::string& set : sets) {
    const size_t eq = set.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == set.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--set '", set, "' is not field=value[,value...]"));
    }
    const std::string path = set.substr(0, eq);
    std::vector<std::string> parts = absl::StrSplit(path, '.');
    std::vector<std::string> values = absl::StrSplit(set.substr(eq + 1), ',');
    std::vector<SweepRun> next;
    for (const SweepRun& r : runs) {
      for (const std::string& value : values) {
        // a.b.c=v as text format: "a { b { c: v } }".
        std::string text;
        for (size_t i = 0; i + 1 < parts.size(); ++i)
          absl::StrAppend(&text, parts[i], " { ");
        absl::StrAppend(&text, parts.back(), ": ", value);
        for (size_t i = 0; i + 1 < parts.size(); ++i)
          absl::StrAppend(&text, " }");
        SweepRun n = r;
        if (!google::protobuf::TextFormat::MergeFromString(text, &n.config)) {
          return absl::InvalidArgumentError(absl::StrCat(
              "--set '", set, "': '", text,
              "' does not apply to the config (a field's path and a value "
              "in text format)"));
        }
        n.name = absl::StrCat(r.name, "_", parts.back(), NamePart(value));
        next.push_back(std::move(n));
      }
    }
    runs = std::move(next);
  }
  std::vector<SweepRun> out;
  for (const SweepRun& r : runs) {
    for (uint64_t seed : seeds) {
      SweepRun n = r;
      n.config.set_seed(seed);
      n.name = absl::StrCat(r.name, "_s", seed);
      n.config.set_name(n.name);
      out.push_back(std::move(n));
    }
  }
  return out;
}

int SubmitCommand(const RunsFlags& f, v1::Coordinator::Stub* stub) {
  if (f.config.empty()) return Usage("submit needs --config=FILE");
  auto text = ReadFile(f.config);
  if (!text.ok()) return Usage(std::string(text.status().message()));
  std::string name;
  if (int rc = Submit(f, stub, f.name, *text, &name); rc != 0) return rc;
  return f.wait ? WaitForRuns(f, stub, {name}) : 0;
}

int SweepCommand(const RunsFlags& f, v1::Coordinator::Stub* stub) {
  if (f.config.empty()) return Usage("sweep needs --config=FILE[,FILE...]");
  auto seeds = ParseSeeds(f.seeds);
  if (!seeds.ok()) return Usage(std::string(seeds.status().message()));
  const std::vector<std::string> configs =
      absl::StrSplit(f.config, ',', absl::SkipEmpty());
  if (configs.size() > 1 && !f.name.empty()) {
    return Usage(
        "--name names the runs of one --config; with several, each "
        "config's name does");
  }
  // Every run of the grid, checked before any is submitted.
  std::vector<SweepRun> all;
  for (const std::string& path : configs) {
    auto base = LoadExperimentFile(path);
    if (!base.ok()) return Usage(std::string(base.status().message()));
    const std::string base_name =
        !f.name.empty() ? f.name
                        : (base->name().empty() ? "mlin" : base->name());
    auto runs = ExpandSweep(*base, base_name, *seeds, f.sets);
    if (!runs.ok()) return Usage(std::string(runs.status().message()));
    for (SweepRun& r : *runs) all.push_back(std::move(r));
  }
  std::set<std::string> names;
  for (const SweepRun& r : all) {
    std::string text;
    google::protobuf::TextFormat::PrintToString(r.config, &text);
    std::string name;
    if (int rc = Submit(f, stub, r.name, text, &name); rc != 0) return rc;
    names.insert(name);
  }
  return f.wait ? WaitForRuns(f, stub, names) : 0;
}

int RunsCommand(const RunsFlags& f, v1::Coordinator::Stub* stub) {
  v1::RunList list;
  grpc::Status st =
      stub->ListRuns(f.context().get(), v1::ListRunsRequest(), &list);
  if (!st.ok()) return Failed("ListRuns", st);
  std::printf("%-32s %-10s %11s %12s %6s %6s %4s %8s\n", "run", "state",
              "generation", "best", "slots", "weight", "prio", "ETA");
  for (const v1::RunSummary& r : list.runs()) {
    const std::string best =
        r.has_best() ? absl::StrFormat("%.3f", r.best()) : std::string("-");
    const std::string eta = r.eta_seconds() > 0 && !Ended(r.state())
                                ? absl::StrFormat("%.0f s", r.eta_seconds())
                                : std::string("-");
    std::printf("%-32s %-10s %5d/%-5d %12s %6d %6g %4d %8s%s%s\n",
                r.name().c_str(), RunStateName(r.state()),
                std::min(r.generation(), r.generations_total()),
                r.generations_total(), best.c_str(), r.slots(), r.weight(),
                r.priority(), eta.c_str(), r.message().empty() ? "" : "  ",
                r.message().c_str());
  }
  return 0;
}

int CancelCommand(const RunsFlags& f, v1::Coordinator::Stub* stub) {
  if (f.run.empty()) return Usage("cancel needs --run=NAME");
  v1::CancelRunRequest req;
  req.set_name(f.run);
  v1::CancelRunResponse resp;
  grpc::Status st = stub->CancelRun(f.context().get(), req, &resp);
  if (!st.ok()) return Failed(absl::StrCat("CancelRun ", f.run), st);
  std::printf("cancelling %s (its last checkpoint stays)\n", f.run.c_str());
  return 0;
}

int PauseCommand(const RunsFlags& f, v1::Coordinator::Stub* stub, bool paused) {
  const char* what = paused ? "pause" : "resume";
  if (f.run.empty()) return Usage(absl::StrCat(what, " needs --run=NAME"));
  v1::PauseRunRequest req;
  req.set_name(f.run);
  req.set_paused(paused);
  v1::PauseRunResponse resp;
  grpc::Status st = stub->PauseRun(f.context().get(), req, &resp);
  if (!st.ok()) return Failed(absl::StrCat("PauseRun ", f.run), st);
  std::printf(
      paused ? "pausing %s (before its next generation)\n" : "resuming %s\n",
      f.run.c_str());
  return 0;
}

}  // namespace mlin
