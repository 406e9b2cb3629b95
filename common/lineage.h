// Lineage genomes (SPEC §4 "Lineage"): a genome named by its history instead
// of its 34,309 parameters.
//
// Every genome of a run is an initial genome (InitialGenome: InitGenome from
// one seeded stream) followed by the MakeChild steps that led to it. A step
// records everything MakeChild consumed: the child's stream seed, sigma_m as
// exact double bits, how many 64-bit draws the parent choice used before the
// noise starts, and the learning-rate rule with its sd. Replaying the steps
// on any machine gives the same bits as the float path (the mutation is only
// IEEE arithmetic, common/numerics.h). An elite shares its parent's lineage.
//
// A step's result (the child's learning rate and a hash of its parameters)
// is only known once someone built the child: the learning-rate draw comes
// after the 34,309 noise draws of its stream. Whoever builds it reports both,
// and every later rebuild is checked against the stored hash.
//
// The cache key of a lineage prefix (LineageKey) hashes the init and every
// step up to it, so two lineages with the same history share their keys.
#ifndef MLIN_COMMON_LINEAGE_H_
#define MLIN_COMMON_LINEAGE_H_

#include <cstdint>
#include <list>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "common/ga.h"
#include "common/genome.h"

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
// come from (common/experiment_config.cc): INVALID_ARGUMENT naming `field`.
absl::Status CheckInit(const LineageInit& init, const std::string& field);
absl::Status CheckStep(const MutationStep& step, const std::string& field);
// CheckStep's test alone (no message): the fast path of a decoder.
bool StepInRange(const MutationStep& step);

// The key of a lineage prefix: the init alone, then one step at a time.
uint64_t LineageKey(const LineageInit& init);
uint64_t LineageKey(uint64_t parent_key, const MutationStep& step);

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
  uint64_t key = 0;                           // LineageKey of this prefix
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
  std::shared_ptr<const Genome> Find(uint64_t key, uint64_t* root = nullptr);
  void Insert(uint64_t key, std::shared_ptr<const Genome> genome,
              uint64_t root = 0);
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
    uint64_t key;
    uint64_t root;
    std::shared_ptr<const Genome> genome;
  };
  std::list<Entry> lru_ ABSL_GUARDED_BY(mu_);  // most recent first
  std::unordered_map<uint64_t, decltype(lru_)::iterator> index_
      ABSL_GUARDED_BY(mu_);
  int64_t bytes_ ABSL_GUARDED_BY(mu_) = 0;
};

// A lineage in its flat form (what the wire carries): the init, the steps,
// and the stored results of the last two prefixes when known.
struct FlatLineage {
  LineageInit init;
  std::vector<MutationStep> steps;
  // A based lineage (the wire's base_key, protocol 4): the genome cached
  // under LineageKey base_key, base_steps steps from the init, then `steps`.
  // BuildLineage starts it from the cache or fails NOT_FOUND; Flatten never
  // makes one.
  bool has_base = false;
  uint64_t base_key = 0;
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
absl::StatusOr<std::shared_ptr<const Genome>> BuildLineage(
    const FlatLineage& lineage, GenomeCache* cache, BuildStats* stats);

}  // namespace mlin

#endif  // MLIN_COMMON_LINEAGE_H_
