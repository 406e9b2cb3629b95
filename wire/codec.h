// The wire contract in code, shared by both sides (one library, so the two
// cannot drift apart): limits, the numerics identity a worker states, and the
// codec of requests and results (encode, decode, validate), lineage included.
// The coordinator and the tools depend on this, never on worker code.
#ifndef MLIN_WIRE_CODEC_H_
#define MLIN_WIRE_CODEC_H_

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/functional/function_ref.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "common/evolution/lineage.h"
#include "common/learning/lifetime.h"
#include "common/nn/genome.h"
#include "mlin/v1/service.pb.h"

namespace google::protobuf::io {
class CodedInputStream;
}  // namespace google::protobuf::io

namespace mlin {

// The meaning of the wire contract (WorkerInfo.protocol): bump it whenever a
// worker of the previous release would compute something else for the same
// request (2: LifetimeConfig carries the Adam betas and advantage epsilon; 3:
// lineage jobs, and results that say the genome's learning rate and ParamHash;
// 4: lineages based on a genome the worker holds, and base_missing answers;
// 5: 128-bit lineage keys, and a bound on the mutation steps a request may
// ask the worker to replay; 6: results count the goals an episode reached,
// and the environment safety_point_goal).
inline constexpr int kProtocolVersion = 6;
inline constexpr int kMaxJobsPerRequest = 64;
// The most evaluations a worker runs at once (WorkerInfo.threads): a worker
// refuses more at start-up; a coordinator counts one that says more as this.
inline constexpr int kMaxWorkerThreads = 1024;
inline constexpr int kMaxTasksPerJob = 16;
// Upper bound of the work one request may ask for (jobs x tasks x steps), so
// no request can pin a worker for hours.
inline constexpr int64_t kMaxStepsPerRequest = 64LL * 16 * 2000;
// Upper bound of the rebuild work one request may ask for, in mutation steps
// x genome parameters (a step draws one normal per parameter): the steps of
// every lineage job beyond its base, a prefix shared with an earlier job
// counted again for each job that shares it (what a worker without a cache
// replays; one with a cache replays less). 2^31 is 62,592 steps of the
// navigation genome (34,309 parameters), about a minute of one core.
inline constexpr int64_t kMaxReplayWorkPerRequest = int64_t{1} << 31;
// gRPC message size limit on both ends: 64 genomes of 137 KB fit.
inline constexpr int kMaxMessageBytes = 16 * 1024 * 1024;

// A request's contents, checked and converted. Errors are INVALID_ARGUMENT
// naming the field and the allowed range.
struct ValidatedRequest {
  LifetimeConfig lifetime;
  std::string lifetime_key;  // serialized lifetime proto: the cache key
  struct Job {
    uint64_t id;
    // Exactly one form: the parameters, or a lineage the worker rebuilds.
    std::shared_ptr<const Genome> genome;
    bool has_lineage = false;
    FlatLineage lineage;
    std::vector<TaskSpec> tasks;
  };
  std::vector<Job> jobs;
  // The mutation steps its lineages may replay (kMaxReplayWorkPerRequest's
  // count, in steps).
  int64_t replay_steps = 0;
};
// A lineage's replay work as kMaxReplayWorkPerRequest counts it: its steps
// beyond its base (a shared prefix included) x the genome's parameters.
int64_t ReplayWork(int64_t steps, const GenomeLayout& layout);
// A lineage from the wire, every field checked (INVALID_ARGUMENT naming it,
// under the prefix `field`).
// `layout`: the request's environment's (a lineage's init takes its
// observation size).
absl::Status DecodeLineage(const v1::Lineage& lineage, const std::string& field,
                           absl::Span<const ValidatedRequest::Job> earlier,
                           FlatLineage* out,
                           const GenomeLayout& layout = layout::kNav2d);
// One job of a request (its index names it in errors); the lifetime and the
// request-wide limits are ValidateRequest's.
// `earlier`: the request's jobs before this one, already validated (a
// lineage may share their history).
// `lifetime`: the request's, whose environment fixes the genome layout (a
// genome of another is INVALID_ARGUMENT with both layouts' sizes).
absl::Status ValidateJob(const v1::GenomeJob& job, int index,
                         absl::Span<const ValidatedRequest::Job> earlier,
                         ValidatedRequest::Job* out,
                         const LifetimeConfig& lifetime);
absl::StatusOr<ValidatedRequest> ValidateRequest(
    const v1::EvaluateRequest& req);

// A pass over the serialized request, guided by its descriptors, before
// anything is parsed: every repeated field within its limit (jobs, tasks,
// hazards, goals), singular message and bytes fields at most once, at most 16
// unknown fields per message, no genome's params longer than a genome, in
// every nested message. So a small message of many empty entries (known or
// unknown) cannot make a worker allocate gigabytes. Errors are
// INVALID_ARGUMENT naming the field; bytes that are not protobuf wire format
// pass (the parse rejects them).
absl::Status PreScanRequest(absl::string_view bytes);

// What a field visitor of ForEachField did with the field whose tag it got.
enum class FieldRead {
  kSkip,      // nothing: ForEachField skips the field
  kConsumed,  // read it (the stream is past the field)
  kStop,      // stop the walk (an error, or the bytes cannot be read)
};
// The tag loop of one serialized message on `in`: `visit` gets each field's
// tag, with `in` at the field's value. True at the end of the message;
// false where `visit` stopped or a field could not be skipped (bytes the
// parser refuses). Reads the bytes where they lie: a gRPC buffer's slices
// (the worker's peek at call_id) or one contiguous buffer (PreScanRequest).
bool ForEachField(google::protobuf::io::CodedInputStream* in,
                  absl::FunctionRef<FieldRead(uint32_t tag)> visit);

// The build's numerics identity: kernels and -march (informational), the
// numerics fingerprint and version, the protocol and limits. `cache_bytes`:
// the worker's lineage cache bound (0 for the coordinator).
std::string IsaDescription();
v1::WorkerInfo LocalWorkerInfo(int threads, int64_t cache_bytes = 0);

// The build labels of a WorkerInfo (version, numerics version and
// fingerprint, kernels), as the coordinator's and the workers'
// mlin_build_info metric carries them.
std::vector<std::pair<std::string, std::string>> BuildLabels(
    const v1::WorkerInfo& info);

// A RunState as the CLI and /metrics name it: starting, running, finished,
// failed (any other value: unknown).
const char* RunStateName(v1::RunState s);

// The bound of --lineage_cache_mb (a worker's, or a stub worker's): the
// flag in [0, kMaxLineageCacheMb], else INVALID_ARGUMENT naming it.
inline constexpr int kMaxLineageCacheMb = 1 << 20;
absl::Status CheckLineageCacheMb(int mb);

// A result on the wire, with the evaluated genome's learning rate, ParamHash
// and the mutation steps its rebuild replayed.
void ToProto(const GenomeResult& r, uint64_t id, v1::GenomeResult* out);
void ToProto(const GenomeResult& r, uint64_t id, double learning_rate,
             uint64_t param_hash, int replayed, v1::GenomeResult* out);
// The wire form back (the PPO statistics are not on the wire).
GenomeResult FromProto(const v1::GenomeResult& r);
// A genome and its tasks as one job on the wire: the parameters, or the
// lineage.
void ToProto(const Genome& genome, absl::Span<const TaskSpec> tasks,
             uint64_t id, v1::GenomeJob* out);
// `prefix`: an ancestor of `lineage` that is the lineage of the request's
// job `prefix_job` (or one of its ancestors): only the steps after it are
// written (Lineage.prefix_job).
void ToProto(const LineageNode& lineage, absl::Span<const TaskSpec> tasks,
             uint64_t id, v1::GenomeJob* out,
             const LineageNode* prefix = nullptr, int prefix_job = -1);
// `base`: an ancestor of `lineage` (or itself) that the receiving worker
// holds in its cache: it goes as its key (Lineage.base_key), then only the
// steps after it (protocol 4).
void ToProtoBased(const LineageNode& lineage, const LineageNode& base,
                  absl::Span<const TaskSpec> tasks, uint64_t id,
                  v1::GenomeJob* out);

}  // namespace mlin

#endif  // MLIN_WIRE_CODEC_H_
