#include "common/math/rng.h"

#include <cmath>
#include <set>

#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(RngTest, SameSeedSameStream) {
  Rng a(42), b(42);
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(a.Next(), b.Next());
  Rng c(42), d(42);
  for (int i = 0; i < 1000; ++i) ASSERT_EQ(c.Normal(), d.Normal());
}

TEST(RngTest, DifferentSeedsDiffer) {
  Rng a(1), b(2);
  int same = 0;
  for (int i = 0; i < 100; ++i) same += a.Next() == b.Next();
  EXPECT_EQ(same, 0);
}

TEST(RngTest, KnownFirstValuesAreStable) {
  // Results of every experiment depend on these: pin them so an accidental
  // change to the engine, the seeding or the seed hash fails loudly. (The
  // first value is xoshiro256**'s with SplitMix64(0) seeding.)
  Rng r(0);
  EXPECT_EQ(r.Next(), 11091344671253066420ULL);
  EXPECT_EQ(r.Next(), 13793997310169335082ULL);
  EXPECT_EQ(DeriveSeed(1, Stream::kLifetime, 2, 3, 4), 5681487386484290108ULL);
  Rng n(42);
  EXPECT_NEAR(n.Normal(), -0.72621913824478568, 1e-15);
}

TEST(RngTest, DeriveSeedDependsOnEveryField) {
  std::set<uint64_t> seeds;
  const uint64_t base = DeriveSeed(7, Stream::kLifetime, 3, 5, 1);
  seeds.insert(base);
  seeds.insert(DeriveSeed(8, Stream::kLifetime, 3, 5, 1));
  seeds.insert(DeriveSeed(7, Stream::kSelect, 3, 5, 1));
  seeds.insert(DeriveSeed(7, Stream::kLifetime, 4, 5, 1));
  seeds.insert(DeriveSeed(7, Stream::kLifetime, 3, 6, 1));
  seeds.insert(DeriveSeed(7, Stream::kLifetime, 3, 5, 2));
  // Swapping two fields must not collide either.
  seeds.insert(DeriveSeed(7, Stream::kLifetime, 5, 3, 1));
  EXPECT_EQ(seeds.size(), 7u);
}

TEST(RngTest, UniformInUnitInterval) {
  Rng r(3);
  double sum = 0;
  for (int i = 0; i < 100000; ++i) {
    const double u = r.Uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    sum += u;
  }
  EXPECT_NEAR(sum / 100000, 0.5, 0.01);
}

TEST(RngTest, UniformIntCoversRangeEvenly) {
  Rng r(4);
  int counts[7] = {};
  for (int i = 0; i < 70000; ++i) ++counts[r.UniformInt(7)];
  for (int c : counts) EXPECT_NEAR(c, 10000, 500);
}

TEST(RngTest, NormalHasUnitMoments) {
  Rng r(5);
  const int n = 200000;
  double s1 = 0, s2 = 0, s4 = 0;
  for (int i = 0; i < n; ++i) {
    const double z = r.Normal();
    s1 += z;
    s2 += z * z;
    s4 += z * z * z * z;
  }
  EXPECT_NEAR(s1 / n, 0.0, 0.01);
  EXPECT_NEAR(s2 / n, 1.0, 0.01);
  EXPECT_NEAR(s4 / n, 3.0, 0.06);  // Gaussian kurtosis
}

}  // namespace
}  // namespace mlin
