#include "common/math/fp_env.h"

#include <atomic>
#include <cfenv>

#include "glog/logging.h"

#if defined(__x86_64__) || defined(__i386__)
#include <xmmintrin.h>
#define MLIN_HAVE_MXCSR 1
#endif

namespace mlin {

bool EnsureIeeeEnvironment() {
  bool ok = true;
  if (std::fegetround() != FE_TONEAREST) {
    std::fesetround(FE_TONEAREST);
    ok = false;
  }
#ifdef MLIN_HAVE_MXCSR
  constexpr unsigned kFtz = 0x8000, kDaz = 0x0040;
  const unsigned csr = _mm_getcsr();
  if (csr & (kFtz | kDaz)) {
    _mm_setcsr(csr & ~(kFtz | kDaz));
    ok = false;
  }
#endif
  if (!ok) {
    static std::atomic<bool> logged{false};
    if (!logged.exchange(true)) {
      LOG(ERROR) << "the floating-point environment was not IEEE default "
                    "(rounding mode, or flush-to-zero / denormals-are-zero "
                    "set, e.g. by a library built with -ffast-math); restored "
                    "for every evaluation";
    }
  }
  return ok;
}

}  // namespace mlin
