// mlin's kernels: every dispatch path gives the same bits, the sums follow
// the documented order, the results match a double reference, and the
// elementwise functions are accurate (SPEC §3 "Numerics").
#include "common/math/kernels.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "common/math/aligned.h"
#include "common/math/rng.h"
#include "gtest/gtest.h"

namespace mlin {
namespace {

class Restore {  // puts the automatic choice back after a test
 public:
  ~Restore() { EXPECT_TRUE(SelectKernels("auto").ok()); }
};

std::vector<std::string> Paths() { return AvailableKernels(); }

uint32_t Bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}

// Distance in units in the last place between two finite floats.
int64_t UlpDistance(float a, float b) {
  auto key = [](float f) {
    const int32_t i = static_cast<int32_t>(Bits(f));
    return i < 0 ? int64_t{INT32_MIN} - i : int64_t{i};
  };
  const int64_t d = key(a) - key(b);
  return d < 0 ? -d : d;
}

FloatVector RandomFloats(size_t n, uint64_t seed, double scale = 1.0) {
  Rng rng(seed);
  FloatVector v(n);
  for (float& x : v) x = static_cast<float>(scale * (2 * rng.Uniform() - 1));
  return v;
}

TEST(KernelsTest, PortableIsAlwaysAvailableAndBadNamesAreRefused) {
  Restore restore;
  const std::vector<std::string> names = Paths();
  ASSERT_FALSE(names.empty());
  EXPECT_EQ(names.back(), "portable");
  const absl::Status s = SelectKernels("sse1");
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("MLIN_KERNELS"), std::string::npos);
  EXPECT_NE(s.message().find("portable"), std::string::npos);
  for (const std::string& n : names) {
    ASSERT_TRUE(SelectKernels(n).ok());
    EXPECT_EQ(Kernels().name, n);
  }
}

// The CPUID-based detection (common/math/kernels.cc) agrees with the compiler's
// own feature test: a wrong bit would not change a result (every path gives
// the same bits) but would silently fall back to a 2x or 100x slower path.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
TEST(KernelsTest, DetectionAgreesWithTheCompilersFeatureTest) {
  __builtin_cpu_init();
  const bool v3 =
      __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
      __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") &&
      __builtin_cpu_supports("f16c") && __builtin_cpu_supports("movbe");
  const bool v4 = v3 && __builtin_cpu_supports("avx512f") &&
                  __builtin_cpu_supports("avx512bw") &&
                  __builtin_cpu_supports("avx512cd") &&
                  __builtin_cpu_supports("avx512dq") &&
                  __builtin_cpu_supports("avx512vl");
  const std::vector<std::string> names = AvailableKernels();
  auto has = [&](const char* n) {
    return std::find(names.begin(), names.end(), n) != names.end();
  };
  EXPECT_EQ(has("avx512"), v4);
  EXPECT_EQ(has("avx2"), v3);
  EXPECT_EQ(names.front(), v4 ? "avx512" : v3 ? "avx2" : "portable");
}
#endif

// The elementwise functions over a sample of all float inputs (exhaustive in
// bench/fmath_accuracy): tanh and the logistic function within 1 ulp of the
// C library's double result rounded to float, nearly always equal.
TEST(KernelsTest, TanhAndSigmoidAreAccurate) {
  Restore restore;
  for (const std::string& path : Paths()) {
    ASSERT_TRUE(SelectKernels(path).ok());
    Rng rng(11);
    int off_tanh = 0, off_sig = 0;
    const int kSamples = 200000;
    for (int k = 0; k < kSamples; ++k) {
      uint32_t u = static_cast<uint32_t>(rng.Next());
      float x;
      std::memcpy(&x, &u, 4);
      if (!std::isfinite(x)) continue;
      const float t = TanhF(x);
      const float t_ref = static_cast<float>(std::tanh(static_cast<double>(x)));
      ASSERT_LE(UlpDistance(t, t_ref), 2) << path << " tanh(" << x << ")";
      off_tanh += t != t_ref;
      const float s = SigmoidF(x);
      const float s_ref =
          static_cast<float>(1.0 / (1.0 + std::exp(-static_cast<double>(x))));
      ASSERT_LE(UlpDistance(s, s_ref), 1) << path << " sigmoid(" << x << ")";
      off_sig += s != s_ref;
    }
    EXPECT_LT(off_tanh, kSamples / 100) << path;
    EXPECT_LT(off_sig, kSamples / 10000) << path;
  }
}

