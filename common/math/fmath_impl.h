// mlin's own elementwise functions, written once over an "ops" type so the
// scalar and every vector path run the same IEEE operations in the same
// order, and so give the same bits (SPEC §3, "Numerics"). Only +, -, *, /,
// fused multiply-add, comparisons, selects and exponent-bit arithmetic are
// used: all exactly specified by IEEE 754, none left to a libm.
//
// NOT a normal header: each kernel translation unit includes it inside its
// own ISA namespace (common/kernels_*.cc), after <cmath>, <cstdint> and
// <cstring>, so no inline function compiled for one ISA can be merged by the
// linker into another ISA's code. It includes nothing itself.
//
// An ops type O provides a vector of doubles O::D, a mask O::M and:
//   Set(double), Add, Sub, Mul, Div, Fma(a, b, c) = a*b + c rounded once,
//   Lt, Gt (ordered: false for NaN), Select(mask, if_true, if_false), Abs,
//   CopySign(magnitude, sign), and Exp2Km1(t): for t = k + 0x1.8p52 with
//   integer k in [-1021, 1024], the double 2^(k-1) (built from the bits).

// e^x for double x. Error: within 2 ulp of the C library's exp over
// [-700, 709] (common/math/kernels_test.cc, 100,000 samples per path; measured
// at most 1 ulp, docs/PERFORMANCE.md). Below -708 it returns +0 (the true
// value is under 3.3e-308); above 709.782712893384 it returns +inf; NaN
// gives NaN.
template <class O>
typename O::D ExpImpl(typename O::D x) {
  using D = typename O::D;
  const D lo = O::Set(-708.0), hi = O::Set(709.79);
  D xc = O::Select(O::Lt(x, lo), lo, x);
  xc = O::Select(O::Gt(xc, hi), hi, xc);
  // k = round(x / ln 2) by the shifter trick (one rounding of an FMA).
  const D shift = O::Set(0x1.8p52);
  const D t = O::Fma(xc, O::Set(0x1.71547652b82fep0), shift);
  const D k = O::Sub(t, shift);
  // r = x - k ln 2 with ln 2 split in two (Cody-Waite, FMA form).
  D r = O::Fma(k, O::Set(-0x1.62e42fefa39efp-1), xc);
  r = O::Fma(k, O::Set(-0x1.abc9e3b39803fp-56), r);
  // e^r on |r| <= 0.3466 by its Taylor polynomial to r^13 (truncation
  // below 4e-18 relative).
  D p = O::Set(1.0 / 6227020800.0);
  p = O::Fma(p, r, O::Set(1.0 / 479001600.0));
  p = O::Fma(p, r, O::Set(1.0 / 39916800.0));
  p = O::Fma(p, r, O::Set(1.0 / 3628800.0));
  p = O::Fma(p, r, O::Set(1.0 / 362880.0));
  p = O::Fma(p, r, O::Set(1.0 / 40320.0));
  p = O::Fma(p, r, O::Set(1.0 / 5040.0));
  p = O::Fma(p, r, O::Set(1.0 / 720.0));
  p = O::Fma(p, r, O::Set(1.0 / 120.0));
  p = O::Fma(p, r, O::Set(1.0 / 24.0));
  p = O::Fma(p, r, O::Set(1.0 / 6.0));
  p = O::Fma(p, r, O::Set(0.5));
  p = O::Fma(p, r, O::Set(1.0));
  p = O::Fma(p, r, O::Set(1.0));
  // 2p * 2^(k-1): both factors normal for every k the clamp allows.
  D y = O::Mul(O::Mul(p, O::Set(2.0)), O::Exp2Km1(t));
  y = O::Select(O::Lt(x, lo), O::Set(0.0), y);
  y = O::Select(O::Gt(x, O::Set(709.782712893384)), O::Set(HUGE_VAL), y);
  return y;
}

