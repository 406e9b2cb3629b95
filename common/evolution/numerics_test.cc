// The numerics version's promise: the fingerprint is a constant of the
// source tree, the same on every dispatch path (and so, by the kernels'
// construction, on every CPU), and a lifetime's bits do not depend on the
// path, on Eigen's cache-size blocking, or on which tasks ride along.
#include "common/evolution/numerics.h"

#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "common/checks/result_checks.h"
#include "common/learning/lifetime.h"
#include "common/math/kernels.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

class Restore {
 public:
  ~Restore() { EXPECT_TRUE(SelectKernels("auto").ok()); }
};

// The portable path's std::fma is a library call where the build's ISA has
// no FMA: a full lifetime takes seconds there, so it runs only when asked
// (MLIN_TEST_PORTABLE_FINGERPRINT=1; .ci/run and `mlin_eval --numerics`
// under MLIN_KERNELS=portable cover it).
bool SkipPath(const std::string& path) {
  return path == "portable" &&
         std::getenv("MLIN_TEST_PORTABLE_FINGERPRINT") == nullptr;
}

TEST(NumericsTest, FingerprintIsTheSourceTreesConstantOnEveryPath) {
  Restore restore;
  for (const std::string& path : AvailableKernels()) {
    if (SkipPath(path)) continue;
    ASSERT_TRUE(SelectKernels(path).ok());
    EXPECT_EQ(NumericsFingerprint(), kNumericsFingerprint)
        << path << ": the numerics changed. If on purpose, bump "
        << "kNumericsVersion, pin the new fingerprint in "
           "common/evolution/numerics.h "
        << "and re-pin tests/golden/ (docs/SPEC.md §3)";
  }
  EXPECT_NE(NumericsDescription(1).find("numerics v2"), std::string::npos);
}

// Every environment's fingerprint is pinned, the same on every path, and
// the navigation task's is the numerics fingerprint itself.
TEST(NumericsTest, EveryEnvironmentsFingerprintIsPinnedOnEveryPath) {
  Restore restore;
  EXPECT_EQ(PinnedEnvFingerprint(EnvKind::kNav2d), kNumericsFingerprint);
  for (const std::string& path : AvailableKernels()) {
    if (SkipPath(path)) continue;
    ASSERT_TRUE(SelectKernels(path).ok());
    for (const EnvInfo& e : EnvRegistry()) {
      if (e.kind == EnvKind::kNav2d) continue;  // the test above
      EXPECT_EQ(EnvFingerprint(e.kind), PinnedEnvFingerprint(e.kind))
          << path << ", " << e.name << ": 0x" << std::hex
          << EnvFingerprint(e.kind)
          << ". If the environment's arithmetic changed on purpose, pin the "
             "new value in common/evolution/numerics.h";
    }
  }
  // Different environments compute different things.
  EXPECT_NE(kPointGoalFingerprint, kNumericsFingerprint);
}

struct Outcome {
  GenomeResult result;
  std::vector<FloatVector> policies;
};

Outcome Lifetime(int steps = 2000) {
  LifetimeConfig config;
  config.exploration_steps = steps;
  GenomeEvaluator ev(config, 4);
  Rng rng(77);
  const Genome g = InitGenome({}, rng);
  std::vector<TaskSpec> tasks;
  for (int k = 0; k < 4; ++k) tasks.push_back({k, 1000u + k});
  Outcome o;
  o.result = ev.Evaluate(g, tasks, nullptr, &o.policies);
  return o;
}

void ExpectSame(const Outcome& a, const Outcome& b, const std::string& what) {
  EXPECT_TRUE(SameResultBits(a.result, b.result)) << what;
  ASSERT_EQ(a.policies.size(), b.policies.size());
  for (size_t k = 0; k < a.policies.size(); ++k) {
    EXPECT_EQ(0, std::memcmp(a.policies[k].data(), b.policies[k].data(),
                             sizeof(float) * a.policies[k].size()))
        << what << ": updated policy " << k;
  }
}

// The experiment behind version 2: with version 1, four cache-size settings
// gave four fitness values. Eigen no longer computes any float of a lifetime,
// so its blocking knob cannot change one.
TEST(NumericsTest, CacheSizesDoNotChangeALifetime) {
  std::ptrdiff_t l1, l2, l3;
  Eigen::internal::manage_caching_sizes(Eigen::GetAction, &l1, &l2, &l3);
  const Outcome base = Lifetime();
  for (std::ptrdiff_t kb : {16, 48, 256, 1024, 32768}) {
    Eigen::setCpuCacheSizes(kb * 1024, kb * 4096, kb * 65536);
    ExpectSame(base, Lifetime(), "cache " + std::to_string(kb) + " KiB");
  }
  Eigen::setCpuCacheSizes(l1, l2, l3);
}

TEST(NumericsTest, EveryPathGivesTheSameLifetime) {
  Restore restore;
  ASSERT_TRUE(SelectKernels("auto").ok());
  const Outcome base = Lifetime(300);  // short enough for the portable path
  for (const std::string& path : AvailableKernels()) {
    ASSERT_TRUE(SelectKernels(path).ok());
    ExpectSame(base, Lifetime(300), path);
  }
}

}  // namespace
}  // namespace mlin
