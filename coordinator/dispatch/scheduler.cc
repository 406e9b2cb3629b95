#include "coordinator/dispatch/scheduler.h"

#include <algorithm>
#include <chrono>
#include <numeric>

#include "absl/strings/str_format.h"
#include "coordinator/dispatch/call_sizing.h"
#include "glog/logging.h"
#include "wire/codec.h"

namespace mlin::dispatch {

void Generation::Refill(int j) {
  Job& s = jobs[j];
  if (s.settled) return;
  int computing = 0;
  for (const Worker* w : s.busy_on)
    computing += w->state != WorkerState::kQuarantined;
  const int want =
      s.need - static_cast<int>(s.answers.size()) - computing - s.queued;
  for (int k = 0; k < want; ++k) pending.push_front(j);
  if (want > 0) s.queued += want;
}

double CallDeadlineSeconds(int in_flight, int jobs, int capacity, int64_t tasks,
                           double min_deadline_s,
                           double expected_seconds_per_task) {
  const int64_t rounds =
      (in_flight + static_cast<int64_t>(jobs) + capacity - 1) / capacity;
  const double tasks_per_job =
      static_cast<double>(tasks) / static_cast<double>(jobs);
  return min_deadline_s + 50.0 * expected_seconds_per_task * tasks_per_job *
                              static_cast<double>(rounds);
}

Worker* Scheduler::FindHolder(const EvalJob& spec, Generation::Job* s) const {
  // A child goes first to the worker that built its parent last time (it
  // holds it in its cache); an elite to the one that built it.
  if (!spec.lineage || spec.verify) return nullptr;
  const LineageNode* n = spec.lineage;
  for (const LineageNode* k : {n, n->parent.get()}) {
    if (!k) continue;
    auto it = holders_.find(k->key);
    if (it != holders_.end() && it->second.worker->state == WorkerState::kUp) {
      Worker* holder = it->second.worker;
      s->base = k;
      s->base_on = holder;
      s->base_instance = holder->instance;
      s->base_at = it->second.evaluations;
      return holder;
    }
  }
  return nullptr;
}

void Scheduler::StartGeneration(WorkerPool& pool, Generation* gen) {
  const std::vector<EvalJob>& jobs = *gen->specs;
  gen->jobs.resize(jobs.size());
  bool audit_chosen = false;
  // Siblings next to each other, so a call's jobs share most of their
  // history on the wire (the order changes no result).
  std::vector<int> order(jobs.size());
  std::iota(order.begin(), order.end(), 0);
  auto parent_key = [&](int i) -> LineageKey {
    const LineageNode* n = jobs[i].lineage;
    return n ? (n->parent ? n->parent->key : n->key) : LineageKey{};
  };
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return parent_key(a) < parent_key(b); });
  for (size_t i = 0; i < jobs.size(); ++i) {
    Generation::Job& s = gen->jobs[i];
    if (jobs[i].verify && !audit_chosen) {
      s.audit = true;  // the first replicated job: deterministic
      audit_chosen = true;
    }
    s.need = jobs[i].verify ? 2 : 1;
    s.queued = s.need;
    s.depth = jobs[i].lineage ? jobs[i].lineage->depth : 0;
  }
  for (int i : order) {
    Generation::Job& s = gen->jobs[i];
    if (Worker* holder = FindHolder(jobs[i], &s)) {
      s.preferred_ticket = true;
      gen->preferred[holder].push_back(i);
      continue;
    }
    for (int k = 0; k < s.need; ++k) gen->pending.push_back(i);
  }
  for (auto& w : pool.workers()) {
    if (gen->preferred.count(w.get())) gen->owners.push_back(w.get());
  }
  holders_.clear();  // rebuilt from this generation's answers
  holders_.reserve(jobs.size());
  pool.StartGeneration();
}

bool Scheduler::SendsBased(const Generation& gen, int j, const Worker& w) {
  const Generation::Job& s = gen.jobs[j];
  // Only while the worker is likely to hold it still: it has answered (or
  // holds) fewer genomes since than half its cache (each rebuild caches a
  // genome and often its parent).
  return w.cache_genomes > 1 && s.base && !s.whole && s.base_on == &w &&
         s.base_instance == w.instance &&
         w.evaluations + w.in_flight - s.base_at < w.cache_genomes / 2;
}

std::vector<const LineageNode*> Scheduler::BasesFor(
    const std::vector<int>& batch, const Generation& gen, const Worker& w,
    int64_t* based) {
  std::vector<const LineageNode*> bases;
  for (size_t k = 0; k < batch.size(); ++k) {
    if (!SendsBased(gen, batch[k], w)) continue;
    if (bases.empty()) bases.resize(batch.size(), nullptr);
    bases[k] = gen.jobs[batch[k]].base;
    ++*based;
  }
  return bases;
}

