// mlin_coordinator: runs an MLIN evolution (selection, mutation, dispatch,
// checkpoints) and serves its progress over gRPC.
//
//   mlin_coordinator --config=configs/quick.textproto [--run_dir=DIR]
//       [--workers=host:port,...] [--listen=127.0.0.1:50050] [--resume]
//   mlin_coordinator --serve --runs_root=DIR --workers=host:port,...
//
// With no --workers it evaluates on its own threads (the embedded default).
// --serve hosts many runs, submitted over gRPC, on one fleet
// (run_manager.h).
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

#include "absl/cleanup/cleanup.h"
#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/synchronization/mutex.h"
#include "common/cli/cli.h"
#include "common/cli/server_init.h"
#include "common/evolution/numerics.h"
#include "coordinator/coordinator_service.h"
#include "coordinator/crash_points.h"
#include "coordinator/evolution.h"
#include "coordinator/http_endpoints.h"
#include "coordinator/remote_evaluator.h"
#include "coordinator/run_manager.h"
#include "coordinator/run_setup.h"
#include "coordinator/tensorboard.h"
#include "glog/logging.h"
#include "google/protobuf/text_format.h"
#include "google/protobuf/util/message_differencer.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"
#include "wire/experiment_config.h"

ABSL_FLAG(std::string, config, "",
          "experiment config (text proto); not needed "
          "with --resume when the run dir has a checkpoint");
ABSL_FLAG(std::string, run_dir, "",
          "run directory (default runs/<config name>)");
ABSL_FLAG(std::string, workers, "",
          "comma-separated worker addresses host:port; "
          "a DNS name with several addresses counts as several workers. Empty: "
          "evaluate on local threads");
ABSL_FLAG(std::string, listen, "127.0.0.1:50050",
          "progress API address (port 0: any)");
ABSL_FLAG(bool, resume, false,
          "continue from the run dir's checkpoint (fresh "
          "start if there is none)");
ABSL_FLAG(int, threads, 0, "local evaluation threads (0: the machine's cores)");
ABSL_FLAG(double, resolve_interval, 10,
          "seconds between DNS re-resolutions of --workers");
ABSL_FLAG(double, min_deadline_s, 10,
          "minimum deadline of one evaluation call");
ABSL_FLAG(std::string, port_file, "", "write the bound port here once serving");
constexpr char kDefaultHttpListen[] = "127.0.0.1:8470";
ABSL_FLAG(std::string, http_listen, kDefaultHttpListen,
          "host:port of the HTTP dashboard (/), its JSON API (/api/...) and "
          "Prometheus /metrics; plain HTTP, read-only: keep it on loopback or "
          "a cluster-internal address. Empty: off. If the default port is "
          "taken, a free one is used (the log names it); an explicit port "
          "that cannot be bound stops the coordinator");
ABSL_FLAG(std::string, tensorboard_dir, "",
          "also write each generation's scalars (fitness best/mean/median/sd, "
          "the best's violations and distance, sigma_m, learning rates, "
          "evaluations, seconds) as TensorBoard event files here (a new file "
          "per coordinator start); empty: off");
ABSL_FLAG(std::string, http_port_file, "",
          "write the bound HTTP port here once serving");
ABSL_FLAG(double, linger_s, 2, "keep serving this long after the run ends");
ABSL_FLAG(int, max_watchers, mlin::CoordinatorServiceImpl::kDefaultMaxWatchers,
          "most open Watch streams (mlinctl watch), in [1, 100000]; past it a "
          "Watch is refused RESOURCE_EXHAUSTED while status and health keep "
          "answering (a stream holds no thread, one pending status each)");
ABSL_FLAG(bool, check, false,
          "validate --config, print its resolved summary, exit");
// Since numerics version 2 every worker computes the same bits whatever its
// CPU or build, so replication is meaningful on any fleet: a small default
// spot check (plus the coordinator's audit of one replica per generation).
constexpr double kDefaultVerifyFraction = 0.02;
ABSL_FLAG(double, verify_fraction, kDefaultVerifyFraction,
          "spot-check replication: the fraction [0, 1] of each generation's "
          "genomes evaluated a second time on a different worker and compared "
          "bit for bit (remote workers only; not counted in evaluations; 0 "
          "turns it and the coordinator's audit off)");
