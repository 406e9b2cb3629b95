// Worker discovery: how --workers entries become addresses.
#include "coordinator/remote_evaluator.h"

#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(ResolveTargetsTest, LiteralAddressesPassThrough) {
  EXPECT_EQ(ResolveTargets({"127.0.0.1:50051"}),
            (std::vector<std::string>{"127.0.0.1:50051"}));
  EXPECT_EQ(ResolveTargets({"[::1]:7"}), (std::vector<std::string>{"[::1]:7"}));
}

TEST(ResolveTargetsTest, NameResolvesToItsAddressesOnceEach) {
  // localhost is in /etc/hosts: IPv4 is preferred, so one worker, not two.
  EXPECT_EQ(ResolveTargets({"localhost:9000"}),
            (std::vector<std::string>{"127.0.0.1:9000"}));
  // The same address named twice is one worker.
  EXPECT_EQ(ResolveTargets({"localhost:9000", "127.0.0.1:9000"}),
            (std::vector<std::string>{"127.0.0.1:9000"}));
}

TEST(ResolveTargetsTest, BadEntriesAreSkipped) {
  EXPECT_TRUE(ResolveTargets({"no-port-here"}).empty());
  EXPECT_EQ(ResolveTargets({"no-port-here", "127.0.0.1:5"}),
            (std::vector<std::string>{"127.0.0.1:5"}));
}

}  // namespace
}  // namespace mlin
