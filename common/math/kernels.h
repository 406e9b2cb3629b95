// The float32 kernels of a lifetime, one set of bits on every machine
// (SPEC §3, "Numerics").
//
// The rule that makes the bits independent of cache sizes, vector width,
// alignment and thread count: every output element is one chain of fused
// multiply-adds in a fixed order; code vectorises across independent outputs,
// never across one sum. The one exception, the weight and bias gradients
// (sums over the samples, which lie along the vector), uses exactly 16
// partial sums, partial p taking samples j = p (mod 16) in order, combined in
// one fixed tree (Tree16) on every path. Blocking only decides which outputs
// are computed together, never the order inside one.
//
// Three implementations of the same operations: AVX-512 (x86-64-v4), AVX2 +
// FMA (x86-64-v3) and portable C++ (std::fma), each compiled for its ISA in
// its own translation unit and chosen at run time by CPU features. They give
// identical bits (common/math/kernels_test.cc, scripts/numerics_check.sh).
// MLIN_KERNELS=avx512|avx2|portable forces one.
//
// Layouts: `RowMajor` activations hold feature r of sample j at r * ld + j;
// ld is a multiple of 16 and a kernel may compute (never reduce over) the
// padding lanes j in [n, ld). Weight matrices are the genome's (out x in,
// column-major).
#ifndef MLIN_COMMON_MATH_KERNELS_H_
#define MLIN_COMMON_MATH_KERNELS_H_

#include <string>
#include <vector>

#include "absl/status/status.h"

namespace mlin {

// What follows the sums of RowGemm.
enum class Epilogue {
  kNone,
  kTanh,   // c = scale * tanh(c)
  kDTanh,  // c *= 1 - h*h, with h the layer's tanh output (backward)
};

// c[r*ldc + j] = bias[r] (or 0) + sum_{k<K} a[r*ars + k*aks] * b[k*ldb + j],
// the sum a single FMA chain in k order, for r < R and j < n rounded up to
// 16; then the epilogue. Forward: a = W, ars = 1, aks = out. Backward data:
// a = W, ars = out, aks = 1 (W transposed).
struct RowGemmArgs {
  int R = 0, K = 0, n = 0;
  const float* a = nullptr;
  int ars = 0, aks = 0;
  const float* bias = nullptr;  // optional
  const float* b = nullptr;
  int ldb = 0;
  float* c = nullptr;
  int ldc = 0;
  Epilogue epilogue = Epilogue::kNone;
  float scale = 1.0f;        // kTanh
  const float* h = nullptr;  // kDTanh
  int ldh = 0;
};

// Weight gradient g[o*gos + i*gis] = sum_{j<n} d[o*ldd + j] * x[i*ldx + j]
// for o < O, i < I, by the 16 fixed partials; if gb, also the bias gradient
// gb[o] = sum_{j<n} d[o*ldd + j] the same way.
struct WeightGradArgs {
  int O = 0, I = 0, n = 0;
  const float* d = nullptr;
  int ldd = 0;
  const float* x = nullptr;
  int ldx = 0;
  float* g = nullptr;
  int gos = 0, gis = 0;
  float* gb = nullptr;
  // Optional, O * I * 16 floats: lets the kernel walk the samples in chunks
  // that stay in cache, keeping the 16 partials here between chunks (the
  // order of every partial's chain is unchanged).
  float* scratch = nullptr;
};

// One Adam step with the gradient clip folded in (torch's clip_grad_norm_
// then Adam, SPEC §3): per k, g = clip ? float(grad[k] * clip_factor) :
// grad[k]; m = b1 m + (1 - b1) g; v = b2 v + ((1 - b2) g) g;
// params[k] = float(params[k] - (step_size m) / (sqrt(v) / bc2_sqrt + eps)).
// Elementwise, so vectorising it changes no bits.
struct AdamArgs {
  int n = 0;
  const float* grad = nullptr;
  bool clip = false;
  float clip_factor = 1.0f;
  double b1 = 0, b2 = 0, step_size = 0, bc2_sqrt = 0, eps = 0;
  double* m = nullptr;
  double* v = nullptr;
  float* params = nullptr;
};

struct KernelSet {
  const char* name;  // "avx512", "avx2" or "portable"
  // Elementwise (fmath_impl.h): e^x, log x (double); tanh and the logistic
  // function of a float, each rounded once to float.
  double (*exp)(double);
  double (*log)(double);
  float (*tanh)(float);
  float (*sigmoid)(float);
  // y[k] = scale * tanh(y[k]) and y[k] = sigmoid(y[k]) for k < n.
  void (*tanh_n)(float* y, int n, float scale);
  void (*sigmoid_n)(float* y, int n);
  // The step kernels' dense layer over a few column-major columns:
  // y[o + out*c] = b[o] + sum_i w[o + out*i] * x[i + in*c], chain over i.
  void (*dense_cols)(const float* w, const float* b, int out, int in,
                     const float* x, int batch, float* y);
  void (*row_gemm)(const RowGemmArgs& args);
  void (*weight_grad)(const WeightGradArgs& args);
  // sum_k double(x[k])^2 by 16 fixed partials (k mod 16) and Tree16 (double).
  double (*sum_squares)(const float* x, int n);
  // x[k] = e^x[k] for k < n (the same bits as exp).
  void (*exp_n)(double* x, int n);
  void (*adam)(const AdamArgs& args);
  // Benchmarks only: `iters` rounds of independent FMAs at this path's
  // widest vector; returns a value to keep the work alive. Counts
  // fma_peak_flops_per_iter floating-point operations per round.
  float (*fma_peak)(long iters);
  int fma_peak_flops_per_iter;
};

// The kernels in use: the best this CPU supports, or MLIN_KERNELS's choice.
// A bad MLIN_KERNELS is fatal here; binaries call InitKernels() first to
// report it as an error instead.
const KernelSet& Kernels();

// Validates MLIN_KERNELS (unset or empty: auto) and selects the kernels.
absl::Status InitKernels();
// Selects the named kernels ("auto" for the best); for tests and benchmarks.
// Not thread-safe with running evaluations.
absl::Status SelectKernels(const std::string& name);
// The names this CPU can run, best first.
std::vector<std::string> AvailableKernels();

// Scalar elementwise functions through the selected kernels (the same bits
// on every path).
inline double ExpD(double x) { return Kernels().exp(x); }
inline double LogD(double x) { return Kernels().log(x); }
inline float ExpF(float x) { return static_cast<float>(Kernels().exp(x)); }
inline float TanhF(float x) { return Kernels().tanh(x); }
inline float SigmoidF(float x) { return Kernels().sigmoid(x); }
// a^b for a > 0 as e^(b log a) with mlin's own functions.
inline double PowD(double a, double b) { return ExpD(b * LogD(a)); }

}  // namespace mlin

#endif  // MLIN_COMMON_MATH_KERNELS_H_
