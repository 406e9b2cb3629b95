#include "coordinator/call_sizing.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <queue>
#include <tuple>
#include <vector>

#include "gtest/gtest.h"

namespace mlin {
namespace {

TEST(SizeCallTest, TwoCallsAtMost) {
  WorkerLoad w{.capacity = 8, .in_flight = 2, .calls_in_flight = 2};
  GenerationLoad g{.tickets = 100, .spread = 100};
  EXPECT_EQ(SizeCall(w, g, 64), 0);
  w.calls_in_flight = 1;
  EXPECT_GT(SizeCall(w, g, 64), 0);
}

TEST(SizeCallTest, NeverMoreThanTheCapOrTheTickets) {
  WorkerLoad w{.capacity = 64};
  GenerationLoad g{.tickets = 10000, .spread = 10000};
  EXPECT_EQ(SizeCall(w, g, 64), 64);
  EXPECT_EQ(SizeCall(w, g, 5), 5);
  g.tickets = 3;
  g.spread = 1;
  EXPECT_EQ(SizeCall(w, g, 64), 1);  // its share by count
  g.spread = 3;
  EXPECT_EQ(SizeCall(w, g, 64), 3);
}

TEST(SizeCallTest, AShareThatFitsTwoRoundsGoesInOneCall) {
  // 10 genomes for an 8-slot worker: one call of 10, not 8 + 2.
  WorkerLoad w{.capacity = 8};
  GenerationLoad g{.tickets = 10240, .spread = 10};
  EXPECT_EQ(SizeCall(w, g, 64), 10);
  // Timed: 1,024 such workers, one second a genome, nothing held: the
  // work takes 1.25 rounds, so two; both in one call.
  w.job_seconds = 1;
  g.mean_job_seconds = 1;
  g.rate = 1024 * 8;
  EXPECT_EQ(SizeCall(w, g, 64), 16);
  // Having been sent 12 of them, 4 more.
  w.calls_in_flight = 1;
  w.in_flight = 12;
  w.busy_jobs = 12;
  EXPECT_EQ(SizeCall(w, g, 64), 4);
}

TEST(SizeCallTest, AWorkerAlreadyFullWaitsButAnIdleOneNeverDoes) {
  GenerationLoad g{.tickets = 10,
                   .spread = 1,
                   .mean_job_seconds = 1,
                   .held = 100,
                   .rate = 100};
  // The estimate ends in (100 + 10) / 100 s: two rounds of one slot. It
  // has been sent 5 genomes.
  WorkerLoad busy{.capacity = 1,
                  .in_flight = 5,
                  .calls_in_flight = 1,
                  .job_seconds = 1,
                  .busy_jobs = 5};
  EXPECT_EQ(SizeCall(busy, g, 64), 0);
  // One that holds nothing gets work even where the estimate says none.
  WorkerLoad idle{.capacity = 1, .job_seconds = 100};
  EXPECT_EQ(SizeCall(idle, g, 64), 1);
}

TEST(SizeCallTest, WholeRoundsLeaningDown) {
  // 64 workers of 32 slots, 10,000 genomes of a second: 4.88 rounds, so 5
  // (160 genomes) for a worker sent 128, even with its time overestimated
  // by 5% (4.65 rounds); 4.2 rounds would be 4.
  GenerationLoad g{
      .tickets = 10000, .spread = 157, .mean_job_seconds = 1, .rate = 64 * 32};
  WorkerLoad w{.capacity = 32,
               .in_flight = 32,
               .calls_in_flight = 1,
               .job_seconds = 1,
               .busy_jobs = 128};
  EXPECT_EQ(SizeCall(w, g, 64), 32);
  w.job_seconds = 1.05;
  EXPECT_EQ(SizeCall(w, g, 64), 32);
  g.tickets = 8602;  // 4.2 rounds
  EXPECT_EQ(SizeCall(w, g, 64), 0);
}

TEST(SizeCallTest, RoomIsTwoCallsWorth) {
  WorkerLoad w{.capacity = 32, .in_flight = 60, .calls_in_flight = 1};
  GenerationLoad g{.tickets = 10000, .spread = 156};
  // By count: a quarter of the share (39); two such calls (78) less the 60
  // it holds leave room for 18.
  EXPECT_EQ(SizeCall(w, g, 64), 18);
  // Two rounds of its slots where calls are smaller: 8 slots, a share of 6.
  WorkerLoad small{.capacity = 8, .in_flight = 12, .calls_in_flight = 1};
  g.spread = 6;
  EXPECT_EQ(SizeCall(small, g, 64), 4);
}

TEST(RecordIdleCallTest, LatencyOverRounds) {
  double mine = 0, fleet = 0;
  RecordIdleCall(3.0, 20, 8, &mine, &fleet);  // 3 rounds
  EXPECT_DOUBLE_EQ(mine, 1.0);
  EXPECT_DOUBLE_EQ(fleet, 1.0);
  RecordIdleCall(4.0, 8, 8, &mine, &fleet);
  EXPECT_DOUBLE_EQ(mine, 0.75 + 0.25 * 4.0);
  EXPECT_DOUBLE_EQ(fleet, 0.9 + 0.1 * 4.0);
  RecordIdleCall(0.0, 8, 8, &mine, &fleet);  // ignored
  EXPECT_DOUBLE_EQ(mine, 1.75);
}

// A simulated fleet driven by the dispatcher's loop (as
// RemoteEvaluator::Dispatch runs it): each worker runs the genomes it is
// sent first come first served over its slots, a genome holding a slot for
// the worker's own time, and answers a call when its last genome is done;
// messages take `latency` each way. No clocks: the times are simulated, so
// the test is exact and fast.
struct Fleet {
  struct SimWorker {
    int capacity;
    double seconds;  // true time per genome
    std::vector<double> slot_free;
    int in_flight = 0, calls = 0;
    double job_seconds = 0;  // the dispatcher's estimate
    double free_at = 0;
    double busy_since = 0;
    int busy_jobs = 0;
  };
  std::vector<SimWorker> workers;
  double latency = 0.01;
  double mean_job_seconds = 0;
  int64_t calls = 0;
  bool count_only = false;  // never timed: calls sized by count alone

