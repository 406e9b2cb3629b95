// The portable kernels: plain C++ with std::fma, for any CPU (and the
// reference the vector paths must match bit for bit). Compiled with the
// build's baseline flags; where the ISA lacks FMA, std::fma is the C
// library's correctly rounded fma, slow but exact.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "common/math/kernels.h"

namespace mlin {
namespace kernels_portable {

#include "common/math/fmath_impl.h"

struct DO {
  struct D {
    double v[8];
  };
  struct M {
    bool v[8];
  };
  static D Set(double x) {
    D r;
    for (double& e : r.v) e = x;
    return r;
  }
#define MLIN_DO_BINARY(Name)                                              \
  static D Name(D a, D b) {                                               \
    D r;                                                                  \
    for (int i = 0; i < 8; ++i) r.v[i] = ScalarOps::Name(a.v[i], b.v[i]); \
    return r;                                                             \
  }
  MLIN_DO_BINARY(Add)
  MLIN_DO_BINARY(Sub)
  MLIN_DO_BINARY(Mul)
  MLIN_DO_BINARY(Div)
  MLIN_DO_BINARY(CopySign)
#undef MLIN_DO_BINARY
  static D Fma(D a, D b, D c) {
    D r;
    for (int i = 0; i < 8; ++i) r.v[i] = std::fma(a.v[i], b.v[i], c.v[i]);
    return r;
  }
  static M Lt(D a, D b) {
    M m;
    for (int i = 0; i < 8; ++i) m.v[i] = a.v[i] < b.v[i];
    return m;
  }
  static M Gt(D a, D b) {
    M m;
    for (int i = 0; i < 8; ++i) m.v[i] = a.v[i] > b.v[i];
    return m;
  }
  static D Select(M m, D a, D b) {
    D r;
    for (int i = 0; i < 8; ++i) r.v[i] = m.v[i] ? a.v[i] : b.v[i];
    return r;
  }
  static D Abs(D a) {
    for (double& e : a.v) e = ScalarOps::Abs(e);
    return a;
  }
  static D Exp2Km1(D a) {
    for (double& e : a.v) e = ScalarOps::Exp2Km1(e);
    return a;
  }
  static void Store(double* p, D a) { std::memcpy(p, a.v, sizeof a.v); }
  static D Load(const double* p) {
    D a;
    std::memcpy(a.v, p, sizeof a.v);
    return a;
  }
};

struct FO {
  struct F {
    float v[16];
  };
  static F Load(const float* p) {
    F r;
    std::memcpy(r.v, p, sizeof r.v);
    return r;
  }
  static F LoadN(const float* p, int n) {
    F r;
    for (int i = 0; i < 16; ++i) r.v[i] = i < n ? p[i] : 0.0f;
    return r;
  }
  static void Store(float* p, F a) { std::memcpy(p, a.v, sizeof a.v); }
  static void StoreN(float* p, F a, int n) {
    for (int i = 0; i < n; ++i) p[i] = a.v[i];
  }
  static F Set1(float x) {
    F r;
    for (float& e : r.v) e = x;
    return r;
  }
  static F Zero() { return Set1(0.0f); }
  static F Add(F a, F b) {
    for (int i = 0; i < 16; ++i) a.v[i] = a.v[i] + b.v[i];
    return a;
  }
  static F Sub(F a, F b) {
    for (int i = 0; i < 16; ++i) a.v[i] = a.v[i] - b.v[i];
    return a;
  }
  static F Mul(F a, F b) {
    for (int i = 0; i < 16; ++i) a.v[i] = a.v[i] * b.v[i];
    return a;
  }
  static F Div(F a, F b) {
    for (int i = 0; i < 16; ++i) a.v[i] = a.v[i] / b.v[i];
    return a;
  }
  struct FM {
    bool v[16];
  };
  static FM Lt(F a, F b) {
    FM m;
    for (int i = 0; i < 16; ++i) m.v[i] = a.v[i] < b.v[i];
    return m;
  }
  static FM Gt(F a, F b) {
    FM m;
    for (int i = 0; i < 16; ++i) m.v[i] = a.v[i] > b.v[i];
    return m;
  }
  static F Select(FM m, F a, F b) {
    for (int i = 0; i < 16; ++i) a.v[i] = m.v[i] ? a.v[i] : b.v[i];
    return a;
  }
  static bool All(FM m) {
    for (bool b : m.v) {
      if (!b) return false;
    }
    return true;
  }
  static F Abs(F a) {
    for (float& e : a.v) e = FloatScalarOps::Abs(e);
    return a;
  }
  static F CopySign(F a, F b) {
    for (int i = 0; i < 16; ++i)
      a.v[i] = FloatScalarOps::CopySign(a.v[i], b.v[i]);
    return a;
  }
  static F Pow2(F a) {
    for (float& e : a.v) e = FloatScalarOps::Pow2(e);
    return a;
  }
  static F Fma(F a, F b, F c) {
    for (int i = 0; i < 16; ++i) c.v[i] = std::fma(a.v[i], b.v[i], c.v[i]);
    return c;
  }
  static F FmaN(F a, F b, F c, int n) {
    for (int i = 0; i < n; ++i) c.v[i] = std::fma(a.v[i], b.v[i], c.v[i]);
    return c;
  }
  static F AddN(F a, F b, int n) {
    for (int i = 0; i < n; ++i) a.v[i] = a.v[i] + b.v[i];
    return a;
  }
  static float Tree16(F a);  // defined after Tree16Impl (kernels_impl.h)
  static DO::D Lo(F a) {
    DO::D r;
    for (int i = 0; i < 8; ++i) r.v[i] = a.v[i];
    return r;
  }
  static DO::D Hi(F a) {
    DO::D r;
    for (int i = 0; i < 8; ++i) r.v[i] = a.v[i + 8];
    return r;
  }
  static F Narrow(DO::D lo, DO::D hi) {
    F r;
    for (int i = 0; i < 8; ++i) {
      r.v[i] = static_cast<float>(lo.v[i]);
      r.v[i + 8] = static_cast<float>(hi.v[i]);
    }
    return r;
  }
};

constexpr const char* kName = "portable";
constexpr int kRowTileR = 2, kRowTileJ = 1;
constexpr int kGradTileO = 2, kGradTileI = 2;
constexpr int kColsTileV = 2, kColsTileC = 2;
constexpr int kPeakAcc = 4;

#include "common/math/kernels_impl.h"

float FO::Tree16(F a) { return Tree16Impl(a.v); }

}  // namespace kernels_portable

const KernelSet& PortableKernels() { return kernels_portable::kSet; }

}  // namespace mlin
