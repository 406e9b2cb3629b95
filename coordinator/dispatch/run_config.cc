#include "coordinator/dispatch/run_config.h"

#include "absl/strings/str_cat.h"
#include "wire/experiment_config.h"

namespace mlin::dispatch {

RunConfig MakeRunConfig(const LifetimeConfig& lifetime) {
  RunConfig run;
  run.lifetime = lifetime;
  run.lifetime_proto = ExportLifetime(lifetime);
  run.result_limits = MakeResultLimits(lifetime);
  // The lifetime is validated once, as a worker will (a job is validated
  // when a worker refuses it: ValidateOwnRequest).
  if (auto v = ResolveLifetime(run.lifetime_proto); !v.ok()) {
    run.lifetime_status = absl::InvalidArgumentError(
        absl::StrCat("the coordinator's own lifetime settings are invalid: ",
                     v.status().message()));
  }
  run.expected_seconds_per_task = 1e-5 * lifetime.exploration_steps;
  return run;
}

}  // namespace mlin::dispatch
