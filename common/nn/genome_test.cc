#include "common/nn/genome.h"

#include <cmath>

#include "Eigen/Dense"
#include "common/env/env.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(GenomeLayoutTest, MatchesSpecSizes) {
  EXPECT_EQ(layout::kGenomeSize, 34309);
  EXPECT_EQ(layout::kPolicySize, 11402 + 2 + 11301);
  EXPECT_EQ(layout::kInstinct.l1.offset, layout::kPolicySize);
  EXPECT_EQ(layout::kCritic.l1.in, 10);
  EXPECT_EQ(layout::kCritic.l3.out, 1);
  EXPECT_EQ(layout::kInstinct.suppression.out, 2);
}

TEST(GenomeInitTest, DefaultInitWithinFanInBounds) {
  Rng rng(1);
  const Genome g = InitGenome(GenomeInitConfig{}, rng);
  ASSERT_EQ(g.params.size(), static_cast<size_t>(layout::kGenomeSize));
  EXPECT_EQ(g.learning_rate, 0.01);
  auto check = [&](const DenseLayout& l) {
    const float bound = 1.0f / std::sqrt(static_cast<float>(l.in));
    double sq = 0;
    for (int k = l.offset; k < l.end(); ++k) {
      ASSERT_LE(std::abs(g.params[k]), bound);
      sq += g.params[k] * g.params[k];
    }
    // U(-b, b) has variance b^2 / 3.
    EXPECT_NEAR(sq / l.size(), bound * bound / 3, bound * bound * 0.1);
  };
  check(layout::kActor.l1);
  check(layout::kActor.l2);
  check(layout::kCritic.l2);
  check(layout::kInstinct.l2);
  check(layout::kInstinct.suppression);
  EXPECT_FLOAT_EQ(g.params[layout::kLogStd], std::log(0.05f));
  EXPECT_FLOAT_EQ(g.params[layout::kLogStd + 1], std::log(0.05f));
}

TEST(GenomeInitTest, OrthogonalInitIsOrthogonalWithGain) {
  Rng rng(2);
  GenomeInitConfig config;
  config.policy_init = PolicyInit::kOrthogonal;
  const Genome g = InitGenome(config, rng);
  auto gram = [&](const DenseLayout& l) {
    Eigen::Map<const Eigen::MatrixXf> w(g.params.data() + l.weights(), l.out,
                                        l.in);
    // Rows orthonormal if out <= in, else columns.
    return l.out <= l.in ? Eigen::MatrixXf(w * w.transpose())
                         : Eigen::MatrixXf(w.transpose() * w);
  };
  const Eigen::MatrixXf h = gram(layout::kActor.l2);
  EXPECT_TRUE(h.isApprox(2.0f * Eigen::MatrixXf::Identity(100, 100), 1e-4f));
  const Eigen::MatrixXf head = gram(layout::kActor.l3);
  EXPECT_TRUE(head.isApprox(Eigen::MatrixXf::Identity(2, 2), 1e-4f));
  const Eigen::MatrixXf first = gram(layout::kCritic.l1);  // 100x10
  EXPECT_TRUE(first.isApprox(2.0f * Eigen::MatrixXf::Identity(10, 10), 1e-4f));
  for (int o = 0; o < 100; ++o) {
    EXPECT_EQ(g.params[layout::kActor.l2.bias() + o], 0.0f);
  }
  // The instinct keeps PyTorch's default even here.
  EXPECT_NE(g.params[layout::kInstinct.l1.bias()], 0.0f);
}

TEST(GenomeInitTest, SameSeedSameGenome) {
  Rng a(9), b(9), c(10);
  EXPECT_EQ(InitGenome({}, a), InitGenome({}, b));
  Rng d(9);
  EXPECT_FALSE(InitGenome({}, d) == InitGenome({}, c));
}

TEST(GenomeMutateTest, NoiseHasRequestedSd) {
  FloatVector p(100000, 1.0f);
  Rng rng(3);
  MutateParams(0.01, rng, absl::MakeSpan(p));
  double s1 = 0, s2 = 0;
  for (float v : p) {
    s1 += v - 1.0;
    s2 += (v - 1.0) * (v - 1.0);
  }
  EXPECT_NEAR(s1 / p.size(), 0.0, 1e-4);
  EXPECT_NEAR(std::sqrt(s2 / p.size()), 0.01, 1e-4);
}

