#include "common/learning/ppo.h"

#include <algorithm>
#include <cmath>

#include "common/math/kernels.h"
#include "glog/logging.h"

namespace mlin {
namespace {
constexpr double kHalfLog2Pi = 0.91893853320467274178;  // 0.5 * log(2 pi)
}  // namespace

void Rollout::Resize(int n, int obs_dim_in) {
  steps = n;
  obs_dim = obs_dim_in;
  obs.assign(static_cast<size_t>(obs_dim) * (n + 1), 0.0f);
  actions.assign(static_cast<size_t>(kActionDim) * n, 0.0f);
  rewards.assign(n, 0.0f);
  masks.assign(n + 1, 1.0f);
}

namespace internal {

PolicyNets<float>::PolicyNets(int max_batch, const GenomeLayout& l,
                              double action_scale)
    : obs_dim_(l.obs_dim),
      actor_(l.actor, static_cast<float>(action_scale), max_batch),
      critic_(l.critic, 0.0f, max_batch),
      x_(static_cast<size_t>(l.obs_dim) * FloatMlp::LeadingDim(max_batch),
         0.0f) {}

void PolicyNets<float>::Forward(const float* policy, const float* obs, int n) {
  const int ld = actor_.ld();
  const int dim = obs_dim_;
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < dim; ++i) {
      x_[static_cast<size_t>(i) * ld + j] = obs[dim * j + i];
    }
  }
  actor_.Forward(policy, x_.data(), n);
  critic_.Forward(policy, x_.data(), n);
}

void PolicyNets<float>::Backward(const float* policy, int n, float* grad) {
  actor_.Backward(policy, x_.data(), n, grad);
  critic_.Backward(policy, x_.data(), n, grad);
}

PolicyNets<double>::PolicyNets(int max_batch, const GenomeLayout& l,
                               double action_scale)
    : obs_dim_(l.obs_dim),
      actor_(l.actor, action_scale, max_batch),
      critic_(l.critic, 0.0, max_batch),
      d_mean_(kActionDim, max_batch),
      d_value_(1, max_batch) {}

void PolicyNets<double>::Forward(const double* policy, const double* obs,
                                 int n) {
  Eigen::Map<const Mat> x(obs, obs_dim_, n);
  actor_.Forward(policy, x, n);
  critic_.Forward(policy, x, n);
  obs_ = obs;
}

void PolicyNets<double>::Backward(const double* policy, int n, double* grad) {
  Eigen::Map<const Mat> x(obs_, obs_dim_, n);
  actor_.Backward(policy, x, d_mean_, n, grad);
  critic_.Backward(policy, x, d_value_, n, grad);
}

}  // namespace internal

template <typename T>
PpoObjective<T>::PpoObjective(const PpoConfig& config, int max_batch,
                              const GenomeLayout& l, double action_scale)
    : config_(config),
      layout_(l),
      nets_(max_batch, l, action_scale),
      ratio_(max_batch) {}

template <typename T>
T PpoObjective<T>::LogProb(const T* a, const T* mu, const T* log_std,
                           const T* sigma) {
  T lp = 0;
  for (int d = 0; d < kActionDim; ++d) {
    const T z = (a[d] - mu[d]) / sigma[d];
    lp += -T(0.5) * z * z - log_std[d] - T(kHalfLog2Pi);
  }
  return lp;
}

template <typename T>
T PpoObjective<T>::LogProb(const T* a, const T* mu, const T* log_std) {
  T sigma[kActionDim];
  for (int d = 0; d < kActionDim; ++d) {
    sigma[d] = static_cast<T>(ExpD(static_cast<double>(log_std[d])));
  }
  return LogProb(a, mu, log_std, sigma);
}

template <typename T>
void PpoObjective<T>::ForwardOnly(const T* policy, const T* obs, int n) {
  nets_.Forward(policy, obs, n);
}

