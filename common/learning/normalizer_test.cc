#include "common/learning/normalizer.h"

#include <cmath>
#include <vector>

#include "gtest/gtest.h"

namespace mlin {
namespace {

// baselines' RunningMeanStd after k one-sample updates equals merging the
// prior (mean 0, var 1, count 1e-4) with the k samples' batch statistics.
TEST(RunningMeanStdTest, MatchesBatchMerge) {
  const std::vector<double> xs = {0.3, -1.2, 4.0, 0.0, 2.5, 2.5, -0.7};
  RunningMeanStd<1> rms;
  for (double x : xs) rms.Update(&x);
  const double k = xs.size();
  double mean = 0;
  for (double x : xs) mean += x;
  mean /= k;
  double m2 = 0;
  for (double x : xs) m2 += (x - mean) * (x - mean);
  const double c0 = 1e-4, total = c0 + k;
  const double merged_mean = mean * k / total;
  const double merged_var =
      (1.0 * c0 + m2 + mean * mean * c0 * k / total) / total;
  EXPECT_NEAR(rms.mean[0], merged_mean, 1e-12);
  EXPECT_NEAR(rms.var[0], merged_var, 1e-12);
  EXPECT_NEAR(rms.count, total, 1e-12);
}

TEST(NormalizerTest, FirstObservationUpdatesThenNormalises) {
  NormalizerConfig config;
  Normalizer norm(config);
  norm.Clear();
  double raw[kObsDim] = {0.2, -0.1, 1, 1, 1, 1, 1, 1, 1, 1};
  float out[kObsDim];
  norm.Observation(raw, out, true);
  // After one sample from the prior: mean ~ x, var ~ 1e-4 * (1 + x^2): the
  // normalised value is (x - mean)/sqrt(var + 1e-8), tiny but exact here.
  for (int i = 0; i < kObsDim; ++i) {
    const double c = 1e-4, t = c + 1;
    const double mean = raw[i] / t;
    const double var = (c + raw[i] * raw[i] * c / t) / t;
    EXPECT_NEAR(out[i], (raw[i] - mean) / std::sqrt(var + 1e-8), 1e-5);
  }
}

TEST(NormalizerTest, FrozenStatisticsDoNotMove) {
  Normalizer norm(NormalizerConfig{});
  norm.Clear();
  double raw[kObsDim] = {0.1, 0.2, 1, 1, 1, 1, 1, 1, 1, 1};
  float out[kObsDim];
  for (int i = 0; i < 5; ++i) {
    raw[0] += 0.05;
    norm.Observation(raw, out, true);
  }
  const double count = norm.obs_stats().count;
  const double mean0 = norm.obs_stats().mean[0];
  float a[kObsDim], b[kObsDim];
  norm.Observation(raw, a, false);
  norm.Observation(raw, b, false);
  EXPECT_EQ(norm.obs_stats().count, count);
  EXPECT_EQ(norm.obs_stats().mean[0], mean0);
  for (int i = 0; i < kObsDim; ++i) EXPECT_EQ(a[i], b[i]);
}

TEST(NormalizerTest, ObservationsAreClipped) {
  Normalizer norm(NormalizerConfig{});
  norm.Clear();
  double raw[kObsDim] = {0, 0, 1, 1, 1, 1, 1, 1, 1, 1};
  float out[kObsDim];
  for (int i = 0; i < 50; ++i) norm.Observation(raw, out, true);
  raw[0] = 1e6;  // a far outlier
  norm.Observation(raw, out, false);
  EXPECT_EQ(out[0], 10.0f);
}

TEST(NormalizerTest, RewardDividedByReturnStd) {
  NormalizerConfig config;
  Normalizer norm(config);
  norm.Clear();
  // Reference: the discounted return's running variance, reset on done.
  RunningMeanStd<1> ret;
  double g = 0;
  const double rewards[] = {-0.6, -0.5, -10.4, -0.3, -0.2, -0.1};
  const bool dones[] = {false, false, true, false, false, true};
  for (int t = 0; t < 6; ++t) {
    g = g * 0.99 + rewards[t];
    ret.Update(&g);
    const double want =
        std::clamp(rewards[t] / std::sqrt(ret.var[0] + 1e-8), -10.0, 10.0);
    EXPECT_NEAR(norm.Reward(rewards[t], dones[t]), want, 1e-5) << t;
    if (dones[t]) g = 0;
  }
}

TEST(NormalizerTest, SwitchedOffPassesThrough) {
  NormalizerConfig config;
  config.normalize_obs = false;
  config.normalize_reward = false;
  Normalizer norm(config);
  norm.Clear();
  double raw[kObsDim] = {0.25, -0.5, 1, 0.5, 1, 1, 1, 1, 1, 1};
  float out[kObsDim];
  norm.Observation(raw, out, true);
  for (int i = 0; i < kObsDim; ++i)
    EXPECT_EQ(out[i], static_cast<float>(raw[i]));
  EXPECT_EQ(norm.Reward(-3.5, false), -3.5f);
}

}  // namespace
}  // namespace mlin
