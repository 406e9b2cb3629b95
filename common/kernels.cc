#include "common/kernels.h"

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

bool CpuHasAvx512() {
#if defined(__x86_64__)
  __builtin_cpu_init();
  // x86-64-v4, the level the AVX-512 file is compiled for (it may use any
  // of these), and the v3 features below it.
  return __builtin_cpu_supports("avx512f") &&
         __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512cd") &&
         __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx2") &&
         __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi2");
#else
  return false;
#endif
}

bool CpuHasAvx2() {
#if defined(__x86_64__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
         __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") &&
         __builtin_cpu_supports("f16c") && __builtin_cpu_supports("movbe");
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
