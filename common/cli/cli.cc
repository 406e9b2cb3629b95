#include "common/cli/cli.h"

#include <cstdlib>
#include <iostream>

#include "absl/flags/internal/parse.h"
#include "absl/flags/internal/usage.h"
#include "absl/flags/usage.h"
#include "common/math/kernels.h"

namespace mlin {

std::vector<char*> ParseFlags(int argc, char** argv) {
  namespace fi = absl::flags_internal;
  std::vector<char*> positional = fi::ParseCommandLineImpl(
      argc, argv, fi::ArgvListAction::kRemoveParsedArgs,
      fi::UsageFlagsAction::kIgnoreUsage,
      fi::OnUndefinedFlag::kAbortIfUndefined);
  // -1: no usage flag given; 1: help was printed (a success for the user);
  // anything else is absl's own exit code (--version, --only_check_args).
  const int code = fi::HandleUsageFlags(std::cout, absl::ProgramUsageMessage());
  if (code == 1) std::exit(0);
  if (code != -1) std::exit(code);
  // MLIN_KERNELS (common/math/kernels.h) is checked here, so every binary
  // refuses a bad value with a message instead of failing at its first
  // lifetime.
  if (const absl::Status s = InitKernels(); !s.ok()) {
    std::cerr << s.message() << "\n";
    std::exit(2);
  }
  return positional;
}

}  // namespace mlin
