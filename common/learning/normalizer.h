// Observation and reward normalisation with the semantics of OpenAI
// baselines' VecNormalize, which the authors' run script turns on (SPEC §1;
// the paper does not mention it).
//
// Observations: a running mean/variance per dimension (parallel-variance
// update, starting at mean 0, var 1, count 1e-4); (x - mean)/sqrt(var + eps)
// clipped to +-clip_obs. Rewards: divided by the running standard deviation of
// the discounted return (gamma), clipped to +-clip_reward; the return is reset
// at episode end. Statistics are kept in double; the normalised observation is
// handed to the networks as float32.
//
// One Normalizer per lifetime (fresh statistics). Not thread-safe. Never
// allocates.
#ifndef MLIN_COMMON_LEARNING_NORMALIZER_H_
#define MLIN_COMMON_LEARNING_NORMALIZER_H_

#include "common/env/nav_env.h"
#include "glog/logging.h"

namespace mlin {

struct NormalizerConfig {
  bool normalize_obs = true;     // authors' run script (VecNormalize)
  bool normalize_reward = true;  // authors' run script (VecNormalize)
  double gamma = 0.99;           // discount of the return statistics
  double clip_obs = 10.0;        // baselines default
  double clip_reward = 10.0;     // baselines default
  double epsilon = 1e-8;         // baselines default
};

// Running mean and variance of a stream of dim-vectors, dim <= D
// (baselines' RunningMeanStd, updated one sample at a time).
template <int D>
struct RunningMeanStd {
  double mean[D];
  double var[D];
  double count;
  int dim = D;

  explicit RunningMeanStd(int d = D) : dim(d) { Clear(); }
  void Clear() {
    for (int i = 0; i < dim; ++i) {
      mean[i] = 0.0;
      var[i] = 1.0;
    }
    count = 1e-4;
  }
  // One sample: batch mean x, batch variance 0, batch count 1.
  void Update(const double* x) {
    const double total = count + 1.0;
    for (int i = 0; i < dim; ++i) {
      const double delta = x[i] - mean[i];
      mean[i] += delta / total;
      const double m2 = var[i] * count + delta * delta * count / total;
      var[i] = m2 / total;
    }
    count = total;
  }
};

class Normalizer {
 public:
  // Observations of `obs_dim` <= kMaxObsDim values.
  explicit Normalizer(const NormalizerConfig& config, int obs_dim = kObsDim)
      : config_(config), obs_(obs_dim) {
    CHECK_LE(obs_dim, kMaxObsDim);  // programmer bug: a registry entry
  }

  // Fresh statistics and a zero return: the start of a lifetime.
  void Clear();
  // Normalises one observation into `out`. With `update`, the statistics take
  // the observation first (baselines order: update, then normalise).
  void Observation(const double* raw, float* out, bool update);
  // The reward the learner sees for one exploration step. `done` resets the
  // discounted return after it has been counted.
  float Reward(double raw, bool done);

  const RunningMeanStd<kMaxObsDim>& obs_stats() const { return obs_; }
  const RunningMeanStd<1>& return_stats() const { return ret_; }

 private:
  NormalizerConfig config_;
  RunningMeanStd<kMaxObsDim> obs_;
  RunningMeanStd<1> ret_;
  double discounted_return_ = 0.0;
};

}  // namespace mlin

#endif  // MLIN_COMMON_LEARNING_NORMALIZER_H_
