// The inner loop's learner: one PPO update (SPEC §3; the authors used the
// ikostrikov pytorch-a2c-ppo-acktr implementation with these settings).
//
// Returns without GAE, R_t = r_t + gamma * mask_{t+1} * R_{t+1}, bootstrapped
// from V of the observation after the last step; advantages A = R - V,
// normalised by (A - mean) / (sample std + 1e-5). Then `epochs` passes over
// `minibatches` minibatches of:
//   ratio = exp(log pi(a_p) - log pi_old(a_p))
//   L_pi  = -mean(min(ratio A, clip(ratio, 1-c, 1+c) A))
//   L_V   = 0.5 mean(max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2))
//   loss  = value_loss_coef L_V + L_pi - entropy_coef mean(entropy)
// with a global gradient-norm clip and Adam (eps 1e-5) created fresh for the
// lifetime. Gradients reach the actor, log sigma and critic only: the
// instinct is not part of the parameters this class sees.
//
// log pi_old and V_old are computed by the update itself from the stored
// observations with the pre-update parameters (mathematically what the
// rollout would have stored; it makes epoch 1's ratio exactly 1).
#ifndef MLIN_COMMON_LEARNING_PPO_H_
#define MLIN_COMMON_LEARNING_PPO_H_

#include <vector>

#include "Eigen/Core"
#include "common/math/aligned.h"
#include "common/math/rng.h"
#include "common/nn/genome.h"
#include "common/nn/mlp.h"

namespace mlin {

struct PpoConfig {
  double gamma = 0.99;             // paper §"Implementation"
  double clip_param = 0.2;         // paper
  int epochs = 4;                  // paper
  int minibatches = 1;             // authors' run script (num_mini_batch 1)
  double value_loss_coef = 0.5;    // paper
  double entropy_coef = 0.01;      // paper
  double max_grad_norm = 0.5;      // ikostrikov default
  double adam_eps = 1e-5;          // authors' run script
  double adam_beta1 = 0.9;         // torch default
  double adam_beta2 = 0.999;       // torch default
  bool clipped_value_loss = true;  // ikostrikov default
  double advantage_eps = 1e-5;     // ikostrikov
};

// The loss terms of one evaluation of the PPO objective.
struct PpoLossTerms {
  double policy_loss = 0;  // L_pi
  double value_loss = 0;   // L_V (before value_loss_coef)
  double entropy = 0;      // mean entropy
  double total = 0;        // the minimised loss
  double surrogate = 0;    // mean(min(...)) = -L_pi
  int clipped_ratio = 0;   // samples whose ratio left [1-c, 1+c]
  int clipped_value = 0;   // samples whose value clip was active
};

// A batch of n samples as the loss sees it; all arrays are float or double
// to match T. Observations are kObsDim x n, column-major.
template <typename T>
struct PpoSamples {
  int n = 0;
  const T* obs = nullptr;
  const T* actions = nullptr;  // kActionDim x n, the raw a_p
  const T* old_log_prob = nullptr;
  const T* old_value = nullptr;
  const T* returns = nullptr;
  const T* advantages = nullptr;  // already normalised
};

namespace internal {

// The actor and critic as the objective sees them: outputs by (row, sample),
// the loss's derivatives set by (row, sample), then one Backward.
template <typename T>
class PolicyNets;

// float: mlin's own kernels (the lifetime's numerics).
template <>
class PolicyNets<float> {
 public:
  PolicyNets(int max_batch, const GenomeLayout& l, double action_scale);
  void Forward(const float* policy, const float* obs, int n);
  float mean(int d, int j) const { return actor_.out(d, j); }
  float value(int j) const { return critic_.out(0, j); }
  void set_d_mean(int d, int j, float g) { actor_.d_out(d)[j] = g; }
  void set_d_value(int j, float g) { critic_.d_out(0)[j] = g; }
  // Writes the actor's and critic's ranges of grad.
  void Backward(const float* policy, int n, float* grad);

 private:
  int obs_dim_;
  FloatMlp actor_, critic_;
  FloatVector x_;  // the observations, row-major (obs_dim x ld)
};

// double: the Eigen reference of the gradient checks.
template <>
class PolicyNets<double> {
 public:
  using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic>;
  PolicyNets(int max_batch, const GenomeLayout& l, double action_scale);
  void Forward(const double* policy, const double* obs, int n);
  double mean(int d, int j) const { return actor_.output()(d, j); }
  double value(int j) const { return critic_.output()(0, j); }
  void set_d_mean(int d, int j, double g) { d_mean_(d, j) = g; }
  void set_d_value(int j, double g) { d_value_(0, j) = g; }
  // Accumulates into the actor's and critic's ranges of grad.
  void Backward(const double* policy, int n, double* grad);