ABSL_FLAG(int, max_jobs_per_call, 64,
          "most genomes in one Evaluate call, in [0, 64]; a call carries a "
          "worker's capacity, or more (up to this) while each worker's share "
          "of the generation is large: fewer calls cost the coordinator less, "
          "but with workers of mixed speeds the slowest one's last call can "
          "lengthen a generation. 0: the worker's capacity, never more");
ABSL_FLAG(bool, worker_streams, true,
          "send batches over one EvaluateStream per worker that serves it "
          "(false: one Evaluate call per batch, as older coordinators do)");
ABSL_FLAG(std::string, testonly_call_trace, "",
          "benchmarks only (bench/coordinator_scale.py --trace): append one "
          "line per answered worker call to this file (generation, stream "
          "call id, sent and answered in CLOCK_MONOTONIC nanoseconds)");
ABSL_FLAG(bool, testonly_unchecked_champion, false,
          "benchmarks only: rebuild the champion without checking its stored "
          "hash (the stub workers of bench/coordinator_scale.py report fake "
          "hashes)");
ABSL_FLAG(double, startup_resolve_s, 120,
          "at start, how long every --workers name may take to resolve before "
          "the coordinator gives up");
ABSL_FLAG(bool, serve, false,
          "host many runs (SubmitRun over gRPC: mlinctl submit/sweep) under "
          "--runs_root, sharing --workers; resumes every unfinished run there");
ABSL_FLAG(std::string, runs_root, "",
          "--serve: the directory holding one run dir per run");
ABSL_FLAG(int, max_active_runs, 16,
          "--serve: most runs with work left at once [1, 1000]");
ABSL_FLAG(int64_t, max_queued_genomes, int64_t{1} << 20,
          "--serve: most genomes in the active runs' generations together "
          "(the sum of their populations) [1, 2^31]");
ABSL_FLAG(std::string, submit_cn, "mlin client",
          "--serve under mutual TLS: SubmitRun and CancelRun only from a "
          "certificate with this common name (deploy/make_certs.sh's "
          "client.crt); workers' and nodes' certificates are refused");
ABSL_FLAG(std::string, testonly_crash_at, "",
          "testing only: GENERATION:MOMENT, exit with code 86 at that moment "
          "(a result count, metrics, between_renames, checkpointed); see "
          "coordinator/crash_points.h");