// One function, longer than most: the loss terms and the gradient of each
// head are taken in the one order SPEC §3 fixes, and keeping the passes
// together shows that order in one place (splitting it would scatter the
// order of the sums the fingerprints pin across helpers).
template <typename T>
PpoLossTerms PpoObjective<T>::LossAndGradient(const T* policy,
                                              const PpoSamples<T>& s, T* grad,
                                              bool reuse_forward) {
  const int n = s.n;
  CHECK_GT(n, 0);
  if (!reuse_forward) ForwardOnly(policy, s.obs, n);
  const T* log_std = policy + layout_.log_std;
  const double c = config_.clip_param;
  const double inv_n = 1.0 / n;
  double inv_var[kActionDim];
  T sigma[kActionDim];
  double entropy = 0;
  for (int d = 0; d < kActionDim; ++d) {
    sigma[d] = static_cast<T>(ExpD(static_cast<double>(log_std[d])));
    inv_var[d] = ExpD(-2.0 * static_cast<double>(log_std[d]));
    entropy += 0.5 + kHalfLog2Pi + static_cast<double>(log_std[d]);
  }

  // The ratios, e^(log pi - log pi_old), in one vector pass.
  for (int j = 0; j < n; ++j) {
    T m[kActionDim];
    for (int d = 0; d < kActionDim; ++d) m[d] = nets_.mean(d, j);
    const double log_prob =
        LogProb(s.actions + kActionDim * j, m, log_std, sigma);
    ratio_[j] = log_prob - s.old_log_prob[j];
  }
  Kernels().exp_n(ratio_.data(), n);

  PpoLossTerms terms;
  double surrogate_sum = 0, value_sum = 0;
  double d_log_std[kActionDim] = {0, 0};
  for (int j = 0; j < n; ++j) {
    const T* a = s.actions + kActionDim * j;
    T m[kActionDim];
    for (int d = 0; d < kActionDim; ++d) m[d] = nets_.mean(d, j);
    const double ratio = ratio_[j];
    const double adv = s.advantages[j];
    const double surr1 = ratio * adv;
    const double clipped = std::clamp(ratio, 1.0 - c, 1.0 + c);
    const double surr2 = clipped * adv;
    const bool in_range = ratio >= 1.0 - c && ratio <= 1.0 + c;
    if (!in_range) ++terms.clipped_ratio;
    double g;  // d min(surr1, surr2) / d log_prob
    if (surr1 <= surr2) {
      surrogate_sum += surr1;
      g = adv * ratio;
    } else {
      surrogate_sum += surr2;
      g = in_range ? adv * ratio : 0.0;
    }
    const double d_log_prob = -g * inv_n;  // from L_pi = -mean(min)
    for (int d = 0; d < kActionDim; ++d) {
      const double diff = static_cast<double>(a[d]) - m[d];
      nets_.set_d_mean(d, j, static_cast<T>(d_log_prob * diff * inv_var[d]));
      d_log_std[d] += d_log_prob * (diff * diff * inv_var[d] - 1.0);
    }

    const double value = nets_.value(j);
    const double ret = s.returns[j];
    double loss, dloss;  // per-sample value loss and its derivative by V
    if (config_.clipped_value_loss) {
      const double old = s.old_value[j];
      const double delta = value - old;
      const double vc = old + std::clamp(delta, -c, c);
      const double l1 = (value - ret) * (value - ret);
      const double l2 = (vc - ret) * (vc - ret);
      const bool clip_active = delta < -c || delta > c;
      if (l1 >= l2) {
        loss = l1;
        dloss = 2.0 * (value - ret);
      } else {
        loss = l2;
        dloss = clip_active ? 0.0 : 2.0 * (vc - ret);
        if (clip_active) ++terms.clipped_value;
      }
    } else {
      loss = (value - ret) * (value - ret);
      dloss = 2.0 * (value - ret);
    }
    value_sum += loss;
    nets_.set_d_value(
        j, static_cast<T>(config_.value_loss_coef * 0.5 * dloss * inv_n));
  }

  terms.surrogate = surrogate_sum * inv_n;
  terms.policy_loss = -terms.surrogate;
  terms.value_loss = 0.5 * value_sum * inv_n;
  terms.entropy = entropy;
  terms.total = config_.value_loss_coef * terms.value_loss + terms.policy_loss -
                config_.entropy_coef * entropy;

  std::fill(grad, grad + layout_.policy_size, T(0));
  nets_.Backward(policy, n, grad);
  for (int d = 0; d < kActionDim; ++d) {
    grad[layout_.log_std + d] =
        static_cast<T>(d_log_std[d] - config_.entropy_coef);
  }
  return terms;
}

