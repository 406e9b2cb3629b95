#include "common/evolution/lineage.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/math/fnv.h"
#include "common/math/fp_env.h"
#include "common/math/sha256.h"
#include "glog/logging.h"

namespace mlin {

namespace {

absl::Status CheckRange(const std::string& f, double v, double lo, double hi,
                        bool open_lo = false) {
  if (std::isfinite(v) && (open_lo ? v > lo : v >= lo) && v <= hi) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(
      absl::StrCat(f, " = ", v, " is out of range ", open_lo ? "(" : "[", lo,
                   ", ", hi, "]"));
}

}  // namespace

absl::Status CheckInit(const LineageInit& init, const std::string& field) {
  if (absl::Status st = CheckRange(field + ".init_sigma",
                                   init.config.initial_sigma, 0, kMaxSd, true);
      !st.ok()) {
    return st;
  }
  return CheckRange(field + ".init_learning_rate",
                    init.config.initial_learning_rate, 0, kMaxLearningRate);
}

bool StepInRange(const MutationStep& step) {
  // (NaN fails every comparison.)
  return step.sigma >= 0 && step.sigma <= kMaxSd && step.skip >= 1 &&
         step.skip <= kMaxStepSkip && step.lr_sd >= 0 && step.lr_sd <= kMaxSd;
}

absl::Status CheckStep(const MutationStep& step, const std::string& field) {
  if (StepInRange(step)) return absl::OkStatus();
  if (absl::Status st = CheckRange(field + ".sigma", step.sigma, 0, kMaxSd);
      !st.ok()) {
    return st;
  }
  if (step.skip < 1 || step.skip > kMaxStepSkip) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".skip = ", step.skip,
                                                   " is out of range [1, ",
                                                   kMaxStepSkip, "]"));
  }
  return CheckRange(field + ".lr_sd", step.lr_sd, 0, kMaxSd);
}

namespace {

// Little-endian fixed-width fields: one encoding per history.
class KeyInput {
 public:
  // `tag`: 8 characters naming the kind of prefix.
  explicit KeyInput(const char* tag) { std::memcpy(buf_, tag, 8); }
  void Add(uint64_t v) {
    for (int i = 0; i < 8; ++i) buf_[n_++] = static_cast<uint8_t>(v >> (8 * i));
  }
  void AddDouble(double d) {
    uint64_t b;
    std::memcpy(&b, &d, sizeof b);
    Add(b);
  }
  LineageKey Finish() const {
    uint8_t md[32];
    Sha256(buf_, n_, md);
    LineageKey k;
    for (int i = 0; i < 8; ++i) {
      k.hi = (k.hi << 8) | md[i];
      k.lo = (k.lo << 8) | md[8 + i];
    }
    return k;
  }

 private:
  uint8_t buf_[8 + 8 * 8];
  size_t n_ = 8;
};

}  // namespace

std::string LineageKey::Bytes() const {
  std::string b(16, '\0');
  for (int i = 0; i < 8; ++i) {
    b[i] = static_cast<char>(hi >> (56 - 8 * i));
    b[8 + i] = static_cast<char>(lo >> (56 - 8 * i));
  }
  return b;
}

bool LineageKey::FromBytes(const std::string& bytes, LineageKey* out) {
  if (bytes.size() != 16) return false;
  *out = LineageKey{};
  for (int i = 0; i < 8; ++i) {
    out->hi = (out->hi << 8) | static_cast<uint8_t>(bytes[i]);
    out->lo = (out->lo << 8) | static_cast<uint8_t>(bytes[8 + i]);
  }
  return true;
}

std::string LineageKey::Hex() const {
  return absl::StrCat(absl::Hex(hi, absl::kZeroPad16),
                      absl::Hex(lo, absl::kZeroPad16));
}

