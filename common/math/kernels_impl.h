// The kernels of common/math/kernels.h, written once over an ISA's ops.
//
// NOT a normal header: a kernel translation unit (common/kernels_*.cc)
// includes it inside its own ISA namespace, after defining
//   FO  float ops on F, a vector of 16 floats (one zmm, two ymm, or an array);
//   DO  double ops for fmath_impl.h on D, a vector of 8 doubles;
//   kRowTileR, kRowTileJ, kGradTileO, kGradTileI, kColsTileV, kColsTileC,
//   kPeakAcc  the register blocking (it changes speed, never bits);
// and after including fmath_impl.h. It includes nothing itself.
//
// FO provides: Tree16 (the fixed tree of 16 partials), Load, LoadN (lanes >= n
// read as 0), Store, StoreN (lanes < n only), Set1, Zero, Add, Sub, Mul, Div,
// Fma(a, b, c) = a*b + c rounded once, FmaN / AddN (lanes >= n keep the
// accumulator), Lo / Hi (the lower and upper 8 floats widened to D), Narrow(lo,
// hi) (round to float), and for TanhFloatImpl: FM, Lt, Gt, Select, Abs,
// CopySign, Pow2.

// The fixed tree for 16 partials, the same on every path
// (common/math/kernels.h).
template <typename T>
inline T Tree16Impl(const T* p) {
  T a[8], b[4], c[2];
  for (int i = 0; i < 8; ++i) a[i] = p[i] + p[i + 8];
  for (int i = 0; i < 4; ++i) b[i] = a[i] + a[i + 4];
  for (int i = 0; i < 2; ++i) c[i] = b[i] + b[i + 2];
  return c[0] + c[1];
}

inline int MinInt(int a, int b) { return a < b ? a : b; }

inline FO::F TanhVec(FO::F v) { return TanhFloatImpl<FO>(v); }
inline FO::F SigmoidVec(FO::F v) {
  return FO::Narrow(SigmoidImpl<DO>(FO::Lo(v)), SigmoidImpl<DO>(FO::Hi(v)));
}

double ExpScalar(double x) { return ExpImpl<ScalarOps>(x); }
double LogScalarFn(double x) { return LogScalar(x); }
float TanhScalar(float x) { return TanhFloatImpl<FloatScalarOps>(x); }
float SigmoidScalar(float x) {
  return static_cast<float>(SigmoidImpl<ScalarOps>(static_cast<double>(x)));
}

void TanhN(float* y, int n, float scale) {
  const FO::F s = FO::Set1(scale);
  int k = 0;
  for (; k + 16 <= n; k += 16)
    FO::Store(y + k, FO::Mul(TanhVec(FO::Load(y + k)), s));
  if (k < n) {
    FO::StoreN(y + k, FO::Mul(TanhVec(FO::LoadN(y + k, n - k)), s), n - k);
  }
}

void SigmoidN(float* y, int n) {
  int k = 0;
  for (; k + 16 <= n; k += 16) FO::Store(y + k, SigmoidVec(FO::Load(y + k)));
  if (k < n) FO::StoreN(y + k, SigmoidVec(FO::LoadN(y + k, n - k)), n - k);
}

// ---- dense_cols: OV output vectors x CB columns per tile. Full vectors
// and the last partial one (kMasked, OV = 1) are separate tiles: a masked
// load inside the loop made GCC keep every accumulator in memory.
template <int OV, int CB, bool kMasked>
void ColsTile(const float* w, const float* b, int out, int in, const float* x,
              float* y, int o0, int c0, int tail) {
  FO::F acc[OV][CB];
  for (int v = 0; v < OV; ++v) {
    const FO::F init =
        kMasked ? FO::LoadN(b + o0, tail) : FO::Load(b + o0 + 16 * v);
    for (int c = 0; c < CB; ++c) acc[v][c] = init;
  }
  const std::ptrdiff_t ld = out;
  for (int i = 0; i < in; ++i) {
    const float* wc = w + ld * i + o0;
    FO::F xv[CB];
    for (int c = 0; c < CB; ++c) xv[c] = FO::Set1(x[i + in * (c0 + c)]);
    for (int v = 0; v < OV; ++v) {
      const FO::F wv = kMasked ? FO::LoadN(wc, tail) : FO::Load(wc + 16 * v);
      for (int c = 0; c < CB; ++c) acc[v][c] = FO::Fma(wv, xv[c], acc[v][c]);
    }
  }
  for (int c = 0; c < CB; ++c) {
    float* yc = y + ld * (c0 + c) + o0;
    for (int v = 0; v < OV; ++v) {
      if (kMasked) {
        FO::StoreN(yc, acc[v][c], tail);
      } else {
        FO::Store(yc + 16 * v, acc[v][c]);
      }
    }
  }
}

