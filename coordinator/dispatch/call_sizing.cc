#include "coordinator/dispatch/call_sizing.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace mlin {

int SizeCall(const WorkerLoad& w, const GenerationLoad& g, int max_per_call) {
  if (g.tickets <= 0 || w.calls_in_flight >= 2 || w.capacity < 1 ||
      max_per_call < 1) {
    return 0;
  }
  const double job_s = PlannedJobSeconds(w.job_seconds, g.mean_job_seconds);
  const bool timed = job_s > 0 && g.rate > 0 && g.untimed == 0;
  int share = g.spread;
  if (timed) {
    const double end_s = (g.held + g.tickets) / g.rate;
    // Its rounds since it became busy, up to the estimated end, whole.
    const double busy_s = std::max(0.0, w.busy_s);
    const double whole = (busy_s + end_s) / job_s;
    const double rounds = std::ceil(whole - std::min(0.25, 0.06 * whole));
    const double fill = w.capacity * rounds - w.busy_jobs;
    // A worker whose queue already runs past the estimate waits for its
    // answers; an idle one always gets work.
    if (!(fill >= 1) && w.calls_in_flight > 0) return 0;
    share =
        static_cast<int>(std::clamp(std::isnan(fill) ? 1.0 : fill, 1.0, 1e6));
  }
  share = std::max(share, 1);
  int per_call;
  if (share <= 2 * static_cast<int64_t>(w.capacity)) {
    per_call = std::min(max_per_call, share);
  } else {
    // Timed: half of it in whole rounds (two calls carry it); by count,
    // while the fleet's speed is unknown, a quarter.
    const int part = timed ? share / 2 / w.capacity * w.capacity : share / 4;
    per_call = std::min(max_per_call, std::max(w.capacity, part));
  }
  // By count, two calls' worth at most; timed, `fill` already bounds what
  // it holds to the estimated end, and its second call may go while the
  // first (however large) computes.
  const int64_t room =
      timed ? per_call
            : 2 * static_cast<int64_t>(std::max(per_call, w.capacity)) -
                  w.in_flight;
  return static_cast<int>(
      std::max<int64_t>(0, std::min<int64_t>({room, per_call, g.tickets})));
}

void CountWorker(const WorkerLoad& w, GenerationLoad* g) {
  const double job_s = PlannedJobSeconds(w.job_seconds, g->mean_job_seconds);
  if (!(job_s > 0) || w.capacity < 1) {
    ++g->untimed;
    return;
  }
  // Calls sent before the timing moved no free_at: their genomes count
  // whole.
  g->held += std::max(w.capacity * std::max(0.0, w.free_s) / job_s,
                      static_cast<double>(w.untimed_in_flight));
  g->rate += w.capacity / job_s;
}

void RecordIdleCall(double latency_s, int jobs, int capacity,
                    double* job_seconds, double* mean_job_seconds) {
  if (jobs < 1 || capacity < 1 || !(latency_s > 0) || !std::isfinite(latency_s))
    return;
  double sample = latency_s / ((jobs - 1) / capacity + 1);
  // One odd call (a warm-up, work left from a failed call) moves an
  // established figure by at most a factor of two.
  if (*job_seconds > 0)
    sample = std::clamp(sample, 0.5 * *job_seconds, 2.0 * *job_seconds);
  // A latency is the genomes' time plus delays (the coordinator's own
  // sending, the network, a warm-up), never less: the figures follow a
  // faster sample quickly and a slower one slowly, tracking the floor.
  auto fold = [sample](double* figure) {
    if (!(*figure > 0)) {
      *figure = sample;
    } else {
      const double weight = sample < *figure ? 0.5 : 0.1;
      *figure = (1 - weight) * *figure + weight * sample;
    }
  };
  fold(job_seconds);
  fold(mean_job_seconds);
}

}  // namespace mlin