// Where tanh is neither x nor +-1: every input in [-10, 10] at a stride.
TEST(KernelsTest, TanhIsWithinTwoUlpOnItsInterestingRange) {
  Restore restore;
  for (const std::string& path : Paths()) {
    ASSERT_TRUE(SelectKernels(path).ok());
    int64_t worst = 0, off = 0, count = 0;
    for (uint32_t u = 0; u < Bits(10.0f); u += 997) {
      float x;
      std::memcpy(&x, &u, 4);
      for (float v : {x, -x}) {
        const float ref = static_cast<float>(std::tanh(static_cast<double>(v)));
        const int64_t d = UlpDistance(TanhF(v), ref);
        worst = std::max(worst, d);
        off += d != 0;
        ++count;
      }
    }
    EXPECT_LE(worst, 2) << path;
    // Exhaustively, 0.15% of all floats are 1 ulp off (bench/fmath_accuracy).
    EXPECT_LT(off, count / 5) << path;
  }
}

TEST(KernelsTest, TanhEdges) {
  Restore restore;
  for (const std::string& path : Paths()) {
    ASSERT_TRUE(SelectKernels(path).ok());
    // The saturation edge: the correctly rounded tanh is 0.99999994f up to
    // |x| ~ 9.0109 and exactly 1 beyond (Eigen's float tanh gave 1 at 8).
    EXPECT_EQ(TanhF(8.5f), 0.99999994f) << path;
    EXPECT_EQ(TanhF(9.0f), 0.99999994f) << path;
    EXPECT_EQ(TanhF(9.1f), 1.0f) << path;
    EXPECT_EQ(TanhF(-9.1f), -1.0f) << path;
    EXPECT_EQ(TanhF(1e30f), 1.0f) << path;
    EXPECT_EQ(TanhF(-std::numeric_limits<float>::infinity()), -1.0f);
    EXPECT_EQ(Bits(TanhF(-0.0f)), Bits(-0.0f)) << path;
    EXPECT_EQ(Bits(TanhF(0.0f)), 0u) << path;
    EXPECT_TRUE(std::isnan(TanhF(std::nanf(""))));
    EXPECT_EQ(TanhF(1e-30f), 1e-30f);
    EXPECT_EQ(SigmoidF(-200.0f), 0.0f) << path;
    EXPECT_EQ(SigmoidF(200.0f), 1.0f) << path;
    EXPECT_EQ(SigmoidF(0.0f), 0.5f) << path;
    // Odd exactly, on both branches.
    for (float x : {0.01f, 0.0624f, 0.0626f, 0.5f, 3.0f, 7.99f}) {
      EXPECT_EQ(TanhF(-x), -TanhF(x)) << x;
    }
  }
}