template <int OV, int CB, bool kMasked>
void ColsDispatch(int ov, int cb, const float* w, const float* b, int out,
                  int in, const float* x, float* y, int o0, int c0, int tail) {
  if constexpr (OV > 1) {
    if (ov < OV) {
      return ColsDispatch<OV - 1, CB, kMasked>(ov, cb, w, b, out, in, x, y, o0,
                                               c0, tail);
    }
  }
  if constexpr (CB > 1) {
    if (cb < CB) {
      return ColsDispatch<OV, CB - 1, kMasked>(ov, cb, w, b, out, in, x, y, o0,
                                               c0, tail);
    }
  }
  ColsTile<OV, CB, kMasked>(w, b, out, in, x, y, o0, c0, tail);
}

void DenseCols(const float* w, const float* b, int out, int in, const float* x,
               int batch, float* y) {
  const int full = out / 16, tail = out % 16;
  for (int c0 = 0; c0 < batch; c0 += kColsTileC) {
    const int cb = MinInt(kColsTileC, batch - c0);
    for (int v0 = 0; v0 < full; v0 += kColsTileV) {
      ColsDispatch<kColsTileV, kColsTileC, false>(MinInt(kColsTileV, full - v0),
                                                  cb, w, b, out, in, x, y,
                                                  16 * v0, c0, 16);
    }
    if (tail > 0) {
      ColsDispatch<1, kColsTileC, true>(1, cb, w, b, out, in, x, y, 16 * full,
                                        c0, tail);
    }
  }
}

// ---- row_gemm: RT rows x JT vectors of samples per tile.
template <int RT, int JT>
void RowTile(const RowGemmArgs& g, int r0, int j0) {
  FO::F acc[RT][JT];
  for (int r = 0; r < RT; ++r) {
    const FO::F init = g.bias ? FO::Set1(g.bias[r0 + r]) : FO::Zero();
    for (int t = 0; t < JT; ++t) acc[r][t] = init;
  }
  const std::ptrdiff_t ars = g.ars, aks = g.aks, ldb = g.ldb;
  const float* a = g.a + ars * r0;
  const float* b = g.b + j0;
  for (int k = 0; k < g.K; ++k) {
    FO::F bv[JT];
    for (int t = 0; t < JT; ++t) bv[t] = FO::Load(b + ldb * k + 16 * t);
    const float* ak = a + aks * k;
    for (int r = 0; r < RT; ++r) {
      const FO::F av = FO::Set1(ak[ars * r]);
      for (int t = 0; t < JT; ++t) acc[r][t] = FO::Fma(av, bv[t], acc[r][t]);
    }
  }
  const std::ptrdiff_t ldc = g.ldc, ldh = g.ldh;
  for (int r = 0; r < RT; ++r) {
    float* c = g.c + ldc * (r0 + r) + j0;
    for (int t = 0; t < JT; ++t) {
      FO::F v = acc[r][t];
      if (g.epilogue == Epilogue::kTanh) {
        v = FO::Mul(TanhVec(v), FO::Set1(g.scale));
      } else if (g.epilogue == Epilogue::kDTanh) {
        const FO::F h = FO::Load(g.h + ldh * (r0 + r) + j0 + 16 * t);
        v = FO::Mul(v, FO::Sub(FO::Set1(1.0f), FO::Mul(h, h)));
      }
      FO::Store(c + 16 * t, v);
    }
  }
}

template <int RT, int JT>
void RowDispatch(int rt, int jt, const RowGemmArgs& g, int r0, int j0) {
  if constexpr (RT > 1) {
    if (rt < RT) return RowDispatch<RT - 1, JT>(rt, jt, g, r0, j0);
  }
  if constexpr (JT > 1) {
    if (jt < JT) return RowDispatch<RT, JT - 1>(rt, jt, g, r0, j0);
  }
  RowTile<RT, JT>(g, r0, j0);
}

