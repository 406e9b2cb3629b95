// The networks' arithmetic (SPEC §2, §3 "Numerics").
//
// Three kinds of kernel:
//  - `DenseCols` and the `*Step` functions: small forward passes over a few
//    columns (one per task) during exploration and evaluation. Each column's
//    result is computed by the same instruction sequence whatever the number
//    of columns, so a task's lifetime does not depend on which tasks ride
//    along with it ("batch invariance"). No allocation.
//  - `FloatMlp`: the actor/critic 3-layer tanh MLP over a whole batch of
//    samples, forward and backward, for the float32 PPO update, on mlin's own
//    kernels (common/math/kernels.h): the same bits on every CPU, ISA, cache
//    size and thread count. Activations are row-major (feature r of sample j at
//    r * ld() + j). Buffers are sized once; no allocation after construction.
//  - `TanhMlp<T>`: the same network on Eigen GEMMs, column-major. The double
//    instantiation is the reference of the gradient checks; the float one is
//    kept only as a benchmark row (the numerics before version 2).
//
// Matrices follow the genome's layout (common/nn/genome.h): weights out x in,
// column-major, bias after. Not thread-safe; one per lifetime worker.
#ifndef MLIN_COMMON_NN_MLP_H_
#define MLIN_COMMON_NN_MLP_H_

#include <algorithm>

#include "Eigen/Core"
#include "common/math/aligned.h"
#include "common/nn/genome.h"
#include "glog/logging.h"

namespace mlin {

// y[:, c] = W x[:, c] + b for c < batch. W is out x in column-major; x has
// leading dimension `in`, y leading dimension `out`. Per output, one FMA
// chain over inputs in order 0..in-1, so every column is batch-invariant.
void DenseCols(const float* __restrict w, const float* __restrict b, int out,
               int in, const float* __restrict x, int batch,
               float* __restrict y);

// Elementwise activations (mlin's own tanh, common/math/fmath_impl.h).
void TanhCols(float* y, int rows, int batch);
void ReluCols(float* y, int rows, int batch);

// Scratch for the step kernels, for up to `max_batch` columns.
struct StepScratch {
  explicit StepScratch(int max_batch)
      : h1(kHidden * max_batch), h2(kHidden * max_batch) {}
  FloatVector h1, h2;
};

// Actor mean for `batch` observation columns (kObsDim x batch) into mu
// (kActionDim x batch): 0.1 * tanh(W3 tanh(W2 tanh(W1 x + b1) + b2) + b3).
// `l` is the genome's layout (the observation size), `action_scale` the
// environment's (common/env/env.h): mean = action_scale * tanh(.).
void ActorMeanStep(const float* params, const float* obs, int batch,
                   StepScratch* s, float* mu,
                   const GenomeLayout& l = layout::kNav2d,
                   float action_scale = 0.1f);
// Instinct for `batch` columns: action a_i = 0.1 * tanh(head), suppression
// s = sigmoid(head); each kActionDim x batch. `params` is the whole genome.
void InstinctStep(const float* params, const float* obs, int batch,
                  StepScratch* s, float* action, float* suppression,
                  const GenomeLayout& l = layout::kNav2d,
                  float action_scale = 0.1f);

// The actor's output scale: mean = kActionScale * tanh(.) (SPEC §2).
inline constexpr double kActionScale = 0.1;

// The float32 MLP of the PPO update on mlin's kernels. Forward and Backward
// on up to max_batch samples never allocate.
class FloatMlp {
 public:
  // `out_scale` > 0: output = out_scale * tanh(W3 h2 + b3) (the actor);
  // 0: linear output (the critic).
  FloatMlp(const MlpLayout& layout, float out_scale, int max_batch);

  // The leading dimension of every row-major buffer for `max_batch` samples
  // (a multiple of 16).
  static int LeadingDim(int max_batch) { return (max_batch + 15) / 16 * 16; }
  int ld() const { return ld_; }
  int max_batch() const { return max_batch_; }

  // Forward over n samples of x (layout.l1.in rows, leading dimension ld()).
  void Forward(const float* params, const float* x, int n);
  float out(int o, int j) const { return y_[static_cast<size_t>(o) * ld_ + j]; }
  // The loss's derivative by output o, for samples 0..n-1, written by the
  // caller before Backward.
  float* d_out(int o) { return dy_.data() + static_cast<size_t>(o) * ld_; }

  // Writes into `grad` (the params layout; this network's range only) the
  // gradient for d_out over the first n samples of the last Forward on x.
  void Backward(const float* params, const float* x, int n, float* grad);

