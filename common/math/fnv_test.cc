#include "common/math/fnv.h"

#include <cstdint>
#include <string>

#include "gtest/gtest.h"

namespace mlin {
namespace {

uint64_t Hash(const std::string& s) {
  Fnv1a h;
  h.Mix(s.data(), s.size());
  return h.value();
}

// Published FNV-1a 64-bit test vectors (Fowler, Noll, Vo).
TEST(Fnv1aTest, KnownAnswers) {
  EXPECT_EQ(Hash(""), 0xcbf29ce484222325ULL);
  EXPECT_EQ(Hash("a"), 0xaf63dc4c8601ec8cULL);
  EXPECT_EQ(Hash("foobar"), 0x85944171f73967e8ULL);
}

TEST(Fnv1aTest, MixingInPiecesEqualsMixingAtOnce) {
  Fnv1a pieces;
  pieces.Mix("foo", 3);
  pieces.Mix("bar", 3);
  EXPECT_EQ(pieces.value(), Hash("foobar"));
}

}  // namespace
}  // namespace mlin
