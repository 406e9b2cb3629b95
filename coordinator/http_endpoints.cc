#include "coordinator/http_endpoints.h"

#include <fstream>
#include <map>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "google/protobuf/util/json_util.h"
#include "http/dashboard.h"
#include "http/prometheus.h"
#include "wire/codec.h"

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

namespace {

// The run's own series: build, name, state, progress and counters.
void RunSeries(const v1::RunStatus& s, const v1::WorkerInfo& local,
               PrometheusText* p) {
  p->Family("mlin_build_info", "gauge",
            "The coordinator's build: version, numerics version and "
            "fingerprint, kernels (value 1).");
  p->Sample("mlin_build_info", BuildLabels(local), 1);
  p->Family("mlin_run_info", "gauge", "The run's name (value 1).");
  p->Sample("mlin_run_info", {{"run", s.run_name()}}, 1);
  std::vector<std::pair<std::string, double>> states;
  for (v1::RunState st : {v1::RUN_STATE_STARTING, v1::RUN_STATE_RUNNING,
                          v1::RUN_STATE_FINISHED, v1::RUN_STATE_FAILED}) {
    states.emplace_back(RunStateName(st), s.state() == st ? 1 : 0);
  }
  p->ByLabel("mlin_run_state", "gauge",
             "1 for the run's state, 0 for the others.", "state", states);
  // The generation in flight is the number completed (after a resume too;
  // at the end it is the total).
  p->Metric("mlin_generations_completed_total", "counter",
            "Generations evaluated, checkpointed and reported.",
            s.generation());
  p->Metric("mlin_run_generations", "gauge", "Generations the run asks for.",
            s.generations_total());
  p->Metric("mlin_population", "gauge", "Genomes per generation.",
            s.population());
  p->Metric("mlin_generation_evaluations_done", "gauge",
            "Evaluations finished in the generation in flight.",
            s.generation_done());
}

// The run's counters and rates, then the last generation's summary (once
// there is one): a family of one sample each.
void SummarySeries(const v1::RunStatus& s, PrometheusText* p) {
  const v1::GenerationSummary& l = s.last();
  const struct {
    const char* name;
    const char* type;
    const char* help;
    double v;
    bool last;  // of the last generation: only once there is one
  } series[] = {
      {"mlin_evaluations_total", "counter",
       "Genome evaluations over the run (replicas not counted).",
       static_cast<double>(s.evaluations_done()), false},
      {"mlin_evaluations_per_second", "gauge",
       "Evaluation rate of this coordinator process.",
       s.evaluations_per_second(), false},
      {"mlin_eta_seconds", "gauge", "Estimated time to the run's end.",
       s.eta_seconds(), false},
      {"mlin_retries_total", "counter",
       "Evaluate calls that failed and were retried elsewhere.",
       static_cast<double>(s.retries()), false},
      {"mlin_verifications_total", "counter",
       "Replicated evaluations settled (--verify_fraction).",
       static_cast<double>(s.verifications()), false},
      {"mlin_mismatches_total", "counter", "Replicated answers that disagreed.",
       static_cast<double>(s.mismatches()), false},
      {"mlin_lineage_jobs_total", "counter",
       "Answers to lineage-encoded jobs (remote workers).",
       static_cast<double>(s.lineage_jobs()), false},
      {"mlin_mutations_replayed_total", "counter",
       "Mutation steps the workers replayed to rebuild lineages.",
       static_cast<double>(s.mutations_replayed()), false},
      {"mlin_best_fitness", "gauge", "Best fitness of the last generation.",
       l.best(), true},
      {"mlin_mean_fitness", "gauge", "Mean fitness of the last generation.",
       l.mean(), true},
      {"mlin_median_fitness", "gauge", "Median fitness of the last generation.",
       l.median(), true},
      {"mlin_fitness_sd", "gauge", "Fitness sd of the last generation.", l.sd(),
       true},
      {"mlin_best_distance_fitness", "gauge",
       "Distance fitness of the last generation's best genome.",
       l.best_eval_return(), true},
      {"mlin_best_violations", "gauge",
       "Exploration violations of the last generation's best genome.",
       static_cast<double>(l.best_violations()), true},
      {"mlin_generation_seconds", "gauge", "Wall time of the last generation.",
       l.seconds(), true},
  };
  for (const auto& m : series) {
    if (!m.last || s.has_last()) p->Metric(m.name, m.type, m.help, m.v);
  }
}

// Evaluation latency and checkpoint writes.
void LatencyAndCheckpointSeries(const v1::RunStatus& s, PrometheusText* p) {
  std::vector<double> bounds(s.latency_bounds_seconds().begin(),
                             s.latency_bounds_seconds().end());
  std::vector<long long> counts(s.latency_counts().begin(),
                                s.latency_counts().end());
  p->Histogram("mlin_evaluation_latency_seconds",
               "Evaluation latency: one Evaluate call's round trip (remote "
               "workers) or one genome (local threads).",
               bounds, counts, s.latency_sum_seconds());
  p->Metric("mlin_checkpoints_written_total", "counter",
            "Checkpoints written by this coordinator process.",
            static_cast<double>(s.checkpoints_written()));
  p->Metric("mlin_checkpoint_write_seconds_total", "counter",
            "Seconds spent writing checkpoints (encode, write, fsync, rename).",
            s.checkpoint_seconds_total());
  p->Metric("mlin_checkpoint_bytes", "gauge", "Size of the last checkpoint.",
            static_cast<double>(s.checkpoint_bytes()));
}

// Workers: a count per state, then one series per address the run has
// known (as the coordinator sees them: mlin_dispatch_*, apart from the
// workers' own mlin_worker_* series).
void WorkerSeries(const v1::WorkerList& workers, PrometheusText* p) {
  std::map<std::string, int> by_state;
  for (const char* st :
       {"new", "probing", "up", "down", "refused", "quarantined"}) {
    by_state[st] = 0;
  }
  for (const v1::WorkerStatus& w : workers.workers()) {
    ++by_state[w.state().empty() ? (w.up() ? "up" : "down") : w.state()];
  }
  p->ByLabel("mlin_workers", "gauge", "Workers known, by state.", "state",
             std::vector<std::pair<std::string, double>>(by_state.begin(),
                                                         by_state.end()));
  auto per_worker = [&](const char* name, const char* type, const char* help,
                        double (*value)(const v1::WorkerStatus&)) {
    p->Family(name, type, help);
    for (const v1::WorkerStatus& w : workers.workers())
      p->Sample(name, {{"worker", w.address()}}, value(w));
  };
  using W = const v1::WorkerStatus&;
  per_worker("mlin_dispatch_worker_up", "gauge", "1 if the worker is usable.",
             [](W w) { return w.up() ? 1.0 : 0.0; });
  per_worker("mlin_dispatch_worker_streaming", "gauge",
             "1 if batches go to the worker on an EvaluateStream, 0 if one "
             "Evaluate call each.",
             [](W w) { return w.streaming() ? 1.0 : 0.0; });
  per_worker("mlin_dispatch_worker_seconds_per_genome", "gauge",
             "The worker's measured seconds per genome, which sizes its calls "
             "(0 until timed).",
             [](W w) { return w.seconds_per_genome(); });
  per_worker("mlin_dispatch_worker_slots", "gauge",
             "Evaluations the worker runs at once.",
             [](W w) { return static_cast<double>(w.capacity()); });
  per_worker("mlin_dispatch_worker_in_flight", "gauge",
             "Genomes in the worker's calls now.",
             [](W w) { return static_cast<double>(w.in_flight()); });
  per_worker("mlin_dispatch_worker_evaluations_total", "counter",
             "Evaluations the worker answered.",
             [](W w) { return static_cast<double>(w.evaluations()); });
  per_worker("mlin_dispatch_worker_failures_total", "counter",
             "Failed calls to the worker.",
             [](W w) { return static_cast<double>(w.failures()); });
}

}  // namespace

