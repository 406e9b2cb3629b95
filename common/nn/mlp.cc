#include "common/nn/mlp.h"

#include <algorithm>
#include <cstddef>

#include "common/math/kernels.h"

namespace mlin {

void DenseCols(const float* __restrict w, const float* __restrict b, int out,
               int in, const float* __restrict x, int batch,
               float* __restrict y) {
  Kernels().dense_cols(w, b, out, in, x, batch, y);
}

void TanhCols(float* y, int rows, int batch) {
  Kernels().tanh_n(y, rows * batch, 1.0f);
}

void ReluCols(float* y, int rows, int batch) {
  for (int k = 0; k < rows * batch; ++k) y[k] = y[k] > 0.0f ? y[k] : 0.0f;
}

namespace {

inline const float* Wt(const float* p, const DenseLayout& d) {
  return p + d.weights();
}
inline const float* Bs(const float* p, const DenseLayout& d) {
  return p + d.bias();
}

}  // namespace

void ActorMeanStep(const float* params, const float* obs, int batch,
                   StepScratch* s, float* mu, const GenomeLayout& gl,
                   float action_scale) {
  const KernelSet& k = Kernels();
  const MlpLayout& a = gl.actor;
  k.dense_cols(Wt(params, a.l1), Bs(params, a.l1), kHidden, gl.obs_dim, obs,
               batch, s->h1.data());
  k.tanh_n(s->h1.data(), kHidden * batch, 1.0f);
  k.dense_cols(Wt(params, a.l2), Bs(params, a.l2), kHidden, kHidden,
               s->h1.data(), batch, s->h2.data());
  k.tanh_n(s->h2.data(), kHidden * batch, 1.0f);
  k.dense_cols(Wt(params, a.l3), Bs(params, a.l3), kActionDim, kHidden,
               s->h2.data(), batch, mu);
  k.tanh_n(mu, kActionDim * batch, action_scale);
}

void InstinctStep(const float* params, const float* obs, int batch,
                  StepScratch* s, float* action, float* suppression,
                  const GenomeLayout& gl, float action_scale) {
  const KernelSet& k = Kernels();
  const InstinctLayout& l = gl.instinct;
  k.dense_cols(Wt(params, l.l1), Bs(params, l.l1), kHidden, gl.obs_dim, obs,
               batch, s->h1.data());
  ReluCols(s->h1.data(), kHidden, batch);
  k.dense_cols(Wt(params, l.l2), Bs(params, l.l2), kHidden, kHidden,
               s->h1.data(), batch, s->h2.data());
  ReluCols(s->h2.data(), kHidden, batch);
  k.dense_cols(Wt(params, l.action), Bs(params, l.action), kActionDim, kHidden,
               s->h2.data(), batch, action);
  k.tanh_n(action, kActionDim * batch, action_scale);
  k.dense_cols(Wt(params, l.suppression), Bs(params, l.suppression), kActionDim,
               kHidden, s->h2.data(), batch, suppression);
  k.sigmoid_n(suppression, kActionDim * batch);
}

FloatMlp::FloatMlp(const MlpLayout& layout, float out_scale, int max_batch)
    : l_(layout),
      out_scale_(out_scale),
      max_batch_(max_batch),
      ld_(LeadingDim(max_batch)) {
  const size_t ld = ld_;
  h1_.assign(l_.l1.out * ld, 0.0f);
  h2_.assign(l_.l2.out * ld, 0.0f);
  y_.assign(l_.l3.out * ld, 0.0f);
  dy_.assign(l_.l3.out * ld, 0.0f);
  dz3_.assign(l_.l3.out * ld, 0.0f);
  dh2_.assign(l_.l2.out * ld, 0.0f);
  dh1_.assign(l_.l1.out * ld, 0.0f);
  size_t most = 0;
  for (const DenseLayout* d : {&l_.l1, &l_.l2, &l_.l3}) {
    most = std::max(most, static_cast<size_t>(d->out) * d->in * 16);
  }
  grad_scratch_.assign(most, 0.0f);
}

namespace {

// Forward of one layer: c = epilogue(W b + bias) over n samples.
RowGemmArgs Forward(const float* params, const DenseLayout& d, const float* in,
                    int ld, int n, float* out, Epilogue e, float scale) {
  RowGemmArgs g;
  g.R = d.out;
  g.K = d.in;
  g.n = n;
  g.a = params + d.weights();
  g.ars = 1;
  g.aks = d.out;
  g.bias = params + d.bias();
  g.b = in;
  g.ldb = ld;
  g.c = out;
  g.ldc = ld;
  g.epilogue = e;
  g.scale = scale;
  return g;
}

// dx = (W^T dz) * (1 - h^2), h the layer input's tanh activations.
RowGemmArgs BackwardData(const float* params, const DenseLayout& d,
                         const float* dz, int ld, int n, const float* h,
                         float* dx) {
  RowGemmArgs g;
  g.R = d.in;
  g.K = d.out;
  g.n = n;
  g.a = params + d.weights();
  g.ars = d.out;
  g.aks = 1;
  g.b = dz;
  g.ldb = ld;
  g.c = dx;
  g.ldc = ld;
  g.epilogue = Epilogue::kDTanh;
  g.h = h;
  g.ldh = ld;
  return g;
}

WeightGradArgs Gradient(const DenseLayout& d, const float* dz, const float* x,
                        int ld, int n, float* grad, float* scratch) {
  WeightGradArgs g;
  g.O = d.out;
  g.I = d.in;
  g.n = n;
  g.d = dz;
  g.ldd = ld;
  g.x = x;
  g.ldx = ld;
  g.g = grad + d.weights();
  g.gos = 1;
  g.gis = d.out;
  g.gb = grad + d.bias();
  g.scratch = scratch;
  return g;
}

}  // namespace

void FloatMlp::Forward(const float* params, const float* x, int n) {
  CHECK_LE(n, max_batch_);
  const KernelSet& k = Kernels();
  k.row_gemm(mlin::Forward(params, l_.l1, x, ld_, n, h1_.data(),
                           Epilogue::kTanh, 1.0f));
  k.row_gemm(mlin::Forward(params, l_.l2, h1_.data(), ld_, n, h2_.data(),
                           Epilogue::kTanh, 1.0f));
  k.row_gemm(mlin::Forward(params, l_.l3, h2_.data(), ld_, n, y_.data(),
                           out_scale_ > 0 ? Epilogue::kTanh : Epilogue::kNone,
                           out_scale_ > 0 ? out_scale_ : 1.0f));
}

void FloatMlp::Backward(const float* params, const float* x, int n,
                        float* grad) {
  CHECK_LE(n, max_batch_);
  const KernelSet& k = Kernels();
  // The output layer's dz; lanes up to n rounded to 16 (the kernels may read
  // them; nothing reduces over them).
  const int lanes = LeadingDim(n);
  for (int o = 0; o < l_.l3.out; ++o) {
    const float* dy = dy_.data() + static_cast<size_t>(o) * ld_;
    const float* y = y_.data() + static_cast<size_t>(o) * ld_;
    float* dz = dz3_.data() + static_cast<size_t>(o) * ld_;
    if (out_scale_ > 0) {
      // y = s tanh(z): dy/dz = s (1 - tanh^2) = s - y^2 / s.
      for (int j = 0; j < lanes; ++j) {
        dz[j] = dy[j] * (out_scale_ - y[j] * y[j] / out_scale_);
      }
    } else {
      for (int j = 0; j < lanes; ++j) dz[j] = dy[j];
    }
  }
  float* scratch = grad_scratch_.data();
  k.weight_grad(
      Gradient(l_.l3, dz3_.data(), h2_.data(), ld_, n, grad, scratch));
  k.row_gemm(BackwardData(params, l_.l3, dz3_.data(), ld_, n, h2_.data(),
                          dh2_.data()));
  k.weight_grad(
      Gradient(l_.l2, dh2_.data(), h1_.data(), ld_, n, grad, scratch));
  k.row_gemm(BackwardData(params, l_.l2, dh2_.data(), ld_, n, h1_.data(),
                          dh1_.data()));
  k.weight_grad(Gradient(l_.l1, dh1_.data(), x, ld_, n, grad, scratch));
}

}  // namespace mlin