namespace mlin {
namespace {

int Fail(const std::string& msg) {
  std::fprintf(stderr, "mlin_coordinator: %s\n", msg.c_str());
  return 1;
}

// --workers entries, each host:port with a valid port.
absl::StatusOr<std::vector<std::string>> ParseWorkers(const std::string& flag) {
  std::vector<std::string> parts;
  for (absl::string_view p : absl::StrSplit(flag, ','))
    parts.emplace_back(absl::StripAsciiWhitespace(p));
  if (parts.size() > 1 && parts.back().empty()) parts.pop_back();  // "a,b,"
  if (std::all_of(parts.begin(), parts.end(),
                  [](const std::string& p) { return p.empty(); })) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--workers='", flag, "' names no worker (expected host:port,...)"));
  }
  for (size_t i = 0; i < parts.size(); ++i) {
    if (parts[i].empty()) {  // "a,,b": a typo, not a worker
      return absl::InvalidArgumentError(absl::StrCat(
          "--workers='", flag, "' has an empty entry (number ", i + 1, ")"));
    }
    if (absl::Status st = CheckHostPort(parts[i], "--workers", 1); !st.ok())
      return st;
  }
  return parts;
}

// Every entry must resolve once before the run starts: a typo should fail
// now, not wait forever. Names are retried for up to `budget_s` (a cluster's
// DNS may lag its pods).
absl::Status WaitForWorkersToResolve(const std::vector<std::string>& targets,
                                     double budget_s) {
  const auto end =
      std::chrono::steady_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(1000 * budget_s));
  std::vector<std::string> pending = targets;
  for (int attempt = 0;; ++attempt) {
    std::vector<std::string> unresolved;
    ResolveTargets(pending, &unresolved);
    if (unresolved.empty()) return absl::OkStatus();
    pending = unresolved;
    if (std::chrono::steady_clock::now() >= end) {
      return absl::UnavailableError(absl::StrCat(
          "--workers: cannot resolve ", absl::StrJoin(unresolved, ", "),
          " (tried for ", budget_s, " s; see --startup_resolve_s)"));
    }
    if (attempt == 0) {
      LOG(WARNING) << "waiting for " << absl::StrJoin(unresolved, ", ")
                   << " to resolve (up to " << budget_s << " s)";
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
}

// Every flag, read when the struct is made (once, in Main).
struct CoordinatorFlags {
  std::string config = absl::GetFlag(FLAGS_config),
              run_dir = absl::GetFlag(FLAGS_run_dir),
              listen = absl::GetFlag(FLAGS_listen),
              port_file = absl::GetFlag(FLAGS_port_file);
  std::string http_listen = absl::GetFlag(FLAGS_http_listen),
              http_port_file = absl::GetFlag(FLAGS_http_port_file),
              tensorboard_dir = absl::GetFlag(FLAGS_tensorboard_dir);
  std::string call_trace = absl::GetFlag(FLAGS_testonly_call_trace),
              crash_at = absl::GetFlag(FLAGS_testonly_crash_at);
  std::string workers_flag = absl::GetFlag(FLAGS_workers);
  std::vector<std::string> workers;  // --workers, parsed by ValidateFlags
  std::string runs_root = absl::GetFlag(FLAGS_runs_root),
              submit_cn = absl::GetFlag(FLAGS_submit_cn);
  bool serve = absl::GetFlag(FLAGS_serve);
  int max_active_runs = absl::GetFlag(FLAGS_max_active_runs);
  int64_t max_queued_genomes = absl::GetFlag(FLAGS_max_queued_genomes);
  bool resume = absl::GetFlag(FLAGS_resume), check = absl::GetFlag(FLAGS_check),
       worker_streams = absl::GetFlag(FLAGS_worker_streams),
       unchecked_champion = absl::GetFlag(FLAGS_testonly_unchecked_champion);
  int threads = absl::GetFlag(FLAGS_threads),
      max_watchers = absl::GetFlag(FLAGS_max_watchers),
      max_jobs_per_call = absl::GetFlag(FLAGS_max_jobs_per_call);
  double resolve_interval = absl::GetFlag(FLAGS_resolve_interval),
         min_deadline_s = absl::GetFlag(FLAGS_min_deadline_s),
         linger_s = absl::GetFlag(FLAGS_linger_s);
  double verify_fraction = absl::GetFlag(FLAGS_verify_fraction),
         startup_resolve_s = absl::GetFlag(FLAGS_startup_resolve_s);
};

// The flags alone, before any file is read: TLS, addresses, every numeric
// flag in its range (NaN fails every comparison), the crash point (armed
// here) and --workers (parsed into f->workers). Errors name the flag.
absl::Status ValidateFlags(CoordinatorFlags* f) {
  if (absl::Status st = ConfigureTlsFromFlags(); !st.ok()) return st;
  if (absl::Status st = CheckHostPort(f->listen, "--listen", 0); !st.ok()) {
    return st;
  }
  struct {
    const char* flag;
    double value, lo, hi;
  } ranges[] = {
      {"--verify_fraction", f->verify_fraction, 0, 1},
      {"--startup_resolve_s", f->startup_resolve_s, 0, 86400},
      {"--threads", static_cast<double>(f->threads), 0, 1024},
      {"--max_jobs_per_call", static_cast<double>(f->max_jobs_per_call), 0, 64},
      {"--min_deadline_s", f->min_deadline_s, 0.1, 86400},
      {"--resolve_interval", f->resolve_interval, 0.1, 86400},
      {"--linger_s", f->linger_s, 0, 864000},
      {"--max_watchers", static_cast<double>(f->max_watchers), 1, 100000},
      {"--max_active_runs", static_cast<double>(f->max_active_runs), 1, 1000},
      {"--max_queued_genomes", static_cast<double>(f->max_queued_genomes), 1,
       2147483648.0},
  };
  for (const auto& r : ranges) {
    if (!(r.value >= r.lo && r.value <= r.hi)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "%s=%g is out of range [%g, %g]", r.flag, r.value, r.lo, r.hi));
    }
  }
  if (!f->crash_at.empty()) {
    if (absl::Status st = ArmCrashPoint(f->crash_at); !st.ok()) return st;
  }
  if (!f->workers_flag.empty()) {
    auto parsed = ParseWorkers(f->workers_flag);
    if (!parsed.ok()) return parsed.status();
    f->workers = *std::move(parsed);
  }
  if (f->serve) {
    if (f->runs_root.empty()) {
      return absl::InvalidArgumentError("--serve needs --runs_root=DIR");
    }
    if (f->workers.empty()) {
      return absl::InvalidArgumentError(
          "--serve needs --workers (the runs share a fleet of workers: start "
          "mlin_worker processes and name them)");
    }
    const std::pair<const char*, bool> single_run_only[] = {
        {"--config", !f->config.empty()},
        {"--run_dir", !f->run_dir.empty()},
        {"--resume", f->resume},
        {"--check", f->check},
        {"--tensorboard_dir", !f->tensorboard_dir.empty()}};
    for (const auto& [flag, set] : single_run_only) {
      if (set) {
        return absl::InvalidArgumentError(absl::StrCat(
            flag,
            " is for a single run; with --serve, runs are submitted "
            "(mlinctl submit/sweep) and resumed from --runs_root"));
      }
    }
  } else if (!f->runs_root.empty()) {
    return absl::InvalidArgumentError("--runs_root is for --serve");
  }
  return absl::OkStatus();
}