std::vector<int> Scheduler::TakeBatch(Worker* w, int max,
                                      Generation* gen) const {
  std::vector<int> batch;
  // The call's replay work as the worker counts it (kMaxReplayWorkPerRequest:
  // a based job's steps after its base, any other its whole depth): a call
  // stops short of the bound; a job fits alone only if what it sends is
  // deeper than the bound (the worker's refusal then ends the run).
  const GenomeLayout layout = gen->run->lifetime.genome_layout();
  int64_t replay = 0;
  auto steps = [&](int j) {
    const Generation::Job& s = gen->jobs[j];
    return SendsBased(*gen, j, *w) ? s.depth - s.base->depth : s.depth;
  };
  auto room = [&](int j) {
    return batch.empty() ||
           ReplayWork(replay + steps(j), layout) <= kMaxReplayWorkPerRequest;
  };
  auto add = [&](int j) {
    replay += steps(j);
    batch.push_back(j);
  };
  auto fits = [&](int j) {
    return std::find(batch.begin(), batch.end(), j) == batch.end() &&
           !gen->Knows(gen->jobs[j], w) && room(j);
  };
  auto take_preferred = [&](std::deque<int>* list, bool from_back) {
    while (static_cast<int>(batch.size()) < max && !list->empty()) {
      const int j = from_back ? list->back() : list->front();
      if (gen->jobs[j].preferred_ticket && !room(j)) return;
      if (from_back) {
        list->pop_back();
      } else {
        list->pop_front();
      }
      Generation::Job& s = gen->jobs[j];
      if (!s.preferred_ticket) continue;  // settled or taken meanwhile
      s.preferred_ticket = false;
      --s.queued;
      add(j);
    }
  };
  auto mine = gen->preferred.find(w);
  if (mine != gen->preferred.end()) take_preferred(&mine->second, false);
  for (auto it = gen->pending.begin();
       it != gen->pending.end() && static_cast<int>(batch.size()) < max;) {
    if (!fits(*it)) {
      ++it;
      continue;
    }
    --gen->jobs[*it].queued;
    add(*it);
    it = gen->pending.erase(it);
  }
  // Then steal from the other workers' preferred lists, from their backs
  // (the jobs their owners would reach last), list after list until the
  // batch is full; a list found empty is dropped, so the scan stays short.
  for (auto it = gen->preferred.begin();
       static_cast<int>(batch.size()) < max && it != gen->preferred.end();) {
    if (it->first != w) take_preferred(&it->second, true);
    it = it->second.empty() ? gen->preferred.erase(it) : std::next(it);
  }
  return batch;
}

std::vector<Worker*> Scheduler::DispatchOrder(WorkerPool& pool,
                                              Generation* gen) {
  std::vector<Worker*> up;
  // Workers holding parents of jobs not yet sent first (Generation::owners;
  // one whose list is drained leaves it), then the rest in the fleet's
  // order.
  ++dispatch_serial_;
  auto owner = gen->owners.begin();
  for (auto it = gen->owners.begin(); it != gen->owners.end(); ++it) {
    Worker* w = *it;
    auto list = gen->preferred.find(w);
    if (list == gen->preferred.end() || list->second.empty()) continue;
    *owner++ = w;
    if (w->state != WorkerState::kUp || w->excluded) continue;
    w->dispatch_serial = dispatch_serial_;
    up.push_back(w);
  }
  gen->owners.erase(owner, gen->owners.end());
  for (auto& w : pool.workers()) {
    if (w->state != WorkerState::kUp || w->excluded) continue;
    if (w->dispatch_serial != dispatch_serial_) up.push_back(w.get());
  }
  return up;
}

void Scheduler::Dispatch(WorkerPool& pool, int max_jobs_per_call,
                         Generation* gen, StartCall start_call) {
  const Clock::time_point now = Clock::now();
  auto seconds = [](Clock::duration d) {
    return std::chrono::duration<double>(d).count();
  };
  // Each worker that is up as call sizing sees it (call_sizing.h).
  auto load_of = [&](const Worker& w) {
    WorkerLoad wl;
    wl.capacity = w.capacity;
    wl.in_flight = w.in_flight;
    wl.untimed_in_flight = w.untimed_in_flight;
    wl.calls_in_flight = w.calls_in_flight;
    wl.job_seconds = w.job_seconds;
    wl.free_s = std::max(0.0, seconds(w.free_at - now));
    const bool busy = w.calls_in_flight > 0;
    wl.busy_s = busy ? std::max(0.0, seconds(now - w.busy_since)) : 0.0;
    wl.busy_jobs = busy ? w.busy_jobs : 0;
    return wl;
  };
  const std::vector<Worker*> up = DispatchOrder(pool, gen);
  GenerationLoad load;
  load.mean_job_seconds = mean_job_seconds_;
  // In the fleet's order, not dispatch order: the load's sums are floating
  // point, and call sizing reads them.
  for (auto& w : pool.workers()) {
    if (w->state == WorkerState::kUp) CountWorker(load_of(*w), &load);
  }
  int tickets = static_cast<int>(gen->pending.size());
  for (const auto& [owner, list] : gen->preferred)
    tickets += static_cast<int>(list.size());
  // Round-robin one call at a time so load spreads over workers; SizeCall
  // (call_sizing.h) says how many genomes each call carries.
  bool failed = false;
  DispatchPasses(
      static_cast<int>(up.size()), tickets, load,
      [&](int i) { return load_of(*up[i]); },
      [&](int i) {
        const int cap =
            max_jobs_per_call == 0
                ? std::min(kMaxJobsPerRequest, up[i]->capacity)
                : std::min(kMaxJobsPerRequest, std::max(1, max_jobs_per_call));
        const Worker& w = *up[i];
        return w.grant > 0 ? std::min(cap, std::max(1, w.grant - w.in_flight))
                           : cap;
      },
      [&](int i, int max) {
        if (failed) return 0;  // the run stops: send nothing more
        // A run sharing the fleet keeps at most its grant on a worker.
        if (up[i]->grant > 0) {
          max = std::min(max, up[i]->grant - up[i]->in_flight);
          if (max <= 0) return 0;
        }
        std::vector<int> batch = TakeBatch(up[i], max, gen);
        const int sent = static_cast<int>(batch.size());
        if (sent == 0) return 0;
        failed = !start_call(up[i], std::move(batch));
        return failed ? 0 : sent;
      });
}

