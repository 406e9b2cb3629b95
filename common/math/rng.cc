#include "common/math/rng.h"

#include <cmath>

#include "common/math/kernels.h"

namespace mlin {

uint64_t Mix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

uint64_t DeriveSeed(uint64_t run_seed, Stream stream, uint64_t generation,
                    uint64_t slot, uint64_t task) {
  // A chain of bijective mixes with a distinct odd constant per field, so no
  // field can cancel another.
  uint64_t h = Mix64(run_seed ^ 0x6d6c696e2d726e67ULL);  // "mlin-rng"
  h = Mix64(h ^ (static_cast<uint64_t>(stream) * 0xd1b54a32d192ed03ULL));
  h = Mix64(h ^ (generation * 0xaef17502108ef2d9ULL));
  h = Mix64(h ^ (slot * 0xf58b2c3a1fd2ba95ULL));
  h = Mix64(h ^ (task * 0x9fb21c651e98df25ULL));
  return h;
}

namespace {
inline uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
}  // namespace

Rng::Rng(uint64_t seed) {
  // Expand the seed with SplitMix64, as xoshiro's authors recommend.
  uint64_t z = seed;
  for (uint64_t& s : s_) {
    z += 0x9e3779b97f4a7c15ULL;
    uint64_t x = z;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
    s = x ^ (x >> 31);
  }
}

uint64_t Rng::Next() {
  const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = Rotl(s_[3], 45);
  return result;
}

double Rng::Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }

uint64_t Rng::UniformInt(uint64_t n) {
  uint32_t draws = 0;
  return UniformInt(n, &draws);
}

uint64_t Rng::UniformInt(uint64_t n, uint32_t* draws) {
  // Rejection sampling on the top of the range (Lemire's threshold).
  const uint64_t threshold = (0 - n) % n;
  for (;;) {
    const uint64_t r = Next();
    ++*draws;
    if (r >= threshold) return r % n;
  }
}

double Rng::Normal() {
  if (has_cached_normal_) {
    has_cached_normal_ = false;
    return cached_normal_;
  }
  double u, v, s;
  do {
    u = 2.0 * Uniform() - 1.0;
    v = 2.0 * Uniform() - 1.0;
    s = u * u + v * v;
  } while (s >= 1.0 || s == 0.0);
  const double m = std::sqrt(-2.0 * LogD(s) / s);
  cached_normal_ = v * m;
  has_cached_normal_ = true;
  return u * m;
}

}  // namespace mlin