TEST(GenomeSerializeTest, RoundTripIsBitExact) {
  Rng rng(4);
  Genome g = InitGenome({}, rng);
  g.learning_rate = 0.0123456789;
  g.params[5] = -0.0f;
  const std::string bytes = SerializeGenome(g);
  EXPECT_EQ(bytes.size(), 20u + 4u * layout::kGenomeSize);
  auto back = ParseGenome(bytes);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(HashGenome(*back), HashGenome(g));
  EXPECT_TRUE(std::signbit(back->params[5]));
  EXPECT_EQ(back->learning_rate, g.learning_rate);
}

TEST(GenomeSerializeTest, RejectsBadInput) {
  EXPECT_FALSE(ParseGenome("").ok());
  EXPECT_FALSE(ParseGenome("garbage bytes that are long enough").ok());
  Rng rng(5);
  std::string bytes = SerializeGenome(InitGenome({}, rng));
  EXPECT_FALSE(ParseGenome(bytes.substr(0, bytes.size() - 1)).ok());
  std::string wrong_version = bytes;
  wrong_version[4] = 9;
  auto st = ParseGenome(wrong_version);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.status().message().find("version"), std::string::npos);
}

TEST(GenomeSerializeTest, PackIsLittleEndianFloat32) {
  const FloatVector v = {1.0f};
  const std::string s = PackFloats(v);
  ASSERT_EQ(s.size(), 4u);
  EXPECT_EQ(static_cast<unsigned char>(s[3]), 0x3f);  // 0x3f800000
  EXPECT_EQ(static_cast<unsigned char>(s[2]), 0x80);
  FloatVector back;
  ASSERT_TRUE(UnpackFloats(s, 1, &back).ok());
  EXPECT_EQ(back[0], 1.0f);
  EXPECT_FALSE(UnpackFloats(s, 2, &back).ok());
}

TEST(GenomeLayoutTest, FollowsTheObservationSize) {
  // The navigation task's layout is SPEC §2's, version 1.
  EXPECT_EQ(layout::kNav2d.genome_size, 34309);
  EXPECT_EQ(layout::kNav2d.version(), 1u);
  // Each observation input is one column more in the actor's, the critic's
  // and the instinct's first layers: 3 * 100 parameters.
  const GenomeLayout pg = GenomeLayout::For(36);
  EXPECT_EQ(pg.genome_size, 34309 + 26 * 300);
  EXPECT_EQ(pg.version(), 2u);
  EXPECT_EQ(pg.actor.l1.in, 36);
  EXPECT_EQ(pg.instinct.l1.in, 36);
  EXPECT_EQ(pg.instinct.end(), pg.genome_size);
  for (int obs : {1, 10, 36, kMaxObsDim}) {
    auto l = LayoutForParamCount(GenomeLayout::For(obs).genome_size);
    ASSERT_TRUE(l.ok()) << obs;
    EXPECT_EQ(l->obs_dim, obs);
  }
  EXPECT_FALSE(LayoutForParamCount(34310).ok());
  EXPECT_FALSE(
      LayoutForParamCount(GenomeLayout::For(kMaxObsDim + 1).genome_size).ok());
}

TEST(GenomeLayoutTest, PointGoalGenomesRoundTripAsVersion2) {
  GenomeInitConfig init;
  init.obs_dim = kPointGoalObsDim;
  Rng rng(3);
  const Genome g = InitGenome(init, rng);
  ASSERT_EQ(g.params.size(),
            static_cast<size_t>(GenomeLayout::For(36).genome_size));
  const std::string bytes = SerializeGenome(g);
  uint32_t version;
  std::memcpy(&version, bytes.data() + 4, 4);
  EXPECT_EQ(version, 2u);
  auto back = ParseGenome(bytes);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(*back == g);
  // A version that disagrees with the count is refused.
  std::string wrong = bytes;
  wrong[4] = 1;
  EXPECT_FALSE(ParseGenome(wrong).ok());
}

}  // namespace
}  // namespace mlin