TEST(KernelsTest, ExpAndLogAreAccurate) {
  Restore restore;
  for (const std::string& path : Paths()) {
    ASSERT_TRUE(SelectKernels(path).ok());
    Rng rng(12);
    for (int k = 0; k < 100000; ++k) {
      const double x = -700 + 1409 * rng.Uniform();
      const double e = ExpD(x), r = std::exp(x);
      ASSERT_LE(std::abs(e - r), 2 * std::abs(r) * 0x1p-52) << path << " " << x;
      const double y = std::exp(-740 + 1449 * rng.Uniform());
      const double l = LogD(y), lr = std::log(y);
      ASSERT_LE(std::abs(l - lr),
                2 * std::max(std::abs(lr), 1e-300) * 0x1p-52 + 1e-300)
          << path << " log " << y;
    }
    std::vector<double> xs(1003);
    for (size_t k = 0; k < xs.size(); ++k)
      xs[k] = -800 + 1.6 * k + 0.001 * k * k;
    std::vector<double> es = xs;
    Kernels().exp_n(es.data(), static_cast<int>(es.size()));
    for (size_t k = 0; k < xs.size(); ++k) {
      const double e = ExpD(xs[k]);
      ASSERT_EQ(0, std::memcmp(&e, &es[k], 8)) << path << " exp_n at " << xs[k];
    }
    EXPECT_EQ(ExpD(0.0), 1.0);
    EXPECT_EQ(LogD(1.0), 0.0);
    EXPECT_EQ(ExpD(-800.0), 0.0);
    EXPECT_EQ(ExpD(710.0), HUGE_VAL);
    EXPECT_TRUE(std::isnan(ExpD(std::nan(""))));
    EXPECT_EQ(LogD(0.0), -HUGE_VAL);
    EXPECT_TRUE(std::isnan(LogD(-1.0)));
    EXPECT_NEAR(LogD(4.9406564584124654e-324), -744.44007192138126, 1e-12);
    EXPECT_EQ(PowD(0.999, 0.0), 1.0);
    EXPECT_NEAR(PowD(0.99, 300), std::pow(0.99, 300), 1e-15);
  }
}

// One output of row_gemm as the documented chain: bias, then fma over k.
float RowGemmScalar(const RowGemmArgs& g, int r, int j) {
  float acc = g.bias ? g.bias[r] : 0.0f;
  for (int k = 0; k < g.K; ++k) {
    acc = std::fma(g.a[r * g.ars + k * g.aks], g.b[k * g.ldb + j], acc);
  }
  return acc;
}

struct GemmCase {
  int R, K, n;
};

TEST(KernelsTest, RowGemmIsTheDocumentedChainOnEveryPath) {
  Restore restore;
  for (const GemmCase& c :
       {GemmCase{100, 10, 2001}, GemmCase{100, 100, 17}, GemmCase{2, 100, 2000},
        GemmCase{1, 100, 33}, GemmCase{13, 7, 1}, GemmCase{100, 2, 2001}}) {
    const int ld = (c.n + 15) / 16 * 16;
    // a with odd strides and an odd offset into its buffer.
    const FloatVector abuf = RandomFloats(c.R * c.K * 3 + 5, 1);
    const float* a = abuf.data() + 3;
    const FloatVector bias = RandomFloats(c.R, 2);
    const FloatVector b = RandomFloats(static_cast<size_t>(c.K) * ld, 3, 2.0);
    const FloatVector h = RandomFloats(static_cast<size_t>(c.R) * ld, 4);
    for (Epilogue e : {Epilogue::kNone, Epilogue::kTanh, Epilogue::kDTanh}) {
      std::vector<FloatVector> outs;
      RowGemmArgs g;
      g.R = c.R;
      g.K = c.K;
      g.n = c.n;
      g.a = a;
      g.ars = 3;
      g.aks = 3 * c.R;
      g.bias = e == Epilogue::kDTanh ? nullptr : bias.data();
      g.b = b.data();
      g.ldb = ld;
      g.ldc = ld;
      g.epilogue = e;
      g.scale = 0.1f;
      g.h = h.data();
      g.ldh = ld;
      for (const std::string& path : Paths()) {
        ASSERT_TRUE(SelectKernels(path).ok());
        FloatVector out(static_cast<size_t>(c.R) * ld, 7.0f);
        g.c = out.data();
        Kernels().row_gemm(g);
        outs.push_back(out);
        for (int r = 0; r < c.R; ++r) {
          for (int j = 0; j < c.n; ++j) {
            float want = RowGemmScalar(g, r, j);
            if (e == Epilogue::kTanh) want = TanhF(want) * 0.1f;
            if (e == Epilogue::kDTanh) {
              const float hv = h[r * ld + j];
              want = want * (1.0f - hv * hv);
            }
            if (e == Epilogue::kNone) {  // and close to the double sum
              double exact = g.bias ? g.bias[r] : 0.0, mag = std::abs(exact);
              for (int k = 0; k < c.K; ++k) {
                const double t =
                    double(g.a[r * g.ars + k * g.aks]) * g.b[k * g.ldb + j];
                exact += t;
                mag += std::abs(t);
              }
              ASSERT_NEAR(out[r * ld + j], exact, 1e-6 * mag + 1e-30);
            }
            ASSERT_EQ(Bits(out[r * ld + j]), Bits(want))
                << path << " R=" << c.R << " K=" << c.K << " n=" << c.n
                << " r=" << r << " j=" << j;
          }
        }
      }
      for (size_t p = 1; p < outs.size(); ++p) {
        for (int r = 0; r < c.R; ++r) {
          ASSERT_EQ(0, std::memcmp(outs[0].data() + r * ld,
                                   outs[p].data() + r * ld, c.n * 4));
        }
      }
    }
  }
}

