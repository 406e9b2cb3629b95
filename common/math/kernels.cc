#include "common/math/kernels.h"

#if defined(__x86_64__)
#include <cpuid.h>
#endif

#include <atomic>
#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "glog/logging.h"

namespace mlin {

const KernelSet& PortableKernels();
#if defined(__x86_64__)
const KernelSet& Avx2Kernels();
const KernelSet& Avx512Kernels();
#endif

namespace {

#if defined(__x86_64__)
// CPU features from CPUID and the OS's enabled register state (XCR0), the
// same test for GCC and clang (whose __builtin_cpu_supports names differ).
struct X86Features {
  bool v3 = false;  // x86-64-v3: AVX, AVX2, BMI1/2, F16C, FMA, LZCNT, MOVBE
  bool v4 = false;  // x86-64-v4: v3 + AVX-512 F/BW/CD/DQ/VL
};

X86Features DetectX86() {
  X86Features f;
  unsigned a, b, c, d;
  if (!__get_cpuid(1, &a, &b, &c, &d)) return f;
  const bool fma = c & (1u << 12), movbe = c & (1u << 22),
             osxsave = c & (1u << 27), avx = c & (1u << 28),
             f16c = c & (1u << 29);
  if (!osxsave || !avx) return f;
  unsigned xcr0_lo, xcr0_hi;
  __asm__ volatile("xgetbv" : "=a"(xcr0_lo), "=d"(xcr0_hi) : "c"(0));
  const bool os_avx = (xcr0_lo & 0x6) == 0x6;       // XMM and YMM state
  const bool os_avx512 = (xcr0_lo & 0xe6) == 0xe6;  // + opmask, ZMM
  if (!__get_cpuid_count(7, 0, &a, &b, &c, &d)) return f;
  const bool bmi1 = b & (1u << 3), avx2 = b & (1u << 5), bmi2 = b & (1u << 8),
             avx512f = b & (1u << 16), avx512dq = b & (1u << 17),
             avx512cd = b & (1u << 28), avx512bw = b & (1u << 30),
             avx512vl = b & (1u << 31);
  unsigned ea, eb, ec, ed;
  const bool lzcnt =
      __get_cpuid(0x80000001, &ea, &eb, &ec, &ed) && (ec & (1u << 5));
  f.v3 = os_avx && fma && movbe && f16c && bmi1 && avx2 && bmi2 && lzcnt;
  f.v4 = f.v3 && os_avx512 && avx512f && avx512dq && avx512cd && avx512bw &&
         avx512vl;
  return f;
}

const X86Features& Features() {
  static const X86Features f = DetectX86();
  return f;
}
#endif

// x86-64-v4, the level the AVX-512 file is compiled for (it may use any of
// its instructions), with the OS saving the AVX-512 registers.
bool CpuHasAvx512() {
#if defined(__x86_64__)
  return Features().v4;
#else
  return false;
#endif
}

// x86-64-v3, the AVX2 file's level.
bool CpuHasAvx2() {
#if defined(__x86_64__)
  return Features().v3;
#else
  return false;
#endif
}

const KernelSet* Find(const std::string& name) {
#if defined(__x86_64__)
  if (name == "avx512") return CpuHasAvx512() ? &Avx512Kernels() : nullptr;
  if (name == "avx2") return CpuHasAvx2() ? &Avx2Kernels() : nullptr;
#endif
  if (name == "portable") return &PortableKernels();
  return nullptr;
}

std::atomic<const KernelSet*> g_kernels{nullptr};

absl::Status Select(const std::string& name) {
  if (name.empty() || name == "auto") {
    g_kernels.store(Find(AvailableKernels().front()));
    return absl::OkStatus();
  }
  const KernelSet* k = Find(name);
  if (k == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("MLIN_KERNELS = '", name, "': this CPU runs ",
                     absl::StrJoin(AvailableKernels(), ", "), " (or auto)"));
  }
  g_kernels.store(k);
  return absl::OkStatus();
}

}  // namespace

std::vector<std::string> AvailableKernels() {
  std::vector<std::string> names;
  if (CpuHasAvx512()) names.push_back("avx512");
  if (CpuHasAvx2()) names.push_back("avx2");
  names.push_back("portable");
  return names;
}

absl::Status InitKernels() {
  const char* env = std::getenv("MLIN_KERNELS");
  return Select(env ? env : "");
}

absl::Status SelectKernels(const std::string& name) { return Select(name); }

const KernelSet& Kernels() {
  const KernelSet* k = g_kernels.load(std::memory_order_acquire);
  if (k != nullptr) return *k;
  const absl::Status s = InitKernels();
  CHECK(s.ok()) << s.message();
  return *g_kernels.load();
}

}  // namespace mlin
