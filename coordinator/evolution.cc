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
  const PopulationEvaluator* e;
  v1::RunStatus s;
  {
    absl::MutexLock lock(&mu_);
    s = status_;
    e = evaluator_;
  }
  // Outside mu_: the evaluator takes its own lock, and the evaluation thread
  // holds that one while it publishes progress here.
  if (e) {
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
  absl::MutexLock lock(&mu_);
  evaluator_ = e;
}

v1::WorkerList RunMonitor::Workers() const {
  const PopulationEvaluator* e;
  {
    absl::MutexLock lock(&mu_);
    e = evaluator_;
  }
  return e ? e->Workers() : v1::WorkerList();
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

absl::Status EvolutionRun::Run(const v1::Checkpoint* resume_from) {
  using Clock = std::chrono::steady_clock;
  const GaConfig& ga = x_.ga;
  const int P = ga.population;
  int first_generation = 0;
  int64_t evaluations = 0;
  int64_t retries_before = 0;
  int64_t verifications_before = 0, mismatches_before = 0;
  double elapsed_before = 0;
  // RunStatus.warning: the checkpoint's, then the evaluator's newest (each
  // new one appended), for the rest of the run.
  std::string warning;
  // The population as lineages, always; as parameters only when the
  // evaluator needs them (local threads).
  const bool materialize = evaluator_->NeedsGenomes();
  std::vector<std::shared_ptr<const LineageNode>> nodes;
  std::vector<Genome> population;
  if (resume_from) {
    const v1::Checkpoint& c = *resume_from;
    if (absl::Status st = ValidateCheckpoint(c, ga); !st.ok()) return st;
    auto parent_nodes = DecodeAncestry(c, ga.init.obs_dim);
    if (!parent_nodes.ok()) return parent_nodes.status();
    std::vector<Genome> parents;
    if (materialize) {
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
    first_generation = c.generation() + 1;
    Breed(c.generation(), *parent_nodes, parents, &nodes, &population);
    evaluations = c.evaluations_done();
    retries_before = c.retries();
    verifications_before = c.verifications();
    mismatches_before = c.mismatches();
    elapsed_before = c.elapsed_seconds();
    warning = c.warning();
    absl::Status st = store_->TruncateMetricsAfter(c.generation());
    if (!st.ok()) return st;
    LOG(INFO) << "resuming after generation " << c.generation();
  } else {
    // A fresh start owns the run dir: drop metrics a crashed earlier attempt
    // left before its first checkpoint.
    absl::Status st = store_->TruncateMetricsAfter(-1);
    if (!st.ok()) return st;
    for (int i = 0; i < P; ++i) {
      nodes.push_back(LineageNode::Root(InitOf(ga, x_.seed, i)));
      if (materialize) population.push_back(InitialGenome(ga, x_.seed, i));
    }
  }

  monitor_->Update([&](v1::RunStatus* s) {
    s->set_run_name(x_.name);
    s->set_state(v1::RUN_STATE_RUNNING);
    s->set_generations_total(ga.generations);
    s->set_population(P);
    s->set_generation(first_generation);
    s->set_evaluations_done(evaluations);
    // The run's totals so far, so a resumed run's counters do not drop.
    s->set_retries(retries_before);
    s->set_verifications(verifications_before);
    s->set_mismatches(mismatches_before);
    s->set_warning(warning);
  });

  const auto run_start = Clock::now();
  const int64_t session_start_evaluations = evaluations;
  double gen_seconds_sum = 0;
  int gens_timed = 0;
  std::vector<GenomeResult> results;
  double cpu_before = ProcessCpuSeconds();
  double thread_before = ThreadCpuSeconds();
  double breed_cpu = 0;  // the last Breed's thread CPU
  for (int g = first_generation; g < ga.generations; ++g) {
    const auto t0 = Clock::now();
    std::vector<EvalJob> jobs(P);
    const std::vector<bool> verify =
        SlotsToVerify(verify_fraction_, x_.seed, g, P);
    for (int i = 0; i < P; ++i) {
      jobs[i].slot = i;
      jobs[i].genome = materialize ? &population[i] : nullptr;
      jobs[i].lineage = nodes[i].get();
      jobs[i].tasks = TasksFor(ga, x_.seed, g, i);
      jobs[i].verify = verify[i];
    }
    CrashPointAtCount(g, 0);
    monitor_->Update([&](v1::RunStatus* s) {
      s->set_generation(g);
      s->set_generation_done(0);
    });
    const int64_t evals_at_start = evaluations;
    const double eval_start = ThreadCpuSeconds();
    absl::Status st = evaluator_->EvaluateAll(jobs, &results, [&](int done) {
      CrashPointAtCount(g, done);
      monitor_->Update([&](v1::RunStatus* s) {
        s->set_generation_done(done);
        s->set_evaluations_done(evals_at_start + done);
        const double el =
            std::chrono::duration<double>(Clock::now() - run_start).count();
        const double done_total = static_cast<double>(
            evals_at_start - session_start_evaluations + done);
        if (el > 0) s->set_evaluations_per_second(done_total / el);
        const double remaining =
            static_cast<double>(ga.generations - g) * P - done;
        if (s->evaluations_per_second() > 0) {
          s->set_eta_seconds(remaining / s->evaluations_per_second());
        }
      });
    });
    if (!st.ok()) return st;
    const double eval_cpu = ThreadCpuSeconds() - eval_start;
    evaluations += P;

    std::vector<double> fitness(P);
    for (int i = 0; i < P; ++i) {
      fitness[i] = results[i].fitness;
      // What was evaluated becomes part of the lineage (the elite's was
      // known, and the evaluator checked the answer against it).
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
    const std::vector<int> order = RankByFitness(fitness);
    const int best = order[0];
    GenerationMetrics m;
    m.generation = g;
    m.fitness = SummariseFitness(fitness);
    m.best_slot = best;
    for (const TaskResult& t : results[best].tasks) {
      m.best_eval_return += t.eval_return;
      m.best_violations += t.violations;
      m.best_reached += t.reached;
    }
    m.sigma_m = MutationSd(ga, g);
    m.lr_best = results[best].learning_rate;
    for (const GenomeResult& r : results) m.lr_mean += r.learning_rate;
    m.lr_mean /= P;
    m.evaluations = evaluations;
    m.retries = retries_before + evaluator_->Retries();
    m.verifications = verifications_before + evaluator_->Verifications();
    m.mismatches = mismatches_before + evaluator_->Mismatches();
    m.workers = evaluator_->WorkersUp();
    m.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    if (const std::string w = evaluator_->Warning();
        !w.empty() && warning.find(w) == std::string::npos) {
      warning = warning.empty() ? w : absl::StrCat(warning, "; ", w);
    }
    m.warning = warning;

    // Order matters for crash safety: metrics and genomes first, then the
    // checkpoint that makes them part of the run (a resume drops metrics
    // lines past its checkpoint and rewrites them identically).
    st = store_->AppendMetrics(MetricsJson(m));
    if (!st.ok()) return st;
    CrashPoint(g, "metrics");
    std::shared_ptr<const Genome> best_genome;
    if (materialize) {
      best_genome = std::make_shared<Genome>(population[best]);
    } else {
      // Rebuilt from its lineage (its parent, usually the last champion or
      // a parent of it, is cached), its stored hash checked.
      FlatLineage flat = Flatten(*nodes[best]);
      if (unchecked_champion_) flat.hash_known = flat.parent_hash_known = false;
      auto built = BuildLineage(flat, &champion_cache_, nullptr);
      if (!built.ok()) return built.status();
      best_genome = *std::move(built);
    }
    if (g % ga.keep_best_every == 0 || g == ga.generations - 1) {
      st = store_->SaveBest(g, *best_genome);
      if (!st.ok()) return st;
    }
    st = store_->SaveChampion(*best_genome);
    if (!st.ok()) return st;

    const int K = ga.num_parents();
    v1::Checkpoint ckpt;
    *ckpt.mutable_config() = x_.proto;
    ckpt.set_generation(g);
    std::vector<std::shared_ptr<const LineageNode>> parent_nodes;
    std::vector<Genome> parents;
    for (int r = 0; r < K; ++r) {
      v1::CheckpointGenome* cg = ckpt.add_parents();
      cg->set_fitness(fitness[order[r]]);
      cg->set_slot(order[r]);
      parent_nodes.push_back(nodes[order[r]]);
      if (materialize) parents.push_back(std::move(population[order[r]]));
    }
    EncodeAncestry(parent_nodes, &ckpt);
    ckpt.set_evaluations_done(evaluations);
    ckpt.set_retries(m.retries);
    ckpt.set_verifications(m.verifications);
    ckpt.set_mismatches(m.mismatches);
    ckpt.set_warning(warning);
    ckpt.set_elapsed_seconds(
        elapsed_before +
        std::chrono::duration<double>(Clock::now() - run_start).count());
    const auto ckpt_start = Clock::now();
    st = store_->SaveCheckpoint(ckpt);
    if (!st.ok()) return st;
    const double ckpt_seconds =
        std::chrono::duration<double>(Clock::now() - ckpt_start).count();
    const int64_t ckpt_bytes = static_cast<int64_t>(ckpt.ByteSizeLong());
    CrashPoint(g, "checkpointed");
    if (on_generation_) on_generation_(m);

    v1::Champion champion;
    champion.set_generation(g);
    champion.set_fitness(fitness[best]);
    champion.set_genome(SerializeGenome(*best_genome));
    monitor_->SetChampion(champion);
    gen_seconds_sum += m.seconds;
    ++gens_timed;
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
      s->set_warning(warning);
      s->set_evaluations_done(evaluations);
      s->set_eta_seconds((ga.generations - 1 - g) * gen_seconds_sum /
                         gens_timed);
      s->set_checkpoints_written(s->checkpoints_written() + 1);
      s->set_checkpoint_seconds_total(s->checkpoint_seconds_total() +
                                      ckpt_seconds);
      s->set_checkpoint_bytes(ckpt_bytes);
    });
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
        m.seconds, cpu_now - cpu_before, breed_cpu, eval_cpu,
        thread_now - thread_before - breed_cpu - eval_cpu);
    cpu_before = cpu_now;
    thread_before = thread_now;

    breed_cpu = 0;
    if (g + 1 < ga.generations) {
      Breed(g, parent_nodes, parents, &nodes, &population);
      breed_cpu = ThreadCpuSeconds() - thread_now;
    }
  }
  monitor_->Update([&](v1::RunStatus* s) {
    s->set_state(v1::RUN_STATE_FINISHED);
    s->set_generation(ga.generations);
    s->set_eta_seconds(0);
    s->set_message("finished");
    s->set_warning(warning);
  });
  return absl::OkStatus();
}

}  // namespace mlin
