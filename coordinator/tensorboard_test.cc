#include "coordinator/tensorboard.h"

#include <cstring>
#include <string>

#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(TensorBoardTest, Crc32cMatchesTheCastagnoliCheckValue) {
  EXPECT_EQ(Crc32c("123456789"), 0xE3069283u);  // the standard check value
  EXPECT_EQ(Crc32c(""), 0u);
  const uint32_t c = Crc32c("abc");
  EXPECT_EQ(MaskedCrc32c("abc"), ((c >> 15) | (c << 17)) + 0xa282ead8u);
}

TEST(TensorBoardTest, RecordFraming) {
  const std::string r = TfRecord("hello");
  ASSERT_EQ(r.size(), 8u + 4 + 5 + 4);
  uint64_t n;
  std::memcpy(&n, r.data(), 8);
  EXPECT_EQ(n, 5u);
  uint32_t len_crc, data_crc;
  std::memcpy(&len_crc, r.data() + 8, 4);
  std::memcpy(&data_crc, r.data() + 17, 4);
  EXPECT_EQ(len_crc, MaskedCrc32c(r.substr(0, 8)));
  EXPECT_EQ(r.substr(12, 5), "hello");
  EXPECT_EQ(data_crc, MaskedCrc32c("hello"));
}

TEST(TensorBoardTest, ScalarEventBytes) {
  // Event{wall_time: 2.0, step: 3, summary{value{tag:"a", simple_value: 1}}}
  // encoded by hand from tensorflow/core/util/event.proto's field numbers.
  const std::string e = ScalarEvent(2.0, 3, {{"a", 1.0f}});
  const std::string want(
      "\x09\x00\x00\x00\x00\x00\x00\x00\x40"  // 1: wall_time 2.0
      "\x10\x03"                              // 2: step 3
      "\x2a\x0a"                              // 5: summary, 10 bytes
      "\x0a\x08"                              //   1: value, 8 bytes
      "\x0a\x01\x61"                          //     1: tag "a"
      "\x15\x00\x00\x80\x3f",                 //     2: simple_value 1.0f
      9 + 2 + 2 + 2 + 3 + 5);
  EXPECT_EQ(e, want);
  const std::string v = FileVersionEvent(0.5);
  EXPECT_NE(v.find("\x1a\x0d"
                   "brain.Event:2"),
            std::string::npos);
}

}  // namespace
}  // namespace mlin
