// mlinctl: query and watch an mlin coordinator.
//
//   mlinctl [--coordinator=127.0.0.1:50050] status
//   mlinctl watch                  live progress until the run ends
//   mlinctl champion --out=FILE    fetch the champion genome
//   mlinctl workers
//   mlinctl adapt --method=M [--genome=FILE] [--json]
//   [--protocol=described|as_run] mlinctl adapt --all --genome=MLIN
//   --no_instinct_genome=ML [--protocol=both] mlinctl trajectories
//   --genome=FILE [--method=M] --out=FILE.json mlinctl arrows --genome=FILE
//   [--grid=21] --out=FILE.json
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <memory>
#include <set>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "analysis/analysis.h"
#include "common/cli/cli.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "mlin/v1/service.grpc.pb.h"
#include "proto/grpc_util.h"
#include "tools/mlinctl_runs.h"
#include "wire/codec.h"

ABSL_FLAG(std::string, coordinator, "127.0.0.1:50050",
          "coordinator address host:port");
ABSL_FLAG(std::string, out, "", "champion: file to write the genome to");
ABSL_FLAG(double, timeout_s, 5, "deadline of each call, and of connecting");
ABSL_FLAG(std::string, method, "mlin",
          "adapt/trajectories: mlin, no_instinct, instinct_removed, "
          "random_policy, pure_rl");
ABSL_FLAG(std::string, genome, "",
          "adapt/trajectories/arrows: genome file (.mlg)");
ABSL_FLAG(std::string, no_instinct_genome, "",
          "adapt --all: the champion of a no-instinct run");
ABSL_FLAG(bool, all, false, "adapt: every method, both tables");
ABSL_FLAG(bool, json, false, "adapt: print JSON");
ABSL_FLAG(std::string, protocol, "described",
          "adapt: described or as_run (SPEC §5); with --all also 'both'");
ABSL_FLAG(int, repetitions, 20,
          "adapt: lifetimes per seed (task = repetition % 4)");
ABSL_FLAG(int, steps, 0,
          "adapt/trajectories: exploration steps per lifetime (0: "
          "4000 for adapt as in SPEC §5, 2000 for trajectories as in the "
          "paper's figures)");
ABSL_FLAG(uint64_t, seed, 1,
          "adapt/trajectories/arrows: seed of the lifetimes");
ABSL_FLAG(std::string, seeds, "1",
          "adapt: how many independent seeds (seed, seed+1, ...); sweep: the "
          "seeds, e.g. 1-5 or 1,3,7");
ABSL_FLAG(std::string, workers, "",
          "adapt: evaluate on these workers instead of "
          "local threads (host:port,...)");
ABSL_FLAG(int, threads, 0, "adapt: local threads (0: all cores)");
ABSL_FLAG(std::string, env, "",
          "adapt/trajectories/arrows: the environment (nav2d, point_goal, "
          "safety_point_goal; "
          "default: the one whose genome layout --genome has, else nav2d)");
ABSL_FLAG(bool, no_hazards, false,
          "adapt/trajectories/arrows: no hazard zones");
ABSL_FLAG(int, updates, 1,
          "adapt/trajectories: PPO updates per lifetime (1..100, dividing "
          "--steps; the config field lifetime.updates)");
ABSL_FLAG(bool, instinct_removed_full, false,
          "instinct_removed as a_f = a_p (authors' code before c5c108e), not "
          "0.5 a_p");
ABSL_FLAG(int, grid, 21, "arrows: points per axis over [-0.5, 0.5]");
ABSL_FLAG(std::string, run, "",
          "status, watch, champion, cancel, pause, resume: the run, on a "
          "coordinator that "
          "hosts several (--serve)");
ABSL_FLAG(std::string, config, "", "submit, sweep: the run's config file");
ABSL_FLAG(std::string, name, "",
          "submit: the run's name; sweep: the runs' name prefix (default: the "
          "config's name)");
ABSL_FLAG(double, weight, 0,
          "submit, sweep: the runs' share of the fleet (0, 1000] (0: 1)");
ABSL_FLAG(int, priority, 0,
          "submit, sweep: runs of a higher priority are served first "
          "[-100, 100]");
ABSL_FLAG(bool, wait, false, "submit, sweep: wait until the runs end");

