// The AVX-512 kernels (x86-64-v4: AVX-512 F/BW/CD/DQ/VL), compiled with
// -march=x86-64-v4 (common/CMakeLists.txt) and run only where the CPU has
// them (common/math/kernels.cc). One zmm register is one F.
#include <immintrin.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "common/math/kernels.h"

namespace mlin {
namespace kernels_avx512 {

struct DO {
  using D = __m512d;
  using M = __mmask8;
  static D Set(double v) { return _mm512_set1_pd(v); }
  static D Add(D a, D b) { return _mm512_add_pd(a, b); }
  static D Sub(D a, D b) { return _mm512_sub_pd(a, b); }
  static D Mul(D a, D b) { return _mm512_mul_pd(a, b); }
  static D Div(D a, D b) { return _mm512_div_pd(a, b); }
  static D Fma(D a, D b, D c) { return _mm512_fmadd_pd(a, b, c); }
  static M Lt(D a, D b) { return _mm512_cmp_pd_mask(a, b, _CMP_LT_OQ); }
  static M Gt(D a, D b) { return _mm512_cmp_pd_mask(a, b, _CMP_GT_OQ); }
  static D Select(M m, D a, D b) { return _mm512_mask_blend_pd(m, b, a); }
  static D Abs(D a) {
    return _mm512_castsi512_pd(_mm512_and_si512(
        _mm512_castpd_si512(a), _mm512_set1_epi64(0x7fffffffffffffffLL)));
  }
  static D CopySign(D mag, D sign) {
    const __m512i s = _mm512_set1_epi64(static_cast<long long>(1ULL << 63));
    return _mm512_castsi512_pd(
        _mm512_or_si512(_mm512_andnot_si512(s, _mm512_castpd_si512(mag)),
                        _mm512_and_si512(s, _mm512_castpd_si512(sign))));
  }
  static D Exp2Km1(D t) {
    const __m512i k = _mm512_sub_epi64(_mm512_castpd_si512(t),
                                       _mm512_set1_epi64(0x4338000000000000LL));
    return _mm512_castsi512_pd(
        _mm512_slli_epi64(_mm512_add_epi64(k, _mm512_set1_epi64(1022)), 52));
  }
  static void Store(double* p, D v) { _mm512_storeu_pd(p, v); }
  static D Load(const double* p) { return _mm512_loadu_pd(p); }
};

struct FO {
  using F = __m512;
  static __mmask16 Mask(int n) {
    return static_cast<__mmask16>((1u << n) - 1u);
  }
  static F Load(const float* p) { return _mm512_loadu_ps(p); }
  static F LoadN(const float* p, int n) {
    return _mm512_maskz_loadu_ps(Mask(n), p);
  }
  static void Store(float* p, F v) { _mm512_storeu_ps(p, v); }
  static void StoreN(float* p, F v, int n) {
    _mm512_mask_storeu_ps(p, Mask(n), v);
  }
  static F Set1(float v) { return _mm512_set1_ps(v); }
  static F Zero() { return _mm512_setzero_ps(); }
  static F Add(F a, F b) { return _mm512_add_ps(a, b); }
  static F Sub(F a, F b) { return _mm512_sub_ps(a, b); }
  static F Mul(F a, F b) { return _mm512_mul_ps(a, b); }
  static F Div(F a, F b) { return _mm512_div_ps(a, b); }
  static F Fma(F a, F b, F c) { return _mm512_fmadd_ps(a, b, c); }
  using FM = __mmask16;
  static FM Lt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
  static FM Gt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
  static F Select(FM m, F a, F b) { return _mm512_mask_blend_ps(m, b, a); }
  static bool All(FM m) { return m == 0xffff; }
  static F Abs(F a) {
    return _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(a),
                                                _mm512_set1_epi32(0x7fffffff)));
  }
  static F CopySign(F mag, F sign) {
    const __m512i s = _mm512_set1_epi32(static_cast<int>(0x80000000u));
    return _mm512_castsi512_ps(
        _mm512_or_si512(_mm512_andnot_si512(s, _mm512_castps_si512(mag)),
                        _mm512_and_si512(s, _mm512_castps_si512(sign))));
  }
  static F Pow2(F t) {
    const __m512i k =
        _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_set1_epi32(0x4b400000));
    return _mm512_castsi512_ps(
        _mm512_slli_epi32(_mm512_add_epi32(k, _mm512_set1_epi32(127)), 23));
  }
  static F FmaN(F a, F b, F c, int n) {
    return _mm512_mask3_fmadd_ps(a, b, c, Mask(n));
  }
  static F AddN(F a, F b, int n) {
    return _mm512_mask_add_ps(a, Mask(n), a, b);
  }
  // The fixed tree of common/math/kernels.h: pairs at distance 8, 4, 2, 1.
  static float Tree16(F v) {
    const __m256 a = _mm256_add_ps(
        _mm512_castps512_ps256(v),
        _mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(v), 1)));
    const __m128 b =
        _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    const __m128 c = _mm_add_ps(b, _mm_movehl_ps(b, b));
    return _mm_cvtss_f32(_mm_add_ss(c, _mm_movehdup_ps(c)));
  }
  static DO::D Lo(F v) { return _mm512_cvtps_pd(_mm512_castps512_ps256(v)); }
  static DO::D Hi(F v) {
    return _mm512_cvtps_pd(
        _mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(v), 1)));
  }
  static F Narrow(DO::D lo, DO::D hi) {
    const __m256 l = _mm512_cvtpd_ps(lo), h = _mm512_cvtpd_ps(hi);
    return _mm512_castpd_ps(_mm512_insertf64x4(
        _mm512_castpd256_pd512(_mm256_castps_pd(l)), _mm256_castps_pd(h), 1));
  }
};

constexpr const char* kName = "avx512";
constexpr int kRowTileR = 6, kRowTileJ = 4;
constexpr int kGradTileO = 4, kGradTileI = 5;
constexpr int kColsTileV = 3, kColsTileC = 4;
constexpr int kPeakAcc = 12;

#include "common/math/fmath_impl.h"
#include "common/math/kernels_impl.h"

}  // namespace kernels_avx512

const KernelSet& Avx512Kernels() { return kernels_avx512::kSet; }

}  // namespace mlin
