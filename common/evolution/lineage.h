// Lineage genomes (SPEC §4 "Lineage"): a genome named by its history instead
// of its 34,309 parameters.
//
// Every genome of a run is an initial genome (InitialGenome: InitGenome from
// one seeded stream) followed by the MakeChild steps that led to it. A step
// records everything MakeChild consumed: the child's stream seed, sigma_m as
// exact double bits, how many 64-bit draws the parent choice used before the
// noise starts, and the learning-rate rule with its sd. Replaying the steps
// on any machine gives the same bits as the float path (the mutation is only
// IEEE arithmetic, common/evolution/numerics.h). An elite shares its parent's
// lineage.
//
// A step's result (the child's learning rate and a hash of its parameters)
// is only known once someone built the child: the learning-rate draw comes
// after the 34,309 noise draws of its stream. Whoever builds it reports both,
// and every later rebuild is checked against the stored hash.
//
// The cache key of a lineage prefix (LineageKey) hashes the init and every
// step up to it, so two lineages with the same history share their keys. A
// worker serves a cached genome by key alone (a based lineage names only its
// base's key), so a key must be collision-resistant against a client who
// chooses steps: it is 128 bits of SHA-256 over the parent's key and the
// step's fields, and finding two histories with one key costs ~2^64 hashes.
#ifndef MLIN_COMMON_EVOLUTION_LINEAGE_H_
#define MLIN_COMMON_EVOLUTION_LINEAGE_H_

#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "common/evolution/ga.h"
#include "common/nn/genome.h"

namespace mlin {

// The initial genome: InitGenome(config, Rng(seed)).
struct LineageInit {
  uint64_t seed = 0;
  GenomeInitConfig config;
};

// One MakeChild.
struct MutationStep {
  uint64_t seed = 0;  // the child's stream: DeriveSeed(run, select, g, slot)
  double sigma = 0;   // sigma_m(g), exact bits
  uint32_t skip = 0;  // 64-bit draws the parent choice took (>= 1)
  LearningRateRule lr_rule = LearningRateRule::kInherited;
  double lr_sd = 0;  // the rule's sd (kPaperText: sigma itself)
};

// The most steps a lineage may have (evolution.generations' upper bound) and
// the most draws a parent choice may skip (rejection sampling needs more than
// 4 with probability < 2^-200).
inline constexpr int kMaxLineageSteps = kMaxGenerations;
inline constexpr uint32_t kMaxStepSkip = 64;

// Range checks of a lineage's values, the ranges of the config fields they
// come from (wire/experiment_config.cc): INVALID_ARGUMENT naming `field`.
absl::Status CheckInit(const LineageInit& init, const std::string& field);
absl::Status CheckStep(const MutationStep& step, const std::string& field);
// CheckStep's test alone (no message): the fast path of a decoder.
bool StepInRange(const MutationStep& step);

// The key of a lineage prefix: the first 128 bits of a SHA-256 chain, the
// init alone, then one step at a time (each hash over a fixed-width encoding
// with its own tag, so no two histories encode alike). Derived, never stored:
// checkpoints hold lineages, not keys.
struct LineageKey {
  uint64_t hi = 0;
  uint64_t lo = 0;
  friend bool operator==(const LineageKey& a, const LineageKey& b) {
    return a.hi == b.hi && a.lo == b.lo;
  }
  friend bool operator!=(const LineageKey& a, const LineageKey& b) {
    return !(a == b);
  }
  friend bool operator<(const LineageKey& a, const LineageKey& b) {
    return a.hi != b.hi ? a.hi < b.hi : a.lo < b.lo;
  }
  template <typename H>
  friend H AbslHashValue(H h, const LineageKey& k) {
    return H::combine(std::move(h), k.hi, k.lo);
  }
  // The wire's form (Lineage.base_key): 16 bytes, hi then lo, big-endian.
  std::string Bytes() const;
  static bool FromBytes(const std::string& bytes, LineageKey* out);
  std::string Hex() const;
};
// For std::unordered_map: the key is already uniform.
struct LineageKeyHash {
  size_t operator()(const LineageKey& k) const {
    return static_cast<size_t>(k.lo);
  }
};
LineageKey KeyOf(const LineageInit& init);
LineageKey KeyOf(const LineageKey& parent, const MutationStep& step);

// A 64-bit hash of a genome's exact bits (learning rate, then the parameters
// as 64-bit little-endian words): what a builder reports for a step. Fixed
// forever: checkpoints store it.
uint64_t ParamHash(const Genome& genome);

LineageInit InitOf(const GaConfig& config, uint64_t run_seed, int slot);
Genome BuildInitial(const LineageInit& init);

// MakeChild's draws before the noise: the parent index and the step that
// builds the child from that parent (MakeChild = PlanChild + ApplyStep).
MutationStep PlanChild(const GaConfig& config, uint64_t run_seed,
                       int generation, int slot, int num_parents,
                       int* parent_index);
// `genome` (the parent) becomes the child, in place.
void ApplyStep(const MutationStep& step, double initial_learning_rate,
               Genome* genome);

// A node of a run's ancestry tree: the coordinator's form of a genome. The
// result fields are filled once the genome has been built (evaluated).
struct LineageNode {
  std::shared_ptr<const LineageNode> parent;  // null: the init
  LineageInit init;                           // the root's, copied down
  MutationStep step;                          // unused at the root
  int depth = 0;                              // steps from the root
  LineageKey key;                             // this prefix's
  // Set when built: the genome's learning rate and ParamHash. Mutable so a
  // shared tree can record results; only the evolution thread writes them.
  mutable bool built = false;
  mutable double learning_rate = 0;
  mutable uint64_t param_hash = 0;

