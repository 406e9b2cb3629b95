// One fleet, many runs: how a coordinator that hosts several runs
// (mlin_coordinator --serve) shares its workers' slots between them.
//
// Every run dispatches its own generations (RemoteEvaluator), over the same
// workers. Before each dispatch round a run tells the broker what it wants
// (its unsettled genomes) and which workers are up for it (their slots); the
// broker answers how many of each worker's slots are the run's now. The run's
// scheduler then sees a worker with that many slots, and one with none as
// not there.
//
// The share: runs are served by priority, highest first; within a priority,
// by weight, a run never given more than it wants (water-filling), so what
// one does not want goes to the others. Each worker's slots are then split
// in proportion to the shares (a run's slots spread over the fleet, so one
// coming back from breeding finds its part of every worker rather than
// workers the others filled); slots rounding or a run's missing workers
// leave go to the run furthest below its share that the worker is up for,
// then to any run that wants more than its share. So no slot idles while a
// run that may use it has work, and two runs that both want more than the
// fleet split it by their weights.
//
// A run's claim outlives a fall in its want by `hold_s` (its generation's
// last answers, its breeding and checkpoint): slots lent to others then
// would be held by their work when it comes back, since a worker's slot is
// not taken back mid-genome. A run that leaves releases its claim at once.
//
// A worker does not know the grants: it computes what it is sent, in
// order. So a run keeps at most its grant of genomes on a worker at once
// (Worker::grant): nothing queues there behind another run's work, and the
// slots it computes for each run are the grants. The price is one round
// trip between a worker's rounds of a run, where a run alone keeps a second
// call queued.
//
// A worker quarantined by one run (it lied) is quarantined for every run:
// the broker keeps the list, by address and process, and each run applies
// it before its next dispatch.
//
// Results never depend on the grants: a run places every answer by its slot
// in the generation, so who computed it and when changes no bit.
//
// Thread-safe.
#ifndef MLIN_COORDINATOR_DISPATCH_SLOT_BROKER_H_
#define MLIN_COORDINATOR_DISPATCH_SLOT_BROKER_H_

#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"

namespace mlin::dispatch {

class SlotBroker {
 public:
  struct Share {
    double weight = 1;  // > 0
    int priority = 0;   // higher first
  };
  // One worker as a run sees it: up for the run, with its slots.
  struct WorkerView {
    std::string address;
    int slots = 0;
  };

  using Clock = std::chrono::steady_clock;
  static constexpr double kDefaultHoldSeconds = 1.0;
  explicit SlotBroker(double hold_s = kDefaultHoldSeconds) : hold_s_(hold_s) {}

  // A run joins (its id is returned) or leaves the fleet's share.
  int Register(const std::string& name, Share share);
  void Unregister(int id);

  // A run's report before a dispatch round: `demand` genomes it wants slots
  // for (0 between generations), the workers up for it. `grants` gets, per
  // entry of `up`, the slots that are the run's now.
  void Update(int id, int demand, const std::vector<WorkerView>& up,
              std::vector<int>* grants, Clock::time_point now = Clock::now())
      ABSL_LOCKS_EXCLUDED(mu_);

  // A run's want alone, its workers as last reported (between generations).
  void SetDemand(int id, int demand, Clock::time_point now = Clock::now())
      ABSL_LOCKS_EXCLUDED(mu_);

  // Fleet-wide quarantine (by address, and by worker process when
  // `instance` is not 0).
  void Quarantine(const std::string& address, uint64_t instance,
                  const std::string& why) ABSL_LOCKS_EXCLUDED(mu_);
  // Whether the worker is quarantined; `why` gets the reason.
  bool Quarantined(const std::string& address, uint64_t instance,
                   std::string* why) const ABSL_LOCKS_EXCLUDED(mu_);

  // Each registered run's current slots (over the whole fleet), by name.
  std::map<std::string, int> SlotsByRun() const ABSL_LOCKS_EXCLUDED(mu_);

  // The share targets (slots, fractional) of runs with `demand`, `share`,
  // over `total` slots: priorities first, then weights with water-filling.
  // Exposed for tests.
  static std::vector<double> Targets(const std::vector<int>& demand,
                                     const std::vector<Share>& share,
                                     double total);

 private:
  struct Run {
    std::string name;
    Share share;
    int demand = 0;  // its claim: its want, held for hold_s after a fall
    int held = 0;    // the want held since it was last that high
    Clock::time_point held_until{};
    std::vector<WorkerView> up;
    int slots = 0;  // its grants at the last allocation
  };
  // Deals every worker's slots (the union of the runs' views) to the runs.
  void Allocate() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The run's claim from its want now.
  void Claim(Run* r, int demand, Clock::time_point now) const;

  const double hold_s_;
  mutable absl::Mutex mu_;
  int next_id_ ABSL_GUARDED_BY(mu_) = 1;
  std::map<int, Run> runs_ ABSL_GUARDED_BY(mu_);
  // (address, run id) -> slots granted, from the last allocation.
  std::map<std::pair<std::string, int>, int> grants_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, std::string> quarantined_addresses_
      ABSL_GUARDED_BY(mu_);
  std::map<uint64_t, std::string> quarantined_instances_ ABSL_GUARDED_BY(mu_);
};

}  // namespace mlin::dispatch

#endif  // MLIN_COORDINATOR_DISPATCH_SLOT_BROKER_H_