LineageKey KeyOf(const LineageInit& init) {
  KeyInput in("mlinINIT");
  in.Add(init.seed);
  in.Add(static_cast<uint64_t>(init.config.policy_init));
  in.AddDouble(init.config.initial_sigma);
  in.AddDouble(init.config.initial_learning_rate);
  // Another environment's genome of the same history is another genome.
  in.Add(static_cast<uint64_t>(init.config.obs_dim));
  return in.Finish();
}

LineageKey KeyOf(const LineageKey& parent, const MutationStep& step) {
  KeyInput in("mlinSTEP");
  in.Add(parent.hi);
  in.Add(parent.lo);
  in.Add(step.seed);
  in.AddDouble(step.sigma);
  in.Add(step.skip);
  in.Add(static_cast<uint64_t>(step.lr_rule));
  in.AddDouble(step.lr_sd);
  return in.Finish();
}

LineageInit InitOf(const GaConfig& config, uint64_t run_seed, int slot) {
  LineageInit init;
  init.seed = DeriveSeed(run_seed, Stream::kInit, 0, slot, 0);
  init.config = config.init;
  return init;
}

Genome BuildInitial(const LineageInit& init) {
  EnsureIeeeEnvironment();
  Rng rng(init.seed);
  return InitGenome(init.config, rng);
}

MutationStep PlanChild(const GaConfig& config, uint64_t run_seed,
                       int generation, int slot, int num_parents,
                       int* parent_index) {
  CHECK_GE(num_parents, 1);
  CHECK_GE(slot, 1);
  EnsureIeeeEnvironment();
  MutationStep step;
  step.seed = DeriveSeed(run_seed, Stream::kSelect, generation, slot, 0);
  Rng rng(step.seed);
  *parent_index = static_cast<int>(
      rng.UniformInt(static_cast<uint64_t>(num_parents), &step.skip));
  step.sigma = MutationSd(config, generation);
  step.lr_rule = config.lr_rule;
  step.lr_sd = config.lr_rule == LearningRateRule::kPaperText
                   ? step.sigma
                   : config.lr_mutation_sd;
  return step;
}

void ApplyStep(const MutationStep& step, double initial_learning_rate,
               Genome* genome) {
  EnsureIeeeEnvironment();
  // Draw order within the child's stream: parent, weights, learning rate.
  Rng rng(step.seed);
  for (uint32_t i = 0; i < step.skip; ++i) rng.Next();
  MutateParams(step.sigma, rng, absl::MakeSpan(genome->params));
  const double z = rng.Normal();
  switch (step.lr_rule) {
    case LearningRateRule::kInherited:
    case LearningRateRule::kPaperText:
      genome->learning_rate = std::abs(genome->learning_rate + step.lr_sd * z);
      break;
    case LearningRateRule::kAuthorsCode:
      genome->learning_rate = std::abs(initial_learning_rate + step.lr_sd * z);
      break;
  }
  // One range for every path (common/nn/genome.h): a rate the workers would
  // refuse is never made.
  genome->learning_rate = std::min(genome->learning_rate, kMaxLearningRate);
}

std::shared_ptr<const LineageNode> LineageNode::Root(const LineageInit& init) {
  auto n = std::make_shared<LineageNode>();
  n->init = init;
  n->key = KeyOf(init);
  return n;
}

std::shared_ptr<const LineageNode> LineageNode::Child(
    std::shared_ptr<const LineageNode> parent, const MutationStep& step) {
  auto n = std::make_shared<LineageNode>();
  n->init = parent->init;
  n->step = step;
  n->depth = parent->depth + 1;
  n->key = KeyOf(parent->key, step);
  n->parent = std::move(parent);
  return n;
}

const LineageNode* CommonAncestor(const LineageNode* a, const LineageNode* b) {
  if (!a || !b) return nullptr;
  while (a->depth > b->depth) a = a->parent.get();
  while (b->depth > a->depth) b = b->parent.get();
  while (a != b && a && b) {
    a = a->parent.get();
    b = b->parent.get();
  }
  return a == b ? a : nullptr;
}