void RowGemm(const RowGemmArgs& g) {
  const int vecs = (g.n + 15) / 16;
  for (int v0 = 0; v0 < vecs; v0 += kRowTileJ) {
    const int jt = MinInt(kRowTileJ, vecs - v0);
    for (int r0 = 0; r0 < g.R; r0 += kRowTileR) {
      RowDispatch<kRowTileR, kRowTileJ>(MinInt(kRowTileR, g.R - r0), jt, g, r0,
                                        16 * v0);
    }
  }
}

// ---- weight_grad: TO output rows x TI input rows per tile; the 16 lanes
// of each accumulator are the 16 fixed partials.
template <int TO, int TI>
void GradTile(const WeightGradArgs& g, int o0, int i0, int j0, int j1,
              bool first, bool last) {
  FO::F acc[TO][TI];
  const std::ptrdiff_t I = g.I;
  float* part = g.scratch;  // partial (o, i) at 16 * (o * I + i)
  for (int o = 0; o < TO; ++o) {
    for (int i = 0; i < TI; ++i) {
      acc[o][i] =
          first ? FO::Zero() : FO::Load(part + 16 * ((o0 + o) * I + i0 + i));
    }
  }
  const std::ptrdiff_t ldd = g.ldd, ldx = g.ldx;
  const float* d = g.d + ldd * o0;
  const float* x = g.x + ldx * i0;
  const int full = j0 + (j1 - j0) / 16 * 16;
  for (int j = j0; j < full; j += 16) {
    FO::F dv[TO], xv[TI];
    for (int o = 0; o < TO; ++o) dv[o] = FO::Load(d + ldd * o + j);
    for (int i = 0; i < TI; ++i) xv[i] = FO::Load(x + ldx * i + j);
    for (int o = 0; o < TO; ++o)
      for (int i = 0; i < TI; ++i) acc[o][i] = FO::Fma(dv[o], xv[i], acc[o][i]);
  }
  if (full < j1) {
    const int rem = j1 - full;
    FO::F dv[TO], xv[TI];
    for (int o = 0; o < TO; ++o) dv[o] = FO::LoadN(d + ldd * o + full, rem);
    for (int i = 0; i < TI; ++i) xv[i] = FO::LoadN(x + ldx * i + full, rem);
    for (int o = 0; o < TO; ++o)
      for (int i = 0; i < TI; ++i)
        acc[o][i] = FO::FmaN(dv[o], xv[i], acc[o][i], rem);
  }
  if (!last) {
    for (int o = 0; o < TO; ++o)
      for (int i = 0; i < TI; ++i)
        FO::Store(part + 16 * ((o0 + o) * I + i0 + i), acc[o][i]);
    return;
  }
  const std::ptrdiff_t gos = g.gos, gis = g.gis;
  for (int o = 0; o < TO; ++o) {
    for (int i = 0; i < TI; ++i) {
      g.g[gos * (o0 + o) + gis * (i0 + i)] = FO::Tree16(acc[o][i]);
    }
  }
}

template <int TO, int TI>
void GradDispatch(int to, int ti, const WeightGradArgs& g, int o0, int i0,
                  int j0, int j1, bool first, bool last) {
  if constexpr (TO > 1) {
    if (to < TO) {
      return GradDispatch<TO - 1, TI>(to, ti, g, o0, i0, j0, j1, first, last);
    }
  }
  if constexpr (TI > 1) {
    if (ti < TI) {
      return GradDispatch<TO, TI - 1>(to, ti, g, o0, i0, j0, j1, first, last);
    }
  }
  GradTile<TO, TI>(g, o0, i0, j0, j1, first, last);
}

// Samples per chunk when the caller gives scratch (a multiple of 16, so
// every sample keeps its partial): a tile's d rows of one chunk (2 KB each)
// stay in L1 while the x rows stream past them.
constexpr int kGradChunk = 512;

