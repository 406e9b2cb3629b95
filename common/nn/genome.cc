#include "common/nn/genome.h"

#include <cmath>
#include <cstring>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "common/math/fnv.h"
#include "common/math/kernels.h"
#include "glog/logging.h"

namespace mlin {
namespace {

static_assert(sizeof(float) == 4, "float32 required");

void InitDefault(const DenseLayout& l, Rng& rng, float* p) {
  const double bound = 1.0 / std::sqrt(static_cast<double>(l.in));
  for (int k = 0; k < l.size(); ++k) {
    p[l.offset + k] = static_cast<float>((2.0 * rng.Uniform() - 1.0) * bound);
  }
}

// torch.nn.init.orthogonal_ on an out x in matrix, then zero bias: the Q of
// the QR decomposition of a Gaussian rows x cols matrix (rows >= cols), with
// the signs that make R's diagonal positive. Q by modified Gram-Schmidt with
// one re-orthogonalisation ("twice is enough"), in plain double loops of a
// fixed order, so the bits are the same on every CPU (Eigen's QR sums in a
// vector-width-dependent order). Gram-Schmidt's R has a positive diagonal by
// construction: the same Q as torch's sign-fixed Householder QR.
void InitOrthogonal(const DenseLayout& l, double gain, Rng& rng, float* p) {
  const bool transpose = l.out < l.in;
  const int rows = transpose ? l.in : l.out;
  const int cols = transpose ? l.out : l.in;
  std::vector<double> q(static_cast<size_t>(rows) * cols);  // column-major
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c)
      q[r + static_cast<size_t>(rows) * c] = rng.Normal();
  }
  for (int c = 0; c < cols; ++c) {
    double* v = q.data() + static_cast<size_t>(rows) * c;
    for (int pass = 0; pass < 2; ++pass) {
      for (int k = 0; k < c; ++k) {
        const double* u = q.data() + static_cast<size_t>(rows) * k;
        double dot = 0;
        for (int r = 0; r < rows; ++r) dot += u[r] * v[r];
        for (int r = 0; r < rows; ++r) v[r] -= dot * u[r];
      }
    }
    double sq = 0;
    for (int r = 0; r < rows; ++r) sq += v[r] * v[r];
    const double norm = std::sqrt(sq);
    for (int r = 0; r < rows; ++r) v[r] /= norm;
  }
  for (int i = 0; i < l.in; ++i) {
    for (int o = 0; o < l.out; ++o) {
      const double w = transpose ? q[i + static_cast<size_t>(rows) * o]
                                 : q[o + static_cast<size_t>(rows) * i];
      p[l.weights() + o + l.out * i] = static_cast<float>(gain * w);
    }
  }
  for (int o = 0; o < l.out; ++o) p[l.bias() + o] = 0.0f;
}

void PutU32(uint32_t v, std::string* s) {
  for (int i = 0; i < 4; ++i)
    s->push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
uint32_t GetU32(const unsigned char* p) {
  return uint32_t{p[0]} | uint32_t{p[1]} << 8 | uint32_t{p[2]} << 16 |
         uint32_t{p[3]} << 24;
}

constexpr char kMagic[4] = {'M', 'L', 'G', '1'};
constexpr size_t kHeaderSize = 4 + 4 + 4 + 8;

}  // namespace

void InitPolicy(const GenomeInitConfig& config, Rng& rng,
                absl::Span<float> params) {
  float* p = params.data();
  const GenomeLayout gl = GenomeLayout::For(config.obs_dim);
  CHECK_GE(params.size(), static_cast<size_t>(gl.policy_size));
  const MlpLayout& a = gl.actor;
  const MlpLayout& c = gl.critic;
  if (config.policy_init == PolicyInit::kDefault) {
    for (const DenseLayout* l : {&a.l1, &a.l2, &a.l3, &c.l1, &c.l2, &c.l3}) {
      InitDefault(*l, rng, p);
    }
  } else {
    const double g = std::sqrt(2.0);
    InitOrthogonal(a.l1, g, rng, p);
    InitOrthogonal(a.l2, g, rng, p);
    InitOrthogonal(a.l3, 1.0, rng, p);
    InitOrthogonal(c.l1, g, rng, p);
    InitOrthogonal(c.l2, g, rng, p);
    InitOrthogonal(c.l3, g, rng, p);
  }
  const float log_std = static_cast<float>(LogD(config.initial_sigma));
  for (int d = 0; d < kActionDim; ++d) p[gl.log_std + d] = log_std;
}

void InitInstinct(Rng& rng, absl::Span<float> params, const GenomeLayout& gl) {
  CHECK_GE(params.size(), static_cast<size_t>(gl.genome_size));
  const InstinctLayout& l = gl.instinct;
  for (const DenseLayout* d : {&l.l1, &l.l2, &l.action, &l.suppression}) {
    InitDefault(*d, rng, params.data());
  }
}

Genome InitGenome(const GenomeInitConfig& config, Rng& rng) {
  Genome g;
  const GenomeLayout gl = GenomeLayout::For(config.obs_dim);
  g.params.assign(gl.genome_size, 0.0f);
  g.learning_rate = config.initial_learning_rate;
  InitPolicy(config, rng, absl::MakeSpan(g.params));
  InitInstinct(rng, absl::MakeSpan(g.params), gl);
  return g;
}

