// SHA-256 (FIPS 180-4) of a byte string, from OpenSSL's libcrypto: the
// collision-resistant hash behind lineage keys (common/evolution/lineage.h).
// Thread-safe; allocates nothing after a thread's first call.
#ifndef MLIN_COMMON_MATH_SHA256_H_
#define MLIN_COMMON_MATH_SHA256_H_

#include <cstddef>
#include <cstdint>

namespace mlin {

void Sha256(const uint8_t* data, size_t size, uint8_t digest[32]);

}  // namespace mlin

#endif  // MLIN_COMMON_MATH_SHA256_H_
