// 64-bit FNV-1a over raw bytes: the one hash behind genome fingerprints,
// the numerics fingerprint and checkpoint checksums. Not cryptographic.
#ifndef MLIN_COMMON_FNV_H_
#define MLIN_COMMON_FNV_H_

#include <cstddef>
#include <cstdint>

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

}  // namespace mlin

#endif  // MLIN_COMMON_FNV_H_
