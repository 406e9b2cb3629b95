#include "coordinator/crash_points.h"

#include <atomic>
#include <cstdio>
#include <cstdlib>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace mlin {
namespace {

struct Armed {
  std::atomic<bool> on{false};
  int generation = -1;
  int count = -1;      // >= 0: a result count
  std::string moment;  // otherwise a named moment
};
Armed& Point() {
  static Armed* a = new Armed;
  return *a;
}

[[noreturn]] void Crash(int generation, const std::string& what) {
  std::fprintf(stderr,
               "mlin_coordinator: testonly crash at generation %d, %s\n",
               generation, what.c_str());
  std::fflush(stderr);
  std::_Exit(kCrashExitCode);
}

}  // namespace

absl::Status ArmCrashPoint(absl::string_view spec) {
  const size_t colon = spec.find(':');
  int generation = -1;
  if (colon == absl::string_view::npos ||
      !absl::SimpleAtoi(spec.substr(0, colon), &generation) || generation < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--testonly_crash_at=", spec,
        ": expected GENERATION:MOMENT with GENERATION >= 0 and MOMENT a "
        "result count, metrics, between_renames or checkpointed"));
  }
  const absl::string_view p = spec.substr(colon + 1);
  Armed& a = Point();
  a.generation = generation;
  int count = -1;
  if (absl::SimpleAtoi(p, &count) && count >= 0) {
    a.count = count;
  } else if (p == "metrics" || p == "between_renames" || p == "checkpointed") {
    a.moment = std::string(p);
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        "--testonly_crash_at=", spec, ": moment '", p,
        "' is not a result count (>= 0), metrics, between_renames or "
        "checkpointed"));
  }
  a.on = true;
  return absl::OkStatus();
}

absl::Status CheckCrashPointFits(int population) {
  const Armed& a = Point();
  if (a.on && a.count > population) {
    return absl::InvalidArgumentError(
        absl::StrCat("--testonly_crash_at=", a.generation, ":", a.count,
                     ": the result count is out of range [0, ", population,
                     "] (the population)"));
  }
  return absl::OkStatus();
}

void CrashPoint(int generation, absl::string_view moment) {
  const Armed& a = Point();
  if (!a.on || a.generation != generation || a.moment != moment) return;
  Crash(generation, std::string(moment));
}

void CrashPointAtCount(int generation, int done) {
  const Armed& a = Point();
  if (!a.on || a.generation != generation || a.count != done) return;
  Crash(generation, absl::StrCat(done, " results in"));
}

}  // namespace mlin