void WeightGrad(const WeightGradArgs& g) {
  // Chunks of samples (one chunk of all n without scratch; n = 0 still
  // writes zero gradients); within a chunk, o-tiles outside.
  const int chunk = g.scratch != nullptr ? kGradChunk : (g.n > 0 ? g.n : 1);
  for (int j0 = 0;; j0 += chunk) {
    const int j1 = MinInt(g.n, j0 + chunk);
    const bool first = j0 == 0, last = j1 == g.n;
    for (int o0 = 0; o0 < g.O; o0 += kGradTileO) {
      const int to = MinInt(kGradTileO, g.O - o0);
      for (int i0 = 0; i0 < g.I; i0 += kGradTileI) {
        GradDispatch<kGradTileO, kGradTileI>(to, MinInt(kGradTileI, g.I - i0),
                                             g, o0, i0, j0, j1, first, last);
      }
    }
    if (last) break;
  }
  if (g.gb == nullptr) return;
  const std::ptrdiff_t ldd = g.ldd;
  const int full = g.n / 16 * 16;
  for (int o = 0; o < g.O; ++o) {
    const float* d = g.d + ldd * o;
    FO::F acc = FO::Zero();
    for (int j = 0; j < full; j += 16) acc = FO::Add(acc, FO::Load(d + j));
    if (full < g.n)
      acc = FO::AddN(acc, FO::LoadN(d + full, g.n - full), g.n - full);
    g.gb[o] = FO::Tree16(acc);
  }
}

double SumSquares(const float* x, int n) {
  // Partial p = fma(x_k, x_k, partial p) over k = p (mod 16) in order, in
  // double (the squares of floats are exact in double).
  DO::D lo = DO::Set(0.0), hi = DO::Set(0.0);
  int k = 0;
  for (; k + 16 <= n; k += 16) {
    const FO::F v = FO::Load(x + k);
    const DO::D a = FO::Lo(v), b = FO::Hi(v);
    lo = DO::Fma(a, a, lo);
    hi = DO::Fma(b, b, hi);
  }
  alignas(64) double p[16];
  DO::Store(p, lo);
  DO::Store(p + 8, hi);
  for (int q = 0; k < n; ++k, ++q) {
    const double v = x[k];
    p[q] = std::fma(v, v, p[q]);
  }
  return Tree16Impl(p);
}

void ExpN(double* x, int n) {
  int k = 0;
  for (; k + 8 <= n; k += 8) DO::Store(x + k, ExpImpl<DO>(DO::Load(x + k)));
  for (; k < n; ++k) x[k] = ExpImpl<ScalarOps>(x[k]);
}

void Adam(const AdamArgs& a) {
  const double b1 = a.b1, b2 = a.b2, c1 = 1.0 - a.b1, c2 = 1.0 - a.b2;
  const double step = a.step_size, bc2 = a.bc2_sqrt, eps = a.eps;
  const float f = a.clip_factor;
  const bool clip = a.clip;
  double* __restrict m = a.m;
  double* __restrict v = a.v;
  float* __restrict p = a.params;
  const float* __restrict grad = a.grad;
  for (int k = 0; k < a.n; ++k) {
    const float gf = clip ? grad[k] * f : grad[k];
    const double g = gf;
    m[k] = b1 * m[k] + c1 * g;
    v[k] = b2 * v[k] + c2 * g * g;
    const double denom = std::sqrt(v[k]) / bc2 + eps;
    p[k] = static_cast<float>(p[k] - step * m[k] / denom);
  }
}

float FmaPeak(long iters) {
  FO::F acc[kPeakAcc];
  for (int i = 0; i < kPeakAcc; ++i) acc[i] = FO::Set1(1.0f + 0.01f * i);
  const FO::F m = FO::Set1(0.9999999f), a = FO::Set1(1e-7f);
  for (long it = 0; it < iters; ++it) {
    for (int i = 0; i < kPeakAcc; ++i) acc[i] = FO::Fma(acc[i], m, a);
  }
  FO::F s = acc[0];
  for (int i = 1; i < kPeakAcc; ++i) s = FO::Add(s, acc[i]);
  // Through memory: FO::Tree16 here trips GCC 12's false -Wuninitialized in
  // its own AVX-512 headers (bug 105593).
  alignas(64) float p[16];
  FO::Store(p, s);
  return Tree16Impl(p);
}

const KernelSet kSet = {
    kName,       &ExpScalar, &LogScalarFn, &TanhScalar, &SigmoidScalar,
    &TanhN,      &SigmoidN,  &DenseCols,   &RowGemm,    &WeightGrad,
    &SumSquares, &ExpN,      &Adam,        &FmaPeak,    kPeakAcc * 32,
};
