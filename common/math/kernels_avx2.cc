// The AVX2 + FMA kernels (x86-64-v3), compiled with -march=x86-64-v3
// (common/CMakeLists.txt) and run only where the CPU has them
// (common/math/kernels.cc). One F is two ymm registers, one D two more.
#include <immintrin.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "common/math/kernels.h"

namespace mlin {
namespace kernels_avx2 {

struct DO {
  struct D {
    __m256d a, b;
  };
  using M = D;  // all-ones lanes where true
  static D Set(double v) { return {_mm256_set1_pd(v), _mm256_set1_pd(v)}; }
  static D Add(D x, D y) {
    return {_mm256_add_pd(x.a, y.a), _mm256_add_pd(x.b, y.b)};
  }
  static D Sub(D x, D y) {
    return {_mm256_sub_pd(x.a, y.a), _mm256_sub_pd(x.b, y.b)};
  }
  static D Mul(D x, D y) {
    return {_mm256_mul_pd(x.a, y.a), _mm256_mul_pd(x.b, y.b)};
  }
  static D Div(D x, D y) {
    return {_mm256_div_pd(x.a, y.a), _mm256_div_pd(x.b, y.b)};
  }
  static D Fma(D x, D y, D z) {
    return {_mm256_fmadd_pd(x.a, y.a, z.a), _mm256_fmadd_pd(x.b, y.b, z.b)};
  }
  static M Lt(D x, D y) {
    return {_mm256_cmp_pd(x.a, y.a, _CMP_LT_OQ),
            _mm256_cmp_pd(x.b, y.b, _CMP_LT_OQ)};
  }
  static M Gt(D x, D y) {
    return {_mm256_cmp_pd(x.a, y.a, _CMP_GT_OQ),
            _mm256_cmp_pd(x.b, y.b, _CMP_GT_OQ)};
  }
  static D Select(M m, D t, D f) {
    return {_mm256_blendv_pd(f.a, t.a, m.a), _mm256_blendv_pd(f.b, t.b, m.b)};
  }
  static __m256d AbsMask() {
    return _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  }
  static D Abs(D x) {
    return {_mm256_and_pd(x.a, AbsMask()), _mm256_and_pd(x.b, AbsMask())};
  }
  static D CopySign(D mag, D sign) {
    const __m256d m = AbsMask();
    return {_mm256_or_pd(_mm256_and_pd(mag.a, m), _mm256_andnot_pd(m, sign.a)),
            _mm256_or_pd(_mm256_and_pd(mag.b, m), _mm256_andnot_pd(m, sign.b))};
  }
  static __m256d Exp2Km1One(__m256d t) {
    const __m256i k = _mm256_sub_epi64(
        _mm256_castpd_si256(t), _mm256_set1_epi64x(0x4338000000000000LL));
    return _mm256_castsi256_pd(
        _mm256_slli_epi64(_mm256_add_epi64(k, _mm256_set1_epi64x(1022)), 52));
  }
  static D Exp2Km1(D t) { return {Exp2Km1One(t.a), Exp2Km1One(t.b)}; }
  static D Load(const double* p) {
    return {_mm256_loadu_pd(p), _mm256_loadu_pd(p + 4)};
  }
  static void Store(double* p, D v) {
    _mm256_storeu_pd(p, v.a);
    _mm256_storeu_pd(p + 4, v.b);
  }
};

struct FO {
  struct F {
    __m256 lo, hi;
  };
  static __m256i Mask8(int n) {  // lanes < n
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(n),
                              _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  }
  static F Load(const float* p) {
    return {_mm256_loadu_ps(p), _mm256_loadu_ps(p + 8)};
  }
  static F LoadN(const float* p, int n) {
    return {_mm256_maskload_ps(p, Mask8(n)),
            _mm256_maskload_ps(p + 8, Mask8(n - 8))};
  }
  static void Store(float* p, F v) {
    _mm256_storeu_ps(p, v.lo);
    _mm256_storeu_ps(p + 8, v.hi);
  }
  static void StoreN(float* p, F v, int n) {
    _mm256_maskstore_ps(p, Mask8(n), v.lo);
    _mm256_maskstore_ps(p + 8, Mask8(n - 8), v.hi);
  }
  static F Set1(float v) { return {_mm256_set1_ps(v), _mm256_set1_ps(v)}; }
  static F Zero() { return {_mm256_setzero_ps(), _mm256_setzero_ps()}; }
  static F Add(F a, F b) {
    return {_mm256_add_ps(a.lo, b.lo), _mm256_add_ps(a.hi, b.hi)};
  }
  static F Sub(F a, F b) {
    return {_mm256_sub_ps(a.lo, b.lo), _mm256_sub_ps(a.hi, b.hi)};
  }
  static F Mul(F a, F b) {
    return {_mm256_mul_ps(a.lo, b.lo), _mm256_mul_ps(a.hi, b.hi)};
  }
  static F Div(F a, F b) {
    return {_mm256_div_ps(a.lo, b.lo), _mm256_div_ps(a.hi, b.hi)};
  }
  using FM = F;  // all-ones lanes where true
  static FM Lt(F a, F b) {
    return {_mm256_cmp_ps(a.lo, b.lo, _CMP_LT_OQ),
            _mm256_cmp_ps(a.hi, b.hi, _CMP_LT_OQ)};
  }
  static FM Gt(F a, F b) {
    return {_mm256_cmp_ps(a.lo, b.lo, _CMP_GT_OQ),
            _mm256_cmp_ps(a.hi, b.hi, _CMP_GT_OQ)};
  }
  static F Select(FM m, F t, F f) {
    return {_mm256_blendv_ps(f.lo, t.lo, m.lo),
            _mm256_blendv_ps(f.hi, t.hi, m.hi)};
  }
  static bool All(FM m) {
    return (_mm256_movemask_ps(m.lo) & _mm256_movemask_ps(m.hi)) == 0xff;
  }
  static __m256 AbsMask() {
    return _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  }
  static F Abs(F a) {
    return {_mm256_and_ps(a.lo, AbsMask()), _mm256_and_ps(a.hi, AbsMask())};
  }
  static F CopySign(F mag, F sign) {
    const __m256 m = AbsMask();
    return {
        _mm256_or_ps(_mm256_and_ps(mag.lo, m), _mm256_andnot_ps(m, sign.lo)),
        _mm256_or_ps(_mm256_and_ps(mag.hi, m), _mm256_andnot_ps(m, sign.hi))};
  }
  static __m256 Pow2One(__m256 t) {
    const __m256i k =
        _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_set1_epi32(0x4b400000));
    return _mm256_castsi256_ps(
        _mm256_slli_epi32(_mm256_add_epi32(k, _mm256_set1_epi32(127)), 23));
  }
  static F Pow2(F t) { return {Pow2One(t.lo), Pow2One(t.hi)}; }
  static F Fma(F a, F b, F c) {
    return {_mm256_fmadd_ps(a.lo, b.lo, c.lo),
            _mm256_fmadd_ps(a.hi, b.hi, c.hi)};
  }
  static F Blend(F keep, F take, int n) {  // lanes < n from take
    return {
        _mm256_blendv_ps(keep.lo, take.lo, _mm256_castsi256_ps(Mask8(n))),
        _mm256_blendv_ps(keep.hi, take.hi, _mm256_castsi256_ps(Mask8(n - 8)))};
  }
  static F FmaN(F a, F b, F c, int n) { return Blend(c, Fma(a, b, c), n); }
  static F AddN(F a, F b, int n) { return Blend(a, Add(a, b), n); }
  // The fixed tree of common/math/kernels.h: pairs at distance 8, 4, 2, 1.
  static float Tree16(F v) {
    const __m256 a = _mm256_add_ps(v.lo, v.hi);
    const __m128 b =
        _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    const __m128 c = _mm_add_ps(b, _mm_movehl_ps(b, b));
    return _mm_cvtss_f32(_mm_add_ss(c, _mm_movehdup_ps(c)));
  }
  static DO::D Lo(F v) {
    return {_mm256_cvtps_pd(_mm256_castps256_ps128(v.lo)),
            _mm256_cvtps_pd(_mm256_extractf128_ps(v.lo, 1))};
  }
  static DO::D Hi(F v) {
    return {_mm256_cvtps_pd(_mm256_castps256_ps128(v.hi)),
            _mm256_cvtps_pd(_mm256_extractf128_ps(v.hi, 1))};
  }
  static __m256 NarrowOne(DO::D d) {
    return _mm256_insertf128_ps(_mm256_castps128_ps256(_mm256_cvtpd_ps(d.a)),
                                _mm256_cvtpd_ps(d.b), 1);
  }
  static F Narrow(DO::D lo, DO::D hi) { return {NarrowOne(lo), NarrowOne(hi)}; }
};

constexpr const char* kName = "avx2";
constexpr int kRowTileR = 3, kRowTileJ = 2;
constexpr int kGradTileO = 3, kGradTileI = 2;
constexpr int kColsTileV = 3, kColsTileC = 2;
constexpr int kPeakAcc = 6;

#include "common/math/fmath_impl.h"
#include "common/math/kernels_impl.h"

}  // namespace kernels_avx2

const KernelSet& Avx2Kernels() { return kernels_avx2::kSet; }

}  // namespace mlin
