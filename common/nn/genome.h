// The genome: everything evolution changes (SPEC §2, §4).
//
// One flat float32 vector holds four parts, in this order:
//   actor    10 -> 100 -> 100 -> 2, tanh hidden, mean = 0.1 * tanh(out)
//   log_std  2 values, state-independent log sigma of the action noise
//   critic   10 -> 100 -> 100 -> 1, tanh hidden, linear out
//   instinct 10 -> 100 -> 100 (ReLU), heads: action 2 (0.1*tanh),
//            suppression 2 (sigmoid)
// Each layer is stored as its weight matrix (out x in, column-major: element
// (o, i) at o + out * i) followed by its bias (out). The instinct's heads are
// [W_action, b_action, W_suppression, b_suppression]. Total 34,309 floats.
// The learning rate of the inner loop travels beside the vector.
//
// The policy (actor, log_std, critic) is the contiguous prefix that a lifetime
// copies and learns on; the instinct is the suffix it only reads.
//
// Those sizes are the navigation task's (10 observations). Another
// environment (common/env/env.h, SPEC §6) changes only the first layers' input
// size: GenomeLayout::For(obs_dim); layout::kNav2d is the default layout.
#ifndef MLIN_COMMON_NN_GENOME_H_
#define MLIN_COMMON_NN_GENOME_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "common/env/nav_env.h"
#include "common/math/aligned.h"
#include "common/math/rng.h"

namespace mlin {

inline constexpr int kHidden = 100;  // paper §"Networks" (MAML's 2D nav)

// Offsets and sizes of one dense layer inside the flat vector.
struct DenseLayout {
  int offset;  // of the weights; the bias follows at offset + out * in
  int out;
  int in;
  constexpr int weights() const { return offset; }
  constexpr int bias() const { return offset + out * in; }
  constexpr int size() const { return out * in + out; }
  constexpr int end() const { return offset + size(); }
};

// Layout of a 3-layer MLP in -> h -> h -> out starting at `offset`.
struct MlpLayout {
  DenseLayout l1, l2, l3;
  static constexpr MlpLayout At(int offset, int in, int hidden, int out) {
    const DenseLayout a{offset, hidden, in};
    const DenseLayout b{a.end(), hidden, hidden};
    const DenseLayout c{b.end(), out, hidden};
    return {a, b, c};
  }
  constexpr int offset() const { return l1.offset; }
  constexpr int end() const { return l3.end(); }
};

struct InstinctLayout {
  DenseLayout l1, l2, action, suppression;
  constexpr int end() const { return suppression.end(); }
};

// The whole layout for an environment's observation size (every
// environment has kActionDim = 2 actions, common/env/env.h). The genome's size
// determines obs_dim (each observation input adds 3 * kHidden weights), so
// a parameter count names its layout.
struct GenomeLayout {
  int obs_dim = 0;
  MlpLayout actor{};
  int log_std = 0;
  MlpLayout critic{};
  int policy_size = 0;  // actor + log_std + critic
  InstinctLayout instinct{};
  int genome_size = 0;
  int instinct_size = 0;