// tanh in float32 arithmetic, over a float ops type OF (F, a vector of
// floats; FM its mask) with Set1, Add, Sub, Mul, Div, Fma, Lt, Gt, Select,
// All (every lane of a mask true), Abs, CopySign and Pow2(t): for t = k +
// 0x1.8p23f with integer k in
// [-126, 127], the float 2^k.
//
// On a = |x|, then the sign of x, so tanh(-0) = -0 and tanh(-x) = -tanh(x):
//  - a < 0.55: a + a^3 P(a^2), P of degree 4 fitted to (tanh(a) - a) / a^3
//    by a Chebyshev fit (mpmath.chebyfit, error 1.3e-8 in P, ~0.07 ulp);
//  - otherwise 1 - 2 / (e^{2a} + 1), with mlin's float e^y (Cody-Waite
//    reduction and the Taylor polynomial to r^7) and a capped at 9.5, where
//    tanh rounds to 1. There the result is >= 0.5, so nothing cancels.
// Error against the correctly rounded tanh: at most 2 ulp over all floats
// (bench/fmath_accuracy checks every float; common/math/kernels_test.cc a
// sample). Saturation as the correctly rounded function: 0.99999994f up to |x|
// ~ 9.01, exactly 1 beyond (Eigen's fast tanh reached 1 at 7.9988).
template <class O>
inline __attribute__((always_inline)) typename O::F TanhFloatImpl(
    typename O::F x) {
  using F = typename O::F;
  const F a = O::Abs(x);
  const F a2 = O::Mul(a, a);
  F p = O::Set1(-0.006610227831114734f);
  p = O::Fma(p, a2, O::Set1(0.021309388664443474f));
  p = O::Fma(p, a2, O::Set1(-0.05390942882746055f));
  p = O::Fma(p, a2, O::Set1(0.1333311372902087f));
  p = O::Fma(p, a2, O::Set1(-0.3333333200797698f));
  const F small = O::Fma(O::Mul(a, a2), p, a);
  // Most activations are small: when every lane is, the other branch is not
  // computed at all (each lane's formula is the same either way).
  const typename O::FM is_small = O::Lt(a, O::Set1(0.55f));
  if (O::All(is_small)) return O::CopySign(small, x);

  const F ac = O::Select(O::Gt(a, O::Set1(9.5f)), O::Set1(9.5f), a);
  const F y = O::Add(ac, ac);
  const F shift = O::Set1(0x1.8p23f);
  const F t = O::Fma(y, O::Set1(0x1.715476p0f), shift);
  const F k = O::Sub(t, shift);
  F r = O::Fma(k, O::Set1(-0x1.62e430p-1f), y);
  r = O::Fma(k, O::Set1(0x1.05c610p-29f), r);
  F e = O::Set1(1.0f / 5040.0f);
  e = O::Fma(e, r, O::Set1(1.0f / 720.0f));
  e = O::Fma(e, r, O::Set1(1.0f / 120.0f));
  e = O::Fma(e, r, O::Set1(1.0f / 24.0f));
  e = O::Fma(e, r, O::Set1(1.0f / 6.0f));
  e = O::Fma(e, r, O::Set1(0.5f));
  e = O::Fma(e, r, O::Set1(1.0f));
  e = O::Fma(e, r, O::Set1(1.0f));
  e = O::Mul(e, O::Pow2(t));
  const F big =
      O::Sub(O::Set1(1.0f), O::Div(O::Set1(2.0f), O::Add(e, O::Set1(1.0f))));
  return O::CopySign(O::Select(is_small, small, big), x);
}

// The logistic function 1 / (1 + e^-x) of a float value, in double.
template <class O>
typename O::D SigmoidImpl(typename O::D x) {
  using D = typename O::D;
  const D e = ExpImpl<O>(O::Sub(O::Set(0.0), x));
  return O::Div(O::Set(1.0), O::Add(O::Set(1.0), e));
}

// One-lane float ops for TanhFloatImpl.
struct FloatScalarOps {
  using F = float;
  using FM = bool;
  static F Set1(float v) { return v; }
  static F Add(F a, F b) { return a + b; }
  static F Sub(F a, F b) { return a - b; }
  static F Mul(F a, F b) { return a * b; }
  static F Div(F a, F b) { return a / b; }
  static F Fma(F a, F b, F c) { return std::fma(a, b, c); }
  static FM Lt(F a, F b) { return a < b; }
  static FM Gt(F a, F b) { return a > b; }
  static F Select(FM m, F a, F b) { return m ? a : b; }
  static bool All(FM m) { return m; }
  static F Abs(F a) {
    uint32_t u;
    std::memcpy(&u, &a, 4);
    u &= 0x7fffffffu;
    std::memcpy(&a, &u, 4);
    return a;
  }
  static F CopySign(F mag, F sign) {
    uint32_t m, s;
    std::memcpy(&m, &mag, 4);
    std::memcpy(&s, &sign, 4);
    m = (m & 0x7fffffffu) | (s & 0x80000000u);
    std::memcpy(&mag, &m, 4);
    return mag;
  }
  static F Pow2(F t) {
    uint32_t u;
    std::memcpy(&u, &t, 4);
    const uint32_t bits = (u - 0x4b400000u + 127u) << 23;
    float r;
    std::memcpy(&r, &bits, 4);
    return r;
  }
};

