// 64-bit FNV-1a over raw bytes: the one hash behind genome fingerprints,
// the numerics fingerprint and checkpoint checksums. Not cryptographic.
#ifndef MLIN_COMMON_MATH_FNV_H_
#define MLIN_COMMON_MATH_FNV_H_

#include <cstddef>
#include <cstdint>
#include <cstring>

namespace mlin {

class Fnv1a {
 public:
  // Mixes n bytes at `data`, in order.
  void Mix(const void* data, size_t n) {
    const auto* b = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h_ = (h_ ^ b[i]) * kPrime;
  }
  uint64_t value() const { return h_; }

 private:
  static constexpr uint64_t kPrime = 0x100000001b3ULL;
  uint64_t h_ = 0xcbf29ce484222325ULL;  // the offset basis
};

// FNV-1a over 64-bit words instead of bytes (8x fewer multiplies: 21 us
// over a genome, bench/lifetime_bench BM_ParamHash): lineage keys and ParamHash
// (common/evolution/lineage.h), which finalise it with Mix64.
class Fnv1aWords {
 public:
  void Mix(uint64_t w) { h_ = (h_ ^ w) * kPrime; }
  void MixDouble(double d) {
    uint64_t b;
    std::memcpy(&b, &d, sizeof b);
    Mix(b);
  }
  uint64_t value() const { return h_; }

 private:
  static constexpr uint64_t kPrime = 0x100000001b3ULL;
  uint64_t h_ = 0xcbf29ce484222325ULL;
};

}  // namespace mlin

#endif  // MLIN_COMMON_MATH_FNV_H_
