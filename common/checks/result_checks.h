// What a worker's answer must satisfy before the coordinator believes it:
// the range and consistency checks of a GenomeResult against the lifetime
// config that produced it, and the bit-for-bit comparison replication and
// audit use. Serves the coordinator's dispatcher and the tests; a worker
// never checks its own answer.
#ifndef MLIN_COMMON_CHECKS_RESULT_CHECKS_H_
#define MLIN_COMMON_CHECKS_RESULT_CHECKS_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/types/span.h"
#include "common/env/env.h"
#include "common/learning/lifetime.h"

namespace mlin {

// Whether `r` is a result a lifetime under `config` can produce for `tasks`:
// the shape, every count in its range (violations and episodes <= exploration
// steps, evaluation violations <= the episode length), no infinity, each
// task's return no better than the best any path to its goal can score (the
// sum of the least possible distances step by step until the goal can first
// be reached: a bound that is tight without hazards) and no worse than the
// farthest path with a violation on every step, a reached goal within the
// reach tolerance, each task's fitness = eval_return - penalty * violations,
// and the genome's fitness = the in-order sum of its tasks' (the way Evaluate
// adds them, so it is exact). NaN passes (the coordinator has a NaN answer
// confirmed by a second source instead). The coordinator runs this on every
// worker's answer; an error names the first field that is out.
absl::Status CheckGenomeResult(const GenomeResult& r,
                               absl::Span<const TaskSpec> tasks,
                               const LifetimeConfig& config);

// The bounds CheckGenomeResult derives from a lifetime config alone (the
// best return per goal among them), computed once: the coordinator checks
// ten thousand answers a generation against one config.
struct ResultLimits {
  double max_distance = 0;  // the farthest the point can be from any goal
  double min_return = 0;    // the lowest an episode can score
  std::vector<double> best_return;  // per goal: the best any path scores
};
ResultLimits MakeResultLimits(const LifetimeConfig& config);
// The same check with `limits` = MakeResultLimits(config).
absl::Status CheckGenomeResult(const GenomeResult& r,
                               absl::Span<const TaskSpec> tasks,
                               const LifetimeConfig& config,
                               const ResultLimits& limits);

// True when any floating-point field of `r` is NaN.
bool HasNan(const GenomeResult& r);

// True when a and b agree bit for bit in every field the coordinator keeps
// (the PPO statistics are not on the wire and are not compared); any two NaNs
// count as equal (NaN payloads differ between CPUs).
bool SameResultBits(const GenomeResult& a, const GenomeResult& b);
// The first field in which they differ, named, with both values ("a against
// b", doubles to 17 digits); empty when every field has the same bits (NaNs
// count alike). SameResultBits is its emptiness.
std::string ResultDifference(const GenomeResult& a, const GenomeResult& b);

}  // namespace mlin

#endif  // MLIN_COMMON_CHECKS_RESULT_CHECKS_H_
