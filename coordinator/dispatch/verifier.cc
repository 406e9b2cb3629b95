#include "coordinator/dispatch/verifier.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "common/checks/result_checks.h"
#include "common/nn/genome.h"
#include "coordinator/dispatch/transport.h"
#include "glog/logging.h"
#include "wire/codec.h"

namespace mlin::dispatch {

namespace {

std::string Describe(const GenomeResult& r) {
  return absl::StrFormat("fitness %.17g, param_hash %016x, learning_rate %.17g",
                         r.fitness, r.param_hash, r.learning_rate);
}

bool CoordinatorAnswered(const Generation::Job& s) {
  return std::any_of(s.answers.begin(), s.answers.end(),
                     [](const auto& a) { return a.first == nullptr; });
}

// The genome an answer says it evaluated must be the one asked for, where
// the coordinator knows it.
absl::Status CheckIdentity(const GenomeResult& r, int j, const EvalJob& job) {
  const LineageNode* node = job.lineage;
  const bool known = node ? node->built : job.genome != nullptr;
  if (known) {
    const uint64_t hash = node ? node->param_hash : ParamHash(*job.genome);
    const double lr = node ? node->learning_rate : job.genome->learning_rate;
    if (r.param_hash != hash || !(r.learning_rate == lr)) {
      return absl::DataLossError(absl::StrFormat(
          "genome %d: it says it evaluated a genome of hash %016x and "
          "learning rate %.17g; the genome is %016x, %.17g",
          j, r.param_hash, r.learning_rate, hash, lr));
    }
  } else if (!(r.learning_rate >= 0 && r.learning_rate <= kMaxLearningRate)) {
    return absl::DataLossError(
        absl::StrCat("genome ", j, ": learning rate ", r.learning_rate,
                     " is out of range [0, ", kMaxLearningRate, "]"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status CheckAnswers(const v1::EvaluateResponse& response,
                          const std::vector<int>& batch,
                          const std::vector<const LineageNode*>& bases,
                          const std::vector<EvalJob>& jobs,
                          const RunConfig& run, std::vector<GenomeResult>* out,
                          AnswerCounts* counts) {
  const int n = static_cast<int>(batch.size());
  if (response.results_size() != n) {
    return absl::DataLossError(
        absl::StrCat("malformed response: ", response.results_size(),
                     " results for ", n, " genomes"));
  }
  out->resize(n);
  for (int k = 0; k < n; ++k) {
    const v1::GenomeResult& p = response.results(k);
    const int j = batch[k];
    if (p.id() != static_cast<uint64_t>(j)) {
      return absl::DataLossError(absl::StrCat("malformed response: result ", k,
                                              " is for id ", p.id(),
                                              "; expected id ", j));
    }
    if (p.base_missing()) {
      // Only a job sent from a base may say its base is gone.
      if (bases.empty() || !bases[k]) {
        return absl::DataLossError(absl::StrCat(
            "malformed response: result ", k, " (genome ", j,
            ") says its base is not cached, but its lineage went whole"));
      }
      continue;
    }
    GenomeResult& r = (*out)[k];
    r = FromProto(p);
    if (absl::Status st = CheckGenomeResult(r, jobs[j].tasks, run.lifetime,
                                            run.result_limits);
        !st.ok()) {
      return absl::DataLossError(
          absl::StrCat("impossible answer for genome ", j, ": ", st.message()));
    }
    if (absl::Status st = CheckIdentity(r, j, jobs[j]); !st.ok()) return st;
    counts->mutations_replayed += p.mutations_replayed();
    counts->lineage_jobs += jobs[j].lineage != nullptr;
  }
  return absl::OkStatus();
}

absl::Status ValidateOwnRequest(const std::vector<int>& batch,
                                const std::vector<const LineageNode*>& bases,
                                const std::vector<EvalJob>& jobs,
                                const RunConfig& run) {
  // The same encoding as the call's (same jobs, same order), checked as a
  // worker checks it: each job (naming the genome), then the pre-scan of
  // the bytes and the request-wide limits.
  v1::EvaluateRequest req;
  *req.mutable_lifetime() = run.lifetime_proto;
  EncodeJobs(batch, jobs, bases, &req);
  std::vector<ValidatedRequest::Job> validated;
  for (int index = 0; index < req.jobs_size(); ++index) {
    ValidatedRequest::Job v;
    if (absl::Status st =
            ValidateJob(req.jobs(index), index, validated, &v, run.lifetime);
        !st.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("the coordinator's own request for genome ",
                       batch[index], " is invalid: ", st.message()));
    }
    validated.push_back(std::move(v));
  }
  absl::Status st = PreScanRequest(req.SerializeAsString());
  if (st.ok()) st = ValidateRequest(req).status();
  if (!st.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "the coordinator's own request for genomes ",
        absl::StrJoin(batch, ", "), " is invalid: ", st.message()));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const Genome>> Arbiter::Rebuild(
    const EvalJob& job) {
  // The coordinator rebuilds the genome itself, checking its stored hashes.
  // Those are what workers reported when they built its ancestors: the
  // coordinator's own rebuild disagreeing with one means a worker
  // misreported it, and the run cannot tell which later answers are sound.
  auto built = BuildLineage(Flatten(*job.lineage), &here_cache_, nullptr);
  if (!built.ok()) {
    return absl::DataLossError(absl::StrCat(
        "genome ", job.slot, ": ", built.status().message(),
        " on the coordinator as well: a worker misreported a hash earlier in "
        "this run; resume from an earlier checkpoint"));
  }
  return built;
}

absl::StatusOr<GenomeResult> Arbiter::Evaluate(const EvalJob& job) {
  if (!evaluator_) {
    evaluator_ =
        std::make_unique<GenomeEvaluator>(run_->lifetime, kMaxTasksPerJob);
  }
  if (job.genome) return evaluator_->Evaluate(*job.genome, job.tasks);
  auto built = Rebuild(job);
  if (!built.ok()) return built.status();
  return evaluator_->Evaluate(**built, job.tasks);
}

void Verifier::Quarantine(Worker* w, const std::string& why, Generation* gen) {
  QuarantineWorker(w, why);
  if (w->evaluations_before > 0) {
    // What it said in earlier generations was believed: spot checks
    // (--verify_fraction < 1) catch a liar only with some probability per
    // answer. Say so where the operator looks.
    warning_ = absl::StrCat(
        "worker ", w->address, " was quarantined after ", w->evaluations_before,
        " answers of earlier generations had been believed; those generations "
        "may be affected (re-run from an earlier checkpoint if exactness "
        "matters)");
    LOG(ERROR) << warning_;
  }
  DropAnswers(w, gen);
}

void Verifier::DropAnswers(Worker* w, Generation* gen) {
  for (size_t j = 0; j < gen->jobs.size(); ++j) {
    Generation::Job& s = gen->jobs[j];
    const size_t before = s.answers.size();
    s.answers.erase(std::remove_if(s.answers.begin(), s.answers.end(),
                                   [&](const auto& a) { return a.first == w; }),
                    s.answers.end());
    if (s.answers.size() == before) {
      if (!s.settled) gen->Refill(static_cast<int>(j));
      continue;
    }
    // The coordinator's own answer is the arbiter's: a job it computed
    // stays settled on it, whoever else answered.
    if (s.settled && CoordinatorAnswered(s)) continue;
    if (s.settled) {
      s.settled = false;
      --gen->done;
    }
    gen->Refill(static_cast<int>(j));
  }
}

void Verifier::Settle(int j, Generation* gen) {
  Generation::Job& s = gen->jobs[j];
  (*gen->results)[j] = s.answers.front().second;
  s.settled = true;
  s.preferred_ticket = false;
  if (s.queued > 0) {  // entries a quarantine queued that are not needed
    gen->pending.erase(std::remove(gen->pending.begin(), gen->pending.end(), j),
                       gen->pending.end());
    s.queued = 0;
  }
  ++gen->done;
  if (s.need >= 2 && !s.verification_counted) {
    ++verifications_;
    s.verification_counted = true;
  }
}

absl::Status Verifier::Accept(Worker* w, int j, GenomeResult r, Generation* gen,
                              EvaluateHere here) {
  Generation::Job& s = gen->jobs[j];
  if (s.settled) return absl::OkStatus();
  if (s.answers.empty()) {
    // NaN can be an honest result (it ranks last), but it is also what a
    // broken worker says: believe it only from two workers.
    if (HasNan(r)) {
      s.need = std::max(s.need, 2);
      s.audit = true;
    }
    s.answers.emplace_back(w, std::move(r));
  } else if (SameResultBits(s.answers.front().second, r)) {
    s.answers.emplace_back(w, std::move(r));
  } else {
    return Arbitrate(w, j, std::move(r), gen, here);
  }
  if (static_cast<int>(s.answers.size()) < s.need) {
    gen->Refill(j);
    return absl::OkStatus();
  }
  if (s.audit && !CoordinatorAnswered(s)) {
    if (absl::Status st = Audit(j, gen, here); !st.ok()) return st;
    if (s.settled) return absl::OkStatus();
  }
  Settle(j, gen);
  return absl::OkStatus();
}

absl::Status Verifier::Arbitrate(Worker* w, int j, GenomeResult r,
                                 Generation* gen, EvaluateHere here) {
  Generation::Job& s = gen->jobs[j];
  ++mismatches_;
  const std::string who = w ? w->address : std::string("the coordinator");
  LOG(WARNING) << "genome " << j << ": " << who << " and "
               << (s.answers.front().first ? s.answers.front().first->address
                                           : std::string("the coordinator"))
               << " differ in " << ResultDifference(r, s.answers.front().second)
               << "; the coordinator arbitrates";
  // The coordinator's own evaluation decides: `r` when the coordinator made
  // it, an answer of its own it already has, or a fresh one.
  const GenomeResult* own = w ? nullptr : &r;
  for (const auto& a : s.answers)
    if (!a.first) own = &a.second;
  GenomeResult mine;
  if (own) {
    mine = *own;
  } else {
    auto computed = here(j);
    if (!computed.ok()) return computed.status();
    mine = *std::move(computed);
  }
  auto all = s.answers;
  all.emplace_back(w, std::move(r));
  // "Every answer differs": two or more workers, no two of them and the
  // coordinator alike. Otherwise the coordinator's answer stands and every
  // worker that disagrees with it is quarantined (two workers agreeing on
  // a wrong answer included).
  int worker_answers = 0;
  bool some_agree = own != nullptr;
  for (size_t a = 0; a < all.size(); ++a) {
    if (!all[a].first) continue;
    ++worker_answers;
    if (SameResultBits(all[a].second, mine)) some_agree = true;
    for (size_t b = a + 1; b < all.size(); ++b) {
      if (all[b].first && SameResultBits(all[a].second, all[b].second))
        some_agree = true;
    }
  }
  if (!some_agree && worker_answers >= 2) {
    std::string said;
    for (const auto& a : all) {
      absl::StrAppend(&said, a.first ? a.first->address : "coordinator", ": ",
                      Describe(a.second), "; ");
    }
    return absl::DataLossError(absl::StrCat(
        "genome ", j, ": every answer differs (", said, "the coordinator: ",
        Describe(mine), "); results are not reproducible on these workers"));
  }
  for (const auto& a : all) {
    if (a.first && !SameResultBits(a.second, mine)) {
      Quarantine(a.first,
                 absl::StrCat("its answer for genome ", j,
                              " differs from the coordinator's in ",
                              ResultDifference(a.second, mine)),
                 gen);
    }
  }
  if (s.settled) return absl::OkStatus();
  s.answers.clear();
  s.answers.emplace_back(nullptr, std::move(mine));
  s.need = std::max(s.need, 2);
  Settle(j, gen);
  return absl::OkStatus();
}

absl::Status Verifier::Audit(int j, Generation* gen, EvaluateHere here) {
  Generation::Job& s = gen->jobs[j];
  auto computed = here(j);
  if (!computed.ok()) return computed.status();
  GenomeResult mine = *std::move(computed);
  if (!SameResultBits(s.answers.front().second, mine)) {
    ++mismatches_;
    const auto agreed = s.answers;
    for (const auto& a : agreed) {
      if (a.first && !SameResultBits(a.second, mine)) {
        Quarantine(a.first,
                   absl::StrCat("the coordinator's audit of genome ", j,
                                " disagrees with the answer it shared "
                                "with another worker, in ",
                                ResultDifference(a.second, mine)),
                   gen);
      }
    }
    if (s.settled) return absl::OkStatus();
    s.answers.clear();
  }
  s.answers.emplace_back(nullptr, std::move(mine));
  return absl::OkStatus();
}

}  // namespace mlin::dispatch