namespace mlin {

// sweep's --set values, in order (main takes them out of argv).
std::vector<std::string>& SetArgs() {
  static std::vector<std::string> sets;
  return sets;
}

namespace {

constexpr const char* kUsage =
    "usage: mlinctl [--coordinator=HOST:PORT] <command>\n"
    "  status                 one status line of the run\n"
    "  watch                  live progress until the run ends\n"
    "  champion --out=FILE    fetch the champion genome\n"
    "  workers                the workers and their state\n"
    "  (status, watch and champion take --run=NAME on a coordinator that\n"
    "   hosts several runs: mlin_coordinator --serve)\n"
    "  submit --config=F [--name=N] [--weight=W] [--priority=P] [--wait]\n"
    "                         submit a run to a --serve coordinator\n"
    "  sweep --config=F[,G...] --seeds=1-5 [--set field=v1,v2 ...] [--wait]\n"
    "                         submit the grid; runs named by coordinates\n"
    "  runs                   the runs: state, generation, best, slots, ETA\n"
    "  cancel --run=NAME      stop a run (its last checkpoint stays)\n"
    "  pause --run=NAME, resume --run=NAME\n"
    "                         hold a run between generations, or go on\n"
    "  adapt --method=M [--genome=FILE] [--protocol=P] [--json]\n"
    "                         the adaptation test of Tables 1-2 (local "
    "threads)\n"
    "  adapt --all --genome=F --no_instinct_genome=G [--protocol=both]\n"
    "  trajectories --genome=F [--method=M] --out=F.json\n"
    "                         exploration and deterministic paths, four goals\n"
    "  arrows --genome=F [--grid=N] --out=F.json\n"
    "  health                 exit 0 if the server at --coordinator (any mlin\n"
    "                         server: coordinator or worker) is SERVING\n"
    "                         the modulated instinct action a_i*(1-s) on a "
    "grid\n";

std::string StatusLine(const v1::RunStatus& s) {
  std::string line = absl::StrFormat(
      "%s: %s, generation %d/%d, %d/%d evaluated, %lld evaluations (%.1f/s), "
      "workers up %d, retries %lld",
      s.run_name(), RunStateName(s.state()),
      std::min(s.generation(), s.generations_total()), s.generations_total(),
      s.generation_done(), s.population(),
      static_cast<long long>(s.evaluations_done()), s.evaluations_per_second(),
      s.workers_up(), static_cast<long long>(s.retries()));
  if (s.verifications() > 0 || s.mismatches() > 0) {
    absl::StrAppendFormat(&line, ", verified %lld (mismatches %lld)",
                          static_cast<long long>(s.verifications()),
                          static_cast<long long>(s.mismatches()));
  }
  if (s.lineage_jobs() > 0) {
    absl::StrAppendFormat(
        &line, ", lineage jobs %lld (%.2f mutations replayed each, %.0f B/job)",
        static_cast<long long>(s.lineage_jobs()),
        static_cast<double>(s.mutations_replayed()) / s.lineage_jobs(),
        s.wire_bytes_per_job());
  }
  if (s.has_last()) {
    absl::StrAppendFormat(
        &line,
        "; last generation %d: best %.3f (distance %.3f, violations %d) "
        "mean %.3f",
        s.last().generation(), s.last().best(), s.last().best_eval_return(),
        s.last().best_violations(), s.last().mean());
  }
  if (s.eta_seconds() > 0)
    absl::StrAppendFormat(&line, "; ETA %.0f s", s.eta_seconds());
  if (!s.message().empty()) absl::StrAppend(&line, "; ", s.message());
  if (!s.warning().empty() && s.warning() != s.message())
    absl::StrAppend(&line, "; warning: ", s.warning());
  return line;
}

std::string GenerationLine(const v1::GenerationSummary& g) {
  return absl::StrFormat(
      "generation %4d  best %9.3f  distance %8.3f  violations %4d  mean %9.3f  "
      "median %9.3f  %.1f s",
      g.generation(), g.best(), g.best_eval_return(), g.best_violations(),
      g.mean(), g.median(), g.seconds());
}

// The flags of the commands that talk to a server, read when the struct is
// made (once, in Main).
struct CtlFlags {
  std::string coordinator = absl::GetFlag(FLAGS_coordinator),
              out = absl::GetFlag(FLAGS_out), run = absl::GetFlag(FLAGS_run);
  double timeout_s = absl::GetFlag(FLAGS_timeout_s);
};

// --timeout_s as a deadline in whole milliseconds (NaN fails the check).
absl::Status ValidateCtlFlags(const CtlFlags& f) {
  if (!(f.timeout_s >= 0.001 && f.timeout_s <= 86400)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--timeout_s=%g is out of range [0.001, 86400]", f.timeout_s));
  }
  return absl::OkStatus();
}

std::chrono::system_clock::time_point Deadline(const CtlFlags& f) {
  return std::chrono::system_clock::now() +
         std::chrono::milliseconds(static_cast<int>(1000 * f.timeout_s));
}

// A context with --timeout_s's deadline, for one call (the temporary lives
// through the call's full expression).
std::unique_ptr<grpc::ClientContext> Context(const CtlFlags& f) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(Deadline(f));
  return ctx;
}

int Unreachable(const std::string& address, const grpc::Status& st) {
  if (st.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
    std::fprintf(stderr,
                 "mlinctl: %s answers, but is not an mlin coordinator (it "
                 "does not serve mlin.v1.Coordinator; a worker? use `mlinctl "
                 "health` for workers)\n",
                 address.c_str());
    return 1;
  }
  std::string why = st.error_message();
  if (why.empty()) why = absl::StrCat("gRPC status ", st.error_code());
  if (st.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED ||
      st.error_code() == grpc::StatusCode::UNAVAILABLE) {
    absl::StrAppend(
        &why,
        TlsEnabled()
            ? " (TLS is on: does the coordinator use the same CA, and do its "
              "certificates carry --tls_server_name?)"
            : " (if the coordinator runs with mutual TLS, pass --tls_cert, "
              "--tls_key and --tls_ca)");
  }
  std::fprintf(stderr, "mlinctl: cannot reach the coordinator at %s: %s\n",
               address.c_str(), why.c_str());
  return 1;
}

AnalysisOptions Analysis() {
  AnalysisOptions o;
  o.method = absl::GetFlag(FLAGS_method);
  o.protocol = absl::GetFlag(FLAGS_protocol);
  o.genome = absl::GetFlag(FLAGS_genome);
  o.no_instinct_genome = absl::GetFlag(FLAGS_no_instinct_genome);
  o.all = absl::GetFlag(FLAGS_all);
  o.json = absl::GetFlag(FLAGS_json);
  o.repetitions = absl::GetFlag(FLAGS_repetitions);
  o.steps = absl::GetFlag(FLAGS_steps);
  o.seed = absl::GetFlag(FLAGS_seed);
  // A count here (out of range, or not a number: refused, naming --seeds).
  if (!absl::SimpleAtoi(absl::GetFlag(FLAGS_seeds), &o.seeds)) o.seeds = -1;
  for (absl::string_view w :
       absl::StrSplit(absl::GetFlag(FLAGS_workers), ',', absl::SkipEmpty())) {
    o.workers.emplace_back(w);
  }
  o.threads = absl::GetFlag(FLAGS_threads);
  o.no_hazards = absl::GetFlag(FLAGS_no_hazards);
  o.updates = absl::GetFlag(FLAGS_updates);
  o.env = absl::GetFlag(FLAGS_env);
  o.instinct_removed_full = absl::GetFlag(FLAGS_instinct_removed_full);
  o.out = absl::GetFlag(FLAGS_out);
  o.grid = absl::GetFlag(FLAGS_grid);
  return o;
}

int Health(const CtlFlags& f, const std::shared_ptr<grpc::Channel>& channel) {
  auto health = grpc::health::v1::Health::NewStub(channel);
  grpc::health::v1::HealthCheckResponse resp;
  grpc::Status st = health->Check(
      Context(f).get(), grpc::health::v1::HealthCheckRequest(), &resp);
  if (st.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
    std::fprintf(stderr,
                 "mlinctl: %s answers, but serves no grpc.health.v1.Health "
                 "(not an mlin server?)\n",
                 f.coordinator.c_str());
    return 1;
  }
  if (!st.ok()) return Unreachable(f.coordinator, st);
  const bool serving =
      resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
  std::printf("%s: %s\n", f.coordinator.c_str(),
              serving ? "SERVING" : "NOT_SERVING");
  return serving ? 0 : 1;
}

int Status(const CtlFlags& f, v1::Coordinator::Stub* stub) {
  v1::RunStatus s;
  v1::StatusRequest req;
  req.set_run(f.run);
  grpc::Status st = stub->GetStatus(Context(f).get(), req, &s);
  if (!st.ok()) return Unreachable(f.coordinator, st);
  std::printf("%s\n", StatusLine(s).c_str());
  return 0;
}

int Workers(const CtlFlags& f, v1::Coordinator::Stub* stub) {
  v1::WorkerList list;
  grpc::Status st =
      stub->ListWorkers(Context(f).get(), v1::WorkersRequest(), &list);
  if (!st.ok()) return Unreachable(f.coordinator, st);
  // batches: "stream" (one EvaluateStream) or "calls" (an Evaluate each);
  // s/genome: its measured time per genome ("-" until timed).
  std::printf("%-28s %-11s %8s %9s %11s %8s %7s %9s  %s\n", "worker", "state",
              "capacity", "in_flight", "evaluations", "failures", "batches",
              "s/genome", "note");
  for (const v1::WorkerStatus& w : list.workers()) {
    const std::string state =
        !w.state().empty() ? w.state() : (w.up() ? "up" : "down");
    const std::string timed =
        w.seconds_per_genome() > 0
            ? absl::StrFormat("%.4f", w.seconds_per_genome())
            : std::string("-");
    std::printf("%-28s %-11s %8d %9d %11lld %8lld %7s %9s  %s\n",
                w.address().c_str(), state.c_str(), w.capacity(), w.in_flight(),
                static_cast<long long>(w.evaluations()),
                static_cast<long long>(w.failures()),
                w.streaming() ? "stream" : "calls", timed.c_str(),
                w.note().c_str());
  }
  return 0;
}

int Champion(const CtlFlags& f, grpc::Channel* channel,
             v1::Coordinator::Stub* stub) {
  if (f.out.empty()) {
    std::fprintf(stderr, "mlinctl champion: --out=FILE is required\n");
    return 2;
  }
  v1::Champion c;
  v1::ChampionRequest req;
  req.set_run(f.run);
  grpc::Status st = stub->GetChampion(Context(f).get(), req, &c);
  if (st.error_code() == grpc::StatusCode::UNAVAILABLE &&
      channel->GetState(false) == GRPC_CHANNEL_READY) {
    std::fprintf(stderr, "mlinctl: %s\n", st.error_message().c_str());
    return 1;
  }
  if (!st.ok()) return Unreachable(f.coordinator, st);
  std::ofstream out(f.out, std::ios::binary);
  out << c.genome();
  if (!out) {
    std::fprintf(stderr, "mlinctl: cannot write %s\n", f.out.c_str());
    return 1;
  }
  std::printf(
      "champion of generation %d (fitness %.4f) written to %s (%zu bytes)\n",
      c.generation(), c.fitness(), f.out.c_str(), c.genome().size());
  return 0;
}

// Live progress: a line per generation, and on a terminal a progress bar
// of the generation in flight.
int Watch(const CtlFlags& f, v1::Coordinator::Stub* stub) {
  grpc::ClientContext ctx;  // no deadline: a watch lasts the run
  v1::WatchRequest req;
  req.set_run(f.run);
  auto reader = stub->Watch(&ctx, req);
  v1::RunStatus s;
  int last_printed = -1;
  const bool tty = isatty(fileno(stdout));
  bool bar_open = false;
  v1::RunState state = v1::RUN_STATE_UNSPECIFIED;
  while (reader->Read(&s)) {
    state = s.state();
    if (s.has_last() && s.last().generation() > last_printed) {
      if (bar_open) std::printf("\r\033[K");
      bar_open = false;
      std::printf("%s\n", GenerationLine(s.last()).c_str());
      last_printed = s.last().generation();
    }
    if (tty && s.state() == v1::RUN_STATE_RUNNING && s.population() > 0) {
      const int width = 30;
      const int filled = width * s.generation_done() / s.population();
      std::printf(
          "\r\033[Kgeneration %d/%d [%s%s] %d/%d  %.1f eval/s  ETA %.0f s",
          s.generation(), s.generations_total(),
          std::string(filled, '#').c_str(),
          std::string(width - filled, '.').c_str(), s.generation_done(),
          s.population(), s.evaluations_per_second(), s.eta_seconds());
      bar_open = true;
    }
    std::fflush(stdout);
  }
  if (bar_open) std::printf("\n");
  grpc::Status st = reader->Finish();
  if (!st.ok() && state == v1::RUN_STATE_UNSPECIFIED)
    return Unreachable(f.coordinator, st);
  std::printf("%s\n", StatusLine(s).c_str());
  if (state != v1::RUN_STATE_FINISHED && state != v1::RUN_STATE_FAILED &&
      state != v1::RUN_STATE_CANCELLED) {
    std::fprintf(
        stderr,
        "mlinctl: lost the coordinator at %s before the run ended%s%s\n",
        f.coordinator.c_str(), st.ok() ? "" : ": ", st.error_message().c_str());
    return 1;
  }
  return state == v1::RUN_STATE_FAILED ? 1 : 0;
}

// The commands that talk to a server at --coordinator, once connected.
int RunServerCommand(const std::string& command, const CtlFlags& f) {
  auto channel = MakeChannel(f.coordinator, 16 * 1024 * 1024);
  if (!channel->WaitForConnected(Deadline(f))) {
    // No connection: nothing listens there, or a TLS handshake failed (a
    // plaintext client at a TLS server, or certificates of another CA).
    std::fprintf(stderr,
                 "mlinctl: cannot reach the coordinator at %s: no connection "
                 "within %.0f s (%s)\n",
                 f.coordinator.c_str(), f.timeout_s,
                 TlsEnabled()
                     ? "is it running, with a certificate from the same CA "
                       "and --tls_server_name?"
                     : "is it running? if it uses mutual TLS, pass "
                       "--tls_cert, --tls_key and --tls_ca");
    return 1;
  }
  if (command == "health") return Health(f, channel);
  auto stub = v1::Coordinator::NewStub(channel);
  if (command == "status") return Status(f, stub.get());
  if (command == "workers") return Workers(f, stub.get());
  if (command == "champion") return Champion(f, channel.get(), stub.get());
  if (command == "watch") return Watch(f, stub.get());
  RunsFlags r;
  r.coordinator = f.coordinator;
  r.config = absl::GetFlag(FLAGS_config);
  r.name = absl::GetFlag(FLAGS_name);
  r.run = f.run;
  r.weight = absl::GetFlag(FLAGS_weight);
  r.priority = absl::GetFlag(FLAGS_priority);
  r.seeds = absl::GetFlag(FLAGS_seeds);
  r.sets = SetArgs();
  r.wait = absl::GetFlag(FLAGS_wait);
  r.context = [&f] { return Context(f); };
  if (command == "submit") return SubmitCommand(r, stub.get());
  if (command == "sweep") return SweepCommand(r, stub.get());
  if (command == "runs") return RunsCommand(r, stub.get());
  if (command == "pause") return PauseCommand(r, stub.get(), true);
  if (command == "resume") return PauseCommand(r, stub.get(), false);
  return CancelCommand(r, stub.get());
}

// Exit codes: 2 for a usage error (an unknown command, a flag out of
// range), 1 for a failure, 0 for success.
int Main(const std::string& command) {
  if (absl::Status st = ConfigureTlsFromFlags(); !st.ok()) {
    std::fprintf(stderr, "mlinctl: %s\n", std::string(st.message()).c_str());
    return 2;
  }
  const int steps = absl::GetFlag(FLAGS_steps);
  if (command == "adapt") {
    AnalysisOptions o = Analysis();
    if (o.seeds < 1 || o.seeds > 1000) {
      std::fprintf(stderr,
                   "mlinctl: --seeds=%s: adapt takes a count in [1, 1000]\n",
                   absl::GetFlag(FLAGS_seeds).c_str());
      return 2;
    }
    o.steps = steps == 0 ? 4000 : steps;
    return RunAdapt(o);
  }
  if (command == "trajectories") {
    AnalysisOptions o = Analysis();
    o.steps = steps == 0 ? 2000 : steps;
    return RunTrajectories(o);
  }
  if (command == "arrows") return RunArrows(Analysis());
  const std::set<std::string> server_commands = {
      "health", "status", "workers", "champion", "watch", "submit",
      "sweep",  "runs",   "cancel",  "pause",    "resume"};
  if (!server_commands.count(command)) {
    std::fprintf(stderr, "mlinctl: unknown command '%s'\n%s", command.c_str(),
                 kUsage);
    return 2;
  }
  const CtlFlags flags;
  if (absl::Status st = ValidateCtlFlags(flags); !st.ok()) {
    std::fprintf(stderr, "mlinctl: %s\n", std::string(st.message()).c_str());
    return 2;
  }
  return RunServerCommand(command, flags);
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(mlin::kUsage);
  // --set may be given many times (sweep): taken out before the flags are
  // parsed, in order.
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--set" && i + 1 < argc) {
      mlin::SetArgs().push_back(argv[++i]);
    } else if (a.rfind("--set=", 0) == 0) {
      mlin::SetArgs().push_back(a.substr(6));
    } else {
      rest.push_back(argv[i]);
    }
  }
  std::vector<char*> args =
      mlin::ParseFlags(static_cast<int>(rest.size()), rest.data());
  if (args.size() != 2) {
    std::fprintf(stderr, "%s", mlin::kUsage);
    return 2;
  }
  return mlin::Main(args[1]);
}
