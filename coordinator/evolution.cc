#include "coordinator/evolution.h"

#include <sys/resource.h>
#include <time.h>

#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "coordinator/ancestry.h"
#include "coordinator/crash_points.h"
#include "glog/logging.h"

namespace mlin {

void RunMonitor::Update(const std::function<void(v1::RunStatus*)>& f) {
  absl::MutexLock lock(&mu_);
  f(&status_);
  ++version_;
}

v1::RunStatus RunMonitor::Status() const {
  v1::RunStatus s;
  {
    absl::MutexLock lock(&mu_);
    s = status_;
  }
  // Outside mu_: the evaluator takes its own lock, and the evaluation thread
  // holds that one while it publishes progress here. Under evaluator_mu_,
  // which nothing takes while holding the evaluator's: the evaluator is not
  // freed while it is read (SetEvaluator).
  absl::MutexLock lock(&evaluator_mu_);
  if (const PopulationEvaluator* e = evaluator_) {
    s.set_workers_up(e->WorkersUp());
    EvaluatorCounters k;
    e->Counters(&k);
    s.set_lineage_jobs(k.lineage_jobs);
    s.set_mutations_replayed(k.mutations_replayed);
    if (k.wire_jobs > 0) {
      s.set_wire_bytes_per_job(static_cast<double>(k.wire_bytes) / k.wire_jobs);
    }
    for (double b : kLatencyBoundsSeconds) s.add_latency_bounds_seconds(b);
    for (int64_t c : k.latency.counts) s.add_latency_counts(c);
    s.set_latency_sum_seconds(k.latency.sum_seconds);
    if (s.state() == v1::RUN_STATE_RUNNING) {
      if (std::string note = e->Note(); !note.empty()) s.set_message(note);
    }
  }
  return s;
}

uint64_t RunMonitor::WaitForChange(uint64_t seen,
                                   std::chrono::milliseconds timeout) const {
  absl::MutexLock lock(&mu_);
  auto changed = [this, seen]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return version_ != seen;
  };
  mu_.AwaitWithTimeout(absl::Condition(&changed),
                       absl::Milliseconds(timeout.count()));
  return version_;
}

uint64_t RunMonitor::version() const {
  absl::MutexLock lock(&mu_);
  return version_;
}

void RunMonitor::SetChampion(const v1::Champion& c) {
  absl::MutexLock lock(&mu_);
  champion_ = c;
  has_champion_ = true;
}

bool RunMonitor::Champion(v1::Champion* out) const {
  absl::MutexLock lock(&mu_);
  if (!has_champion_) return false;
  *out = champion_;
  return true;
}

void RunMonitor::SetEvaluator(const PopulationEvaluator* e) {
  absl::MutexLock lock(&evaluator_mu_);
  evaluator_ = e;
}

v1::WorkerList RunMonitor::Workers() const {
  // Held through the call: once SetEvaluator(nullptr) returns, nothing
  // reads the old evaluator, which may then be freed.
  absl::MutexLock lock(&evaluator_mu_);
  return evaluator_ ? evaluator_->Workers() : v1::WorkerList();
}

namespace {

// The calling thread's CPU (the dispatch thread's share of the above).
double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double ProcessCpuSeconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_utime.tv_sec + 1e-6 * ru.ru_utime.tv_usec + ru.ru_stime.tv_sec +
         1e-6 * ru.ru_stime.tv_usec;
}

std::string Num(double v) {
  if (!std::isfinite(v)) return "null";  // JSON has no NaN/Inf
  return absl::StrFormat("%.17g", v);
}

// A JSON string: quotes, backslashes and control characters escaped.
std::string Quoted(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
    } else if (c < 0x20) {
      absl::StrAppendFormat(&out, "\\u%04x", c);
    } else {
      out += static_cast<char>(c);
    }
  }
  return out + "\"";
}

}  // namespace