 private:
  MlpLayout l_;
  float out_scale_;
  int max_batch_, ld_;
  FloatVector h1_, h2_, y_, dy_, dz3_, dh2_, dh1_;
  FloatVector grad_scratch_;  // the weight gradients' partials (kernels.h)
};

template <typename T>
class TanhMlp {
 public:
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic>;
  using MapMat = Eigen::Map<Mat>;
  using CMapMat = Eigen::Map<const Mat>;
  using CMapVec = Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 1>>;
  using MapVec = Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, 1>>;

  // `out_scale` > 0: output = out_scale * tanh(W3 h2 + b3) (the actor);
  // 0: linear output (the critic). Offsets in `layout` are relative to the
  // `params` pointer later passed in.
  TanhMlp(const MlpLayout& layout, double out_scale, int max_batch)
      : l_(layout),
        out_scale_(static_cast<T>(out_scale)),
        h1_(layout.l1.out, max_batch),
        h2_(layout.l2.out, max_batch),
        y_(layout.l3.out, max_batch),
        dz3_(layout.l3.out, max_batch),
        dh2_(layout.l2.out, max_batch),
        dh1_(layout.l1.out, max_batch) {}

  int max_batch() const { return static_cast<int>(h1_.cols()); }

  // Forward over the first n columns of x (in x n). The output is
  // output().leftCols(n); activations are kept for Backward.
  void Forward(const T* params, const Eigen::Ref<const Mat>& x, int n) {
    CHECK_LE(n, max_batch());
    auto h1 = h1_.leftCols(n);
    auto h2 = h2_.leftCols(n);
    auto y = y_.leftCols(n);
    // Hidden layers start from the bias and let the GEMM add W x to it:
    // that saves Eigen's zero-fill of the product and a bias pass, with the
    // same bits (the GEMM adds its finished dot products once, and
    // b + Wx == Wx + b). Not for the output layer: with one output row Eigen
    // takes a GEMV path that would add partial sums to the bias.
    h1.colwise() = B(params, l_.l1);
    h1.noalias() += W(params, l_.l1) * x.leftCols(n);
    h1 = h1.array().tanh();
    h2.colwise() = B(params, l_.l2);
    h2.noalias() += W(params, l_.l2) * h1;
    h2 = h2.array().tanh();
    y.noalias() = W(params, l_.l3) * h2;
    y.colwise() += B(params, l_.l3);
    if (out_scale_ > 0) y = out_scale_ * y.array().tanh();
  }

  const Mat& output() const { return y_; }

  // Accumulates into `grad` (same layout as params) the gradient of a loss
  // whose derivative by the outputs is d_out (out x n), for the last Forward
  // on x. Columns of d_out that are zero contribute nothing.
  void Backward(const T* params, const Eigen::Ref<const Mat>& x,
                const Eigen::Ref<const Mat>& d_out, int n, T* grad) {
    auto h1 = h1_.leftCols(n);
    auto h2 = h2_.leftCols(n);
    auto dz3 = dz3_.leftCols(n);
    auto dh2 = dh2_.leftCols(n);
    auto dh1 = dh1_.leftCols(n);
    if (out_scale_ > 0) {
      // y = s*tanh(z): dy/dz = s*(1 - tanh^2) = s - y^2/s.
      auto y = y_.leftCols(n).array();
      dz3 = d_out.leftCols(n).array() * (out_scale_ - y * y / out_scale_);
    } else {
      dz3 = d_out.leftCols(n);
    }
    GW(grad, l_.l3).noalias() += dz3 * h2.transpose();
    GB(grad, l_.l3) += dz3.rowwise().sum();
    dh2.noalias() = W(params, l_.l3).transpose() * dz3;
    dh2.array() *= (T(1) - h2.array().square());
    GW(grad, l_.l2).noalias() += dh2 * h1.transpose();
    GB(grad, l_.l2) += dh2.rowwise().sum();
    dh1.noalias() = W(params, l_.l2).transpose() * dh2;
    dh1.array() *= (T(1) - h1.array().square());
    GW(grad, l_.l1).noalias() += dh1 * x.leftCols(n).transpose();
    GB(grad, l_.l1) += dh1.rowwise().sum();
  }

 private:
  static CMapMat W(const T* p, const DenseLayout& d) {
    return CMapMat(p + d.weights(), d.out, d.in);
  }
  static CMapVec B(const T* p, const DenseLayout& d) {
    return CMapVec(p + d.bias(), d.out);
  }
  static MapMat GW(T* p, const DenseLayout& d) {
    return MapMat(p + d.weights(), d.out, d.in);
  }
  static MapVec GB(T* p, const DenseLayout& d) {
    return MapVec(p + d.bias(), d.out);
  }

  MlpLayout l_;
  T out_scale_;
  Mat h1_, h2_, y_, dz3_, dh2_, dh1_;
};

}  // namespace mlin

#endif  // MLIN_COMMON_NN_MLP_H_