std::string CoordinatorMetrics(const v1::RunStatus& s,
                               const v1::WorkerList& workers,
                               const v1::WorkerInfo& local) {
  PrometheusText p;
  RunSeries(s, local, &p);
  SummarySeries(s, &p);
  LatencyAndCheckpointSeries(s, &p);
  WorkerSeries(workers, &p);
  return p.text();
}

std::string ServiceMetrics(const RunHost& host, const v1::WorkerInfo& local,
                           int max_runs) {
  PrometheusText p;
  const v1::RunList list = host.List();
  std::map<v1::RunState, int> by_state;
  for (const v1::RunSummary& r : list.runs()) ++by_state[r.state()];
  std::vector<std::pair<std::string, double>> states;
  for (v1::RunState st :
       {v1::RUN_STATE_STARTING, v1::RUN_STATE_RUNNING, v1::RUN_STATE_FINISHED,
        v1::RUN_STATE_FAILED, v1::RUN_STATE_CANCELLED}) {
    states.emplace_back(RunStateName(st), by_state[st]);
  }
  p.ByLabel("mlin_service_runs", "gauge", "The service's runs, by state.",
            "state", states);
  // Each listed run's series, labelled with its name: the runs with work
  // left, then those ended most recently, at most max_runs of them.
  for (const std::string& name : host.MetricsRuns(max_runs)) {
    auto monitor = host.Find(name);
    if (!monitor.ok()) continue;
    const v1::RunStatus s = (*monitor)->Status();
    p.SetCommonLabels({{"run", name}});
    RunSeries(s, local, &p);
    SummarySeries(s, &p);
    LatencyAndCheckpointSeries(s, &p);
  }
  p.SetCommonLabels({});
  WorkerSeries(host.Workers(), &p);
  return p.text();
}

