// The small inputs the lifetime's and the result checks' tests share (tests
// only): four tasks (one per goal) from a base seed, and a fresh genome.
#ifndef MLIN_COMMON_LEARNING_LIFETIME_FIXTURES_H_
#define MLIN_COMMON_LEARNING_LIFETIME_FIXTURES_H_

#include <cstdint>
#include <vector>

#include "common/env/env.h"
#include "common/math/rng.h"
#include "common/nn/genome.h"

namespace mlin::fixtures {

inline std::vector<TaskSpec> FourTasks(uint64_t base_seed) {
  std::vector<TaskSpec> t;
  for (int k = 0; k < 4; ++k) t.push_back({k, base_seed + 100 * k});
  return t;
}

inline Genome TestGenome(uint64_t seed) {
  Rng rng(seed);
  return InitGenome({}, rng);
}

}  // namespace mlin::fixtures

#endif  // MLIN_COMMON_LEARNING_LIFETIME_FIXTURES_H_
