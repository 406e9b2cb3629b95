// Command-line parsing shared by every mlin binary: absl flags, with --help
// and its variants printing the usage and exiting 0 (Abseil 20220623 exits 1
// after printing help, which scripts read as a failure).
#ifndef MLIN_COMMON_CLI_CLI_H_
#define MLIN_COMMON_CLI_CLI_H_

#include <vector>

namespace mlin {

// Parses argv like absl::ParseCommandLine (an unknown flag or a bad value
// exits 1 with absl's message); returns the positional arguments.
std::vector<char*> ParseFlags(int argc, char** argv);

// A long-running server's start (the coordinator, the worker): its usage
// message, ParseFlags, glog to stderr, and Abseil's deadlock detector off
// (in debug builds it costs ~4% of the coordinator's CPU at a thousand
// workers, a graph update per lock; the tests and the clang
// -Wthread-safety build check the lock order instead).
void InitServerProcess(int argc, char** argv, const char* usage);

}  // namespace mlin

#endif  // MLIN_COMMON_CLI_CLI_H_
