// Exhaustive accuracy of mlin's float tanh and logistic function
// (common/fmath_impl.h) against the C library's double-precision values
// rounded to float, on every float32 input, for every kernel path this CPU
// has (their bits are identical; this checks it too).
//
//   build/bench/fmath_accuracy              # every float (minutes)
//   build/bench/fmath_accuracy --stride=97  # a sample
//
// Prints, per function: the largest error in ulps, how many inputs are off
// by 1 and by 2 ulps, and any input where two paths disagree. Exit status 1
// if an error exceeds the documented bound (2 ulp for tanh, 1 for sigmoid)
// or two paths disagree.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "common/aligned.h"
#include "common/kernels.h"

namespace {

int64_t Key(float f) {
  int32_t i;
  std::memcpy(&i, &f, 4);
  return i < 0 ? int64_t{INT32_MIN} - i : int64_t{i};
}

struct Tally {
  int64_t worst = 0, off1 = 0, off2 = 0, count = 0, disagree = 0;
  float worst_x = 0;
};

}  // namespace

int main(int argc, char** argv) {
  uint64_t stride = 1;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--stride=", 9) == 0) {
      stride = std::strtoull(argv[i] + 9, nullptr, 10);
    } else {
      std::fprintf(stderr, "usage: fmath_accuracy [--stride=N]\n");
      return 2;
    }
  }
  if (stride < 1) stride = 1;
  const std::vector<std::string> paths = mlin::AvailableKernels();
  const int kBlock = 4096;
  mlin::FloatVector x(kBlock), t(kBlock), s(kBlock), t2(kBlock), s2(kBlock);
  Tally tanh_t, sig_t;
  uint64_t next_report = 1ull << 28;
  for (uint64_t u = 0; u < (1ull << 32);) {
    int n = 0;
    for (; n < kBlock && u < (1ull << 32); u += stride) {
      const uint32_t b = static_cast<uint32_t>(u);
      float f;
      std::memcpy(&f, &b, 4);
      if (std::isfinite(f)) x[n++] = f;
    }
    for (size_t p = 0; p < paths.size(); ++p) {
      if (!mlin::SelectKernels(paths[p]).ok()) return 2;
      float* tt = p == 0 ? t.data() : t2.data();
      float* ss = p == 0 ? s.data() : s2.data();
      std::memcpy(tt, x.data(), 4 * n);
      std::memcpy(ss, x.data(), 4 * n);
      mlin::Kernels().tanh_n(tt, n, 1.0f);
      mlin::Kernels().sigmoid_n(ss, n);
      if (p > 0) {
        for (int k = 0; k < n; ++k) {
          if (std::memcmp(&t[k], &t2[k], 4) != 0) ++tanh_t.disagree;
          if (std::memcmp(&s[k], &s2[k], 4) != 0) ++sig_t.disagree;
        }
      }
    }
    for (int k = 0; k < n; ++k) {
      const double xd = x[k];
      const float rt = static_cast<float>(std::tanh(xd));
      const float rs = static_cast<float>(1.0 / (1.0 + std::exp(-xd)));
      for (auto [got, ref, tally] :
           {std::tuple<float, float, Tally*>{t[k], rt, &tanh_t},
            std::tuple<float, float, Tally*>{s[k], rs, &sig_t}}) {
        int64_t d = Key(got) - Key(ref);
        if (d < 0) d = -d;
        ++tally->count;
        if (d == 1) ++tally->off1;
        if (d == 2) ++tally->off2;
        if (d > tally->worst) {
          tally->worst = d;
          tally->worst_x = x[k];
        }
      }
    }
    if (stride == 1 && u >= next_report) {
      std::fprintf(stderr, "  %.0f%%\n", 100.0 * u / 4294967296.0);
      next_report += 1ull << 28;
    }
  }
  bool ok = true;
  for (auto [name, tally, bound] :
       {std::tuple<const char*, Tally*, int64_t>{"tanh", &tanh_t, 2},
        std::tuple<const char*, Tally*, int64_t>{"sigmoid", &sig_t, 1}}) {
    std::printf(
        "%-8s inputs %lld  max %lld ulp (at %.9g)  off by 1: %lld (%.4f%%)  "
        "by 2: %lld  paths disagree: %lld\n",
        name, static_cast<long long>(tally->count),
        static_cast<long long>(tally->worst), tally->worst_x,
        static_cast<long long>(tally->off1), 100.0 * tally->off1 / tally->count,
        static_cast<long long>(tally->off2),
        static_cast<long long>(tally->disagree));
    ok = ok && tally->worst <= bound && tally->disagree == 0;
  }
  std::printf("paths:");
  for (const std::string& p : paths) std::printf(" %s", p.c_str());
  std::printf("\n");
  return ok ? 0 : 1;
}