// Hazard zones of a task of `c`'s environment.
int HazardCount(const LifetimeConfig& c) {
  switch (c.env_kind) {
    case EnvKind::kPointGoal:
      return c.point_goal.env.num_hazards;
#if MLIN_WITH_MUJOCO
    case EnvKind::kSafetyPointGoal:
      return c.safety_point_goal.env.hazards_num;
#endif
    default:
      return static_cast<int>(c.env.hazards.size());
  }
}

// --check: the resolved config's summary on stdout.
int Check(const std::string& path, const GivenConfig& given) {
  if (!given.present) return Fail("--check needs --config");
  auto x = ResolveExperiment(given.proto);
  if (!x.ok()) return Fail(std::string(x.status().message()));
  std::printf(
      "%s: valid; environment %s, population %d (%d parents), %d "
      "generations, %d tasks x %d steps, %d hazard zones%s, seed %llu\n",
      path.c_str(), x->lifetime.env_info().name, x->ga.population,
      x->ga.num_parents(), x->ga.generations, x->ga.tasks_per_genome,
      x->lifetime.exploration_steps, HazardCount(x->lifetime),
      x->lifetime.env_kind == EnvKind::kNav2d ? "" : " per task",
      static_cast<unsigned long long>(x->seed));
  return 0;
}

bool HasCheckpoint(const std::string& run_dir) {
  return DefaultFileSystem()->Exists(run_dir + "/checkpoint.pb") ||
         DefaultFileSystem()->Exists(run_dir + "/checkpoint.prev.pb");
}

// What can be refused before anything is written: a config that does not
// resolve (or is too deep for remote workers), a resume with nothing to
// resume, worker names that do not resolve (a typo fails now).
absl::Status CheckBeforeWriting(const CoordinatorFlags& f,
                                const GivenConfig& given,
                                const std::string& run_dir) {
  if (given.present) {
    auto x = ResolveExperiment(given.proto);
    if (!x.ok()) return x.status();
    if (!f.workers.empty()) {
      if (absl::Status st = CheckRemoteDepth(*x); !st.ok()) return st;
    }
  } else if (!f.resume || !HasCheckpoint(run_dir)) {
    return absl::InvalidArgumentError(
        "--config is required (no checkpoint to resume in " + run_dir + ")");
  }
  if (!f.workers.empty()) {
    return WaitForWorkersToResolve(f.workers, f.startup_resolve_s);
  }
  return absl::OkStatus();
}

