// libFuzzer: checkpoint and genome files as the coordinator reads them on
// --resume: DecodeCheckpoint (header, length, checksum, proto), then every
// parent genome and the config. Also ParseGenome on the raw bytes.
#include <cstdint>
#include <string>

#include "coordinator/ancestry.h"
#include "coordinator/run_store.h"
#include "wire/experiment_config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  (void)mlin::ParseGenome(bytes);
  // The checksum makes random bytes fail early; also try the body alone as
  // if its checksum were right, so the proto and genome parsers are reached.
  for (const std::string& candidate : {bytes, mlin::EncodeCheckpoint([&] {
                                         mlin::v1::Checkpoint c;
                                         (void)c.ParseFromString(bytes);
                                         return c;
                                       }())}) {
    auto c = mlin::DecodeCheckpoint(candidate);
    if (!c.ok()) continue;
    for (const auto& p : c->parents()) (void)mlin::ParseGenome(p.genome());
    // The lineage table (format 2): any bytes, refused or decoded.
    (void)mlin::DecodeAncestry(*c);
    (void)mlin::ResolveExperiment(c->config());
  }
  return 0;
}
