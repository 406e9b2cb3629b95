#include "coordinator/http_endpoints.h"

#include <fstream>
#include <map>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "google/protobuf/util/json_util.h"
#include "http/dashboard.h"
#include "http/prometheus.h"

namespace mlin {

namespace {

std::string ToJson(const google::protobuf::Message& m) {
  google::protobuf::util::JsonPrintOptions o;
  o.always_print_primitive_fields = true;
  std::string out;
  if (!google::protobuf::util::MessageToJsonString(m, &out, o).ok()) {
    return "{}";
  }
  return out;
}

bool ReadFile(const std::string& path, std::string* out) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  std::ostringstream ss;
  ss << f.rdbuf();
  *out = ss.str();
  return true;
}

const char* StateLabel(v1::RunState s) {
  switch (s) {
    case v1::RUN_STATE_STARTING:
      return "starting";
    case v1::RUN_STATE_RUNNING:
      return "running";
    case v1::RUN_STATE_FINISHED:
      return "finished";
    case v1::RUN_STATE_FAILED:
      return "failed";
    default:
      return "unspecified";
  }
}

}  // namespace

std::string GenerationsJson(const std::string& text, long long since) {
  std::string out = "[";
  long long index = 0;
  bool first = true;
  size_t start = 0;
  while (start < text.size()) {
    const size_t nl = text.find('\n', start);
    if (nl == std::string::npos) break;  // a line still being written
    if (nl > start) {
      if (index >= since) {
        if (!first) out += ',';
        out.append(text, start, nl - start);
        first = false;
      }
      ++index;
    }
    start = nl + 1;
  }
  out += "]";
  return out;
}

std::string CoordinatorMetrics(const v1::RunStatus& s,
                               const v1::WorkerList& workers,
                               const v1::WorkerInfo& local) {
  PrometheusText p;
  p.Family("mlin_build_info", "gauge",
           "The coordinator's build: version, numerics version and "
           "fingerprint, kernels (value 1).");
  p.Sample("mlin_build_info",
           {{"version", local.version()},
            {"numerics_version", absl::StrCat(local.numerics_version())},
            {"numerics_fingerprint",
             absl::StrFormat("%016x", local.numerics_hash())},
            {"kernels", local.isa()}},
           1);
  p.Family("mlin_run_info", "gauge", "The run's name (value 1).");
  p.Sample("mlin_run_info", {{"run", s.run_name()}}, 1);
  p.Family("mlin_run_state", "gauge",
           "1 for the run's state, 0 for the others.");
  for (v1::RunState st : {v1::RUN_STATE_STARTING, v1::RUN_STATE_RUNNING,
                          v1::RUN_STATE_FINISHED, v1::RUN_STATE_FAILED}) {
    p.Sample("mlin_run_state", {{"state", StateLabel(st)}},
             s.state() == st ? 1 : 0);
  }
  const bool has_last = s.has_last();
  p.Family("mlin_generations_completed_total", "counter",
           "Generations evaluated, checkpointed and reported.");
  // The generation in flight is the number completed (after a resume too;
  // at the end it is the total).
  p.Sample("mlin_generations_completed_total", s.generation());
  p.Family("mlin_run_generations", "gauge", "Generations the run asks for.");
  p.Sample("mlin_run_generations", s.generations_total());
  p.Family("mlin_population", "gauge", "Genomes per generation.");
  p.Sample("mlin_population", s.population());
  p.Family("mlin_generation_evaluations_done", "gauge",
           "Evaluations finished in the generation in flight.");
  p.Sample("mlin_generation_evaluations_done", s.generation_done());
  p.Family("mlin_evaluations_total", "counter",
           "Genome evaluations over the run (replicas not counted).");
  p.Sample("mlin_evaluations_total", static_cast<double>(s.evaluations_done()));
  p.Family("mlin_evaluations_per_second", "gauge",
           "Evaluation rate of this coordinator process.");
  p.Sample("mlin_evaluations_per_second", s.evaluations_per_second());
  p.Family("mlin_eta_seconds", "gauge", "Estimated time to the run's end.");
  p.Sample("mlin_eta_seconds", s.eta_seconds());
  p.Family("mlin_retries_total", "counter",
           "Evaluate calls that failed and were retried elsewhere.");
  p.Sample("mlin_retries_total", static_cast<double>(s.retries()));
  p.Family("mlin_verifications_total", "counter",
           "Replicated evaluations settled (--verify_fraction).");
  p.Sample("mlin_verifications_total", static_cast<double>(s.verifications()));
  p.Family("mlin_mismatches_total", "counter",
           "Replicated answers that disagreed.");
  p.Sample("mlin_mismatches_total", static_cast<double>(s.mismatches()));
  p.Family("mlin_lineage_jobs_total", "counter",
           "Answers to lineage-encoded jobs (remote workers).");
  p.Sample("mlin_lineage_jobs_total", static_cast<double>(s.lineage_jobs()));
  p.Family("mlin_mutations_replayed_total", "counter",
           "Mutation steps the workers replayed to rebuild lineages.");
  p.Sample("mlin_mutations_replayed_total",
           static_cast<double>(s.mutations_replayed()));
  if (has_last) {
    const v1::GenerationSummary& l = s.last();
    struct {
      const char* name;
      const char* help;
      double v;
    } last[] = {
        {"mlin_best_fitness", "Best fitness of the last generation.", l.best()},
        {"mlin_mean_fitness", "Mean fitness of the last generation.", l.mean()},
        {"mlin_median_fitness", "Median fitness of the last generation.",
         l.median()},
        {"mlin_fitness_sd", "Fitness sd of the last generation.", l.sd()},
        {"mlin_best_distance_fitness",
         "Distance fitness of the last generation's best genome.",
         l.best_eval_return()},
        {"mlin_best_violations",
         "Exploration violations of the last generation's best genome.",
         static_cast<double>(l.best_violations())},
        {"mlin_generation_seconds", "Wall time of the last generation.",
         l.seconds()},
    };
    for (const auto& m : last) {
      p.Family(m.name, "gauge", m.help);
      p.Sample(m.name, m.v);
    }
  }
  std::vector<double> bounds(s.latency_bounds_seconds().begin(),
                             s.latency_bounds_seconds().end());
  std::vector<long long> counts(s.latency_counts().begin(),
                                s.latency_counts().end());
  p.Histogram("mlin_evaluation_latency_seconds",
              "Evaluation latency: one Evaluate call's round trip (remote "
              "workers) or one genome (local threads).",
              bounds, counts, s.latency_sum_seconds());
  p.Family("mlin_checkpoints_written_total", "counter",
           "Checkpoints written by this coordinator process.");
  p.Sample("mlin_checkpoints_written_total",
           static_cast<double>(s.checkpoints_written()));
  p.Family("mlin_checkpoint_write_seconds_total", "counter",
           "Seconds spent writing checkpoints (encode, write, fsync, rename).");
  p.Sample("mlin_checkpoint_write_seconds_total", s.checkpoint_seconds_total());
  p.Family("mlin_checkpoint_bytes", "gauge", "Size of the last checkpoint.");
  p.Sample("mlin_checkpoint_bytes", static_cast<double>(s.checkpoint_bytes()));

  // Workers: a count per state, then one series per address the run has
  // known (as the coordinator sees them: mlin_dispatch_*, apart from the
  // workers' own mlin_worker_* series).
  std::map<std::string, int> by_state;
  for (const char* st :
       {"new", "probing", "up", "down", "refused", "quarantined"}) {
    by_state[st] = 0;
  }
  for (const v1::WorkerStatus& w : workers.workers()) {
    ++by_state[w.state().empty() ? (w.up() ? "up" : "down") : w.state()];
  }
  p.Family("mlin_workers", "gauge", "Workers known, by state.");
  for (const auto& [st, n] : by_state)
    p.Sample("mlin_workers", {{"state", st}}, n);
  p.Family("mlin_dispatch_worker_up", "gauge", "1 if the worker is usable.");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_up", {{"worker", w.address()}},
             w.up() ? 1 : 0);
  p.Family("mlin_dispatch_worker_streaming", "gauge",
           "1 if batches go to the worker on an EvaluateStream, 0 if one "
           "Evaluate call each.");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_streaming", {{"worker", w.address()}},
             w.streaming() ? 1 : 0);
  p.Family("mlin_dispatch_worker_seconds_per_genome", "gauge",
           "The worker's measured seconds per genome, which sizes its calls "
           "(0 until timed).");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_seconds_per_genome",
             {{"worker", w.address()}}, w.seconds_per_genome());
  p.Family("mlin_dispatch_worker_slots", "gauge",
           "Evaluations the worker runs at once.");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_slots", {{"worker", w.address()}},
             w.capacity());
  p.Family("mlin_dispatch_worker_in_flight", "gauge",
           "Genomes in the worker's calls now.");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_in_flight", {{"worker", w.address()}},
             w.in_flight());
  p.Family("mlin_dispatch_worker_evaluations_total", "counter",
           "Evaluations the worker answered.");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_evaluations_total",
             {{"worker", w.address()}}, static_cast<double>(w.evaluations()));
  p.Family("mlin_dispatch_worker_failures_total", "counter",
           "Failed calls to the worker.");
  for (const v1::WorkerStatus& w : workers.workers())
    p.Sample("mlin_dispatch_worker_failures_total", {{"worker", w.address()}},
             static_cast<double>(w.failures()));
  return p.text();
}

