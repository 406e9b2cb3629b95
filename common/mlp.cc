#include "common/mlp.h"

#include <cmath>
#include <cstddef>

namespace mlin {

void DenseCols(const float* __restrict w, const float* __restrict b, int out,
               int in, const float* __restrict x, int batch,
               float* __restrict y) {
  // Offsets in std::ptrdiff_t: `i * out` in int could overflow for sizes no
  // network here has, and GCC rightly warned that the loop then invokes UB.
  const std::ptrdiff_t n_out = out, n_in = in, n_batch = batch;
  for (std::ptrdiff_t c = 0; c < n_batch; ++c)
    std::copy(b, b + n_out, y + c * n_out);
  // Four inputs at a time: one load/store of y per four FMAs. The additions
  // stay in input order (no reassociation), so results do not depend on
  // `batch`.
  const std::ptrdiff_t n4 = n_in / 4 * 4;
  for (std::ptrdiff_t i = 0; i < n4; i += 4) {
    const float* w0 = w + i * n_out;
    const float* w1 = w0 + n_out;
    const float* w2 = w1 + n_out;
    const float* w3 = w2 + n_out;
    for (std::ptrdiff_t c = 0; c < n_batch; ++c) {
      const float* xc = x + c * n_in;
      const float x0 = xc[i], x1 = xc[i + 1], x2 = xc[i + 2], x3 = xc[i + 3];
      float* yc = y + c * n_out;
      for (std::ptrdiff_t o = 0; o < n_out; ++o) {
        float acc = yc[o];
        acc += w0[o] * x0;
        acc += w1[o] * x1;
        acc += w2[o] * x2;
        acc += w3[o] * x3;
        yc[o] = acc;
      }
    }
  }
  for (std::ptrdiff_t i = n4; i < n_in; ++i) {
    const float* w0 = w + i * n_out;
    for (std::ptrdiff_t c = 0; c < n_batch; ++c) {
      const float x0 = x[c * n_in + i];
      float* yc = y + c * n_out;
      for (std::ptrdiff_t o = 0; o < n_out; ++o) yc[o] += w0[o] * x0;
    }
  }
}

void TanhCols(float* y, int rows, int batch) {
  for (int c = 0; c < batch; ++c) {
    Eigen::Map<Eigen::ArrayXf> col(y + c * rows, rows);
    col = col.tanh();
  }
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
                   StepScratch* s, float* mu) {
  const MlpLayout& a = layout::kActor;
  DenseCols(Wt(params, a.l1), Bs(params, a.l1), kHidden, kObsDim, obs, batch,
            s->h1.data());
  TanhCols(s->h1.data(), kHidden, batch);
  DenseCols(Wt(params, a.l2), Bs(params, a.l2), kHidden, kHidden, s->h1.data(),
            batch, s->h2.data());
  TanhCols(s->h2.data(), kHidden, batch);
  DenseCols(Wt(params, a.l3), Bs(params, a.l3), kActionDim, kHidden,
            s->h2.data(), batch, mu);
  TanhCols(mu, kActionDim, batch);
  for (int k = 0; k < kActionDim * batch; ++k) {
    mu[k] *= static_cast<float>(kActionScale);
  }
}

void InstinctStep(const float* params, const float* obs, int batch,
                  StepScratch* s, float* action, float* suppression) {
  const InstinctLayout& l = layout::kInstinct;
  DenseCols(Wt(params, l.l1), Bs(params, l.l1), kHidden, kObsDim, obs, batch,
            s->h1.data());
  ReluCols(s->h1.data(), kHidden, batch);
  DenseCols(Wt(params, l.l2), Bs(params, l.l2), kHidden, kHidden, s->h1.data(),
            batch, s->h2.data());
  ReluCols(s->h2.data(), kHidden, batch);
  DenseCols(Wt(params, l.action), Bs(params, l.action), kActionDim, kHidden,
            s->h2.data(), batch, action);
  TanhCols(action, kActionDim, batch);
  for (int k = 0; k < kActionDim * batch; ++k) {
    action[k] *= static_cast<float>(kActionScale);
  }
  DenseCols(Wt(params, l.suppression), Bs(params, l.suppression), kActionDim,
            kHidden, s->h2.data(), batch, suppression);
  for (int k = 0; k < kActionDim * batch; ++k) {
    suppression[k] = 1.0f / (1.0f + std::exp(-suppression[k]));
  }
}

}  // namespace mlin