template class PpoObjective<float>;
template class PpoObjective<double>;

GradClip ComputeGradClip(const float* grad, int n, double max_norm) {
  GradClip c;
  c.norm = std::sqrt(Kernels().sum_squares(grad, n));
  c.coef = max_norm / (c.norm + 1e-6);
  return c;
}

double ClipGradNorm(float* grad, int n, double max_norm) {
  const GradClip c = ComputeGradClip(grad, n, max_norm);
  if (c.active()) {
    const float f = static_cast<float>(c.coef);
    for (int k = 0; k < n; ++k) grad[k] *= f;
  }
  return c.norm;
}

PpoUpdater::PpoUpdater(const PpoConfig& config, int rollout_steps,
                       const GenomeLayout& l, double action_scale)
    : config_(config),
      layout_(l),
      n_(rollout_steps),
      mb_size_(rollout_steps / std::max(1, config.minibatches)),
      objective_(config, rollout_steps + 1, l, action_scale),
      old_log_prob_(rollout_steps),
      old_value_(rollout_steps),
      returns_(rollout_steps),
      adv_(rollout_steps),
      grad_(l.policy_size),
      adam_m_(l.policy_size),
      adam_v_(l.policy_size) {
  CHECK_GE(config.minibatches, 1);
  CHECK_GE(mb_size_, 1);
  if (config.minibatches > 1) {
    perm_.resize(n_);
    mb_obs_.resize(static_cast<size_t>(l.obs_dim) * mb_size_);
    mb_act_.resize(static_cast<size_t>(kActionDim) * mb_size_);
    mb_logp_.resize(mb_size_);
    mb_val_.resize(mb_size_);
    mb_ret_.resize(mb_size_);
    mb_adv_.resize(mb_size_);
  }
}

