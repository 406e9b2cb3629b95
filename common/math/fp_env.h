// The floating-point environment every lifetime assumes: IEEE rounding to
// nearest, and (on x86) no flush-to-zero or denormals-are-zero. A library
// linked with -ffast-math (crtfastmath.o sets FTZ/DAZ at start-up), a caller
// that changed the rounding mode, or a plugin that did either would silently
// change fitness bits; GenomeEvaluator::Evaluate calls EnsureIeeeEnvironment
// first, so a lifetime always computes the same numbers (numerics issue,
// SPEC §3). The build also refuses -ffast-math, -Ofast and -mrecip
// (CMakeLists.txt).
#ifndef MLIN_COMMON_MATH_FP_ENV_H_
#define MLIN_COMMON_MATH_FP_ENV_H_

namespace mlin {

// Restores round-to-nearest and clears FTZ/DAZ on this thread if they are
// set otherwise; returns false (and logs once per process) when it had to.
// Cheap (a few register reads) when all is well.
bool EnsureIeeeEnvironment();

}  // namespace mlin

#endif  // MLIN_COMMON_MATH_FP_ENV_H_
