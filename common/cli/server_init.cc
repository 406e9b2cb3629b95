#include "common/cli/server_init.h"

#include "absl/flags/usage.h"
#include "absl/synchronization/mutex.h"
#include "common/cli/cli.h"
#include "glog/logging.h"

namespace mlin {

void InitServerProcess(int argc, char** argv, const char* usage) {
  absl::SetProgramUsageMessage(usage);
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  ParseFlags(argc, argv);
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
}

}  // namespace mlin
