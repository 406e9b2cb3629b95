// The experiment config on disk and on the wire (proto/mlin/v1/config.proto)
// turned into the core's structs. This file is the one place where SPEC's
// defaults meet the proto: an unset field takes the default member value of
// the struct it fills (those carry the source of each number), a set field is
// range-checked here, and every error names the field and its allowed range.
// Protobuf, no gRPC.
#ifndef MLIN_WIRE_EXPERIMENT_CONFIG_H_
#define MLIN_WIRE_EXPERIMENT_CONFIG_H_

#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/evolution/ga.h"
#include "common/learning/lifetime.h"
#include "mlin/v1/config.pb.h"

namespace mlin {

// The largest population a config may ask for (memory; see
// ResolveExperiment's message).
inline constexpr int kMaxPopulation = 20000;

struct Experiment {
  std::string name;
  uint64_t seed = 1;
  LifetimeConfig lifetime;
  GaConfig ga;
  v1::ExperimentConfig proto;  // as given (unset fields stay unset)
};

// Text format (`configs/*.textproto`). Errors carry the line and column.
absl::StatusOr<v1::ExperimentConfig> ParseExperimentText(
    absl::string_view text);
absl::StatusOr<v1::ExperimentConfig> LoadExperimentFile(
    const std::string& path);

absl::StatusOr<Experiment> ResolveExperiment(const v1::ExperimentConfig& proto);

// Lifetime settings alone (what a worker receives). Unset action modes are
// INSTINCT.
absl::StatusOr<LifetimeConfig> ResolveLifetime(const v1::LifetimeConfig& proto);
// Every field set explicitly, so the receiver needs no defaults of its own.
v1::LifetimeConfig ExportLifetime(const LifetimeConfig& config);

// The GA's enums on the wire and in checkpoints. Unknown values are
// INVALID_ARGUMENT naming `field`.
absl::StatusOr<LearningRateRule> LearningRateRuleFromProto(
    int value, absl::string_view field);
absl::StatusOr<PolicyInit> PolicyInitFromProto(int value,
                                               absl::string_view field);
v1::LearningRateRule ToProto(LearningRateRule rule);
v1::PolicyInit ToProto(PolicyInit init);

}  // namespace mlin

#endif  // MLIN_WIRE_EXPERIMENT_CONFIG_H_
