#include "common/nn/mlp.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "common/testing/gradient_check.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

using MatD = Eigen::MatrixXd;

std::vector<double> ToDouble(const FloatVector& v) {
  return std::vector<double>(v.begin(), v.end());
}

MatD RandomObs(int n, Rng& rng) {
  MatD x(kObsDim, n);
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < kObsDim; ++i) x(i, j) = 2.0 * rng.Normal();
  }
  return x;
}

// Loss = sum(c .* output) for fixed random c; its gradient by every
// parameter from Backward must match central differences.
void CheckMlpGradient(const MlpLayout& l, double out_scale) {
  Rng rng(11);
  const Genome g = InitGenome({}, rng);
  std::vector<double> p = ToDouble(g.params);
  const int n = 7;
  const MatD x = RandomObs(n, rng);
  MatD c(l.l3.out, n);
  for (int k = 0; k < c.size(); ++k) c.data()[k] = rng.Normal();

  TanhMlp<double> net(l, out_scale, n);
  auto loss = [&](const std::vector<double>& q) {
    net.Forward(q.data(), x, n);
    return (c.array() * net.output().leftCols(n).array()).sum();
  };
  loss(p);
  std::vector<double> grad(p.size(), 0.0);
  net.Backward(p.data(), x, c, n, grad.data());

  // Every bias and log-spaced weights in every layer.
  std::vector<int> idx;
  for (const DenseLayout* d : {&l.l1, &l.l2, &l.l3}) {
    for (int k = 0; k < d->out; k += 7) idx.push_back(d->bias() + k);
    for (int k = 1; k < d->out * d->in; k = k * 3 / 2 + 1) {
      idx.push_back(d->weights() + k);
    }
  }
  const int checked = fixtures::ExpectGradientMatches(loss, p, grad, idx, 1e-6);
  EXPECT_GT(checked, 60);
}

// mlin's float kernels (FloatMlp) against the double reference (TanhMlp,
// itself checked by finite differences above) at awkward sizes: a forward
// and a backward with outputs and every gradient entry within float
// rounding of the double result.
void CheckFloatAgainstDouble(const MlpLayout& l, double out_scale, int n) {
  Rng rng(21 + n);
  const Genome g = InitGenome({}, rng);
  const std::vector<double> pd = ToDouble(g.params);
  MatD x(kObsDim, n);
  for (int k = 0; k < x.size(); ++k)
    x.data()[k] = static_cast<float>(rng.Normal());
  MatD c(l.l3.out, n);
  for (int k = 0; k < c.size(); ++k)
    c.data()[k] = static_cast<float>(rng.Normal());

  TanhMlp<double> ref(l, out_scale, n);
  ref.Forward(pd.data(), x, n);
  std::vector<double> gd(pd.size(), 0.0);
  ref.Backward(pd.data(), x, c, n, gd.data());

  FloatMlp net(l, static_cast<float>(out_scale), n);
  FloatVector xf(static_cast<size_t>(kObsDim) * net.ld());
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < kObsDim; ++i)
      xf[i * net.ld() + j] = static_cast<float>(x(i, j));
  net.Forward(g.params.data(), xf.data(), n);
  for (int o = 0; o < l.l3.out; ++o)
    for (int j = 0; j < n; ++j) net.d_out(o)[j] = static_cast<float>(c(o, j));
  FloatVector gf(g.params.size(), 0.0f);
  net.Backward(g.params.data(), xf.data(), n, gf.data());

  for (int o = 0; o < l.l3.out; ++o) {
    for (int j = 0; j < n; ++j) {
      ASSERT_NEAR(net.out(o, j), ref.output()(o, j),
                  1e-6 + 1e-5 * std::abs(ref.output()(o, j)))
          << "n=" << n << " output (" << o << ", " << j << ")";
    }
  }
  double scale = 0;
  for (int k = l.offset(); k < l.end(); ++k)
    scale = std::max(scale, std::abs(gd[k]));
  for (int k = l.offset(); k < l.end(); ++k) {
    ASSERT_NEAR(gf[k], gd[k], 1e-5 * scale) << "n=" << n << " parameter " << k;
  }
}

TEST(FloatMlpTest, MatchesTheDoubleReferenceAtAwkwardSizes) {
  for (int n : {1, 15, 17, 2001}) {
    CheckFloatAgainstDouble(layout::kActor, kActionScale, n);
    CheckFloatAgainstDouble(layout::kCritic, 0.0, n);
  }
}

TEST(TanhMlpGradientTest, ActorMatchesFiniteDifferences) {
  CheckMlpGradient(layout::kActor, kActionScale);
}

TEST(TanhMlpGradientTest, CriticMatchesFiniteDifferences) {
  CheckMlpGradient(layout::kCritic, 0.0);
}