 private:
  int obs_dim_;
  TanhMlp<double> actor_, critic_;
  Mat d_mean_, d_value_;
  const double* obs_ = nullptr;  // of the last Forward
};

}  // namespace internal

// The PPO objective and its gradient for the policy prefix of a genome
// (actor, log_std, critic). Buffers sized for `max_batch` samples.
template <typename T>
class PpoObjective {
 public:
  // `l`: the genome's layout; `action_scale`: the environment's
  // (common/env/env.h).
  PpoObjective(const PpoConfig& config, int max_batch,
               const GenomeLayout& l = layout::kNav2d,
               double action_scale = kActionScale);

  // Forward both nets on the samples, then the loss. Writes the gradient of
  // `total` by every policy parameter into grad (kPolicySize values,
  // overwritten). If `reuse_forward`, the activations of the last
  // `ForwardOnly` on the same samples are used instead of a new forward.
  PpoLossTerms LossAndGradient(const T* policy, const PpoSamples<T>& s, T* grad,
                               bool reuse_forward = false);

  // Forward only: the actor's mean and the critic's value for n samples
  // (obs kObsDim x n, column-major), read by mean() and value().
  void ForwardOnly(const T* policy, const T* obs, int n);
  T mean(int d, int j) const { return nets_.mean(d, j); }
  T value(int j) const { return nets_.value(j); }

  static T LogProb(const T* a, const T* mu, const T* log_std);
  // The same with sigma = e^log_std already computed (the same bits).
  static T LogProb(const T* a, const T* mu, const T* log_std, const T* sigma);

 private:
  PpoConfig config_;
  GenomeLayout layout_;
  internal::PolicyNets<T> nets_;
  std::vector<double> ratio_;  // per sample: log pi - log pi_old, then e^that
};

// Diagnostics of one update.
struct PpoStats {
  PpoLossTerms first;  // the loss of the first minibatch of the first epoch
  PpoLossTerms last;   // the loss of the last minibatch of the last epoch
  double grad_norm_first = 0;  // before clipping
};

// The rollout an update learns from (float, as stored by the lifetime).
struct Rollout {
  int steps = 0;  // n
  int obs_dim = kObsDim;
  FloatVector obs;      // obs_dim x (n + 1): includes the obs after
                        // the last step (bootstrap)
  FloatVector actions;  // kActionDim x n, raw policy samples a_p
  FloatVector rewards;  // n, as the learner sees them
  FloatVector masks;    // n + 1; masks[t+1] = 0 if step t ended an
                        // episode; masks[0] = 1
  void Resize(int n, int obs_dim = kObsDim);
};

// One PPO update in float32, allocation-free after construction.
class PpoUpdater {
 public:
  PpoUpdater(const PpoConfig& config, int rollout_steps,
             const GenomeLayout& l = layout::kNav2d,
             double action_scale = kActionScale);

  // Updates policy (kPolicySize floats) in place from the rollout, with a
  // fresh Adam at `learning_rate`. `rng` drives minibatch shuffling (unused
  // with one minibatch).
  PpoStats Update(const Rollout& rollout, double learning_rate, Rng& rng,
                  float* policy);

  // For tests: the returns and normalised advantages of the last update.
  const FloatVector& returns() const { return returns_; }
  const FloatVector& advantages() const { return adv_; }
  const FloatVector& old_log_prob() const { return old_log_prob_; }
  const FloatVector& old_value() const { return old_value_; }

 private:
  PpoConfig config_;
  GenomeLayout layout_;
  int n_;
  int mb_size_;
  PpoObjective<float> objective_;
  FloatVector old_log_prob_, old_value_, returns_, adv_;
  FloatVector grad_;
  std::vector<double> adam_m_, adam_v_;
  // Minibatch gather buffers (used only with more than one minibatch).
  std::vector<int> perm_;
  FloatVector mb_obs_, mb_act_, mb_logp_, mb_val_, mb_ret_, mb_adv_;
};

// torch's clip_grad_norm_: the global L2 norm of a gradient and the factor
// max_norm / (norm + 1e-6) it is scaled by when that is below 1.
struct GradClip {
  double norm = 0;
  double coef = 1;
  bool active() const { return coef < 1.0; }
};
GradClip ComputeGradClip(const float* grad, int n, double max_norm);

// Applies the clip in place (float32: grad[k] *= float(coef)); returns the
// norm before it. The PPO update folds the same scaling into its Adam pass.
double ClipGradNorm(float* grad, int n, double max_norm);

}  // namespace mlin

#endif  // MLIN_COMMON_LEARNING_PPO_H_
