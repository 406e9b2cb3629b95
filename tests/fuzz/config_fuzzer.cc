// libFuzzer: experiment config text through parsing and resolution. Any
// input must give a config or an error, never a crash or a hang.
#include <cstdint>
#include <string>

#include "wire/experiment_config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  auto p = mlin::ParseExperimentText(
      std::string(reinterpret_cast<const char*>(data), size));
  if (!p.ok()) return 0;
  auto x = mlin::ResolveExperiment(*p);
  if (x.ok()) {
    // A resolved config must re-export to a lifetime that resolves again.
    auto back = mlin::ResolveLifetime(mlin::ExportLifetime(x->lifetime));
    if (!back.ok()) __builtin_trap();
  }
  return 0;
}
