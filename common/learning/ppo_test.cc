#include "common/learning/ppo.h"

#include <cmath>
#include <vector>

#include "common/env/point_goal_env.h"
#include "common/testing/gradient_check.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

// A small batch around the current policy whose old log-probabilities and
// values are shifted, so that both the clipped and the unclipped branches of
// the policy and value losses are exercised.
struct Batch {
  int n;
  std::vector<double> obs, actions, old_logp, old_value, returns, adv;
  PpoSamples<double> View() const {
    return {n,
            obs.data(),
            actions.data(),
            old_logp.data(),
            old_value.data(),
            returns.data(),
            adv.data()};
  }
};

// PointGoal's observation size and action scale (common/env/env.h): the same
// checks run through its layout.
const GenomeLayout kPointGoalLayout = GenomeLayout::For(kPointGoalObsDim);
constexpr double kPointGoalScale = 1.0;

Batch MakeBatch(const std::vector<double>& policy, int n, Rng& rng,
                const GenomeLayout& l = layout::kNav2d,
                double scale = kActionScale) {
  Batch b;
  b.n = n;
  b.obs.resize(l.obs_dim * n);
  for (double& v : b.obs) v = 1.5 * rng.Normal();
  PpoObjective<double> obj(PpoConfig{}, n, l, scale);
  obj.ForwardOnly(policy.data(), b.obs.data(), n);
  const double* log_std = policy.data() + l.log_std;
  for (int j = 0; j < n; ++j) {
    for (int d = 0; d < kActionDim; ++d) {
      b.actions.push_back(obj.mean(d, j) + std::exp(log_std[d]) * rng.Normal());
    }
    const double mu[kActionDim] = {obj.mean(0, j), obj.mean(1, j)};
    const double lp = PpoObjective<double>::LogProb(
        b.actions.data() + kActionDim * j, mu, log_std);
    b.old_logp.push_back(lp + (rng.Uniform() - 0.5) * 0.9);
    b.old_value.push_back(obj.value(j) + (rng.Uniform() - 0.5) * 1.0);
    b.returns.push_back(rng.Normal());
    b.adv.push_back(rng.Normal());
  }
  return b;
}

std::vector<double> PolicyD(uint64_t seed,
                            const GenomeLayout& l = layout::kNav2d,
                            double sigma = 0.05) {
  Rng rng(seed);
  GenomeInitConfig init;
  init.obs_dim = l.obs_dim;
  init.initial_sigma = sigma;
  const Genome g = InitGenome(init, rng);
  return std::vector<double>(g.params.begin(),
                             g.params.begin() + l.policy_size);
}

void CheckFullLossGradient(const GenomeLayout& l, double scale, double sigma) {
  std::vector<double> p = PolicyD(21, l, sigma);
  Rng rng(22);
  const Batch b = MakeBatch(p, 24, rng, l, scale);
  PpoObjective<double> obj(PpoConfig{}, b.n, l, scale);
  std::vector<double> grad(l.policy_size);
  const PpoLossTerms terms =
      obj.LossAndGradient(p.data(), b.View(), grad.data());
  // Both regions of both clips are present in this batch.
  EXPECT_GT(terms.clipped_ratio, 0);
  EXPECT_LT(terms.clipped_ratio, b.n);
  EXPECT_GT(terms.clipped_value, 0);
  EXPECT_LT(terms.clipped_value, b.n);

  std::vector<double> scratch(l.policy_size);
  auto loss = [&](const std::vector<double>& q) {
    return obj.LossAndGradient(q.data(), b.View(), scratch.data()).total;
  };
  std::vector<int> idx = {l.log_std, l.log_std + 1};
  for (const MlpLayout* m : {&l.actor, &l.critic}) {
    for (const DenseLayout* d : {&m->l1, &m->l2, &m->l3}) {
      for (int k = 0; k < d->out; k += 9) idx.push_back(d->bias() + k);
      for (int k = 2; k < d->out * d->in; k = k * 2 + 3) {
        idx.push_back(d->weights() + k);
      }
    }
  }
  fixtures::ExpectGradientMatches(loss, p, grad, idx, 2e-6);
}

TEST(PpoGradientTest, FullLossMatchesFiniteDifferences) {
  CheckFullLossGradient(layout::kNav2d, kActionScale, 0.05);
}

// Through PointGoal's 36 observation inputs and unit action scale.
TEST(PpoGradientTest, FullLossMatchesFiniteDifferencesPointGoalSizes) {
  CheckFullLossGradient(kPointGoalLayout, kPointGoalScale, 0.5);
}