std::string MetricsJson(const GenerationMetrics& m) {
  return absl::StrCat(
      "{\"generation\":", m.generation, ",\"best\":", Num(m.fitness.best),
      ",\"mean\":", Num(m.fitness.mean), ",\"median\":", Num(m.fitness.median),
      ",\"sd\":", Num(m.fitness.sd), ",\"finite\":", m.fitness.finite,
      ",\"best_eval_return\":", Num(m.best_eval_return),
      ",\"best_violations\":", m.best_violations,
      ",\"best_slot\":", m.best_slot, ",\"best_reached\":", m.best_reached,
      ",\"sigma_m\":", Num(m.sigma_m), ",\"lr_best\":", Num(m.lr_best),
      ",\"lr_mean\":", Num(m.lr_mean), ",\"evaluations\":", m.evaluations,
      ",\"retries\":", m.retries, ",\"verifications\":", m.verifications,
      ",\"mismatches\":", m.mismatches, ",\"workers\":", m.workers,
      ",\"seconds\":", Num(m.seconds),
      m.warning.empty() ? "" : absl::StrCat(",\"warning\":", Quoted(m.warning)),
      "}");
}

namespace {

absl::Status BadCheckpoint(const std::string& what) {
  return absl::DataLossError(absl::StrCat("checkpoint: ", what));
}

// Each parent is another member of the generation: its own slot and its own
// history (every slot of a generation has its own init or step stream, and
// the elite is parents[0] only). A parent copied into another's place, even
// under a second ancestry entry, would have the copied one bred twice as
// often. Histories compare by lineage key (common/evolution/lineage.h), which
// two lineages share only when they are the same history. Equal parameters
// alone are legal: at evolution.mutation_sd = 0 every child is its parent's
// bits, under a history of its own.
absl::Status CheckParentsDistinct(
    const v1::Checkpoint& c,
    const std::vector<std::shared_ptr<const LineageNode>>& nodes) {
  std::map<decltype(LineageNode::key), int> by_history;
  std::map<int, int> by_slot;
  for (int i = 0; i < c.parents_size(); ++i) {
    const auto [history, new_history] = by_history.emplace(nodes[i]->key, i);
    if (!new_history) {
      const int j = history->second;
      const int li = c.parents(i).lineage(), lj = c.parents(j).lineage();
      return BadCheckpoint(absl::StrCat(
          "parents[", i, "] is a copy of parents[", j, "] (",
          li == lj ? absl::StrCat("both lineage = ", li)
                   : absl::StrCat("lineage = ", li,
                                  " repeats the history of lineage = ", lj),
          "): parents are distinct members of the generation"));
    }
    const auto [slot, new_slot] = by_slot.emplace(c.parents(i).slot(), i);
    if (!new_slot) {
      return BadCheckpoint(absl::StrCat(
          "parents[", i, "].slot = ", c.parents(i).slot(), " is parents[",
          slot->second,
          "]'s too: parents are distinct members of the generation"));
    }
  }
  return absl::OkStatus();
}

// The parents are in RankByFitness's order (common/evolution/ga.h): fitness
// descending, ties by slot ascending, NaN last; another order would change
// which parent each child is bred from. NaN is an honest result (believed
// from two workers), so NaN parents are legal at the end, where a generation
// with fewer finite genomes than parents puts them; above a number it is
// not. Slots are distinct (CheckParentsDistinct).
absl::Status CheckParentsRanked(const v1::Checkpoint& c) {
  for (int i = 1; i < c.parents_size(); ++i) {
    const v1::CheckpointGenome& above = c.parents(i - 1);
    const v1::CheckpointGenome& p = c.parents(i);
    const std::string field = absl::StrCat("parents[", i, "]");
    const std::string above_field = absl::StrCat("parents[", i - 1, "]");
    const bool nan_above = std::isnan(above.fitness());
    const bool nan = std::isnan(p.fitness());
    if (nan_above && !nan) {
      return BadCheckpoint(absl::StrCat(
          above_field, ".fitness = ", above.fitness(), " is above ", field,
          ".fitness = ", p.fitness(), ": NaN ranks last"));
    }
    if (!nan && p.fitness() > above.fitness()) {
      return BadCheckpoint(absl::StrCat(field, ".fitness = ", p.fitness(),
                                        " is above ", above_field,
                                        ".fitness = ", above.fitness(),
                                        ": parents must be ranked best first"));
    }
    const bool tie = nan ? nan_above : p.fitness() == above.fitness();
    if (tie && p.slot() < above.slot()) {
      return BadCheckpoint(
          absl::StrCat(field, ".slot = ", p.slot(), " is below ", above_field,
                       ".slot = ", above.slot(), " at equal fitness (",
                       p.fitness(), "): ties rank by slot ascending"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateCheckpoint(const v1::Checkpoint& c, const GaConfig& ga) {
  auto bad = [](const std::string& what) {
    return absl::DataLossError(absl::StrCat("checkpoint: ", what));
  };
  if (absl::Status st = CheckCheckpointFormat(c); !st.ok()) return st;
  if (c.generation() < 0 || c.generation() >= ga.generations) {
    return bad(absl::StrCat("generation = ", c.generation(),
                            " is out of range [0, ", ga.generations - 1,
                            "] (evolution.generations = ", ga.generations,
                            ")"));
  }
  if (c.parents_size() != ga.num_parents()) {
    return bad(absl::StrCat("parents has ", c.parents_size(),
                            " entries; the config has ", ga.num_parents(),
                            " parents"));
  }
  for (int i = 0; i < c.parents_size(); ++i) {
    const int slot = c.parents(i).slot();
    if (slot < 0 || slot >= ga.population) {
      return bad(absl::StrCat("parents[", i, "].slot = ", slot,
                              " is out of range [0, ", ga.population - 1, "]"));
    }
    if (std::isinf(c.parents(i).fitness())) {
      return bad(absl::StrCat("parents[", i, "].fitness is infinite"));
    }
  }
  // The lineages: the elite is copied bit for bit into every later
  // generation, so a value no worker would accept is refused here, by name.
  auto nodes = DecodeAncestry(c, ga.init.obs_dim);
  if (!nodes.ok()) return nodes.status();
  if (absl::Status st = CheckParentsDistinct(c, *nodes); !st.ok()) return st;
  if (absl::Status st = CheckParentsRanked(c); !st.ok()) return st;
  const int64_t want = static_cast<int64_t>(c.generation() + 1) * ga.population;
  if (c.evaluations_done() != want) {
    return bad(absl::StrCat("evaluations_done = ", c.evaluations_done(),
                            "; generation ", c.generation(), " at population ",
                            ga.population, " means ", want));
  }
  if (c.retries() < 0 || c.verifications() < 0 || c.mismatches() < 0) {
    return bad("retries, verifications and mismatches must be >= 0");
  }
  if (!std::isfinite(c.elapsed_seconds()) || c.elapsed_seconds() < 0) {
    return bad(absl::StrCat("elapsed_seconds = ", c.elapsed_seconds(),
                            " must be finite and >= 0"));
  }
  return absl::OkStatus();
}

EvolutionRun::EvolutionRun(Experiment experiment, RunStore* store,
                           PopulationEvaluator* evaluator, RunMonitor* monitor)
    : x_(std::move(experiment)),
      store_(store),
      evaluator_(evaluator),
      monitor_(monitor) {}

void EvolutionRun::Breed(
    int generation,
    const std::vector<std::shared_ptr<const LineageNode>>& parent_nodes,
    const std::vector<Genome>& parents,
    std::vector<std::shared_ptr<const LineageNode>>* nodes,
    std::vector<Genome>* population) const {
  // NextPopulation in two halves (common/evolution/lineage.h): the plan is
  // drawn here, the mutation only where the parameters are needed.
  const GaConfig& ga = x_.ga;
  std::vector<int> picks;
  *nodes = NextLineages(ga, x_.seed, generation, parent_nodes, &picks);
  std::vector<Genome> next;
  if (!parents.empty()) {
    next.reserve(ga.population);
    next.push_back(parents[0]);  // the elite, bit for bit
    for (int slot = 1; slot < ga.population; ++slot) {
      next.push_back(parents[picks[slot]]);
      ApplyStep((*nodes)[slot]->step, ga.init.initial_learning_rate,
                &next.back());
    }
  }
  *population = std::move(next);
}

struct EvolutionRun::Loop {
  int first_generation = 0;
  int64_t evaluations = 0;
  // The run's totals before this process (a resumed checkpoint's).
  int64_t retries_before = 0;
  int64_t verifications_before = 0, mismatches_before = 0;
  double elapsed_before = 0;
  // RunStatus.warning: the checkpoint's, then the evaluator's newest (each
  // new one appended), for the rest of the run.
  std::string warning;
  // The population as lineages, always; as parameters only when the
  // evaluator needs them (local threads).
  bool materialize = false;
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  std::vector<Genome> population;
  std::vector<GenomeResult> results;
  std::chrono::steady_clock::time_point run_start;
  int64_t process_start_evaluations = 0;
  double gen_seconds_sum = 0;
  int gens_timed = 0;
  double cpu_before = 0, thread_before = 0;
  double breed_cpu = 0;           // the last Breed's thread CPU
  double checkpoint_seconds = 0;  // the last checkpoint's write
  int64_t checkpoint_bytes = 0;
};

absl::Status EvolutionRun::Run(const v1::Checkpoint* resume_from) {
  const GaConfig& ga = x_.ga;
  Loop loop;
  loop.materialize = evaluator_->NeedsGenomes();
  if (absl::Status st = Start(resume_from, &loop); !st.ok()) return st;
  monitor_->Update([&](v1::RunStatus* s) {
    s->set_run_name(x_.name);
    s->set_state(v1::RUN_STATE_RUNNING);
    s->set_generations_total(ga.generations);
    s->set_population(ga.population);
    s->set_generation(loop.first_generation);
    s->set_evaluations_done(loop.evaluations);
    // The run's totals so far, so a resumed run's counters do not drop.
    s->set_retries(loop.retries_before);
    s->set_verifications(loop.verifications_before);
    s->set_mismatches(loop.mismatches_before);
    s->set_warning(loop.warning);
  });
  loop.run_start = std::chrono::steady_clock::now();
  loop.process_start_evaluations = loop.evaluations;
  loop.cpu_before = ProcessCpuSeconds();
  loop.thread_before = ThreadCpuSeconds();
  for (int g = loop.first_generation; g < ga.generations; ++g) {
    if (absl::Status st = Step(g, &loop); !st.ok()) return st;
  }
  monitor_->Update([&](v1::RunStatus* s) {
    s->set_state(v1::RUN_STATE_FINISHED);
    s->set_generation(ga.generations);
    s->set_eta_seconds(0);
    s->set_message("finished");
    s->set_warning(loop.warning);
  });
  return absl::OkStatus();
}

absl::Status EvolutionRun::Start(const v1::Checkpoint* resume_from,
                                 Loop* loop) {
  const GaConfig& ga = x_.ga;
  if (!resume_from) {
    // A fresh start owns the run dir: drop metrics a crashed earlier attempt
    // left before its first checkpoint.
    if (absl::Status st = store_->TruncateMetricsAfter(-1); !st.ok()) return st;
    for (int i = 0; i < ga.population; ++i) {
      loop->nodes.push_back(LineageNode::Root(InitOf(ga, x_.seed, i)));
      if (loop->materialize) {
        loop->population.push_back(InitialGenome(ga, x_.seed, i));
      }
    }
    return absl::OkStatus();
  }
  const v1::Checkpoint& c = *resume_from;
  if (absl::Status st = ValidateCheckpoint(c, ga); !st.ok()) return st;
  auto parent_nodes = DecodeAncestry(c, ga.init.obs_dim);
  if (!parent_nodes.ok()) return parent_nodes.status();
  std::vector<Genome> parents;
  if (loop->materialize) {
    // Rebuilt once, shared history from a cache; every stored hash checked.
    GenomeCache cache(int64_t{64} << 20);
    for (const auto& n : *parent_nodes) {
      auto g = BuildLineage(Flatten(*n), &cache, nullptr);
      if (!g.ok()) {
        return absl::DataLossError(
            absl::StrCat("checkpoint: ", g.status().message()));
      }
      parents.push_back(**g);
    }
  }
  loop->first_generation = c.generation() + 1;
  Breed(c.generation(), *parent_nodes, parents, &loop->nodes,
        &loop->population);
  loop->evaluations = c.evaluations_done();
  loop->retries_before = c.retries();
  loop->verifications_before = c.verifications();
  loop->mismatches_before = c.mismatches();
  loop->elapsed_before = c.elapsed_seconds();
  loop->warning = c.warning();
  if (absl::Status st = store_->TruncateMetricsAfter(c.generation());
      !st.ok()) {
    return st;
  }
  LOG(INFO) << "resuming after generation " << c.generation();
  return absl::OkStatus();
}

namespace {

// Each result's fitness, and what was evaluated made part of its lineage
// (the elite's was known, and the evaluator checked the answer against it).
absl::Status AcceptResults(
    const std::vector<std::shared_ptr<const LineageNode>>& nodes,
    const std::vector<GenomeResult>& results, std::vector<double>* fitness) {
  const int n_slots = static_cast<int>(nodes.size());
  fitness->resize(n_slots);
  for (int i = 0; i < n_slots; ++i) {
    (*fitness)[i] = results[i].fitness;
    const LineageNode& n = *nodes[i];
    if (!n.built) {
      n.built = true;
      n.learning_rate = results[i].learning_rate;
      n.param_hash = results[i].param_hash;
    } else if (n.param_hash != results[i].param_hash) {
      return absl::DataLossError(absl::StrFormat(
          "slot %d: the evaluated genome's param_hash %016x is not its "
          "lineage's %016x",
          i, results[i].param_hash, n.param_hash));
    } else if (!(n.learning_rate == results[i].learning_rate)) {
      return absl::DataLossError(absl::StrFormat(
          "slot %d: the evaluated genome's learning_rate %.17g is not its "
          "lineage's %.17g (param_hash %016x agrees)",
          i, results[i].learning_rate, n.learning_rate, n.param_hash));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status EvolutionRun::Step(int g, Loop* loop) {
  const GaConfig& ga = x_.ga;
  const auto t0 = std::chrono::steady_clock::now();
  double eval_cpu = 0;
  if (absl::Status st = Evaluate(g, loop, &eval_cpu); !st.ok()) return st;
  loop->evaluations += ga.population;
  std::vector<double> fitness;
  if (absl::Status st = AcceptResults(loop->nodes, loop->results, &fitness);
      !st.ok()) {
    return st;
  }
  const std::vector<int> order = RankByFitness(fitness);
  const GenerationMetrics m = Summarise(g, fitness, order[0], t0, loop);
  auto best_genome = SaveResults(g, m, *loop);
  if (!best_genome.ok()) return best_genome.status();
  std::vector<std::shared_ptr<const LineageNode>> parent_nodes;
  std::vector<Genome> parents;
  if (absl::Status st =
          SaveCheckpoint(g, m, fitness, order, loop, &parent_nodes, &parents);
      !st.ok()) {
    return st;
  }
  CrashPoint(g, "checkpointed");
  if (on_generation_) on_generation_(m);
  Publish(g, m, fitness[order[0]], **best_genome, loop);
  const double thread_now = LogGeneration(g, m, eval_cpu, loop);
  loop->breed_cpu = 0;
  if (g + 1 < ga.generations) {
    Breed(g, parent_nodes, parents, &loop->nodes, &loop->population);
    loop->breed_cpu = ThreadCpuSeconds() - thread_now;
  }
  return absl::OkStatus();
}

absl::Status EvolutionRun::Evaluate(int g, Loop* loop, double* eval_cpu) {
  using Clock = std::chrono::steady_clock;
  const GaConfig& ga = x_.ga;
  const int P = ga.population;
  std::vector<EvalJob> jobs(P);
  const std::vector<bool> verify =
      SlotsToVerify(verify_fraction_, x_.seed, g, P);
  for (int i = 0; i < P; ++i) {
    jobs[i].slot = i;
    jobs[i].genome = loop->materialize ? &loop->population[i] : nullptr;
    jobs[i].lineage = loop->nodes[i].get();
    jobs[i].tasks = TasksFor(ga, x_.seed, g, i);
    jobs[i].verify = verify[i];
  }
  CrashPointAtCount(g, 0);
  monitor_->Update([&](v1::RunStatus* s) {
    s->set_generation(g);
    s->set_generation_done(0);
  });
  const int64_t evals_at_start = loop->evaluations;
  const double eval_start = ThreadCpuSeconds();
  absl::Status st =
      evaluator_->EvaluateAll(jobs, &loop->results, [&](int done) {
        CrashPointAtCount(g, done);
        monitor_->Update([&](v1::RunStatus* s) {
          s->set_generation_done(done);
          s->set_evaluations_done(evals_at_start + done);
          const double el =
              std::chrono::duration<double>(Clock::now() - loop->run_start)
                  .count();
          const double done_total = static_cast<double>(
              evals_at_start - loop->process_start_evaluations + done);
          if (el > 0) s->set_evaluations_per_second(done_total / el);
          const double remaining =
              static_cast<double>(ga.generations - g) * P - done;
          if (s->evaluations_per_second() > 0) {
            s->set_eta_seconds(remaining / s->evaluations_per_second());
          }
        });
      });
  if (!st.ok()) return st;
  *eval_cpu = ThreadCpuSeconds() - eval_start;
  return absl::OkStatus();
}

GenerationMetrics EvolutionRun::Summarise(
    int g, const std::vector<double>& fitness, int best,
    std::chrono::steady_clock::time_point t0, Loop* loop) const {
  const std::vector<GenomeResult>& results = loop->results;
  GenerationMetrics m;
  m.generation = g;
  m.fitness = SummariseFitness(fitness);
  m.best_slot = best;
  for (const TaskResult& t : results[best].tasks) {
    m.best_eval_return += t.eval_return;
    m.best_violations += t.violations;
    m.best_reached += t.reached;
  }
  m.sigma_m = MutationSd(x_.ga, g);
  m.lr_best = results[best].learning_rate;
  for (const GenomeResult& r : results) m.lr_mean += r.learning_rate;
  m.lr_mean /= x_.ga.population;
  m.evaluations = loop->evaluations;
  m.retries = loop->retries_before + evaluator_->Retries();
  m.verifications = loop->verifications_before + evaluator_->Verifications();
  m.mismatches = loop->mismatches_before + evaluator_->Mismatches();
  m.workers = evaluator_->WorkersUp();
  m.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  std::string& warning = loop->warning;
  if (const std::string w = evaluator_->Warning();
      !w.empty() && warning.find(w) == std::string::npos) {
    warning = warning.empty() ? w : absl::StrCat(warning, "; ", w);
  }
  m.warning = warning;
  return m;
}

absl::StatusOr<std::shared_ptr<const Genome>> EvolutionRun::SaveResults(
    int g, const GenerationMetrics& m, const Loop& loop) {
  // Order matters for crash safety: metrics and genomes first, then the
  // checkpoint that makes them part of the run (a resume drops metrics
  // lines past its checkpoint and rewrites them identically).
  if (absl::Status st = store_->AppendMetrics(MetricsJson(m)); !st.ok()) {
    return st;
  }
  CrashPoint(g, "metrics");
  const int best = m.best_slot;
  std::shared_ptr<const Genome> best_genome;
  if (loop.materialize) {
    best_genome = std::make_shared<Genome>(loop.population[best]);
  } else {
    // Rebuilt from its lineage (its parent, usually the last champion or
    // a parent of it, is cached), its stored hash checked.
    FlatLineage flat = Flatten(*loop.nodes[best]);
    if (unchecked_champion_) flat.hash_known = flat.parent_hash_known = false;
    auto built = BuildLineage(flat, &champion_cache_, nullptr);
    if (!built.ok()) return built.status();
    best_genome = *std::move(built);
  }
  if (g % x_.ga.keep_best_every == 0 || g == x_.ga.generations - 1) {
    if (absl::Status st = store_->SaveBest(g, *best_genome); !st.ok()) {
      return st;
    }
  }
  if (absl::Status st = store_->SaveChampion(*best_genome); !st.ok()) {
    return st;
  }
  return best_genome;
}

absl::Status EvolutionRun::SaveCheckpoint(
    int g, const GenerationMetrics& m, const std::vector<double>& fitness,
    const std::vector<int>& order, Loop* loop,
    std::vector<std::shared_ptr<const LineageNode>>* parent_nodes,
    std::vector<Genome>* parents) {
  using Clock = std::chrono::steady_clock;
  v1::Checkpoint ckpt;
  *ckpt.mutable_config() = x_.proto;
  ckpt.set_generation(g);
  for (int r = 0; r < x_.ga.num_parents(); ++r) {
    v1::CheckpointGenome* cg = ckpt.add_parents();
    cg->set_fitness(fitness[order[r]]);
    cg->set_slot(order[r]);
    parent_nodes->push_back(loop->nodes[order[r]]);
    if (loop->materialize) {
      parents->push_back(std::move(loop->population[order[r]]));
    }
  }
  EncodeAncestry(*parent_nodes, &ckpt);
  ckpt.set_evaluations_done(loop->evaluations);
  ckpt.set_retries(m.retries);
  ckpt.set_verifications(m.verifications);
  ckpt.set_mismatches(m.mismatches);
  ckpt.set_warning(loop->warning);
  ckpt.set_elapsed_seconds(
      loop->elapsed_before +
      std::chrono::duration<double>(Clock::now() - loop->run_start).count());
  const auto ckpt_start = Clock::now();
  if (absl::Status st = store_->SaveCheckpoint(ckpt); !st.ok()) return st;
  loop->checkpoint_seconds =
      std::chrono::duration<double>(Clock::now() - ckpt_start).count();
  loop->checkpoint_bytes = static_cast<int64_t>(ckpt.ByteSizeLong());
  return absl::OkStatus();
}

void EvolutionRun::Publish(int g, const GenerationMetrics& m,
                           double best_fitness, const Genome& best_genome,
                           Loop* loop) {
  v1::Champion champion;
  champion.set_generation(g);
  champion.set_fitness(best_fitness);
  champion.set_genome(SerializeGenome(best_genome));
  monitor_->SetChampion(champion);
  loop->gen_seconds_sum += m.seconds;
  ++loop->gens_timed;
  monitor_->Update([&](v1::RunStatus* s) {
    v1::GenerationSummary* last = s->mutable_last();
    last->set_generation(g);
    last->set_best(m.fitness.best);
    last->set_mean(m.fitness.mean);
    last->set_median(m.fitness.median);
    last->set_sd(m.fitness.sd);
    last->set_best_eval_return(m.best_eval_return);
    last->set_best_violations(m.best_violations);
    last->set_seconds(m.seconds);
    s->set_retries(m.retries);
    s->set_verifications(m.verifications);
    s->set_mismatches(m.mismatches);
    s->set_warning(loop->warning);
    s->set_evaluations_done(loop->evaluations);
    s->set_eta_seconds((x_.ga.generations - 1 - g) * loop->gen_seconds_sum /
                       loop->gens_timed);
    s->set_checkpoints_written(s->checkpoints_written() + 1);
    s->set_checkpoint_seconds_total(s->checkpoint_seconds_total() +
                                    loop->checkpoint_seconds);
    s->set_checkpoint_bytes(loop->checkpoint_bytes);
  });
}

double EvolutionRun::LogGeneration(int g, const GenerationMetrics& m,
                                   double eval_cpu, Loop* loop) const {
  // The coordinator's own CPU over the last loop (breeding, dispatch,
  // checking, checkpoint): what bounds how many workers one can feed.
  // The dispatch thread's part of it: breeding (the previous loop's),
  // EvaluateAll, and the rest (ranking, metrics, champion, checkpoint);
  // the remainder is gRPC's own threads (polling, sends).
  const double cpu_now = ProcessCpuSeconds();
  const double thread_now = ThreadCpuSeconds();
  LOG(INFO) << absl::StrFormat(
      "generation %d: best %.3f (%s %.3f, violations %d) mean %.3f "
      "sigma_m %.5f, %.1f s, coordinator cpu %.3f s (dispatch thread: "
      "breed %.3f, evaluate %.3f, other %.3f)",
      g, m.fitness.best,
      // The navigation task's evaluation return is minus the distance
      // walked from the goal; another environment's is its own return.
      x_.lifetime.env_kind == EnvKind::kNav2d ? "distance" : "return",
      m.best_eval_return, m.best_violations, m.fitness.mean, m.sigma_m,
      m.seconds, cpu_now - loop->cpu_before, loop->breed_cpu, eval_cpu,
      thread_now - loop->thread_before - loop->breed_cpu - eval_cpu);
  loop->cpu_before = cpu_now;
  loop->thread_before = thread_now;
  return thread_now;
}

}  // namespace mlin