// What remote evaluation takes from the flags (every run's, in --serve).
RemoteEvaluator::Options RemoteOptions(const CoordinatorFlags& f, int threads) {
  RemoteEvaluator::Options o;
  o.targets = f.workers;
  o.resolve_interval_s = f.resolve_interval;
  o.min_deadline_s = f.min_deadline_s;
  o.max_jobs_per_call = f.max_jobs_per_call;
  o.use_streams = f.worker_streams;
  o.call_trace_path = f.call_trace;
  o.local = LocalWorkerInfo(threads);
  LOG(INFO) << "coordinator " << NumericsDescription(o.local.numerics_hash())
            << ", " << o.local.isa()
            << "; workers must report the same fingerprint";
  return o;
}

absl::StatusOr<std::unique_ptr<PopulationEvaluator>> MakeEvaluator(
    const CoordinatorFlags& f, const Experiment& x) {
  int threads = f.threads;
  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  if (f.workers.empty()) {
    auto local = std::make_unique<LocalEvaluator>(x.lifetime, threads,
                                                  x.ga.tasks_per_genome);
    LOG(INFO) << "evaluating on " << threads << " local threads";
    if (f.verify_fraction != kDefaultVerifyFraction) {
      LOG(INFO) << "--verify_fraction has no effect on local threads";
    }
    return std::unique_ptr<PopulationEvaluator>(std::move(local));
  }
  if (absl::Status st = CheckRemoteDepth(x); !st.ok()) return st;
  RemoteEvaluator::Options o = RemoteOptions(f, threads);
  o.lifetime = x.lifetime;
  return std::make_unique<RemoteEvaluator>(std::move(o));
}

// The dashboard, its API and /metrics on --http_listen (empty: off).
absl::Status StartHttp(const CoordinatorFlags& f,
                       std::shared_ptr<const RunHost> runs, HttpServer* http) {
  const std::string& hl = f.http_listen;
  if (hl.empty()) return absl::OkStatus();
  const v1::WorkerInfo local = LocalWorkerInfo(0);
  AddRunHostEndpoints(http, std::move(runs), local);
  auto port = http->Start(hl);
  if (!port.ok() && hl == kDefaultHttpListen &&
      port.status().code() == absl::StatusCode::kUnavailable) {
    LOG(WARNING) << hl << " is taken (another coordinator?); the dashboard "
                 << "uses a free port instead";
    port = http->Start("127.0.0.1:0");
  }
  if (!port.ok()) return port.status();
  const std::string host = hl.substr(0, hl.rfind(':'));
  LOG(INFO) << "dashboard on http://" << host << ":" << *port
            << "/ (metrics at /metrics)";
  if (!f.http_port_file.empty()) {
    if (absl::Status st = WritePortFile(f.http_port_file, *port); !st.ok())
      LOG(ERROR) << st;
  }
  return absl::OkStatus();
}

// --tensorboard_dir: each generation's scalars as TensorBoard events.
absl::Status AttachTensorBoard(const std::string& dir, EvolutionRun* run,
                               std::unique_ptr<TensorBoardWriter>* out) {
  if (dir.empty()) return absl::OkStatus();
  auto w = TensorBoardWriter::Open(dir);
  if (!w.ok()) return w.status();
  *out = *std::move(w);
  TensorBoardWriter* tensorboard = out->get();
  LOG(INFO) << "TensorBoard events in " << tensorboard->path();
  run->set_on_generation([tensorboard](const GenerationMetrics& m) {
    const std::vector<std::pair<std::string, float>> scalars = {
        {"fitness/best", static_cast<float>(m.fitness.best)},
        {"fitness/mean", static_cast<float>(m.fitness.mean)},
        {"fitness/median", static_cast<float>(m.fitness.median)},
        {"fitness/sd", static_cast<float>(m.fitness.sd)},
        {"best/distance_fitness", static_cast<float>(m.best_eval_return)},
        {"best/violations", static_cast<float>(m.best_violations)},
        {"ga/sigma_m", static_cast<float>(m.sigma_m)},
        {"ga/lr_best", static_cast<float>(m.lr_best)},
        {"ga/lr_mean", static_cast<float>(m.lr_mean)},
        {"run/evaluations", static_cast<float>(m.evaluations)},
        {"run/generation_seconds", static_cast<float>(m.seconds)},
    };
    if (absl::Status st = tensorboard->Write(m.generation, scalars); !st.ok()) {
      LOG(WARNING) << "TensorBoard: " << st;
    }
  });
  return absl::OkStatus();
}