TEST(PpoGradientTest, UnclippedValueLossGradient) {
  PpoConfig config;
  config.clipped_value_loss = false;
  std::vector<double> p = PolicyD(23);
  Rng rng(24);
  const Batch b = MakeBatch(p, 12, rng);
  PpoObjective<double> obj(config, b.n);
  std::vector<double> grad(layout::kPolicySize), scratch(layout::kPolicySize);
  obj.LossAndGradient(p.data(), b.View(), grad.data());
  const int k = layout::kCritic.l3.bias();
  const double h = 1e-6;
  std::vector<double> q = p;
  q[k] += h;
  const double up =
      obj.LossAndGradient(q.data(), b.View(), scratch.data()).total;
  q[k] -= 2 * h;
  const double dn =
      obj.LossAndGradient(q.data(), b.View(), scratch.data()).total;
  EXPECT_NEAR(grad[k], (up - dn) / (2 * h), 1e-6);
}

void CheckFloatAgreesWithDouble(const GenomeLayout& l, double scale,
                                double sigma) {
  std::vector<double> p = PolicyD(25, l, sigma);
  Rng rng(26);
  const Batch b = MakeBatch(p, 32, rng, l, scale);
  PpoObjective<double> od(PpoConfig{}, b.n, l, scale);
  std::vector<double> gd(l.policy_size);
  const double ld = od.LossAndGradient(p.data(), b.View(), gd.data()).total;

  auto f = [](const std::vector<double>& v) {
    return FloatVector(v.begin(), v.end());
  };
  const FloatVector pf = f(p), obs = f(b.obs), act = f(b.actions),
                    lp = f(b.old_logp), ov = f(b.old_value), ret = f(b.returns),
                    adv = f(b.adv);
  PpoObjective<float> of(PpoConfig{}, b.n, l, scale);
  FloatVector gf(l.policy_size);
  const PpoSamples<float> s{b.n,       obs.data(), act.data(), lp.data(),
                            ov.data(), ret.data(), adv.data()};
  const double lf = of.LossAndGradient(pf.data(), s, gf.data()).total;
  EXPECT_NEAR(lf, ld, 1e-4 * (1 + std::abs(ld)));
  double num = 0, den = 0;
  for (int k = 0; k < l.policy_size; ++k) {
    num += (gf[k] - gd[k]) * (gf[k] - gd[k]);
    den += gd[k] * gd[k];
  }
  EXPECT_LT(std::sqrt(num / den), 1e-3);
}

TEST(PpoGradientTest, FloatPathAgreesWithDouble) {
  CheckFloatAgreesWithDouble(layout::kNav2d, kActionScale, 0.05);
}

TEST(PpoGradientTest, FloatPathAgreesWithDoublePointGoalSizes) {
  CheckFloatAgreesWithDouble(kPointGoalLayout, kPointGoalScale, 0.5);
}

TEST(PpoGradientTest, EntropyIsStateIndependentGaussian) {
  std::vector<double> p = PolicyD(27);
  Rng rng(28);
  const Batch b = MakeBatch(p, 4, rng);
  PpoObjective<double> obj(PpoConfig{}, b.n);
  std::vector<double> grad(layout::kPolicySize);
  const PpoLossTerms t = obj.LossAndGradient(p.data(), b.View(), grad.data());
  const double want = 2 * (0.5 + 0.5 * std::log(2 * M_PI) + std::log(0.05f));
  EXPECT_NEAR(t.entropy, want, 1e-6);
}

TEST(ClipGradNormTest, ScalesOnlyAboveMax) {
  FloatVector g = {3.0f, 4.0f};
  EXPECT_NEAR(ClipGradNorm(g.data(), 2, 0.5), 5.0, 1e-9);
  EXPECT_NEAR(std::hypot(g[0], g[1]), 0.5, 1e-6);
  FloatVector small = {0.1f, 0.1f};
  ClipGradNorm(small.data(), 2, 0.5);
  EXPECT_EQ(small[0], 0.1f);
}

// A rollout from the policy itself in a fake world: rewards from a fixed rule.
Rollout MakeRollout(const FloatVector& policy, int n, Rng& rng) {
  Rollout r;
  r.Resize(n);
  for (float& v : r.obs) v = static_cast<float>(rng.Normal());
  PpoObjective<float> obj(PpoConfig{}, n);
  obj.ForwardOnly(policy.data(), r.obs.data(), n);
  for (int j = 0; j < n; ++j) {
    for (int d = 0; d < kActionDim; ++d) {
      r.actions[kActionDim * j + d] =
          obj.mean(d, j) + 0.05f * static_cast<float>(rng.Normal());
    }
    // Reward: moving along +x is good.
    r.rewards[j] = 10.0f * r.actions[kActionDim * j];
    r.masks[j + 1] = (j % 21 == 20) ? 0.0f : 1.0f;
  }
  return r;
}

