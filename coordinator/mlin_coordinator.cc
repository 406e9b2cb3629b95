// mlin_coordinator: runs an MLIN evolution (selection, mutation, dispatch,
// checkpoints) and serves its progress over gRPC.
//
//   mlin_coordinator --config=configs/quick.textproto [--run_dir=DIR]
//       [--workers=host:port,...] [--listen=127.0.0.1:50050] [--resume]
//
// With no --workers it evaluates on its own threads (the embedded default).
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
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/synchronization/mutex.h"
#include "common/cli/cli.h"
#include "common/evolution/numerics.h"
#include "coordinator/coordinator_service.h"
#include "coordinator/crash_points.h"
#include "coordinator/evolution.h"
#include "coordinator/http_endpoints.h"
#include "coordinator/remote_evaluator.h"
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
ABSL_FLAG(std::string, testonly_crash_at, "",
          "testing only: GENERATION:MOMENT, exit with code 86 at that moment "
          "(a result count, metrics, between_renames, checkpointed); see "
          "coordinator/crash_points.h");

namespace mlin {
namespace {

// The last generation's genomes are lineages of generations - 1 steps, and
// one may have to go whole: within what a worker replays for one request
// (kMaxReplayWorkPerRequest), or no worker will take it.
absl::Status CheckRemoteDepth(const Experiment& x) {
  const GenomeLayout layout = x.lifetime.genome_layout();
  if (ReplayWork(x.ga.generations - 1, layout) <= kMaxReplayWorkPerRequest) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "evolution.generations = ", x.ga.generations,
      " is too many for remote workers: a last-generation genome is a lineage "
      "of ",
      x.ga.generations - 1, " mutation steps, and a worker replays at most ",
      kMaxReplayWorkPerRequest / layout.genome_size, " steps of ",
      layout.genome_size,
      " parameters per request; run it on local threads, or as shorter runs"));
}

int Fail(const std::string& msg) {
  std::fprintf(stderr, "mlin_coordinator: %s\n", msg.c_str());
  return 1;
}

