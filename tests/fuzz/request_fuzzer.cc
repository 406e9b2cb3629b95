// libFuzzer: an EvaluateRequest as bytes, through validation and, when it is
// valid, a capped evaluation (at most 2 jobs x 2 tasks x 64 steps). With the
// first byte odd, the input instead perturbs a valid request: its bytes
// overwrite genome parameters (any float bit pattern: huge, denormal) and
// pick lifetime settings, so the numerics see hostile values too.
#include <cstdint>
#include <cstring>

#include "common/checks/result_checks.h"
#include "common/evolution/ga.h"
#include "wire/experiment_config.h"
#include "worker/evaluation_service.h"

namespace {

mlin::v1::EvaluateRequest ValidRequest() {
  mlin::LifetimeConfig lc;
  lc.exploration_steps = 32;
  mlin::v1::EvaluateRequest req;
  *req.mutable_lifetime() = mlin::ExportLifetime(lc);
  mlin::GaConfig ga;
  const mlin::Genome g = mlin::InitialGenome(ga, 1, 0);
  mlin::ToProto(g, {mlin::TaskSpec{1, 7}}, 0, req.add_jobs());
  return req;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  mlin::v1::EvaluateRequest req;
  if (size > 0 && (data[0] & 1)) {
    req = ValidRequest();
    std::string* params =
        req.mutable_jobs(0)->mutable_genome()->mutable_params();
    for (size_t i = 1; i + 7 < size; i += 8) {
      uint32_t off;
      std::memcpy(&off, data + i, 4);
      off = (off % (params->size() / 4)) * 4;
      std::memcpy(&(*params)[off], data + i + 4, 4);
    }
    if (size > 2)
      req.mutable_lifetime()->set_exploration_steps(2 + data[1] % 62);
    if (size > 3)
      req.mutable_lifetime()->mutable_ppo()->set_epochs(1 + data[2] % 4);
    if (size > 4)
      req.mutable_jobs(0)->mutable_genome()->set_learning_rate(data[3] / 25.0);
  } else {
    // The count scan must survive any bytes, and never refuse a request the
    // full validation accepts (checked below on its serialization).
    (void)mlin::PreScanRequest(
        absl::string_view(reinterpret_cast<const char*>(data), size));
    if (!req.ParseFromArray(data, static_cast<int>(size))) return 0;
  }
  auto v = mlin::ValidateRequest(req);
  if (!v.ok()) return 0;
  if (!mlin::PreScanRequest(req.SerializeAsString()).ok()) __builtin_trap();
  // Cap the work so an iteration stays in milliseconds.
  if (v->lifetime.exploration_steps > 64) return 0;
  if (v->jobs.size() > 2) v->jobs.resize(2);
  for (auto& job : v->jobs) {
    if (job.tasks.size() > 2) job.tasks.resize(2);
    // A lineage replays a mutation per step (~0.4 ms): keep it short.
    if (job.has_lineage && job.lineage.steps.size() > 4) return 0;
  }
  static mlin::EvaluationService service(1, int64_t{8} << 20);
  mlin::v1::EvaluateResponse out;
  const absl::Status st = service.EvaluateJobs(*v, &out);
  // The one refusal after validation: a lineage whose stored hash its
  // rebuild does not match.
  if (!st.ok()) {
    if (st.code() != absl::StatusCode::kDataLoss) __builtin_trap();
    return 0;
  }
  if (out.results_size() != static_cast<int>(v->jobs.size())) __builtin_trap();
  // An honest worker's answer always passes the coordinator's result check
  // (a false alarm would quarantine honest workers).
  for (int i = 0; i < out.results_size(); ++i) {
    const mlin::GenomeResult r = mlin::FromProto(out.results(i));
    if (!mlin::CheckGenomeResult(r, v->jobs[i].tasks, v->lifetime).ok())
      __builtin_trap();
  }
  return 0;
}