namespace {

// The run a request names (?run=NAME; empty: the only one), or the error
// the response should carry.

HttpResponse Refused(const absl::Status& st) {
  HttpResponse r;
  r.status = absl::IsNotFound(st) ? 404 : 400;
  r.body = absl::StrCat(st.message(), "\n");
  return r;
}

std::string RunParam(const HttpRequest& req) {
  auto it = req.params.find("run");
  return it == req.params.end() ? std::string() : it->second;
}

absl::StatusOr<const RunMonitor*> RunOf(const RunHost& host,
                                        const HttpRequest& req) {
  return host.Find(RunParam(req));
}

}  // namespace

void AddCoordinatorEndpoints(HttpServer* server, const RunMonitor* monitor,
                             const std::string& run_dir,
                             const v1::WorkerInfo& local) {
  AddRunHostEndpoints(
      server, std::make_shared<const SingleRunHost>(monitor, run_dir), local);
}

void AddRunHostEndpoints(HttpServer* server,
                         std::shared_ptr<const RunHost> host,
                         const v1::WorkerInfo& local) {
  server->Get("/", [](const HttpRequest&) {
    HttpResponse r;
    r.content_type = "text/html; charset=utf-8";
    r.body = DashboardHtml();
    return r;
  });
  server->Get("/metrics", [host, local](const HttpRequest&) {
    HttpResponse r;
    r.content_type = kPrometheusContentType;
    if (host->Hosts()) {
      r.body = ServiceMetrics(*host, local, kMetricsRuns);
      return r;
    }
    auto monitor = host->Find("");
    if (!monitor.ok()) return Refused(monitor.status());
    r.body = CoordinatorMetrics((*monitor)->Status(), host->Workers(), local);
    return r;
  });
  server->Get("/api/runs", [host](const HttpRequest&) {
    HttpResponse r;
    r.content_type = "application/json";
    v1::RunList list = host->List();
    r.body = ToJson(list);
    return r;
  });
  server->Get("/api/status", [host](const HttpRequest& req) {
    auto monitor = RunOf(*host, req);
    if (!monitor.ok()) return Refused(monitor.status());
    HttpResponse r;
    r.content_type = "application/json";
    r.body = ToJson((*monitor)->Status());
    return r;
  });
  server->Get("/api/workers", [host](const HttpRequest&) {
    HttpResponse r;
    r.content_type = "application/json";
    r.body = ToJson(host->Workers());
    return r;
  });
  server->Get("/api/generations", [host](const HttpRequest& req) {
    HttpResponse r;
    auto since = IntParam(req, "since", 0, 0, 100000000);
    if (!since.ok()) {
      r.status = 400;
      r.body = absl::StrCat(since.status().message(), "\n");
      return r;
    }
    if (auto monitor = RunOf(*host, req); !monitor.ok()) {
      return Refused(monitor.status());
    }
    std::string text;
    ReadFile(host->RunDir(RunParam(req)) + "/metrics.jsonl",
             &text);  // none yet: []
    r.content_type = "application/json";
    r.body = GenerationsJson(text, *since);
    return r;
  });
  server->Get("/api/config", [host](const HttpRequest& req) {
    if (auto monitor = RunOf(*host, req); !monitor.ok()) {
      return Refused(monitor.status());
    }
    HttpResponse r;
    if (!ReadFile(host->RunDir(RunParam(req)) + "/config.textproto", &r.body)) {
      r.status = 404;
      r.body = "no config.textproto in the run dir yet\n";
    }
    return r;
  });
}

}  // namespace mlin
