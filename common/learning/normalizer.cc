#include "common/learning/normalizer.h"

#include <algorithm>
#include <cmath>

namespace mlin {

void Normalizer::Clear() {
  obs_.Clear();
  ret_.Clear();
  discounted_return_ = 0.0;
}

void Normalizer::Observation(const double* raw, float* out, bool update) {
  const int dim = obs_.dim;
  if (!config_.normalize_obs) {
    for (int i = 0; i < dim; ++i) out[i] = static_cast<float>(raw[i]);
    return;
  }
  if (update) obs_.Update(raw);
  for (int i = 0; i < dim; ++i) {
    const double z =
        (raw[i] - obs_.mean[i]) / std::sqrt(obs_.var[i] + config_.epsilon);
    out[i] =
        static_cast<float>(std::clamp(z, -config_.clip_obs, config_.clip_obs));
  }
}

float Normalizer::Reward(double raw, bool done) {
  if (!config_.normalize_reward) return static_cast<float>(raw);
  discounted_return_ = discounted_return_ * config_.gamma + raw;
  ret_.Update(&discounted_return_);
  const double r = raw / std::sqrt(ret_.var[0] + config_.epsilon);
  if (done) discounted_return_ = 0.0;
  return static_cast<float>(
      std::clamp(r, -config_.clip_reward, config_.clip_reward));
}

}  // namespace mlin
