// The numerics version: which arithmetic this build's lifetimes, genome
// initialisation and mutation compute (SPEC §3 "Numerics").
//
// Version 2 (this tree) computes the same bits on every CPU, dispatch path,
// cache size and -march (common/math/kernels.h); its fingerprint is therefore a
// constant of the source tree, kNumericsFingerprint, checked by
// common/evolution/numerics_test.cc on every path. A change to any arithmetic
// that reaches a fitness or a genome changes the fingerprint: bump
// kNumericsVersion and pin the new value (and re-pin tests/golden/).
//
// Version 1 (before) was Eigen's GEMMs, Eigen's tanh and glibc's exp, log,
// pow and hypot, with -ffp-contract=fast: bit-identical only within one
// build on one CPU model. The runs under results/ were made with it.
#ifndef MLIN_COMMON_EVOLUTION_NUMERICS_H_
#define MLIN_COMMON_EVOLUTION_NUMERICS_H_

#include <cstdint>
#include <string>

#include "common/env/env.h"

namespace mlin {

inline constexpr int kNumericsVersion = 2;
// NumericsFingerprint() of this tree, on every machine.
inline constexpr uint64_t kNumericsFingerprint = 0xf34d92eae5902c06;

// FNV-1a over the exact bits of: a full default lifetime (4 tasks x 2,000
// exploration steps, so every kernel's blocking and tail paths run) of a
// fixed genome, every result field and the four updated policies; a fresh
// genome of each policy initialisation; and one child of the GA (mutation
// and the learning-rate rule). Costs one genome evaluation.
uint64_t NumericsFingerprint();

// The fingerprint of a lifetime on environment `kind` (common/env/env.h): for
// the navigation task NumericsFingerprint() itself; for any other the same
// recipe on that environment's defaults and genome layout (a lifetime, and a
// child of the GA). A worker states one per environment it has; a
// coordinator refuses, for a run on that environment, a worker whose
// fingerprint for it differs or is missing.
uint64_t EnvFingerprint(EnvKind kind);
// EnvFingerprint(kPointGoal) of this tree, on every machine.
inline constexpr uint64_t kPointGoalFingerprint = 0x95d2bd0b1d4f7720;
// EnvFingerprint(kSafetyPointGoal) of this tree on the supported fleet for
// it (SPEC §7: x86-64 CPUs with FMA, Debian 12's glibc, MuJoCo 2.2.2): its
// bits come through glibc's libm, so another CPU family or C library may
// compute another value, and its workers are then refused for that
// environment. A shorter lifetime than the run's (4 tasks x 300 steps,
// episodes of 200) keeps a worker's start-up cheap.
inline constexpr uint64_t kSafetyPointGoalFingerprint = 0x4f2a671203b3951c;
// The pinned constant of `kind` (kNumericsFingerprint for the navigation
// task).
uint64_t PinnedEnvFingerprint(EnvKind kind);

// "numerics v2 (fingerprint 0123456789abcdef, kernels avx512)".
std::string NumericsDescription(uint64_t fingerprint);

}  // namespace mlin

#endif  // MLIN_COMMON_EVOLUTION_NUMERICS_H_