TEST(TanhMlpTest, BackwardAccumulates) {
  Rng rng(2);
  const Genome g = InitGenome({}, rng);
  std::vector<double> p = ToDouble(g.params);
  const MatD x = RandomObs(3, rng);
  const MatD d = MatD::Ones(1, 3);
  TanhMlp<double> net(layout::kCritic, 0.0, 3);
  net.Forward(p.data(), x, 3);
  std::vector<double> once(p.size(), 0.0), twice(p.size(), 0.0);
  net.Backward(p.data(), x, d, 3, once.data());
  net.Backward(p.data(), x, d, 3, twice.data());
  net.Backward(p.data(), x, d, 3, twice.data());
  const int k = layout::kCritic.l2.weights() + 17;
  EXPECT_NEAR(twice[k], 2 * once[k], 1e-12);
  EXPECT_EQ(once[0], 0.0);  // actor parameters untouched by the critic
}

// The rollout kernels compute what the batched MLP computes.
TEST(StepKernelTest, ActorStepMatchesBatchedForward) {
  Rng rng(3);
  const Genome g = InitGenome({}, rng);
  const MatD x = RandomObs(5, rng);
  Eigen::MatrixXf xf = x.cast<float>();
  StepScratch scratch(5);
  float mu[kActionDim * 5];
  ActorMeanStep(g.params.data(), xf.data(), 5, &scratch, mu);
  std::vector<double> p = ToDouble(g.params);
  TanhMlp<double> net(layout::kActor, kActionScale, 5);
  net.Forward(p.data(), xf.cast<double>(), 5);
  for (int j = 0; j < 5; ++j) {
    for (int d = 0; d < kActionDim; ++d) {
      EXPECT_NEAR(mu[kActionDim * j + d], net.output()(d, j), 1e-6);
    }
  }
}

TEST(StepKernelTest, ColumnsAreBatchInvariant) {
  Rng rng(4);
  const Genome g = InitGenome({}, rng);
  const Eigen::MatrixXf x = RandomObs(8, rng).cast<float>();
  StepScratch scratch(8);
  float mu_all[kActionDim * 8], a_all[kActionDim * 8], s_all[kActionDim * 8];
  ActorMeanStep(g.params.data(), x.data(), 8, &scratch, mu_all);
  InstinctStep(g.params.data(), x.data(), 8, &scratch, a_all, s_all);
  for (int j = 0; j < 8; ++j) {
    float mu[kActionDim], a[kActionDim], s[kActionDim];
    ActorMeanStep(g.params.data(), x.data() + kObsDim * j, 1, &scratch, mu);
    InstinctStep(g.params.data(), x.data() + kObsDim * j, 1, &scratch, a, s);
    for (int d = 0; d < kActionDim; ++d) {
      // Bit-identical, not merely close.
      EXPECT_EQ(mu[d], mu_all[kActionDim * j + d]);
      EXPECT_EQ(a[d], a_all[kActionDim * j + d]);
      EXPECT_EQ(s[d], s_all[kActionDim * j + d]);
    }
  }
}

TEST(StepKernelTest, InstinctHeadsHaveTheirRanges) {
  Rng rng(5);
  Genome g = InitGenome({}, rng);
  // Large head weights: outputs saturate but stay in range.
  for (int k = layout::kInstinct.action.offset;
       k < layout::kInstinct.suppression.end(); ++k) {
    g.params[k] *= 50.0f;
  }
  const Eigen::MatrixXf x = RandomObs(16, rng).cast<float>();
  StepScratch scratch(16);
  float a[kActionDim * 16], s[kActionDim * 16];
  InstinctStep(g.params.data(), x.data(), 16, &scratch, a, s);
  for (int k = 0; k < kActionDim * 16; ++k) {
    EXPECT_LE(std::abs(a[k]), 0.1f + 1e-7f);
    EXPECT_GE(s[k], 0.0f);
    EXPECT_LE(s[k], 1.0f);
  }
}

TEST(StepKernelTest, InstinctMatchesDirectComputation) {
  Rng rng(6);
  const Genome g = InitGenome({}, rng);
  const Eigen::MatrixXf x = RandomObs(1, rng).cast<float>();
  const InstinctLayout& l = layout::kInstinct;
  auto dense = [&](const DenseLayout& d, const Eigen::VectorXd& in) {
    Eigen::Map<const Eigen::MatrixXf> w(g.params.data() + d.weights(), d.out,
                                        d.in);
    Eigen::Map<const Eigen::VectorXf> b(g.params.data() + d.bias(), d.out);
    return Eigen::VectorXd(w.cast<double>() * in + b.cast<double>());
  };
  Eigen::VectorXd h = dense(l.l1, x.col(0).cast<double>()).cwiseMax(0.0);
  h = dense(l.l2, h).cwiseMax(0.0);
  const Eigen::VectorXd act = 0.1 * dense(l.action, h).array().tanh();
  const Eigen::VectorXd sup =
      1.0 / (1.0 + (-dense(l.suppression, h).array()).exp());
  StepScratch scratch(1);
  float a[kActionDim], s[kActionDim];
  InstinctStep(g.params.data(), x.data(), 1, &scratch, a, s);
  for (int d = 0; d < kActionDim; ++d) {
    EXPECT_NEAR(a[d], act(d), 1e-6);
    EXPECT_NEAR(s[d], sup(d), 1e-6);
  }
}

}  // namespace
}  // namespace mlin