TEST(PpoUpdaterTest, ReturnsAreDiscountedWithMasksAndBootstrap) {
  Rng rng(31);
  Genome g = InitGenome({}, rng);
  // Critic output == 2.5 everywhere: zero last layer, bias 2.5.
  const DenseLayout& out = layout::kCritic.l3;
  for (int k = out.weights(); k < out.end(); ++k) g.params[k] = 0.0f;
  g.params[out.bias()] = 2.5f;
  FloatVector policy(g.params.begin(), g.params.begin() + layout::kPolicySize);
  Rollout r = MakeRollout(policy, 5, rng);
  r.rewards = {1, 2, 3, 4, 5};
  r.masks = {1, 1, 0, 1, 1, 1};  // step 1 ended an episode
  PpoUpdater up(PpoConfig{}, 5);
  up.Update(r, 0.0, rng, policy.data());
  const double v = 2.5, y = 0.99;
  const double r4 = 5 + y * v, r3 = 4 + y * r4, r2 = 3 + y * r3;
  const double r1 = 2 + y * 0 * r2, r0 = 1 + y * r1;
  const double want[5] = {r0, r1, r2, r3, r4};
  for (int t = 0; t < 5; ++t) EXPECT_NEAR(up.returns()[t], want[t], 1e-5);
  // Normalised advantages: mean 0, sample sd 1 (up to the 1e-5 epsilon).
  double m = 0, s = 0;
  for (float a : up.advantages()) m += a;
  m /= 5;
  for (float a : up.advantages()) s += (a - m) * (a - m);
  EXPECT_NEAR(m, 0.0, 1e-6);
  EXPECT_NEAR(std::sqrt(s / 4), 1.0, 1e-4);
}

TEST(PpoUpdaterTest, ZeroLearningRateLeavesPolicyUnchanged) {
  Rng rng(32);
  const Genome g = InitGenome({}, rng);
  FloatVector policy(g.params.begin(), g.params.begin() + layout::kPolicySize);
  const FloatVector before = policy;
  Rollout r = MakeRollout(policy, 64, rng);
  PpoUpdater up(PpoConfig{}, 64);
  const PpoStats st = up.Update(r, 0.0, rng, policy.data());
  EXPECT_EQ(policy, before);
  EXPECT_EQ(st.first.clipped_ratio, 0);  // epoch 1: ratio exactly 1
}

// On a fixed batch the update must improve its own objective: a higher
// clipped surrogate and a lower value loss than before the update.
TEST(PpoUpdaterTest, UpdateRaisesSurrogateAndLowersValueLoss) {
  for (uint64_t seed : {41, 42, 43}) {
    Rng rng(seed);
    const Genome g = InitGenome({}, rng);
    FloatVector policy(g.params.begin(),
                       g.params.begin() + layout::kPolicySize);
    Rollout r = MakeRollout(policy, 400, rng);
    PpoUpdater up(PpoConfig{}, 400);
    const PpoStats st = up.Update(r, 0.003, rng, policy.data());
    PpoObjective<float> obj(PpoConfig{}, 400);
    FloatVector grad(layout::kPolicySize);
    const PpoSamples<float> s{400,
                              r.obs.data(),
                              r.actions.data(),
                              up.old_log_prob().data(),
                              up.old_value().data(),
                              up.returns().data(),
                              up.advantages().data()};
    const PpoLossTerms after =
        obj.LossAndGradient(policy.data(), s, grad.data());
    EXPECT_GT(after.surrogate, st.first.surrogate + 1e-3) << seed;
    EXPECT_LT(after.value_loss, st.first.value_loss) << seed;
  }
}

TEST(PpoUpdaterTest, MinibatchesAreSupported) {
  PpoConfig config;
  config.minibatches = 4;
  Rng rng(51);
  const Genome g = InitGenome({}, rng);
  FloatVector policy(g.params.begin(), g.params.begin() + layout::kPolicySize);
  Rollout r = MakeRollout(policy, 200, rng);
  FloatVector a = policy, b = policy;
  Rng r1(7), r2(7);
  PpoUpdater up(config, 200);
  up.Update(r, 0.003, r1, a.data());
  up.Update(r, 0.003, r2, b.data());
  EXPECT_EQ(a, b);  // shuffling is seeded
  EXPECT_NE(a, policy);
}

}  // namespace
}  // namespace mlin