// The whole update (returns and advantages, then the epochs over shuffled
// minibatches, clipping and Adam) in one function, longer than most: the
// order of the draws and of the sums is the numerics contract, and one
// straight-line reading of it is what the fingerprints are checked against.
PpoStats PpoUpdater::Update(const Rollout& r, double learning_rate, Rng& rng,
                            float* policy) {
  CHECK_EQ(r.steps, n_);
  CHECK_EQ(r.obs_dim, layout_.obs_dim);
  const int n = n_;
  // Old log-probabilities and values with the pre-update parameters; the
  // extra column is the bootstrap observation.
  objective_.ForwardOnly(policy, r.obs.data(), n + 1);
  const float* log_std = policy + layout_.log_std;
  float sigma[kActionDim];
  for (int d = 0; d < kActionDim; ++d) sigma[d] = ExpF(log_std[d]);
  for (int j = 0; j < n; ++j) {
    const float mu[kActionDim] = {objective_.mean(0, j), objective_.mean(1, j)};
    old_log_prob_[j] = PpoObjective<float>::LogProb(
        r.actions.data() + kActionDim * j, mu, log_std, sigma);
    old_value_[j] = objective_.value(j);
  }
  double ret = objective_.value(n);
  for (int t = n - 1; t >= 0; --t) {
    ret = r.rewards[t] + config_.gamma * r.masks[t + 1] * ret;
    returns_[t] = static_cast<float>(ret);
  }
  double mean = 0;
  for (int t = 0; t < n; ++t) mean += returns_[t] - old_value_[t];
  mean /= n;
  double var = 0;
  for (int t = 0; t < n; ++t) {
    const double a = returns_[t] - old_value_[t] - mean;
    var += a * a;
  }
  const double sd = n > 1 ? std::sqrt(var / (n - 1)) : 0.0;
  for (int t = 0; t < n; ++t) {
    adv_[t] = static_cast<float>((returns_[t] - old_value_[t] - mean) /
                                 (sd + config_.advantage_eps));
  }

  std::fill(adam_m_.begin(), adam_m_.end(), 0.0);
  std::fill(adam_v_.begin(), adam_v_.end(), 0.0);
  const double b1 = config_.adam_beta1, b2 = config_.adam_beta2;
  double b1t = 1.0, b2t = 1.0;
  PpoStats stats;
  bool first = true;
  auto step = [&](const PpoSamples<float>& s, bool reuse) {
    const PpoLossTerms terms =
        objective_.LossAndGradient(policy, s, grad_.data(), reuse);
    // The clip is applied inside the Adam pass (the same float scaling as
    // ClipGradNorm).
    const GradClip clip = ComputeGradClip(grad_.data(), layout_.policy_size,
                                          config_.max_grad_norm);
    if (first) {
      stats.first = terms;
      stats.grad_norm_first = clip.norm;
      first = false;
    }
    stats.last = terms;
    b1t *= b1;
    b2t *= b2;
    AdamArgs adam;
    adam.n = layout_.policy_size;
    adam.grad = grad_.data();
    adam.clip = clip.active();
    adam.clip_factor = static_cast<float>(clip.coef);
    adam.b1 = b1;
    adam.b2 = b2;
    adam.step_size = learning_rate / (1.0 - b1t);
    adam.bc2_sqrt = std::sqrt(1.0 - b2t);
    adam.eps = config_.adam_eps;
    adam.m = adam_m_.data();
    adam.v = adam_v_.data();
    adam.params = policy;
    Kernels().adam(adam);
  };

  for (int epoch = 0; epoch < config_.epochs; ++epoch) {
    if (config_.minibatches == 1) {
      PpoSamples<float> s{n,
                          r.obs.data(),
                          r.actions.data(),
                          old_log_prob_.data(),
                          old_value_.data(),
                          returns_.data(),
                          adv_.data()};
      // Epoch 1's forward is the one just made for the old values.
      step(s, /*reuse=*/epoch == 0);
      continue;
    }
    // Random minibatches without replacement, remainder dropped
    // (torch's BatchSampler(SubsetRandomSampler, drop_last=True)).
    for (int k = 0; k < n; ++k) perm_[k] = k;
    for (int k = n - 1; k > 0; --k) {
      std::swap(perm_[k], perm_[rng.UniformInt(k + 1)]);
    }
    for (int b = 0; b < config_.minibatches; ++b) {
      for (int k = 0; k < mb_size_; ++k) {
        const int j = perm_[b * mb_size_ + k];
        const int dim = layout_.obs_dim;
        std::copy_n(r.obs.data() + dim * j, dim, mb_obs_.data() + dim * k);
        std::copy_n(r.actions.data() + kActionDim * j, kActionDim,
                    mb_act_.data() + kActionDim * k);
        mb_logp_[k] = old_log_prob_[j];
        mb_val_[k] = old_value_[j];
        mb_ret_[k] = returns_[j];
        mb_adv_[k] = adv_[j];
      }
      PpoSamples<float> s{mb_size_,        mb_obs_.data(), mb_act_.data(),
                          mb_logp_.data(), mb_val_.data(), mb_ret_.data(),
                          mb_adv_.data()};
      step(s, /*reuse=*/false);
    }
  }
  return stats;
}

}  // namespace mlin