  void Add(int n, int capacity, double seconds) {
    for (int i = 0; i < n; ++i) {
      workers.push_back(
          SimWorker{capacity, seconds, std::vector<double>(capacity, 0.0)});
    }
  }

  // Runs one generation of `population` genomes from time `start`; returns
  // when its last answer arrives.
  double Generation(int population, double start) {
    struct Done {
      double t;
      int64_t seq;
      int worker, jobs;
      double sent;
      bool idle;
      bool operator>(const Done& o) const {
        return std::tie(t, seq) > std::tie(o.t, o.seq);
      }
    };
    std::priority_queue<Done, std::vector<Done>, std::greater<Done>> events;
    int tickets = population;
    int64_t seq = 0;
    auto dispatch = [&](double now) {
      const int up = static_cast<int>(workers.size());
      auto load_of = [&](const SimWorker& w) {
        const bool busy = w.calls > 0;
        return WorkerLoad{w.capacity,
                          w.in_flight,
                          w.calls,
                          w.job_seconds,
                          std::max(0.0, w.free_at - now),
                          busy ? now - w.busy_since : 0.0,
                          busy ? w.busy_jobs : 0};
      };
      GenerationLoad load;
      load.mean_job_seconds = mean_job_seconds;
      for (const SimWorker& w : workers) CountWorker(load_of(w), &load);
      bool progressed = true;
      while (tickets > 0 && progressed) {
        progressed = false;
        load.spread = (tickets + up - 1) / up;
        for (int i = 0; i < up && tickets > 0; ++i) {
          SimWorker& w = workers[i];
          load.tickets = tickets;
          const int n = SizeCall(load_of(w), load, 64);
          if (n <= 0) continue;
          EXPECT_LE(n, 64);
          const double job_s =
              w.job_seconds > 0 ? w.job_seconds : mean_job_seconds;
          const double before = std::max(w.free_at, now);
          if (job_s > 0) w.free_at = before + job_s * n / w.capacity;
          load.held += n;
          const bool idle = w.calls == 0;
          if (idle) {
            w.busy_since = now;
            w.busy_jobs = 0;
          }
          w.busy_jobs += n;
          double done = 0;
          for (int k = 0; k < n; ++k) {
            auto slot =
                std::min_element(w.slot_free.begin(), w.slot_free.end());
            *slot = std::max(*slot, now + latency) + w.seconds;
            done = std::max(done, *slot);
          }
          events.push(Done{done + latency, seq++, i, n, now, idle});
          tickets -= n;
          w.in_flight += n;
          ++w.calls;
          ++calls;
          progressed = true;
        }
      }
    };
    dispatch(start);
    double end = start;
    while (!events.empty()) {
      const Done d = events.top();
      events.pop();
      SimWorker& w = workers[d.worker];
      w.in_flight -= d.jobs;
      --w.calls;
      w.free_at = w.calls == 0 ? d.t : std::max(w.free_at, d.t);
      if (d.idle && !count_only) {
        RecordIdleCall(d.t - d.sent, d.jobs, w.capacity, &w.job_seconds,
                       &mean_job_seconds);
      }
      end = d.t;
      dispatch(d.t);
    }
    EXPECT_EQ(tickets, 0);
    return end - start;
  }
};

struct Shape {
  int workers, capacity, population;
};

class EvenFleetTest : public testing::TestWithParam<Shape> {};

// Once genomes are timed (the second generation on), a generation takes the
// rounds it must: ceil(P / slots) genome times plus the messages. Sizing
// calls by count alone took 7 rounds for 10,000 genomes on 64 workers of 32
// slots (calls shrank geometrically as answers came in one by one, and the
// last ones straddled rounds), 6 on 256 workers of 8.
TEST_P(EvenFleetTest, EndsInTheRoundsItMust) {
  const Shape s = GetParam();
  Fleet fleet;
  fleet.Add(s.workers, s.capacity, 1.0);
  const double rounds =
      std::ceil(static_cast<double>(s.population) / (s.workers * s.capacity));
  double t = fleet.Generation(s.population, 0.0);
  EXPECT_LE(t, 2 * rounds);  // untimed: by count, but it ends
  Fleet by_count;            // the same fleet, its calls sized by count alone
  by_count.Add(s.workers, s.capacity, 1.0);
  by_count.count_only = true;
  by_count.Generation(s.population, 0.0);
  for (int g = 0; g < 3; ++g) {
    const int64_t calls_before = fleet.calls;
    const int64_t count_calls_before = by_count.calls;
    const double start = 1000.0 * (g + 1);
    t = fleet.Generation(s.population, start);
    EXPECT_LE(t, rounds + 0.1) << "generation " << g + 2;
    by_count.Generation(s.population, start);
    // No more calls than sizing by count makes (each costs the
    // coordinator far more than a genome does), give or take a tenth.
    EXPECT_LE(fleet.calls - calls_before,
              1.1 * (by_count.calls - count_calls_before) + 2)
        << "generation " << g + 2;
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, EvenFleetTest,
                         testing::Values(Shape{64, 32, 10000},
                                         Shape{32, 64, 10000},
                                         Shape{256, 8, 10000},
                                         Shape{1024, 8, 10000},
                                         Shape{32, 8, 10000}, Shape{16, 4, 480},
                                         Shape{256, 8, 480}, Shape{3, 1, 10}),
                         [](const testing::TestParamInfo<Shape>& p) {
                           return std::to_string(p.param.workers) + "x" +
                                  std::to_string(p.param.capacity) + "_p" +
                                  std::to_string(p.param.population);
                         });

// 1,024 workers of 8 slots and 10,000 genomes: ~10 a worker, one call each
// (what keeps the coordinator's CPU per genome down), not 8 + 2.
TEST(FleetTest, OneCallPerWorkerWhereTheShareFitsTwoRounds) {
  Fleet fleet;
  fleet.Add(1024, 8, 1.0);
  fleet.Generation(10000, 0.0);
  const int64_t before = fleet.calls;
  fleet.Generation(10000, 1000.0);
  EXPECT_LE(fleet.calls - before, 1024 + 16);
}

// Half the workers twice as slow: the fast ones take twice the genomes, and
// the generation ends near the fluid bound P / sum(slots / seconds).
TEST(FleetTest, SlowAndFastWorkersEndTogether) {
  Fleet fleet;
  for (int i = 0; i < 8; ++i) {
    fleet.Add(1, 8, 1.0);
    fleet.Add(1, 8, 2.0);
  }
  const int population = 4000;
  const double bound = population / (8 * 8 / 1.0 + 8 * 8 / 2.0);
  fleet.Generation(population, 0.0);
  const double t = fleet.Generation(population, 10000.0);
  EXPECT_LE(t, 1.05 * bound + 2.0);  // + at most one slow genome
}

}  // namespace
}  // namespace mlin