// The weight gradient is the 16 fixed partials and the fixed tree; and it is
// close to the double-precision sum.
TEST(KernelsTest, WeightGradIsSixteenFixedPartialsOnEveryPath) {
  Restore restore;
  for (const GemmCase& c :
       {GemmCase{100, 100, 2000}, GemmCase{100, 10, 2001}, GemmCase{3, 5, 1043},
        GemmCase{4, 4, 0}, GemmCase{2, 100, 2000}, GemmCase{1, 100, 7},
        GemmCase{7, 3, 16}, GemmCase{16, 5, 31}}) {
    const int O = c.R, I = c.K, n = c.n, ld = (n + 15) / 16 * 16;
    const FloatVector d = RandomFloats(static_cast<size_t>(O) * ld, 5);
    const FloatVector x = RandomFloats(static_cast<size_t>(I) * ld, 6);
    std::vector<float> want(O * I), want_b(O);
    for (int o = 0; o < O; ++o) {
      float pb[16] = {};
      for (int i = 0; i < I; ++i) {
        float p[16] = {};
        double exact = 0, mag = 0;
        for (int j = 0; j < n; ++j) {
          const double t = double(d[o * ld + j]) * x[i * ld + j];
          p[j % 16] = std::fma(d[o * ld + j], x[i * ld + j], p[j % 16]);
          exact += t;
          mag += std::abs(t);
        }
        float a[8], b[4];
        for (int q = 0; q < 8; ++q) a[q] = p[q] + p[q + 8];
        for (int q = 0; q < 4; ++q) b[q] = a[q] + a[q + 4];
        want[o * I + i] = (b[0] + b[2]) + (b[1] + b[3]);
        EXPECT_NEAR(want[o * I + i], exact, 1e-6 * mag + 1e-30);
      }
      for (int j = 0; j < n; ++j) pb[j % 16] += d[o * ld + j];
      float a[8], b[4];
      for (int q = 0; q < 8; ++q) a[q] = pb[q] + pb[q + 8];
      for (int q = 0; q < 4; ++q) b[q] = a[q] + a[q + 4];
      want_b[o] = (b[0] + b[2]) + (b[1] + b[3]);
    }
    for (const std::string& path : Paths()) {
      ASSERT_TRUE(SelectKernels(path).ok());
      std::vector<float> g(O * I + 3, -1.0f), gb(O, -1.0f);
      WeightGradArgs w;
      w.O = O;
      w.I = I;
      w.n = n;
      w.d = d.data();
      w.ldd = ld;
      w.x = x.data();
      w.ldx = ld;
      w.g = g.data();
      w.gos = I;  // row-major output, to exercise the strides
      w.gis = 1;
      w.gb = gb.data();
      Kernels().weight_grad(w);
      // In chunks (with scratch): the same bits.
      std::vector<float> g2(O * I + 3, -1.0f), gb2(O, -1.0f);
      FloatVector scratch(static_cast<size_t>(O) * I * 16, 123.0f);
      WeightGradArgs w2 = w;
      w2.g = g2.data();
      w2.gb = gb2.data();
      w2.scratch = scratch.data();
      Kernels().weight_grad(w2);
      ASSERT_EQ(0, std::memcmp(g.data(), g2.data(), sizeof(float) * g.size()));
      ASSERT_EQ(0, std::memcmp(gb.data(), gb2.data(), sizeof(float) * O));
      for (int k = 0; k < O * I; ++k) {
        ASSERT_EQ(Bits(g[k]), Bits(want[k]))
            << path << " O=" << O << " I=" << I << " n=" << n << " k=" << k;
      }
      for (int o = 0; o < O; ++o)
        ASSERT_EQ(Bits(gb[o]), Bits(want_b[o])) << path;
      EXPECT_EQ(g[O * I], -1.0f);  // nothing written past the end
    }
  }
}

