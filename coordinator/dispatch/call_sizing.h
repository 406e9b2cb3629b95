// How many genomes the dispatcher puts in the next call to a worker
// (Scheduler::Dispatch, scheduler.h): the sizing policy, apart from gRPC so it
// can be tested against a simulated fleet.
#ifndef MLIN_COORDINATOR_DISPATCH_CALL_SIZING_H_
#define MLIN_COORDINATOR_DISPATCH_CALL_SIZING_H_

#include <cstdint>

namespace mlin {

// What the dispatcher knows of one worker that is up.
struct WorkerLoad {
  int capacity = 1;           // slots: genomes it computes at once
  int in_flight = 0;          // genomes in its unanswered calls
  int untimed_in_flight = 0;  // of them, sent before any timing
  int calls_in_flight = 0;    // those calls
  double job_seconds = 0;     // its measured seconds per genome (0: none yet)
  double free_s = 0;          // seconds until its queue should drain (>= 0)
  double busy_s = 0;          // seconds since it last went from no call to one
  int busy_jobs = 0;          // genomes sent to it since then
};

// What it knows of the generation, over the workers that are up.
struct GenerationLoad {
  int tickets = 0;  // genomes not yet sent
  int spread = 0;   // ceil(tickets / workers up), fixed for one pass
  double mean_job_seconds = 0;  // over every measurement (0: none yet)
  // Over the workers up (CountWorker): the genomes they hold, unfinished
  // (each worker's queue time over its time per genome, times its slots),
  // the genomes per second they compute together, and how many of them
  // have no time yet (none of the fleet's either): while any, calls are
  // sized by count.
  double held = 0;
  double rate = 0;
  int untimed = 0;
};

// Adds a worker that is up to `g`'s held and rate, at its own time per
// genome or else the fleet's; with neither, the rate stays 0 (untimed).
void CountWorker(const WorkerLoad& w, GenerationLoad* g);

// The genomes the next call to `w` carries, at most `max_per_call`; 0: none
// now (it holds two calls, or enough work). A worker with no call always
// gets at least one while tickets are left (capacity and max_per_call >= 1),
// so dispatch stalls only where no worker may take the genomes left, which
// is FindStranded's to resolve.
//
// A worker holds at most two calls: by count, two rounds of its slots (or
// two calls' worth where calls carry more); once timed, what `fill` allows
// up to the estimated end of the generation. Once genomes have been timed, a
// worker gets what fills it up to when the generation would end were the
// work left spread evenly over every slot ((held + tickets) / rate),
// rounded to a whole number of its rounds
// (its slots start together, so a part-filled last round costs a whole
// one; the rounding leans a quarter round down, so a few percent of error
// in the timing does not cost a round): workers of any size and speed then
// end together. Before that, its share of the tickets by count. A share that
// fits the two-call window goes in one call; a larger one, once timed, in
// calls of half of it in whole rounds of the worker's slots (two calls
// carry it; a call costs the coordinator far more than a genome does), and
// by count, while the fleet's speed is unknown, in calls of a quarter.
int SizeCall(const WorkerLoad& w, const GenerationLoad& g, int max_per_call);

// Folds in an answered call that was sent while its worker held no other:
// it took ceil(jobs / capacity) rounds, so latency / rounds is a sample of
// the worker's seconds per genome. Updates the worker's own figure and the
// fleet's (`mean_job_seconds`, the time of a genome on a worker not yet
// timed): moving averages that take half of a faster sample and a tenth of
// a slower one (delays only ever add to a latency), a sample clamped to
// within a factor of two of the worker's figure.
void RecordIdleCall(double latency_s, int jobs, int capacity,
                    double* job_seconds, double* mean_job_seconds);

// The time per genome a call to a worker is planned with: its own
// measured one, else the fleet's (0: untimed).
inline double PlannedJobSeconds(double own, double fleet) {
  return own > 0 ? own : fleet;
}

// One dispatch: passes round-robin over the `up` workers that are up while
// any call goes out. `load` holds the CountWorker sums over them. For
// worker i, load_of(i) is its WorkerLoad now, max_per_call(i) its cap, and
// send(i, max) sends it a call of at most `max` genomes and returns how
// many it carried (0: none fit it). A worker's share by count (`spread`) is
// fixed for a pass: recomputed per worker it would shrink along the pass
// and give the last workers crumbs. Returns the calls sent.
// Scheduler::Dispatch and the simulated fleet of call_sizing_test
// both run this loop.
template <typename LoadOf, typename MaxPerCall, typename Send>
int64_t DispatchPasses(int up, int tickets, GenerationLoad load,
                       LoadOf&& load_of, MaxPerCall&& max_per_call,
                       Send&& send) {
  int64_t calls = 0;
  if (up <= 0) return 0;
  bool progressed = true;
  while (tickets > 0 && progressed) {
    progressed = false;
    load.spread = (tickets + up - 1) / up;
    for (int i = 0; i < up && tickets > 0; ++i) {
      load.tickets = tickets;
      const int max = SizeCall(load_of(i), load, max_per_call(i));
      if (max <= 0) continue;
      const int sent = send(i, max);
      if (sent <= 0) continue;
      tickets -= sent;
      load.held += sent;
      ++calls;
      progressed = true;
    }
  }
  return calls;
}

}  // namespace mlin

#endif  // MLIN_COORDINATOR_DISPATCH_CALL_SIZING_H_