  static std::shared_ptr<const LineageNode> Root(const LineageInit& init);
  static std::shared_ptr<const LineageNode> Child(
      std::shared_ptr<const LineageNode> parent, const MutationStep& step);
};

// The deepest node that is an ancestor of both (or either itself), or null
// when they come from different inits.
const LineageNode* CommonAncestor(const LineageNode* a, const LineageNode* b);

// The next generation's lineages from the ranked parents of `generation`
// (parents[0] the best): slot 0 the elite itself, every other slot a child
// planned by PlanChild; `picks`, when given, gets each slot's parent index.
// NextPopulation's plan without the mutation.
std::vector<std::shared_ptr<const LineageNode>> NextLineages(
    const GaConfig& config, uint64_t run_seed, int generation,
    const std::vector<std::shared_ptr<const LineageNode>>& parents,
    std::vector<int>* picks = nullptr);

// Rebuilt genomes by lineage key, bounded in bytes, least recently used out,
// each with the key of its lineage's init (`root`). Thread-safe.
class GenomeCache {
 public:
  explicit GenomeCache(int64_t max_bytes);
  std::shared_ptr<const Genome> Find(const LineageKey& key,
                                     LineageKey* root = nullptr);
  void Insert(const LineageKey& key, std::shared_ptr<const Genome> genome,
              const LineageKey& root = LineageKey{});
  int64_t bytes() const;
  int64_t max_bytes() const { return max_bytes_; }
  int size() const;
  // The bytes one cached genome of `params` parameters costs (parameters and
  // bookkeeping).
  static int64_t EntryBytes(int64_t params = layout::kGenomeSize);

 private:
  const int64_t max_bytes_;
  mutable absl::Mutex mu_;
  struct Entry {
    LineageKey key;
    LineageKey root;
    std::shared_ptr<const Genome> genome;
  };
  std::list<Entry> lru_ ABSL_GUARDED_BY(mu_);  // most recent first
  std::unordered_map<LineageKey, decltype(lru_)::iterator, LineageKeyHash>
      index_ ABSL_GUARDED_BY(mu_);
  int64_t bytes_ ABSL_GUARDED_BY(mu_) = 0;
};

// A lineage in its flat form (what the wire carries): the init, the steps,
// and the stored results of the last two prefixes when known.
struct FlatLineage {
  LineageInit init;
  std::vector<MutationStep> steps;
  // A based lineage (the wire's base_key, protocol 4): the genome cached
  // under base_key, base_steps steps from the init, then `steps`.
  // BuildLineage starts it from the cache or fails NOT_FOUND; Flatten never
  // makes one.
  bool has_base = false;
  LineageKey base_key;
  int base_steps = 0;
  bool parent_hash_known = false;  // of the prefix without the last step
  uint64_t parent_hash = 0;
  bool hash_known = false;  // of the whole lineage
  uint64_t hash = 0;
};
FlatLineage Flatten(const LineageNode& node);

struct BuildStats {
  int replayed = 0;  // mutation steps applied (0: the genome was cached)
};
// Rebuilds `lineage` from the deepest cached prefix (or the init), checking
// the stored hashes it passes (DataLoss on a mismatch, naming the step), and
// caches the result, its parent and every 8th ancestor on the way. A based
// lineage whose base (and every later prefix) is not cached is NOT_FOUND:
// it cannot start from the init; one whose cached start comes from another
// init is INVALID_ARGUMENT naming base_key.
// `cancelled`, when given, is polled before each step (a step is ~1 ms): a
// rebuild whose caller went away stops with CANCELLED.
absl::StatusOr<std::shared_ptr<const Genome>> BuildLineage(
    const FlatLineage& lineage, GenomeCache* cache, BuildStats* stats,
    const std::function<bool()>& cancelled = nullptr);

// The genome in `slot` (>= 1) of generation `generation + 1`, from the ranked
// parents of `generation` (parents[0] is the best). Slot 0 is the elite:
// parents[0] itself, which callers copy unchanged.
Genome MakeChild(const GaConfig& config, uint64_t run_seed, int generation,
                 int slot, absl::Span<const Genome* const> parents);

// The next generation: elite in slot 0, children elsewhere.
std::vector<Genome> NextPopulation(const GaConfig& config, uint64_t run_seed,
                                   int generation,
                                   absl::Span<const Genome* const> parents);

}  // namespace mlin

#endif  // MLIN_COMMON_EVOLUTION_LINEAGE_H_
