// Deterministic randomness for mlin.
//
// Every random draw in the system comes from an `Rng` seeded explicitly from
// the run seed through `DeriveSeed` (SPEC §4 "Seeds"): one stream per
// (purpose, generation, slot, task). The engine is xoshiro256** and the normal
// sampler is our own (Marsaglia's polar method) with mlin's own logarithm
// (common/math/kernels.h), so the draws are the same on every standard library
// and CPU: only IEEE arithmetic is involved.
//
// An Rng is a value type, cheap to copy, and not thread-safe (give each thread
// its own).
#ifndef MLIN_COMMON_MATH_RNG_H_
#define MLIN_COMMON_MATH_RNG_H_

#include <cstdint>

namespace mlin {

// The purposes a random stream serves (SPEC §4 "Seeds"). The numeric values
// are part of the reproducibility contract: never renumber.
enum class Stream : uint64_t {
  kInit = 1,        // the initial population; slot = genome index
  kSelect = 2,      // parent choice and mutation noise of one generation
  kLifetime = 3,    // one task's exploration of the genome in one slot
  kAdapt = 4,       // repetition r of an adaptation test
  kVerify = 5,      // which genomes of a generation are evaluated twice
  kTaskLayout = 6,  // a PointGoal task's goal and hazards; run = task seed
};

// A 64-bit hash of (run seed, stream, generation, slot, task). Distinct inputs
// give unrelated seeds; the function is fixed forever (results depend on it).
uint64_t DeriveSeed(uint64_t run_seed, Stream stream, uint64_t generation,
                    uint64_t slot, uint64_t task);

// SplitMix64 finaliser: a bijective 64-bit mixer.
uint64_t Mix64(uint64_t x);

class Rng {
 public:
  explicit Rng(uint64_t seed);

  // Uniform 64-bit integer.
  uint64_t Next();
  // Uniform double in [0, 1) with 53 random bits.
  double Uniform();
  // Uniform integer in [0, n) without modulo bias. n must be > 0.
  uint64_t UniformInt(uint64_t n);
  // The same draw, adding to `*draws` the 64-bit values it consumed
  // (rejection sampling: 1 almost always). A lineage records the count.
  uint64_t UniformInt(uint64_t n, uint32_t* draws);
  // Standard normal N(0, 1), double precision (polar method; the second
  // value of each pair is cached).
  double Normal();

 private:
  uint64_t s_[4];
  double cached_normal_ = 0.0;
  bool has_cached_normal_ = false;
};

}  // namespace mlin

#endif  // MLIN_COMMON_MATH_RNG_H_
