#include "coordinator/dispatch/call_sizing.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <queue>
#include <tuple>
#include <vector>

#include "gtest/gtest.h"

namespace mlin {
namespace {

// Loads built field by field (the project is C++17: no designated
// initializers).
WorkerLoad Worker(int capacity, int in_flight = 0, int calls = 0,
                  double job_seconds = 0, int busy_jobs = 0) {
  WorkerLoad w;
  w.capacity = capacity;
  w.in_flight = in_flight;
  w.calls_in_flight = calls;
  w.job_seconds = job_seconds;
  w.busy_jobs = busy_jobs;
  return w;
}

GenerationLoad ByCount(int tickets, int spread) {
  GenerationLoad g;
  g.tickets = tickets;
  g.spread = spread;
  return g;
}

// Timed: every worker at `job_seconds`, `slots` of them in all, `held`
// genomes unfinished.
GenerationLoad Timed(int tickets, double slots, double held = 0,
                     double job_seconds = 1) {
  GenerationLoad g;
  g.tickets = tickets;
  g.spread = 1;
  g.mean_job_seconds = job_seconds;
  g.held = held;
  g.rate = slots / job_seconds;
  return g;
}

TEST(SizeCallTest, TwoCallsAtMost) {
  EXPECT_EQ(SizeCall(Worker(8, 2, 2), ByCount(100, 100), 64), 0);
  EXPECT_GT(SizeCall(Worker(8, 2, 1), ByCount(100, 100), 64), 0);
}

TEST(SizeCallTest, NeverMoreThanTheCapOrTheTickets) {
  EXPECT_EQ(SizeCall(Worker(64), ByCount(10000, 10000), 64), 64);
  EXPECT_EQ(SizeCall(Worker(64), ByCount(10000, 10000), 5), 5);
  EXPECT_EQ(SizeCall(Worker(64), ByCount(3, 1), 64), 1);  // its share
  EXPECT_EQ(SizeCall(Worker(64), ByCount(3, 3), 64), 3);
  EXPECT_EQ(SizeCall(Worker(64, 0, 0, 1), Timed(3, 64), 64), 3);
}

TEST(SizeCallTest, AShareThatFitsTwoRoundsGoesInOneCall) {
  // 10 genomes for an 8-slot worker: one call of 10, not 8 + 2.
  EXPECT_EQ(SizeCall(Worker(8), ByCount(10240, 10), 64), 10);
  // Timed: 1,024 such workers, one second a genome, nothing held: the work
  // takes 1.25 rounds, so two; both in one call.
  EXPECT_EQ(SizeCall(Worker(8, 0, 0, 1), Timed(10240, 1024 * 8), 64), 16);
  // Having been sent 12 of them, 4 more.
  EXPECT_EQ(SizeCall(Worker(8, 12, 1, 1, 12), Timed(10240, 1024 * 8), 64), 4);
}

TEST(SizeCallTest, AWorkerAlreadyFullWaitsButAnIdleOneNeverDoes) {
  // 10 genomes left, 100 held, 100 slots: the estimate ends in 1.1 s, two
  // rounds of one slot. A worker sent 5 since it became busy waits.
  const GenerationLoad g = Timed(10, 100, 100);
  EXPECT_EQ(SizeCall(Worker(1, 5, 1, 1, 5), g, 64), 0);
  // The same count with no call in flight (its answers came back) gets
  // work, whatever the estimate says.
  EXPECT_EQ(SizeCall(Worker(1, 0, 0, 1, 5), g, 64), 1);
}

TEST(SizeCallTest, WholeRoundsLeaningDown) {
  // 64 workers of 32 slots, 10,000 genomes of a second: 4.88 rounds, so 5
  // (160 genomes) for a worker sent 128.
  EXPECT_EQ(SizeCall(Worker(32, 32, 1, 1, 128), Timed(10000, 64 * 32), 64), 32);
  // Its time underestimated by 3% (5.03 rounds): still 5, not 6, so it
  // does not become the generation's last worker. Without the lean it
  // would get 64.
  EXPECT_EQ(SizeCall(Worker(32, 32, 1, 0.97, 128), Timed(10000, 64 * 32), 64),
            32);
  // 4.2 rounds: 4, and it has them.
  EXPECT_EQ(SizeCall(Worker(32, 32, 1, 1, 128), Timed(8602, 64 * 32), 64), 0);
}

TEST(SizeCallTest, ALargeTimedShareGoesInTwoCallsOfWholeRounds) {
  // 256 workers of 8 slots, 10,000 genomes of a second: 4.9 rounds, so 5
  // (40 genomes): a call of half of it in whole rounds (16), and while it
  // computes a second of half of what is left (8 of 24); by count it
  // would be calls of a quarter.
  const GenerationLoad g = Timed(10000, 256 * 8);
  EXPECT_EQ(SizeCall(Worker(8, 0, 0, 1), g, 64), 16);
  EXPECT_EQ(SizeCall(Worker(8, 16, 1, 1, 16), g, 64), 8);
  // Two calls out: nothing more until one comes back.
  EXPECT_EQ(SizeCall(Worker(8, 24, 2, 1, 24), g, 64), 0);
  // The first answered (8 in flight): the 16 left of its 40 in one call.
  EXPECT_EQ(SizeCall(Worker(8, 8, 1, 1, 24), g, 64), 16);
}

TEST(SizeCallTest, RoomIsTwoCallsWorth) {
  // By count: a quarter of the share (39); two such calls (78) less the 60
  // it holds leave room for 18.
  EXPECT_EQ(SizeCall(Worker(32, 60, 1), ByCount(10000, 156), 64), 18);
  // Two rounds of its slots where calls are smaller: 8 slots, a share of 6.
  EXPECT_EQ(SizeCall(Worker(8, 12, 1), ByCount(10000, 6), 64), 4);
}

TEST(SizeCallTest, AbsurdCapacitiesDoNotOverflow) {
  const int huge = std::numeric_limits<int>::max();
  EXPECT_EQ(SizeCall(Worker(huge), ByCount(100, 100), 64), 64);
  EXPECT_EQ(SizeCall(Worker(huge, 0, 0, 1), Timed(100, 1e9), 64), 64);
  GenerationLoad g = Timed(100, 8);
  CountWorker(Worker(huge, 0, 0, 1), &g);
  EXPECT_TRUE(std::isfinite(g.rate));
  double mine = 0, fleet = 0;
  RecordIdleCall(1.0, 64, huge, &mine, &fleet);
  EXPECT_DOUBLE_EQ(mine, 1.0);
}

TEST(CountWorkerTest, HeldIsQueueTimeOverGenomeTimeOrTheUntimedCalls) {
  GenerationLoad g;
  g.mean_job_seconds = 0.5;
  WorkerLoad w = Worker(8, 16, 1, 0.25);
  w.free_s = 0.5;  // two rounds of 0.25 s
  CountWorker(w, &g);
  EXPECT_DOUBLE_EQ(g.held, 16);
  EXPECT_DOUBLE_EQ(g.rate, 32);
  // Untimed calls moved no free_at: their genomes count.
  WorkerLoad late = Worker(8, 12, 2);
  late.untimed_in_flight = 12;
  CountWorker(late, &g);  // at the fleet's 0.5 s
  EXPECT_DOUBLE_EQ(g.held, 28);
  EXPECT_DOUBLE_EQ(g.rate, 48);
  EXPECT_EQ(g.untimed, 0);
  GenerationLoad none = ByCount(100, 8);
  CountWorker(Worker(8), &none);
  EXPECT_EQ(none.untimed, 1);
  EXPECT_EQ(SizeCall(Worker(8), none, 64), 8);  // by count (spread 0 -> 1)
}

TEST(RecordIdleCallTest, LatencyOverRoundsLeaningToTheFastest) {
  double mine = 0, fleet = 0;
  RecordIdleCall(3.0, 20, 8, &mine, &fleet);  // 3 rounds
  EXPECT_DOUBLE_EQ(mine, 1.0);
  EXPECT_DOUBLE_EQ(fleet, 1.0);
  RecordIdleCall(1.5, 8, 8, &mine, &fleet);  // slower: a tenth of it
  EXPECT_DOUBLE_EQ(mine, 0.9 + 0.1 * 1.5);
  EXPECT_DOUBLE_EQ(fleet, 0.9 + 0.1 * 1.5);
  double before = mine;
  RecordIdleCall(0.8, 8, 8, &mine, &fleet);  // faster: half of it
  EXPECT_DOUBLE_EQ(mine, 0.5 * before + 0.5 * 0.8);
  before = mine;
  RecordIdleCall(100.0, 8, 8, &mine, &fleet);  // counts as twice the figure
  EXPECT_DOUBLE_EQ(mine, 0.9 * before + 0.1 * 2 * before);
  const double kept = mine;
  RecordIdleCall(0.0, 8, 8, &mine, &fleet);  // ignored
  RecordIdleCall(std::numeric_limits<double>::infinity(), 8, 8, &mine, &fleet);
  EXPECT_DOUBLE_EQ(mine, kept);
}

// A simulated fleet driven by the dispatcher's own loop (DispatchPasses,
// which Scheduler::Dispatch runs too): each worker runs the genomes it is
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
    int untimed_in_flight = 0;
  };
  std::vector<SimWorker> workers;
  double latency = 0.01;
  double mean_job_seconds = 0;
  int64_t calls = 0;
  bool count_only = false;  // never timed: calls sized by count alone
  // Each genome takes its worker's time times 1 + jitter * u, u uniform in
  // [0, 1) from a fixed-seed generator, so runs are exact and repeatable.
  double jitter = 0;
  uint64_t state = 0x9e3779b97f4a7c15ull;
  double Uniform() {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(state >> 11) * 0x1.0p-53;
  }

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
      bool untimed;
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
        WorkerLoad wl;
        wl.capacity = w.capacity;
        wl.in_flight = w.in_flight;
        wl.untimed_in_flight = w.untimed_in_flight;
        wl.calls_in_flight = w.calls;
        wl.job_seconds = w.job_seconds;
        wl.free_s = std::max(0.0, w.free_at - now);
        wl.busy_s = busy ? now - w.busy_since : 0.0;
        wl.busy_jobs = busy ? w.busy_jobs : 0;
        return wl;
      };
      GenerationLoad load;
      load.mean_job_seconds = mean_job_seconds;
      for (const SimWorker& w : workers) CountWorker(load_of(w), &load);
      // The dispatcher's own loop; `send` does what StartCall does to the
      // worker's bookkeeping, and the slot model runs the genomes.
      calls += DispatchPasses(
          up, tickets, load, [&](int i) { return load_of(workers[i]); },
          [](int) { return 64; },
          [&](int i, int n) {
            EXPECT_LE(n, 64);
            SimWorker& w = workers[i];
            const double job_s =
                PlannedJobSeconds(w.job_seconds, mean_job_seconds);
            const double before = std::max(w.free_at, now);
            if (job_s > 0) w.free_at = before + job_s * n / w.capacity;
            const bool untimed = !(job_s > 0);
            if (untimed) w.untimed_in_flight += n;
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
              *slot = std::max(*slot, now + latency) +
                      w.seconds * (1 + jitter * Uniform());
              done = std::max(done, *slot);
            }
            events.push(Done{done + latency, seq++, i, n, now, idle, untimed});
            tickets -= n;
            w.in_flight += n;
            ++w.calls;
            return n;
          });
    };
    dispatch(start);
    double end = start;
    while (!events.empty()) {
      const Done d = events.top();
      events.pop();
      SimWorker& w = workers[d.worker];
      w.in_flight -= d.jobs;
      if (d.untimed) w.untimed_in_flight -= d.jobs;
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

// Genome times that vary by up to 5%: still the rounds it must (each at
// most 5% longer), where sizing by count loses one or two.
TEST(FleetTest, JitteredGenomesEndInTheRoundsTheyMust) {
  for (const Shape s :
       {Shape{64, 32, 10000}, Shape{256, 8, 10000}, Shape{32, 64, 10000}}) {
    Fleet fleet;
    fleet.Add(s.workers, s.capacity, 1.0);
    fleet.jitter = 0.05;
    const double rounds =
        std::ceil(static_cast<double>(s.population) / (s.workers * s.capacity));
    fleet.Generation(s.population, 0.0);
    for (int g = 1; g <= 3; ++g) {
      const double t = fleet.Generation(s.population, 1000.0 * g);
      EXPECT_LE(t, 1.05 * rounds + 0.1)
          << s.workers << " x " << s.capacity << ", generation " << g + 1;
    }
  }
}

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