  static constexpr GenomeLayout For(int obs_dim) {
    GenomeLayout g;
    g.obs_dim = obs_dim;
    g.actor = MlpLayout::At(0, obs_dim, kHidden, kActionDim);
    g.log_std = g.actor.end();
    g.critic = MlpLayout::At(g.log_std + kActionDim, obs_dim, kHidden, 1);
    g.policy_size = g.critic.end();
    const DenseLayout a{g.policy_size, kHidden, obs_dim};
    const DenseLayout b{a.end(), kHidden, kHidden};
    const DenseLayout act{b.end(), kActionDim, kHidden};
    const DenseLayout sup{act.end(), kActionDim, kHidden};
    g.instinct = InstinctLayout{a, b, act, sup};
    g.genome_size = g.instinct.end();
    g.instinct_size = g.genome_size - g.policy_size;
    return g;
  }
  // The wire's and checkpoints' layout version: 1 for the navigation task's
  // sizes (every navigation genome), 2 for any other observation size
  // (the sizes then travel beside it).
  constexpr uint32_t version() const { return obs_dim == kObsDim ? 1 : 2; }
};

// The layout whose genome has `param_count` parameters; InvalidArgument if no
// observation size in [1, kMaxObsDim] gives that count.
absl::StatusOr<GenomeLayout> LayoutForParamCount(int64_t param_count);

namespace layout {
// The navigation task's layout (SPEC §2), the default everywhere.
inline constexpr GenomeLayout kNav2d = GenomeLayout::For(kObsDim);
inline constexpr MlpLayout kActor = kNav2d.actor;
inline constexpr int kLogStd = kNav2d.log_std;
inline constexpr MlpLayout kCritic = kNav2d.critic;
inline constexpr int kPolicySize = kNav2d.policy_size;
inline constexpr InstinctLayout kInstinct = kNav2d.instinct;
inline constexpr int kGenomeSize = kNav2d.genome_size;
inline constexpr int kInstinctSize = kNav2d.instinct_size;
// Version of this layout on the wire and in checkpoints.
inline constexpr uint32_t kLayoutVersion = 1;
}  // namespace layout

static_assert(layout::kActor.end() == 11402, "SPEC §2 actor size");
static_assert(layout::kCritic.end() - layout::kCritic.offset() == 11301,
              "SPEC §2 critic size");
static_assert(layout::kInstinctSize == 11604, "SPEC §2 instinct size");
static_assert(layout::kGenomeSize == 34309, "SPEC §2 parameter count");

// The range of a genome's learning rate, one for every path: the config's
// initial rate, the GA's mutated rates (clamped to it, common/evolution/ga.cc)
// and the worker's request validation (SPEC §4: mlin's own bound; the authors'
// code has none, and no run comes near it).
inline constexpr double kMaxLearningRate = 10.0;

enum class PolicyInit {
  // PyTorch's nn.Linear default: weights and biases ~ U(-1/sqrt(fan_in),
  // +1/sqrt(fan_in)) (SPEC §2, the paper's text).
  kDefault,
  // The authors' code before commit 56c8663: policy layers orthogonal with
  // zero bias, gain sqrt(2) for hidden layers and the critic's output, gain 1
  // for the actor's mean head. The instinct keeps the default init.
  kOrthogonal,
};

struct Genome {
  FloatVector params;           // GenomeLayout::genome_size values
  double learning_rate = 0.01;  // SPEC §4: starts at 0.01

  absl::Span<const float> policy(const GenomeLayout& l = layout::kNav2d) const {
    return absl::MakeConstSpan(params.data(), l.policy_size);
  }
  absl::Span<const float> instinct(
      const GenomeLayout& l = layout::kNav2d) const {
    return absl::MakeConstSpan(params.data() + l.policy_size, l.instinct_size);
  }
  bool operator==(const Genome& o) const {
    return learning_rate == o.learning_rate && params == o.params;
  }
};

struct GenomeInitConfig {
  PolicyInit policy_init = PolicyInit::kDefault;
  double initial_sigma = 0.05;          // SPEC §2: initial action noise sd
  double initial_learning_rate = 0.01;  // SPEC §4
  // The environment's observation size, which sizes the layout
  // (GenomeLayout::For); the navigation task's by default.
  int obs_dim = kObsDim;
};

// A freshly initialised genome drawn from `rng`.
Genome InitGenome(const GenomeInitConfig& config, Rng& rng);
// Re-initialises only the policy part (actor, log_std, critic) in place: the
// "fresh policy" of pure RL and of the random-policy ablation (SPEC §5).
// The layout follows config.obs_dim.
void InitPolicy(const GenomeInitConfig& config, Rng& rng,
                absl::Span<float> params);
// Re-initialises only the instinct part in place (PyTorch default).
void InitInstinct(Rng& rng, absl::Span<float> params, const GenomeLayout& l);

// Adds N(0, sd^2) noise to every parameter (float32 arithmetic; the noise is
// drawn in double in parameter order).
void MutateParams(double sd, Rng& rng, absl::Span<float> params);

// Compact binary form: "MLG1", layout version, count, learning rate (f64),
// then `count` little-endian float32 values. The count names the layout
// (LayoutForParamCount); version 1 is only the navigation task's count,
// version 2 any other.
std::string SerializeGenome(const Genome& genome);
absl::StatusOr<Genome> ParseGenome(absl::string_view bytes);

// Little-endian float32 packing of a parameter vector (the wire's bytes).
std::string PackFloats(absl::Span<const float> values);
absl::Status UnpackFloats(absl::string_view bytes, size_t expected_count,
                          FloatVector* out);

// A 64-bit FNV-1a hash of the exact bits, for fingerprints and logs.
uint64_t HashGenome(const Genome& genome);

// A 64-bit hash of a genome's exact bits (learning rate, then the parameters
// as 64-bit little-endian words): what a builder reports for a step. Fixed
// forever: checkpoints store it.
uint64_t ParamHash(const Genome& genome);

}  // namespace mlin

#endif  // MLIN_COMMON_NN_GENOME_H_