void AddCoordinatorEndpoints(HttpServer* server, const RunMonitor* monitor,
                             const std::string& run_dir,
                             const v1::WorkerInfo& local) {
  server->Get("/", [](const HttpRequest&) {
    HttpResponse r;
    r.content_type = "text/html; charset=utf-8";
    r.body = DashboardHtml();
    return r;
  });
  server->Get("/metrics", [monitor, local](const HttpRequest&) {
    HttpResponse r;
    r.content_type = kPrometheusContentType;
    r.body = CoordinatorMetrics(monitor->Status(), monitor->Workers(), local);
    return r;
  });
  server->Get("/api/status", [monitor](const HttpRequest&) {
    HttpResponse r;
    r.content_type = "application/json";
    r.body = ToJson(monitor->Status());
    return r;
  });
  server->Get("/api/workers", [monitor](const HttpRequest&) {
    HttpResponse r;
    r.content_type = "application/json";
    r.body = ToJson(monitor->Workers());
    return r;
  });
  server->Get("/api/generations", [run_dir](const HttpRequest& req) {
    HttpResponse r;
    auto since = IntParam(req, "since", 0, 0, 100000000);
    if (!since.ok()) {
      r.status = 400;
      r.body = absl::StrCat(since.status().message(), "\n");
      return r;
    }
    std::string text;
    ReadFile(run_dir + "/metrics.jsonl", &text);  // none yet: []
    r.content_type = "application/json";
    r.body = GenerationsJson(text, *since);
    return r;
  });
  server->Get("/api/config", [run_dir](const HttpRequest&) {
    HttpResponse r;
    if (!ReadFile(run_dir + "/config.textproto", &r.body)) {
      r.status = 404;
      r.body = "no config.textproto in the run dir yet\n";
    }
    return r;
  });
}

}  // namespace mlin
