// Test-only crash points: the coordinator kills itself (exit code 86, no
// cleanup, as a SIGKILL would leave things) at a named moment of a named
// generation, so fault tests hit exact moments instead of racing the run
// (leveldb's fault-injection style). Off unless --testonly_crash_at is given.
//
// Moments of generation G (--testonly_crash_at=G:P):
//   E (an integer in [0, population])  as soon as E results of G are in
//                                      (0: at G's start, before any result)
//   metrics          right after G's metrics line is appended
//   between_renames  inside G's checkpoint save, after checkpoint.pb became
//                    checkpoint.prev.pb and before the new one is in place
//   checkpointed     after G's checkpoint is saved
// Thread-safe (set once before the run starts, read from any thread).
#ifndef MLIN_COORDINATOR_CRASH_POINTS_H_
#define MLIN_COORDINATOR_CRASH_POINTS_H_

#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace mlin {

inline constexpr int kCrashExitCode = 86;

// Parses "G:P" and arms the crash point. An error names the flag.
absl::Status ArmCrashPoint(absl::string_view spec);

// An armed result count must lie in [0, population] (else it never fires).
absl::Status CheckCrashPointFits(int population);

// Exit here if the armed point is (generation, moment).
void CrashPoint(int generation, absl::string_view moment);
// Exit here if the armed point is (generation, `done` results in).
void CrashPointAtCount(int generation, int done);

}  // namespace mlin

#endif  // MLIN_COORDINATOR_CRASH_POINTS_H_