std::vector<std::shared_ptr<const LineageNode>> NextLineages(
    const GaConfig& config, uint64_t run_seed, int generation,
    const std::vector<std::shared_ptr<const LineageNode>>& parents,
    std::vector<int>* picks) {
  std::vector<std::shared_ptr<const LineageNode>> next{parents[0]};
  next.reserve(config.population);
  if (picks) picks->assign(1, 0);
  for (int slot = 1; slot < config.population; ++slot) {
    int pick = 0;
    const MutationStep step =
        PlanChild(config, run_seed, generation, slot,
                  static_cast<int>(parents.size()), &pick);
    next.push_back(LineageNode::Child(parents[pick], step));
    if (picks) picks->push_back(pick);
  }
  return next;
}

GenomeCache::GenomeCache(int64_t max_bytes) : max_bytes_(max_bytes) {}

int64_t GenomeCache::EntryBytes(int64_t params) {
  // The parameters plus an allowance for the Genome, list and map nodes.
  return params * 4 + 256;
}

std::shared_ptr<const Genome> GenomeCache::Find(const LineageKey& key,
                                                LineageKey* root) {
  absl::MutexLock lock(&mu_);
  auto it = index_.find(key);
  if (it == index_.end()) return nullptr;
  lru_.splice(lru_.begin(), lru_, it->second);
  if (root) *root = it->second->root;
  return it->second->genome;
}

void GenomeCache::Insert(const LineageKey& key,
                         std::shared_ptr<const Genome> genome,
                         const LineageKey& root) {
  const int64_t cost = EntryBytes(static_cast<int64_t>(genome->params.size()));
  if (cost > max_bytes_) return;
  absl::MutexLock lock(&mu_);
  auto it = index_.find(key);
  if (it != index_.end()) {
    lru_.splice(lru_.begin(), lru_, it->second);
    return;
  }
  while (bytes_ + cost > max_bytes_ && !lru_.empty()) {
    bytes_ -=
        EntryBytes(static_cast<int64_t>(lru_.back().genome->params.size()));
    index_.erase(lru_.back().key);
    lru_.pop_back();
  }
  lru_.push_front(Entry{key, root, std::move(genome)});
  index_[key] = lru_.begin();
  bytes_ += cost;
}

int64_t GenomeCache::bytes() const {
  absl::MutexLock lock(&mu_);
  return bytes_;
}

int GenomeCache::size() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(lru_.size());
}

FlatLineage Flatten(const LineageNode& node) {
  FlatLineage f;
  f.init = node.init;
  f.steps.resize(node.depth);
  const LineageNode* n = &node;
  for (int d = node.depth; d >= 1; --d) {
    f.steps[d - 1] = n->step;
    n = n->parent.get();
  }
  f.hash_known = node.built;
  f.hash = node.param_hash;
  if (node.parent) {
    f.parent_hash_known = node.parent->built;
    f.parent_hash = node.parent->param_hash;
  }
  return f;
}