void MutateParams(double sd, Rng& rng, absl::Span<float> params) {
  for (float& v : params) {
    v = static_cast<float>(v + static_cast<float>(sd * rng.Normal()));
  }
}

std::string PackFloats(absl::Span<const float> values) {
  std::string out(values.size() * 4, '\0');
  for (size_t k = 0; k < values.size(); ++k) {
    uint32_t bits;
    std::memcpy(&bits, &values[k], 4);
    for (int i = 0; i < 4; ++i) {
      out[4 * k + i] = static_cast<char>((bits >> (8 * i)) & 0xff);
    }
  }
  return out;
}

absl::Status UnpackFloats(absl::string_view bytes, size_t expected_count,
                          FloatVector* out) {
  if (bytes.size() != expected_count * 4) {
    return absl::InvalidArgumentError(absl::StrCat(
        "genome has ", bytes.size(), " bytes; expected ", expected_count * 4,
        " (", expected_count, " float32 values)"));
  }
  out->resize(expected_count);
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  for (size_t k = 0; k < expected_count; ++k) {
    const uint32_t bits = GetU32(p + 4 * k);
    std::memcpy(&(*out)[k], &bits, 4);
  }
  return absl::OkStatus();
}

absl::StatusOr<GenomeLayout> LayoutForParamCount(int64_t param_count) {
  constexpr int64_t kBase = GenomeLayout::For(0).genome_size;
  constexpr int64_t kPerInput = GenomeLayout::For(1).genome_size - kBase;
  const int64_t extra = param_count - kBase;
  if (extra >= kPerInput && extra % kPerInput == 0 &&
      extra / kPerInput <= kMaxObsDim) {
    return GenomeLayout::For(static_cast<int>(extra / kPerInput));
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "a genome of ", param_count, " parameters matches no layout (", kBase,
      " + ", kPerInput, " per observation input, 1 to ", kMaxObsDim,
      " inputs; the navigation "
      "task's is ",
      layout::kGenomeSize, ")"));
}

std::string SerializeGenome(const Genome& genome) {
  std::string s(kMagic, 4);
  const absl::StatusOr<GenomeLayout> gl =
      LayoutForParamCount(static_cast<int64_t>(genome.params.size()));
  CHECK(gl.ok()) << gl.status();
  PutU32(gl->version(), &s);
  PutU32(static_cast<uint32_t>(genome.params.size()), &s);
  uint64_t lr_bits;
  std::memcpy(&lr_bits, &genome.learning_rate, 8);
  PutU32(static_cast<uint32_t>(lr_bits), &s);
  PutU32(static_cast<uint32_t>(lr_bits >> 32), &s);
  s += PackFloats(genome.params);
  return s;
}

absl::StatusOr<Genome> ParseGenome(absl::string_view bytes) {
  if (bytes.size() < kHeaderSize || std::memcmp(bytes.data(), kMagic, 4) != 0) {
    return absl::InvalidArgumentError(
        "not an mlin genome (missing the 'MLG1' header)");
  }
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const uint32_t version = GetU32(p + 4);
  if (version != 1 && version != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("genome layout version ", version,
                     " is not supported (this build: 1 and 2)"));
  }
  const uint32_t count = GetU32(p + 8);
  const absl::StatusOr<GenomeLayout> gl = LayoutForParamCount(count);
  if (!gl.ok()) return gl.status();
  if (gl->version() != version) {
    return absl::InvalidArgumentError(
        absl::StrCat("genome layout version ", version, " with ", count,
                     " parameters (observation size ", gl->obs_dim,
                     ") should be version ", gl->version()));
  }
  const uint64_t lr_bits = uint64_t{GetU32(p + 12)} | uint64_t{GetU32(p + 16)}
                                                          << 32;
  Genome g;
  std::memcpy(&g.learning_rate, &lr_bits, 8);
  absl::Status st = UnpackFloats(bytes.substr(kHeaderSize), count, &g.params);
  if (!st.ok()) return st;
  return g;
}

uint64_t HashGenome(const Genome& genome) {
  Fnv1a h;
  h.Mix(&genome.learning_rate, 8);
  h.Mix(genome.params.data(), genome.params.size() * 4);
  return h.value();
}

uint64_t ParamHash(const Genome& genome) {
  Fnv1aWords h;
  h.MixDouble(genome.learning_rate);
  const size_t n = genome.params.size();
  const float* p = genome.params.data();
  size_t k = 0;
  for (; k + 2 <= n; k += 2) {
    uint32_t a, b;
    std::memcpy(&a, p + k, 4);
    std::memcpy(&b, p + k + 1, 4);
    h.Mix(static_cast<uint64_t>(a) | (static_cast<uint64_t>(b) << 32));
  }
  if (k < n) {
    uint32_t a;
    std::memcpy(&a, p + k, 4);
    h.Mix(a);
  }
  h.Mix(n);
  return Mix64(h.value());
}

}  // namespace mlin