// What differs between the checkpoint's config and the one given on
// resume, except the fields a resume may change (evolution.generations: a
// run may be extended or cut short). Empty: compatible.
std::string ResumeConfigDifferences(const v1::ExperimentConfig& checkpoint,
                                    const v1::ExperimentConfig& given) {
  google::protobuf::util::MessageDifferencer d;
  d.IgnoreField(
      v1::EvolutionConfig::descriptor()->FindFieldByName("generations"));
  std::string report;
  d.ReportDifferencesToString(&report);
  if (d.Compare(checkpoint, given)) return "";
  std::vector<std::string> lines;
  for (absl::string_view l : absl::StrSplit(report, '\n', absl::SkipEmpty())) {
    if (absl::StartsWith(l, "ignored:")) continue;  // the changeable field
    lines.emplace_back(l);
  }
  return absl::StrJoin(lines, "; ");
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

int Main() {
  if (absl::Status st = ConfigureTlsFromFlags(); !st.ok()) {
    std::fprintf(stderr, "mlin_coordinator: %s\n",
                 std::string(st.message()).c_str());
    return 2;
  }
  if (absl::Status st =
          CheckHostPort(absl::GetFlag(FLAGS_listen), "--listen", 0);
      !st.ok()) {
    std::fprintf(stderr, "mlin_coordinator: %s\n",
                 std::string(st.message()).c_str());
    return 2;
  }
  const double verify_fraction = absl::GetFlag(FLAGS_verify_fraction);
  const double startup_resolve_s = absl::GetFlag(FLAGS_startup_resolve_s);
  const int threads_flag = absl::GetFlag(FLAGS_threads);
  // Every numeric flag in its range (NaN fails every comparison).
  struct {
    const char* flag;
    double value, lo, hi;
  } ranges[] = {
      {"--verify_fraction", verify_fraction, 0, 1},
      {"--startup_resolve_s", startup_resolve_s, 0, 86400},
      {"--threads", static_cast<double>(threads_flag), 0, 1024},
      {"--max_jobs_per_call",
       static_cast<double>(absl::GetFlag(FLAGS_max_jobs_per_call)), 0, 64},
      {"--min_deadline_s", absl::GetFlag(FLAGS_min_deadline_s), 0.1, 86400},
      {"--resolve_interval", absl::GetFlag(FLAGS_resolve_interval), 0.1, 86400},
      {"--linger_s", absl::GetFlag(FLAGS_linger_s), 0, 864000},
      {"--max_watchers", static_cast<double>(absl::GetFlag(FLAGS_max_watchers)),
       1, 100000},
  };
  for (const auto& r : ranges) {
    if (!(r.value >= r.lo && r.value <= r.hi)) {
      std::fprintf(stderr, "mlin_coordinator: %s=%g is out of range [%g, %g]\n",
                   r.flag, r.value, r.lo, r.hi);
      return 2;
    }
  }
  if (const std::string c = absl::GetFlag(FLAGS_testonly_crash_at);
      !c.empty()) {
    if (absl::Status st = ArmCrashPoint(c); !st.ok()) {
      std::fprintf(stderr, "mlin_coordinator: %s\n",
                   std::string(st.message()).c_str());
      return 2;
    }
  }
  std::vector<std::string> worker_targets;
  if (const std::string w = absl::GetFlag(FLAGS_workers); !w.empty()) {
    auto parsed = ParseWorkers(w);
    if (!parsed.ok()) {
      std::fprintf(stderr, "mlin_coordinator: %s\n",
                   std::string(parsed.status().message()).c_str());
      return 2;
    }
    worker_targets = *std::move(parsed);
  }
  const bool resume = absl::GetFlag(FLAGS_resume);
  const std::string config_path = absl::GetFlag(FLAGS_config);
  std::string run_dir = absl::GetFlag(FLAGS_run_dir);
  v1::ExperimentConfig proto;
  bool have_config = false;
  std::string config_text;
  if (!config_path.empty()) {
    auto p = LoadExperimentFile(config_path);
    if (!p.ok()) return Fail(std::string(p.status().message()));
    proto = *p;
    have_config = true;
    std::ifstream in(config_path);
    std::stringstream buf;
    buf << in.rdbuf();
    config_text = buf.str();
  }
  if (absl::GetFlag(FLAGS_check)) {
    if (!have_config) return Fail("--check needs --config");
    auto x = ResolveExperiment(proto);
    if (!x.ok()) return Fail(std::string(x.status().message()));
    std::printf(
        "%s: valid; environment %s, population %d (%d parents), %d "
        "generations, %d tasks x %d steps, %d hazard zones%s, seed %llu\n",
        config_path.c_str(), x->lifetime.env_info().name, x->ga.population,
        x->ga.num_parents(), x->ga.generations, x->ga.tasks_per_genome,
        x->lifetime.exploration_steps,
        x->lifetime.env_kind == EnvKind::kPointGoal
            ? x->lifetime.point_goal.env.num_hazards
            : static_cast<int>(x->lifetime.env.hazards.size()),
        x->lifetime.env_kind == EnvKind::kPointGoal ? " per task" : "",
        static_cast<unsigned long long>(x->seed));
    return 0;
  }
  if (run_dir.empty()) {
    if (!have_config) return Fail("--run_dir or --config is required");
    run_dir =
        "runs/" + (proto.name().empty() ? std::string("mlin") : proto.name());
  }
  // A config that does not resolve is refused before anything is written.
  if (have_config) {
    auto x = ResolveExperiment(proto);
    if (!x.ok()) return Fail(std::string(x.status().message()));
    if (!worker_targets.empty()) {
      if (absl::Status st = CheckRemoteDepth(*x); !st.ok()) {
        return Fail(std::string(st.message()));
      }
    }
  } else if (!resume ||
             !(DefaultFileSystem()->Exists(run_dir + "/checkpoint.pb") ||
               DefaultFileSystem()->Exists(run_dir + "/checkpoint.prev.pb"))) {
    return Fail("--config is required (no checkpoint to resume in " + run_dir +
                ")");
  }
  // Worker names must resolve before anything is written (a typo fails now).
  if (!worker_targets.empty()) {
    if (absl::Status st =
            WaitForWorkersToResolve(worker_targets, startup_resolve_s);
        !st.ok()) {
      return Fail(std::string(st.message()));
    }
  }
  RunStore store(run_dir, DefaultFileSystem());
  if (absl::Status st = store.Init(); !st.ok())
    return Fail(std::string(st.message()));
  // One coordinator per run dir, for its whole life.
  auto lock = RunDirLock::Acquire(run_dir);
  if (!lock.ok()) return Fail(std::string(lock.status().message()));

  v1::Checkpoint checkpoint;
  bool resuming = false;
  if (!resume && (DefaultFileSystem()->Exists(store.CheckpointPath()) ||
                  DefaultFileSystem()->Exists(store.PrevCheckpointPath()))) {
    return Fail("run dir " + run_dir +
                " already holds a run: continue it with --resume, or choose "
                "another --run_dir");
  }
  if (resume) {
    auto c = store.LoadCheckpoint();
    if (c.ok()) {
      checkpoint = *std::move(c);
      resuming = true;
      if (have_config) {
        const std::string diff =
            ResumeConfigDifferences(checkpoint.config(), proto);
        if (!diff.empty()) {
          return Fail(absl::StrCat(
              "--config differs from the config of the run in ", run_dir, ": ",
              diff,
              " (a resume may change only evolution.generations; resume "
              "without --config, or start a new --run_dir)"));
        }
        if (proto.evolution().generations() !=
            checkpoint.config().evolution().generations()) {
          LOG(INFO) << "evolution.generations changes on resume: "
                    << checkpoint.config().evolution().generations() << " -> "
                    << proto.evolution().generations();
        }
        // A --config that leaves generations unset keeps the run's.
        if (proto.evolution().has_generations()) {
          if (proto.evolution().generations() <= checkpoint.generation()) {
            return Fail(absl::StrCat(
                "--config sets evolution.generations = ",
                proto.evolution().generations(), ", but the run in ", run_dir,
                " has completed generation ", checkpoint.generation(),
                ": to go on, evolution.generations must be at least ",
                checkpoint.generation() + 2));
          }
          checkpoint.mutable_config()->mutable_evolution()->set_generations(
              proto.evolution().generations());
        }
      }
      proto = checkpoint.config();
      have_config = true;
    } else if (c.status().code() == absl::StatusCode::kNotFound) {
      LOG(INFO) << "no checkpoint in " << run_dir << ": starting fresh";
    } else {
      return Fail(std::string(c.status().message()));
    }
  }
  if (!have_config)
    return Fail("--config is required (no checkpoint to resume)");
  auto experiment = ResolveExperiment(proto);
  if (!experiment.ok()) return Fail(std::string(experiment.status().message()));
  if (absl::Status st = CheckCrashPointFits(experiment->ga.population);
      !st.ok()) {
    return Fail(std::string(st.message()));
  }
  if (resuming) {
    // Before anything serves or runs: a crafted checkpoint is refused here.
    if (absl::Status st = ValidateCheckpoint(checkpoint, experiment->ga);
        !st.ok()) {
      return Fail(std::string(st.message()));
    }
  }
  if (!resuming || !store.HasConfig()) {
    // A resumed run dir without its config.textproto (copied from a
    // checkpoint and its metrics alone, say) gets the checkpoint's config,
    // which is the run's.
    if (config_text.empty() || resuming) {
      config_text.clear();
      google::protobuf::TextFormat::PrintToString(proto, &config_text);
    }
    if (absl::Status st = store.WriteConfig(config_text); !st.ok()) {
      return Fail(std::string(st.message()));
    }
  }

  int threads = threads_flag;
  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  std::unique_ptr<PopulationEvaluator> evaluator;
  if (worker_targets.empty()) {
    evaluator = std::make_unique<LocalEvaluator>(
        experiment->lifetime, threads, experiment->ga.tasks_per_genome);
    LOG(INFO) << "evaluating on " << threads << " local threads";
    if (verify_fraction != kDefaultVerifyFraction) {
      LOG(INFO) << "--verify_fraction has no effect on local threads";
    }
  } else {
    if (absl::Status st = CheckRemoteDepth(*experiment); !st.ok()) {
      return Fail(std::string(st.message()));
    }
    RemoteEvaluator::Options o;
    o.targets = worker_targets;
    o.resolve_interval_s = absl::GetFlag(FLAGS_resolve_interval);
    o.min_deadline_s = absl::GetFlag(FLAGS_min_deadline_s);
    o.max_jobs_per_call = absl::GetFlag(FLAGS_max_jobs_per_call);
    o.use_streams = absl::GetFlag(FLAGS_worker_streams);
    o.call_trace_path = absl::GetFlag(FLAGS_testonly_call_trace);
    o.local = LocalWorkerInfo(threads);
    LOG(INFO) << "coordinator " << NumericsDescription(o.local.numerics_hash())
              << ", " << o.local.isa()
              << "; workers must report the same fingerprint";
    o.lifetime = experiment->lifetime;
    evaluator = std::make_unique<RemoteEvaluator>(std::move(o));
  }

  RunMonitor monitor;
  monitor.SetEvaluator(evaluator.get());
  monitor.Update([&](v1::RunStatus* s) {
    s->set_run_name(experiment->name);
    s->set_state(v1::RUN_STATE_STARTING);
    s->set_generations_total(experiment->ga.generations);
    s->set_population(experiment->ga.population);
  });
  CoordinatorServiceImpl service(&monitor, absl::GetFlag(FLAGS_max_watchers));
  auto server =
      StartServer(absl::GetFlag(FLAGS_listen), {&service}, kMaxMessageBytes);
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
            << "; run dir " << run_dir;
  if (const std::string pf = absl::GetFlag(FLAGS_port_file); !pf.empty()) {
    if (absl::Status st = WritePortFile(pf, server->port); !st.ok())
      LOG(ERROR) << st;
  }
  HttpServer http;
  if (const std::string hl = absl::GetFlag(FLAGS_http_listen); !hl.empty()) {
    const v1::WorkerInfo local = LocalWorkerInfo(0);
    AddCoordinatorEndpoints(&http, &monitor, run_dir, local);
    auto port = http.Start(hl);
    if (!port.ok() && hl == kDefaultHttpListen &&
        port.status().code() == absl::StatusCode::kUnavailable) {
      LOG(WARNING) << hl << " is taken (another coordinator?); the dashboard "
                   << "uses a free port instead";
      port = http.Start("127.0.0.1:0");
    }
    if (!port.ok()) return Fail(std::string(port.status().message()));
    const std::string host = hl.substr(0, hl.rfind(':'));
    LOG(INFO) << "dashboard on http://" << host << ":" << *port
              << "/ (metrics at /metrics)";
    if (const std::string pf = absl::GetFlag(FLAGS_http_port_file);
        !pf.empty()) {
      if (absl::Status st = WritePortFile(pf, *port); !st.ok())
        LOG(ERROR) << st;
    }
  }
  std::thread([] {
    const int sig = WaitForTerminationSignal();
    LOG(WARNING) << "signal " << sig
                 << ": stopping; the last checkpoint is intact "
                 << "(continue with --resume)";
    std::_Exit(128 + sig);
  }).detach();

  EvolutionRun run(*experiment, &store, evaluator.get(), &monitor);
  if (!worker_targets.empty()) run.set_verify_fraction(verify_fraction);
  run.set_unchecked_champion(absl::GetFlag(FLAGS_testonly_unchecked_champion));
  std::unique_ptr<TensorBoardWriter> tensorboard;
  if (const std::string tb = absl::GetFlag(FLAGS_tensorboard_dir);
      !tb.empty()) {
    auto w = TensorBoardWriter::Open(tb);
    if (!w.ok()) return Fail(std::string(w.status().message()));
    tensorboard = *std::move(w);
    LOG(INFO) << "TensorBoard events in " << tensorboard->path();
    run.set_on_generation([&tensorboard](const GenerationMetrics& m) {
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
      if (absl::Status st = tensorboard->Write(m.generation, scalars);
          !st.ok()) {
        LOG(WARNING) << "TensorBoard: " << st;
      }
    });
  }
  const absl::Status st = run.Run(resuming ? &checkpoint : nullptr);
  if (!st.ok()) {
    monitor.Update([&](v1::RunStatus* s) {
      s->set_state(v1::RUN_STATE_FAILED);
      s->set_message(std::string(st.message()));
    });
    LOG(ERROR) << "run failed: " << st;
  } else {
    LOG(INFO) << "run finished; champion in " << store.ChampionPath();
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(
      static_cast<int>(1000 * absl::GetFlag(FLAGS_linger_s))));
  service.Stop();
  http.Stop();
  server->server->Shutdown(std::chrono::system_clock::now() +
                           std::chrono::seconds(2));
  evaluator.reset();
  return st.ok() ? 0 : 1;
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  mlin::BlockTerminationSignals();
  absl::SetProgramUsageMessage("Run an MLIN evolution and serve its progress.");
  // Abseil's debug-build deadlock detector costs ~4% of the coordinator's
  // CPU at a thousand workers (a graph update per lock); the tests and the
  // clang -Wthread-safety build check the lock order instead.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  mlin::ParseFlags(argc, argv);
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
  return mlin::Main();
}