// One function, a little longer than most: finding the deepest cached
// prefix, replaying the steps after it with a hash check per step, and
// caching what was built share the step index and the cancellation poll, and
// reading them in one place shows that every step is checked exactly once.
absl::StatusOr<std::shared_ptr<const Genome>> BuildLineage(
    const FlatLineage& lineage, GenomeCache* cache, BuildStats* stats,
    const std::function<bool()>& cancelled) {
  const int n = static_cast<int>(lineage.steps.size());
  // Depth of the first prefix this lineage names: its base's, or the init.
  const int b = lineage.has_base ? lineage.base_steps : 0;
  const int total = b + n;
  // Every cached genome records the key of its init: a based lineage may
  // only start from a genome of its own init (another's would be another
  // genome, or another environment's layout, cached under a true key).
  const LineageKey root = KeyOf(lineage.init);
  // keys[d]: the prefix of b + d steps.
  std::vector<LineageKey> keys(n + 1);
  keys[0] = lineage.has_base ? lineage.base_key : root;
  for (int d = 1; d <= n; ++d)
    keys[d] = KeyOf(keys[d - 1], lineage.steps[d - 1]);
  auto check = [&](int d, const Genome& g) -> absl::Status {
    const bool known =
        d == n ? lineage.hash_known : (d == n - 1 && lineage.parent_hash_known);
    if (!known) return absl::OkStatus();
    const uint64_t want = d == n ? lineage.hash : lineage.parent_hash;
    const uint64_t got = ParamHash(g);
    if (got == want) return absl::OkStatus();
    return absl::DataLossError(absl::StrCat(
        "lineage: the genome after step ", b + d, " of ", total, " hashes to ",
        absl::Hex(got, absl::kZeroPad16), " but the lineage says ",
        absl::Hex(want, absl::kZeroPad16),
        " (this build's mutation differs, or the hash was misreported)"));
  };
  std::shared_ptr<const Genome> start;
  int from = n;
  if (cache) {
    for (; from >= 0; --from) {
      LineageKey start_root;
      start = cache->Find(keys[from], &start_root);
      if (!start) continue;
      if (start_root != root) {
        return absl::InvalidArgumentError(absl::StrCat(
            "lineage.base_key ", lineage.base_key.Hex(),
            ": the genome this worker holds there (or after it) comes from "
            "another init than the lineage's init_* fields"));
      }
      break;
    }
  }
  if (stats) *stats = BuildStats{};
  if (!start && lineage.has_base) {
    return absl::NotFoundError(
        absl::StrCat("lineage: base_key ", lineage.base_key.Hex(), " (", b,
                     " steps) is not in this worker's cache"));
  }
  if (from == n && start) {
    // Cached genomes were checked when built; a stored hash is checked again
    // (a cache never holds another lineage's genome under a key, but the
    // stored hash may have come from elsewhere).
    if (absl::Status st = check(n, *start); !st.ok()) return st;
    return start;
  }
  auto g = std::make_shared<Genome>();
  if (start) {
    *g = *start;
  } else {
    from = 0;
    *g = BuildInitial(lineage.init);
    if (absl::Status st = check(0, *g); !st.ok()) return st;
    if (cache && n > 0) {
      cache->Insert(keys[0], std::make_shared<Genome>(*g), root);
    }
  }
  for (int d = from + 1; d <= n; ++d) {
    if (cancelled && cancelled()) {
      return absl::CancelledError(
          absl::StrCat("lineage: the rebuild was abandoned after step ",
                       b + d - 1, " of ", total, " (the caller went away)"));
    }
    ApplyStep(lineage.steps[d - 1], lineage.init.config.initial_learning_rate,
              g.get());
    if (stats) ++stats->replayed;
    if (absl::Status st = check(d, *g); !st.ok()) return st;
    if (cache && d < n && (d == n - 1 || (b + d) % 8 == 0)) {
      cache->Insert(keys[d], std::make_shared<Genome>(*g), root);
    }
  }
  if (cache) cache->Insert(keys[n], g, root);
  return std::shared_ptr<const Genome>(std::move(g));
}

Genome MakeChild(const GaConfig& config, uint64_t run_seed, int generation,
                 int slot, absl::Span<const Genome* const> parents) {
  CHECK(!parents.empty());
  // The two halves a lineage records (PlanChild) and replays (ApplyStep).
  int parent = 0;
  const MutationStep step =
      PlanChild(config, run_seed, generation, slot,
                static_cast<int>(parents.size()), &parent);
  Genome child = *parents[parent];
  ApplyStep(step, config.init.initial_learning_rate, &child);
  return child;
}

std::vector<Genome> NextPopulation(const GaConfig& config, uint64_t run_seed,
                                   int generation,
                                   absl::Span<const Genome* const> parents) {
  std::vector<Genome> next;
  next.reserve(config.population);
  next.push_back(*parents[0]);  // the elite, bit for bit
  for (int slot = 1; slot < config.population; ++slot) {
    next.push_back(MakeChild(config, run_seed, generation, slot, parents));
  }
  return next;
}

}  // namespace mlin
