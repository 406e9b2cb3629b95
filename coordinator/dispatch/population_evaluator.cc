#include "coordinator/dispatch/population_evaluator.h"

#include <chrono>
#include <mutex>
#include <thread>

namespace mlin {

void LatencyHistogram::Add(double seconds) {
  int b = 0;
  while (b < kLatencyBuckets - 1 && seconds > kLatencyBoundsSeconds[b]) ++b;
  ++counts[b];
  sum_seconds += seconds;
}

LocalEvaluator::LocalEvaluator(const LifetimeConfig& lifetime, int threads,
                               int max_tasks) {
  for (int i = 0; i < threads; ++i) {
    evaluators_.push_back(
        std::make_unique<GenomeEvaluator>(lifetime, max_tasks));
  }
}

LocalEvaluator::~LocalEvaluator() = default;

absl::Status LocalEvaluator::EvaluateAll(
    const std::vector<EvalJob>& jobs, std::vector<GenomeResult>* results,
    const std::function<void(int)>& progress) {
  results->assign(jobs.size(), GenomeResult{});
  std::atomic<size_t> next{0};
  std::mutex progress_mu;
  int done = 0;
  auto work = [&](GenomeEvaluator* ev) {
    for (;;) {
      const size_t i = next.fetch_add(1);
      if (i >= jobs.size()) return;
      const auto t0 = std::chrono::steady_clock::now();
      (*results)[i] = ev->Evaluate(*jobs[i].genome, jobs[i].tasks);
      const double s =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
              .count();
      ++evaluations_;
      {
        absl::MutexLock lock(&latency_mu_);
        latency_.Add(s);
      }
      std::lock_guard<std::mutex> lock(progress_mu);
      if (progress) progress(++done);
    }
  };
  std::vector<std::thread> threads;
  for (size_t t = 1; t < evaluators_.size(); ++t) {
    threads.emplace_back(work, evaluators_[t].get());
  }
  work(evaluators_[0].get());
  for (std::thread& t : threads) t.join();
  return absl::OkStatus();
}

void LocalEvaluator::Counters(EvaluatorCounters* out) const {
  *out = {};
  absl::MutexLock lock(&latency_mu_);
  out->latency = latency_;
}

v1::WorkerList LocalEvaluator::Workers() const {
  v1::WorkerList list;
  list.set_local(true);
  v1::WorkerStatus* w = list.add_workers();
  w->set_address("local");
  w->set_up(true);
  w->set_state("up");
  w->set_capacity(static_cast<int>(evaluators_.size()));
  w->set_evaluations(evaluations_.load());
  return list;
}

}  // namespace mlin