TEST(KernelsTest, DenseColsIsTheDocumentedChainOnEveryPath) {
  Restore restore;
  for (int out : {1, 2, 4, 16, 17, 100}) {
    for (int in : {1, 10, 100}) {
      for (int batch : {1, 3, 4, 5, 16}) {
        const FloatVector w = RandomFloats(out * in, 7);
        const FloatVector b = RandomFloats(out, 8);
        const FloatVector x = RandomFloats(in * batch, 9);
        for (const std::string& path : Paths()) {
          ASSERT_TRUE(SelectKernels(path).ok());
          FloatVector y(out * batch + 1, 5.0f);
          Kernels().dense_cols(w.data(), b.data(), out, in, x.data(), batch,
                               y.data());
          for (int c = 0; c < batch; ++c) {
            for (int o = 0; o < out; ++o) {
              float acc = b[o];
              for (int i = 0; i < in; ++i)
                acc = std::fma(w[o + out * i], x[i + in * c], acc);
              ASSERT_EQ(Bits(y[o + out * c]), Bits(acc))
                  << path << " out=" << out << " in=" << in << " c=" << c;
            }
          }
          EXPECT_EQ(y[out * batch], 5.0f);  // no store past the end
        }
      }
    }
  }
}

TEST(KernelsTest, ArraysAndSumOfSquaresAgreeOnEveryPath) {
  Restore restore;
  const FloatVector x = RandomFloats(22705, 10, 6.0);
  std::vector<double> sums;
  std::vector<FloatVector> tanhs, sigs;
  for (const std::string& path : Paths()) {
    ASSERT_TRUE(SelectKernels(path).ok());
    sums.push_back(Kernels().sum_squares(x.data(), static_cast<int>(x.size())));
    FloatVector t(x.begin(), x.end()), s(x.begin(), x.end());
    Kernels().tanh_n(t.data(), 2001, 0.1f);
    Kernels().sigmoid_n(s.data(), 2001);
    for (int k = 0; k < 2001; ++k) {
      ASSERT_EQ(Bits(t[k]), Bits(TanhF(x[k]) * 0.1f)) << path << " " << k;
      ASSERT_EQ(Bits(s[k]), Bits(SigmoidF(x[k]))) << path << " " << k;
    }
    EXPECT_EQ(t[2001], x[2001]);  // the tail is not touched
    tanhs.push_back(t);
  }
  double p[16] = {};
  for (size_t k = 0; k < x.size(); ++k) {
    p[k % 16] = std::fma(double(x[k]), double(x[k]), p[k % 16]);
  }
  double a[8], b[4];
  for (int q = 0; q < 8; ++q) a[q] = p[q] + p[q + 8];
  for (int q = 0; q < 4; ++q) b[q] = a[q] + a[q + 4];
  const double want = (b[0] + b[2]) + (b[1] + b[3]);
  for (double s : sums) EXPECT_EQ(s, want);
}

}  // namespace
}  // namespace mlin
