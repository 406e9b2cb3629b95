// The start of a long-running server (the coordinator, the worker). Apart
// from cli.h because it needs glog's flags, which the core-only cross build
// (scripts/numerics_aarch64.sh, MLIN_GLOG_SHIM) does not have.
#ifndef MLIN_COMMON_CLI_SERVER_INIT_H_
#define MLIN_COMMON_CLI_SERVER_INIT_H_

namespace mlin {

// A long-running server's start (the coordinator, the worker): its usage
// message, ParseFlags, glog to stderr, and Abseil's deadlock detector off
// (in debug builds it costs ~4% of the coordinator's CPU at a thousand
// workers, a graph update per lock; the tests and the clang
// -Wthread-safety build check the lock order instead).
void InitServerProcess(int argc, char** argv, const char* usage);

}  // namespace mlin

#endif  // MLIN_COMMON_CLI_SERVER_INIT_H_
