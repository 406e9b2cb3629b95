// Coordinator overhead per dispatched genome: RemoteEvaluator feeding
// in-process workers on loopback with a tiny lifetime (2 exploration steps,
// 1 task), so nearly all of the time is dispatch: packing a 137 KB genome,
// the RPC, the worker's validation and unpacking, the reply.
//
//   build/bench/dispatch_bench --benchmark_repetitions=5
#include <memory>
#include <vector>

#include "benchmark/benchmark.h"
#include "common/evolution/ga.h"
#include "coordinator/remote_evaluator.h"
#include "proto/grpc_util.h"
#include "worker/worker_service.h"

namespace mlin {
namespace {

void BM_DispatchPerGenome(benchmark::State& state) {
  const int num_workers = static_cast<int>(state.range(0));
  LifetimeConfig lifetime;
  lifetime.exploration_steps = 2;
  std::vector<std::unique_ptr<EvaluationService>> services;
  std::vector<std::unique_ptr<WorkerServiceImpl>> impls;
  std::vector<ServerHandle> servers;
  RemoteEvaluator::Options o;
  for (int i = 0; i < num_workers; ++i) {
    services.push_back(std::make_unique<EvaluationService>(2));
    impls.push_back(std::make_unique<WorkerServiceImpl>(services.back().get()));
    auto h = StartServer("127.0.0.1:0", {impls.back().get()}, kMaxMessageBytes);
    o.targets.push_back("127.0.0.1:" + std::to_string(h->port));
    servers.push_back(std::move(*h));
  }
  o.local = LocalWorkerInfo(2);
  o.lifetime = lifetime;
  RemoteEvaluator evaluator(o);
  GaConfig ga;
  ga.tasks_per_genome = 1;
  const int n = 256;
  std::vector<Genome> genomes;
  for (int i = 0; i < n; ++i) genomes.push_back(InitialGenome(ga, 1, i));
  std::vector<EvalJob> jobs(n);
  for (int i = 0; i < n; ++i) {
    jobs[i].slot = i;
    jobs[i].genome = &genomes[i];
    jobs[i].tasks = TasksFor(ga, 1, 0, i);
  }
  std::vector<GenomeResult> results;
  // Warm-up: probes, connections, evaluator caches.
  (void)evaluator.EvaluateAll(jobs, &results, nullptr);
  for (auto _ : state) {
    absl::Status st = evaluator.EvaluateAll(jobs, &results, nullptr);
    if (!st.ok()) state.SkipWithError(std::string(st.message()).c_str());
  }
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["us_per_genome"] = benchmark::Counter(
      static_cast<double>(state.iterations()) * n,
      benchmark::Counter::kIsRate | benchmark::Counter::kInvert,
      benchmark::Counter::kIs1000);
  for (auto& s : servers) s.server->Shutdown();
}
BENCHMARK(BM_DispatchPerGenome)
    ->Arg(1)
    ->Arg(4)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace mlin

BENCHMARK_MAIN();
