// Exhaustive accuracy of mlin's float tanh and logistic function
// (common/math/fmath_impl.h) against the C library's double-precision values
// rounded to float, on every float32 input, for every kernel path this CPU
// has (their bits are identical; this checks it too).
//
//   build/bench/fmath_accuracy              # every float (minutes)
//   build/bench/fmath_accuracy --stride=97  # a sample
//
// Prints, per function: the largest error in ulps, how many inputs are off
// by 1 and by 2 ulps, and any input where two paths disagree. Then e^x and
// ln x (double) against the C library on 2e7 seeded random inputs. Exit
// status 1 if an error exceeds the documented bound (tanh 2 ulp, sigmoid 1,
// exp and log 2) or two paths disagree.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "common/math/aligned.h"
#include "common/math/kernels.h"
#include "common/math/rng.h"

namespace {

int64_t Key(float f) {
  int32_t i;
  std::memcpy(&i, &f, 4);
  return i < 0 ? int64_t{INT32_MIN} - i : int64_t{i};
}

// Distance in ulps between two finite doubles of the same sign.
int64_t UlpsD(double a, double b) {
  int64_t i, j;
  std::memcpy(&i, &a, 8);
  std::memcpy(&j, &b, 8);
  return i > j ? i - j : j - i;
}

struct Tally {
  int64_t worst = 0, off1 = 0, off2 = 0, count = 0, disagree = 0;
  float worst_x = 0;
};

}  // namespace

// One sweep over every float32 input (or every stride-th) on every kernel
// path, then the double e^x and ln x on seeded inputs: a benchmark's main,
// kept in one piece so each sweep and its tallies read together.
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
  // exp on [-708, 709.7] and log over the normal doubles, the selected path
  // (the scalar functions are the same code on every path).
  if (!mlin::SelectKernels("auto").ok()) return 2;
  mlin::Rng rng(5);
  int64_t exp_worst = 0, log_worst = 0;
  for (int k = 0; k < 20000000; ++k) {
    const double x = -708 + 1417.7 * rng.Uniform();
    exp_worst = std::max(exp_worst, UlpsD(mlin::ExpD(x), std::exp(x)));
    const double y = std::exp(-744 + 1453 * rng.Uniform());
    log_worst = std::max(log_worst, UlpsD(mlin::LogD(y), std::log(y)));
  }
  std::printf(
      "exp      max %lld ulp, log max %lld ulp (vs the C library, 2e7 "
      "samples each)\n",
      static_cast<long long>(exp_worst), static_cast<long long>(log_worst));
  ok = ok && exp_worst <= 2 && log_worst <= 2;
  std::printf("paths:");
  for (const std::string& p : paths) std::printf(" %s", p.c_str());
  std::printf("\n");
  return ok ? 0 : 1;
}