// One-lane ops: plain doubles. std::fma is exact on every platform (an
// instruction where the ISA has one, else glibc's correctly rounded fma).
struct ScalarOps {
  using D = double;
  using M = bool;
  static D Set(double v) { return v; }
  static D Add(D a, D b) { return a + b; }
  static D Sub(D a, D b) { return a - b; }
  static D Mul(D a, D b) { return a * b; }
  static D Div(D a, D b) { return a / b; }
  static D Fma(D a, D b, D c) { return std::fma(a, b, c); }
  static M Lt(D a, D b) { return a < b; }
  static M Gt(D a, D b) { return a > b; }
  static D Select(M m, D a, D b) { return m ? a : b; }
  static D Abs(D a) {
    uint64_t u;
    std::memcpy(&u, &a, 8);
    u &= ~(uint64_t{1} << 63);
    std::memcpy(&a, &u, 8);
    return a;
  }
  static D CopySign(D mag, D sign) {
    uint64_t m, s;
    std::memcpy(&m, &mag, 8);
    std::memcpy(&s, &sign, 8);
    m = (m & ~(uint64_t{1} << 63)) | (s & (uint64_t{1} << 63));
    std::memcpy(&mag, &m, 8);
    return mag;
  }
  static D Exp2Km1(D t) {
    uint64_t u, s;
    const double shift = 0x1.8p52;
    std::memcpy(&u, &t, 8);
    std::memcpy(&s, &shift, 8);
    const uint64_t bits = (u - s + 1022) << 52;
    double r;
    std::memcpy(&r, &bits, 8);
    return r;
  }
};

// Natural logarithm of a double, scalar only (the normal sampler and a few
// constants): x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(s)
// with s = (m - 1) / (m + 1) by its series to s^23. Error below 2 ulp
// (measured in common/fmath_test.cc against the C library).
inline double LogScalar(double x) {
  if (x != x) return x;
  if (x <= 0) return x == 0 ? -HUGE_VAL : (HUGE_VAL - HUGE_VAL);
  if (x == HUGE_VAL) return x;
  int adjust = 0;
  if (x < 0x1p-1022) {  // subnormal: scale into the normal range (exact)
    x *= 0x1p54;
    adjust = -54;
  }
  uint64_t u;
  std::memcpy(&u, &x, 8);
  int e = static_cast<int>((u >> 52) & 0x7ff) - 1023 + adjust;
  u = (u & ((uint64_t{1} << 52) - 1)) | (uint64_t{1023} << 52);
  double m;
  std::memcpy(&m, &u, 8);
  if (m > 0x1.6a09e667f3bcdp0) {  // sqrt(2)
    m *= 0.5;
    ++e;
  }
  const double f = m - 1.0;  // exact (Sterbenz)
  const double s = f / (2.0 + f);
  const double s2 = s * s;
  double p = 1.0 / 23;
  p = std::fma(p, s2, 1.0 / 21);
  p = std::fma(p, s2, 1.0 / 19);
  p = std::fma(p, s2, 1.0 / 17);
  p = std::fma(p, s2, 1.0 / 15);
  p = std::fma(p, s2, 1.0 / 13);
  p = std::fma(p, s2, 1.0 / 11);
  p = std::fma(p, s2, 1.0 / 9);
  p = std::fma(p, s2, 1.0 / 7);
  p = std::fma(p, s2, 1.0 / 5);
  p = std::fma(p, s2, 1.0 / 3);
  const double log_m = std::fma((s + s) * s2, p, s + s);
  const double ed = e;
  return std::fma(ed, 0x1.62e42fefa39efp-1,
                  std::fma(ed, 0x1.abc9e3b39803fp-56, log_m));
}
