// The slot broker's shares: priorities, weights, water-filling, which
// workers a run may use, and the fleet-wide quarantine.
#include "coordinator/dispatch/slot_broker.h"

#include <chrono>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

namespace mlin::dispatch {
namespace {

std::vector<SlotBroker::WorkerView> Fleet(int workers, int slots) {
  std::vector<SlotBroker::WorkerView> fleet;
  for (int i = 0; i < workers; ++i) {
    fleet.push_back({absl::StrCat("10.0.0.", i, ":50051"), slots});
  }
  return fleet;
}

int Sum(const std::vector<int>& v) {
  int s = 0;
  for (int x : v) s += x;
  return s;
}

TEST(SlotBrokerTargets, WeightsSplitWhatBothWant) {
  const auto t = SlotBroker::Targets({4096, 4096}, {{1, 0}, {3, 0}}, 1024);
  EXPECT_DOUBLE_EQ(t[0], 256);
  EXPECT_DOUBLE_EQ(t[1], 768);
}

TEST(SlotBrokerTargets, WhatOneDoesNotWantGoesToTheOther) {
  // Water-filling: the light run gets all it wants, the rest the other.
  const auto t = SlotBroker::Targets({100, 4096}, {{1, 0}, {1, 0}}, 1024);
  EXPECT_DOUBLE_EQ(t[0], 100);
  EXPECT_DOUBLE_EQ(t[1], 924);
}

TEST(SlotBrokerTargets, HigherPriorityIsServedFirst) {
  const auto t =
      SlotBroker::Targets({800, 800, 800}, {{1, 1}, {5, 0}, {1, 0}}, 1024);
  EXPECT_DOUBLE_EQ(t[0], 800);
  EXPECT_DOUBLE_EQ(t[1], 224 * 5.0 / 6.0);
  EXPECT_DOUBLE_EQ(t[2], 224 * 1.0 / 6.0);
}

TEST(SlotBrokerTargets, NoDemandNoSlots) {
  const auto t = SlotBroker::Targets({0, 10}, {{1, 0}, {1, 0}}, 64);
  EXPECT_DOUBLE_EQ(t[0], 0);
  EXPECT_DOUBLE_EQ(t[1], 10);
}

TEST(SlotBroker, TwoRunsOfFourHundredEightyShareAThousandSlots) {
  // 64 workers x 16 slots: each run gets its whole generation at once.
  SlotBroker b;
  const int a = b.Register("a", {});
  const int c = b.Register("c", {});
  const auto fleet = Fleet(64, 16);
  std::vector<int> ga, gc;
  // Alone, a run's slots are spread over the fleet, not packed on its first
  // workers: the other, when it comes, finds its part of every worker.
  b.Update(a, 480, fleet, &ga);
  EXPECT_EQ(Sum(ga), 480);
  for (int g : ga) EXPECT_LE(g, 8);
  b.Update(c, 480, fleet, &gc);
  b.Update(a, 480, fleet, &ga);
  EXPECT_EQ(Sum(ga), 480);
  EXPECT_EQ(Sum(gc), 480);
  for (size_t i = 0; i < fleet.size(); ++i) EXPECT_LE(ga[i] + gc[i], 16);
}

TEST(SlotBroker, WeightsOneToThreeSplitTheSlotsOneToThree) {
  SlotBroker b;
  const int a = b.Register("a", {1, 0});
  const int c = b.Register("c", {3, 0});
  const auto fleet = Fleet(64, 16);
  std::vector<int> ga, gc;
  b.Update(a, 4096, fleet, &ga);
  b.Update(c, 4096, fleet, &gc);
  b.Update(a, 4096, fleet, &ga);
  EXPECT_EQ(Sum(ga), 256);
  EXPECT_EQ(Sum(gc), 768);
  EXPECT_EQ(b.SlotsByRun().at("a"), 256);
}

TEST(SlotBroker, NoSlotIdlesWhileARunWantsIt) {
  // A run that wants nothing (between generations) leaves every slot to
  // the other, even past the other's share.
  SlotBroker b;
  const int a = b.Register("a", {});
  const int c = b.Register("c", {});
  const auto fleet = Fleet(4, 8);
  std::vector<int> ga, gc;
  b.Update(a, 0, fleet, &ga);
  b.Update(c, 100, fleet, &gc);
  EXPECT_EQ(Sum(ga), 0);
  EXPECT_EQ(Sum(gc), 32);
  b.Unregister(a);
  // A fall in want is held (AClaimOutlivesAFallInWantByTheHold); past the
  // hold the claim is the want.
  b.Update(c, 5, fleet, &gc,
           SlotBroker::Clock::now() + std::chrono::seconds(2));
  EXPECT_EQ(Sum(gc), 5);
}

TEST(SlotBroker, AClaimOutlivesAFallInWantByTheHold) {
  // b's generation ends (want 0: it breeds): for the hold, its claim
  // stands and a gets no more than its share; past it, a gets the fleet.
  SlotBroker br(/*hold_s=*/1.0);
  const int a = br.Register("a", {});
  const int b = br.Register("b", {});
  const auto fleet = Fleet(4, 8);
  const SlotBroker::Clock::time_point t0{};
  std::vector<int> ga, gb;
  br.Update(a, 100, fleet, &ga, t0);
  br.Update(b, 100, fleet, &gb, t0);
  br.SetDemand(b, 0, t0 + std::chrono::milliseconds(100));
  br.Update(a, 100, fleet, &ga, t0 + std::chrono::milliseconds(200));
  EXPECT_EQ(Sum(ga), 16);
  br.SetDemand(b, 0, t0 + std::chrono::milliseconds(1200));
  br.Update(a, 100, fleet, &ga, t0 + std::chrono::milliseconds(1300));
  EXPECT_EQ(Sum(ga), 32);
  // b's next generation claims its share again at once.
  br.Update(b, 100, fleet, &gb, t0 + std::chrono::milliseconds(1400));
  br.Update(a, 100, fleet, &ga, t0 + std::chrono::milliseconds(1400));
  EXPECT_EQ(Sum(ga), 16);
  EXPECT_EQ(Sum(gb), 16);
}

TEST(SlotBroker, ARunGetsOnlyWorkersUpForIt) {
  // Worker 0 is up for run a only (say, the only one with its
  // environment): c's share comes from the others, and a's lack elsewhere
  // is made up on worker 0.
  SlotBroker b;
  const int a = b.Register("a", {});
  const int c = b.Register("c", {});
  const auto fleet = Fleet(3, 4);
  const std::vector<SlotBroker::WorkerView> only_a = {fleet[0]};
  const std::vector<SlotBroker::WorkerView> rest = {fleet[1], fleet[2]};
  std::vector<int> ga, gc;
  b.Update(a, 100, only_a, &ga);
  b.Update(c, 100, rest, &gc);
  b.Update(a, 100, only_a, &ga);
  EXPECT_EQ(ga, std::vector<int>({4}));
  EXPECT_EQ(gc, std::vector<int>({4, 4}));
}

TEST(SlotBroker, QuarantineIsFleetWide) {
  SlotBroker b;
  std::string why;
  EXPECT_FALSE(b.Quarantined("10.0.0.1:50051", 7, &why));
  b.Quarantine("10.0.0.1:50051", 7, "it lied");
  EXPECT_TRUE(b.Quarantined("10.0.0.1:50051", 0, &why));
  EXPECT_EQ(why, "it lied");
  // The same process at another address.
  EXPECT_TRUE(b.Quarantined("10.0.0.9:50051", 7, &why));
  EXPECT_FALSE(b.Quarantined("10.0.0.2:50051", 8, &why));
}

}  // namespace
}  // namespace mlin::dispatch
