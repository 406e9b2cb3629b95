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

}  // namespace mlin

#endif  // MLIN_COMMON_CLI_CLI_H_
