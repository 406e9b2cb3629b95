#include "coordinator/dispatch/slot_broker.h"

#include <algorithm>
#include <numeric>
#include <utility>

#include "glog/logging.h"

namespace mlin::dispatch {

int SlotBroker::Register(const std::string& name, Share share) {
  CHECK_GT(share.weight, 0) << "a run's weight is validated before it joins";
  absl::MutexLock lock(&mu_);
  const int id = next_id_++;
  Run& r = runs_[id];
  r.name = name;
  r.share = share;
  return id;
}

void SlotBroker::Unregister(int id) {
  absl::MutexLock lock(&mu_);
  runs_.erase(id);
  Allocate();
}

std::vector<double> SlotBroker::Targets(const std::vector<int>& demand,
                                        const std::vector<Share>& share,
                                        double total) {
  const size_t n = demand.size();
  std::vector<double> target(n, 0.0);
  std::vector<int> tiers;
  for (const Share& s : share) tiers.push_back(s.priority);
  std::sort(tiers.begin(), tiers.end(), std::greater<int>());
  tiers.erase(std::unique(tiers.begin(), tiers.end()), tiers.end());
  double left = total;
  for (int tier : tiers) {
    // Water-filling within the tier: a run that wants less than its weight's
    // part gets what it wants, and the rest is shared again.
    std::vector<size_t> open;
    for (size_t i = 0; i < n; ++i) {
      if (share[i].priority == tier && demand[i] > 0) open.push_back(i);
    }
    while (!open.empty() && left > 0) {
      double weights = 0;
      for (size_t i : open) weights += share[i].weight;
      std::vector<size_t> still;
      bool capped = false;
      for (size_t i : open) {
        const double part = left * share[i].weight / weights;
        if (demand[i] - target[i] <= part) capped = true;
      }
      if (!capped) {
        for (size_t i : open) target[i] += left * share[i].weight / weights;
        left = 0;
        break;
      }
      // Cap every run whose want fits its part; share the rest again.
      double given = 0;
      for (size_t i : open) {
        const double part = left * share[i].weight / weights;
        if (demand[i] - target[i] <= part) {
          given += demand[i] - target[i];
          target[i] = demand[i];
        } else {
          still.push_back(i);
        }
      }
      left -= given;
      open = std::move(still);
    }
  }
  return target;
}

void SlotBroker::Allocate() {
  grants_.clear();
  std::vector<int> ids;
  std::vector<int> demand;
  std::vector<Share> share;
  // The fleet: every worker some run sees up, with the runs it is up for.
  std::map<std::string, std::pair<int, std::vector<size_t>>> fleet;
  for (auto& [id, r] : runs_) {
    const size_t k = ids.size();
    ids.push_back(id);
    demand.push_back(r.demand);
    share.push_back(r.share);
    r.slots = 0;
    for (const WorkerView& v : r.up) {
      auto& f = fleet[v.address];
      f.first = std::max(f.first, v.slots);
      f.second.push_back(k);
    }
  }
  double total = 0;
  for (const auto& [address, f] : fleet) total += f.first;
  const std::vector<double> target = Targets(demand, share, total);
  std::vector<int> given(ids.size(), 0);
  // First, each worker's slots in proportion to the shares (the run's
  // target over the fleet's slots), so a run's slots are spread over the
  // fleet rather than packed on its first workers: a run that comes back
  // from breeding then finds its part of every worker free, not workers
  // filled by the others. Each run carries its rounding from worker to
  // worker, so its total comes out at its target.
  std::vector<double> carry(ids.size(), 0.0);
  std::map<std::string, int> left;
  for (const auto& [address, f] : fleet) {
    int free = f.first;
    for (size_t k : f.second) {
      if (target[k] <= 0 || free == 0) continue;
      const double want = f.first * target[k] / total + carry[k];
      const int g = std::min(free, std::max(0, static_cast<int>(want)));
      carry[k] = want - g;
      free -= g;
      given[k] += g;
      if (g > 0) grants_[{address, ids[k]}] += g;
    }
    left[address] = free;
  }
  // Then the slots rounding or a run's missing workers left: to the run
  // furthest below its share among those the worker is up for, then to the
  // run furthest below what it wants (no slot idles while one does).
  for (const auto& [address, f] : fleet) {
    for (int& free = left[address]; free > 0; --free) {
      size_t best = ids.size();
      double best_gap = 0.5;  // a rounding's remainder is not a want
      for (size_t k : f.second) {
        const double gap = target[k] - given[k];
        if (gap > best_gap) {
          best = k;
          best_gap = gap;
        }
      }
      if (best == ids.size()) {
        best_gap = 0;
        for (size_t k : f.second) {
          const double gap = static_cast<double>(demand[k] - given[k]);
          if (gap > best_gap && demand[k] > target[k]) {
            best = k;
            best_gap = gap;
          }
        }
      }
      if (best == ids.size()) break;  // no run here wants another slot
      ++given[best];
      ++grants_[{address, ids[best]}];
    }
  }
  for (size_t k = 0; k < ids.size(); ++k) runs_[ids[k]].slots = given[k];
}

void SlotBroker::Claim(Run* r, int demand, Clock::time_point now) const {
  demand = std::max(0, demand);
  if (demand >= r->held || now >= r->held_until) {
    r->held = demand;
    r->held_until = now + std::chrono::duration_cast<Clock::duration>(
                              std::chrono::duration<double>(hold_s_));
  }
  r->demand = std::max(demand, r->held);
}

void SlotBroker::SetDemand(int id, int demand, Clock::time_point now) {
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(id);
  CHECK(it != runs_.end()) << "SetDemand of a run not registered";
  Claim(&it->second, demand, now);
  Allocate();
}

void SlotBroker::Update(int id, int demand, const std::vector<WorkerView>& up,
                        std::vector<int>* grants, Clock::time_point now) {
  absl::MutexLock lock(&mu_);
  auto it = runs_.find(id);
  CHECK(it != runs_.end()) << "Update of a run not registered";
  Claim(&it->second, demand, now);
  it->second.up = up;
  Allocate();
  grants->assign(up.size(), 0);
  for (size_t i = 0; i < up.size(); ++i) {
    auto g = grants_.find({up[i].address, id});
    if (g != grants_.end()) (*grants)[i] = g->second;
  }
}

void SlotBroker::Quarantine(const std::string& address, uint64_t instance,
                            const std::string& why) {
  absl::MutexLock lock(&mu_);
  quarantined_addresses_.emplace(address, why);
  if (instance != 0) quarantined_instances_.emplace(instance, why);
}

bool SlotBroker::Quarantined(const std::string& address, uint64_t instance,
                             std::string* why) const {
  absl::MutexLock lock(&mu_);
  auto a = quarantined_addresses_.find(address);
  if (a != quarantined_addresses_.end()) {
    *why = a->second;
    return true;
  }
  if (instance == 0) return false;
  auto i = quarantined_instances_.find(instance);
  if (i == quarantined_instances_.end()) return false;
  *why = i->second;
  return true;
}

std::map<std::string, int> SlotBroker::SlotsByRun() const {
  absl::MutexLock lock(&mu_);
  std::map<std::string, int> out;
  for (const auto& [id, r] : runs_) out[r.name] = r.slots;
  return out;
}

}  // namespace mlin::dispatch