void Scheduler::FindStranded(const WorkerPool& pool, Generation* gen,
                             std::vector<int>* here) const {
  // Workers that are up or about to be; a job none of them may take (it
  // wants a second answer, and they gave or compute the first) is computed
  // here.
  std::vector<Worker*> eligible;
  for (auto& w : pool.workers()) {
    // One entry per worker process (two addresses of one process are one
    // source), so the size test below counts sources; past four sources
    // the test is false, so the list stops growing (a thousand workers
    // would make this quadratic).
    if (eligible.size() <= 3 &&
        ((w->state == WorkerState::kUp && !w->excluded) ||
         w->state == WorkerState::kNew || w->state == WorkerState::kProbing) &&
        std::none_of(eligible.begin(), eligible.end(),
                     [&](Worker* e) { return SameProcess(e, w.get()); })) {
      eligible.push_back(w.get());
    }
  }
  if (eligible.size() > 3) return;
  for (auto it = gen->pending.begin(); it != gen->pending.end();) {
    const Generation::Job& s = gen->jobs[*it];
    const bool blocked =
        !s.answers.empty() &&
        std::all_of(eligible.begin(), eligible.end(),
                    [&](Worker* w) { return gen->Knows(s, w); }) &&
        std::none_of(s.answers.begin(), s.answers.end(),
                     [](const auto& a) { return a.first == nullptr; });
    if (blocked) {
      here->push_back(*it);
      --gen->jobs[*it].queued;
      it = gen->pending.erase(it);
    } else {
      ++it;
    }
  }
}

SentCall Scheduler::NoteSent(Worker* w, int jobs, Clock::time_point started) {
  SentCall sent;
  sent.idle = w->calls_in_flight == 0;
  sent.capacity = w->capacity;
  VLOG(2) << w->address << ": a call of " << jobs << " genomes ("
          << w->in_flight << " in flight on " << w->calls_in_flight
          << " calls)";
  if (sent.idle) {
    w->busy_since = started;
    w->busy_jobs = 0;
  }
  w->busy_jobs += jobs;
  const double job_s = PlannedJobSeconds(w->job_seconds, mean_job_seconds_);
  sent.untimed = !(job_s > 0);
  if (sent.untimed) w->untimed_in_flight += jobs;
  if (job_s > 0) {
    w->free_at = std::max(w->free_at, started) +
                 std::chrono::duration_cast<Clock::duration>(
                     std::chrono::duration<double>(
                         job_s * static_cast<double>(jobs) / w->capacity));
  }
  w->in_flight += jobs;
  ++w->calls_in_flight;
  return sent;
}

void Scheduler::NoteAnswered(Worker* w, const SentCall& sent, int jobs,
                             double latency_s) {
  if (!sent.idle) return;
  RecordIdleCall(latency_s, jobs, sent.capacity, &w->job_seconds,
                 &mean_job_seconds_);
}

void Scheduler::ForgetWorker(const Worker* w) {
  absl::erase_if(holders_,
                 [w](const auto& kv) { return kv.second.worker == w; });
}

void Scheduler::LogTimings(const WorkerPool& pool) const {
  // What call sizing works from (call_sizing.h).
  double lo = 0, hi = 0;
  int timed = 0;
  for (const auto& w : pool.workers()) {
    if (w->job_seconds <= 0) continue;
    lo = timed ? std::min(lo, w->job_seconds) : w->job_seconds;
    hi = timed ? std::max(hi, w->job_seconds) : w->job_seconds;
    ++timed;
  }
  if (timed > 0) {
    VLOG(0) << absl::StrFormat(
        "seconds per genome: %.4f on average, %.4f-%.4f over %d timed "
        "workers",
        mean_job_seconds_, lo, hi, timed);
  }
}

}  // namespace mlin::dispatch
