// The parents' lineages in a checkpoint (format 2): one table of ancestry
// entries, each node once, parents before children, so parents that share
// most of their history store it once (~50 bytes a node).
#ifndef MLIN_COORDINATOR_ANCESTRY_H_
#define MLIN_COORDINATOR_ANCESTRY_H_

#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "common/evolution/lineage.h"
#include "mlin/v1/checkpoint.pb.h"

namespace mlin {

inline constexpr int kCheckpointFormat = 2;

// Writes the ancestry of `nodes` into `c` and sets c->parents(i).lineage to
// the entry of nodes[i] (c must have nodes.size() parents).
void EncodeAncestry(absl::Span<const std::shared_ptr<const LineageNode>> nodes,
                    v1::Checkpoint* c);

// DataLoss naming the format unless `c` is format 2 (format 1, from before
// lineage genomes, cannot be resumed).
absl::Status CheckCheckpointFormat(const v1::Checkpoint& c);

// The parents' lineages of `c`, every entry checked (DataLoss naming the
// field), after CheckCheckpointFormat. `obs_dim`: the run's environment's
// observation size, which the inits take (the checkpoint's config names the
// environment; the ancestry table does not repeat it).
absl::StatusOr<std::vector<std::shared_ptr<const LineageNode>>> DecodeAncestry(
    const v1::Checkpoint& c, int obs_dim = kObsDim);

}  // namespace mlin

#endif  // MLIN_COORDINATOR_ANCESTRY_H_