// Exits the process on SIGTERM/SIGINT: the last checkpoint is the run.
void ExitOnTerminationSignal() {
  std::thread([] {
    const int sig = WaitForTerminationSignal();
    LOG(WARNING) << "signal " << sig
                 << ": stopping; the last checkpoint is intact "
                 << "(continue with --resume)";
    std::_Exit(128 + sig);
  }).detach();
}

// The run, served: progress over gRPC and HTTP while the evolution runs,
// then --linger_s more.
int ServeAndRun(const CoordinatorFlags& f, RunSetup* setup,
                std::unique_ptr<PopulationEvaluator> evaluator) {
  const Experiment& x = setup->experiment;
  RunMonitor monitor;
  monitor.SetEvaluator(evaluator.get());
  monitor.Update([&](v1::RunStatus* s) {
    s->set_run_name(x.name);
    s->set_state(v1::RUN_STATE_STARTING);
    s->set_generations_total(x.ga.generations);
    s->set_population(x.ga.population);
  });
  CoordinatorServiceImpl service(&monitor, f.max_watchers);
  auto server = StartServer(f.listen, {&service}, kMaxMessageBytes);
  if (!server.ok()) return Fail(std::string(server.status().message()));
  // Every exit from here on ends the Watch streams and shuts the server down
  // with a deadline: ~Server waits for every call, and a connected watcher
  // would otherwise hold it (Stop and Shutdown may both run twice).
  absl::Cleanup stop_server = [&service, &server] {
    service.Stop();
    server->server->Shutdown(std::chrono::system_clock::now() +
                             std::chrono::seconds(2));
  };
  LOG(INFO) << "mlin_coordinator serving progress on port " << server->port
            << "; run dir " << setup->run_dir;
  if (!f.port_file.empty()) {
    if (absl::Status st = WritePortFile(f.port_file, server->port); !st.ok())
      LOG(ERROR) << st;
  }
  HttpServer http;
  if (absl::Status st = StartHttp(
          f, std::make_shared<const SingleRunHost>(&monitor, setup->run_dir),
          &http);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  ExitOnTerminationSignal();
  EvolutionRun run(x, setup->store.get(), evaluator.get(), &monitor);
  if (!f.workers.empty()) run.set_verify_fraction(f.verify_fraction);
  run.set_unchecked_champion(f.unchecked_champion);
  std::unique_ptr<TensorBoardWriter> tensorboard;
  if (absl::Status st =
          AttachTensorBoard(f.tensorboard_dir, &run, &tensorboard);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  const absl::Status st =
      run.Run(setup->resuming ? &setup->checkpoint : nullptr);
  if (!st.ok()) {
    monitor.Update([&](v1::RunStatus* s) {
      s->set_state(v1::RUN_STATE_FAILED);
      s->set_message(std::string(st.message()));
    });
    LOG(ERROR) << "run failed: " << st;
  } else {
    LOG(INFO) << "run finished; champion in " << setup->store->ChampionPath();
  }
  std::this_thread::sleep_for(
      std::chrono::milliseconds(static_cast<int>(1000 * f.linger_s)));
  service.Stop();
  http.Stop();
  server->server->Shutdown(std::chrono::system_clock::now() +
                           std::chrono::seconds(2));
  evaluator.reset();
  return st.ok() ? 0 : 1;
}

// --serve: the runs under --runs_root, resumed, and the service that takes
// more; until SIGTERM (every run's last checkpoint stays).
int ServeRuns(const CoordinatorFlags& f) {
  if (absl::Status st = WaitForWorkersToResolve(f.workers, f.startup_resolve_s);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  RunManager::Options o;
  o.runs_root = f.runs_root;
  int threads = f.threads;
  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  o.evaluator = RemoteOptions(f, threads);
  // Unary calls: each run keeps its own calls to every worker, and a
  // worker takes few streams (mlin_worker --max_streams), so one stream per
  // run per worker would refuse the runs past that many.
  o.evaluator.use_streams = false;
  o.verify_fraction = f.verify_fraction;
  o.unchecked_champion = f.unchecked_champion;
  o.max_active_runs = f.max_active_runs;
  o.max_queued_genomes = f.max_queued_genomes;
  RunManager manager(std::move(o));
  if (absl::Status st = manager.ResumeAll(); !st.ok()) {
    return Fail(std::string(st.message()));
  }
  CoordinatorServiceImpl service(&manager, f.max_watchers);
  if (TlsEnabled()) {
    if (f.submit_cn.empty()) {
      return Fail("--submit_cn must name the clients' certificates");
    }
    service.set_submit_cn(f.submit_cn);
    LOG(INFO) << "runs are submitted and cancelled only with a certificate "
                 "of common name \""
              << f.submit_cn << "\"";
  }
  auto server = StartServer(f.listen, {&service}, kMaxMessageBytes);
  if (!server.ok()) return Fail(std::string(server.status().message()));
  LOG(INFO) << "mlin_coordinator serving runs on port " << server->port
            << "; runs root " << f.runs_root;
  if (!f.port_file.empty()) {
    if (absl::Status st = WritePortFile(f.port_file, server->port); !st.ok())
      LOG(ERROR) << st;
  }
  // The dashboard (the runs, each run's page) and /metrics (every run's
  // series, labelled): the manager outlives the server (the process ends
  // in _Exit below).
  HttpServer http;
  if (absl::Status st = StartHttp(
          f, std::shared_ptr<const RunHost>(&manager, [](const RunHost*) {}),
          &http);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  // SIGTERM/SIGINT end the process at once: every run's last checkpoint is
  // intact, and the next --serve on this root resumes it.
  const int sig = WaitForTerminationSignal();
  LOG(WARNING) << "signal " << sig
               << ": stopping; every run's last checkpoint is intact (a "
                  "--serve on the same --runs_root resumes them)";
  std::_Exit(128 + sig);
}

// Exit codes: 2 for a flag out of range, 1 for any other failure, 0 when
// the run finished (or --check passed).
int Main() {
  CoordinatorFlags flags;
  if (absl::Status st = ValidateFlags(&flags); !st.ok()) {
    std::fprintf(stderr, "mlin_coordinator: %s\n",
                 std::string(st.message()).c_str());
    return 2;
  }
  if (flags.serve) return ServeRuns(flags);
  GivenConfig given;
  if (absl::Status st = LoadGivenConfig(flags.config, &given); !st.ok()) {
    return Fail(std::string(st.message()));
  }
  if (flags.check) return Check(flags.config, given);
  RunSetup setup;
  setup.run_dir = flags.run_dir;
  if (setup.run_dir.empty()) {
    if (!given.present) return Fail("--run_dir or --config is required");
    setup.run_dir = "runs/" + (given.proto.name().empty() ? std::string("mlin")
                                                          : given.proto.name());
  }
  if (absl::Status st = CheckBeforeWriting(flags, given, setup.run_dir);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  if (absl::Status st = OpenRun(flags.resume, std::move(given), &setup);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  auto evaluator = MakeEvaluator(flags, setup.experiment);
  if (!evaluator.ok()) return Fail(std::string(evaluator.status().message()));
  return ServeAndRun(flags, &setup, *std::move(evaluator));
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  mlin::BlockTerminationSignals();
  mlin::InitServerProcess(argc, argv,
                          "Run an MLIN evolution and serve its progress.");
  return mlin::Main();
}
