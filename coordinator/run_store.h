// The run directory: everything a run leaves on disk, written so that a crash
// at any moment loses nothing that --resume needs.
//
//   config.textproto      the run's config as given
//   metrics.jsonl         one JSON line per completed generation (fsync'd)
//   checkpoint.pb         newest checkpoint: "MLCK", length, FNV-1a checksum,
//                         then a serialized v1.Checkpoint
//   checkpoint.prev.pb    the one before (fallback if the newest is torn)
//   best/gen_NNNNNN.mlg   best genome of kept generations
//   champion.mlg          best genome of the last completed generation
//
// All file I/O goes through `FileSystem`, so tests can inject failures (the
// leveldb Env pattern). Not thread-safe: one writer (the evolution loop).
#ifndef MLIN_COORDINATOR_RUN_STORE_H_
#define MLIN_COORDINATOR_RUN_STORE_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "common/genome.h"
#include "mlin/v1/checkpoint.pb.h"

namespace mlin {

class FileSystem {
 public:
  virtual ~FileSystem() = default;
  // Write to path.tmp, fsync, rename over path, fsync the directory.
  virtual absl::Status WriteAtomic(const std::string& path,
                                   const std::string& data) = 0;
  virtual absl::Status Append(const std::string& path,
                              const std::string& data) = 0;
  virtual absl::StatusOr<std::string> Read(const std::string& path) = 0;
  virtual absl::Status Rename(const std::string& from,
                              const std::string& to) = 0;
  virtual bool Exists(const std::string& path) = 0;
  virtual absl::Status MakeDirs(const std::string& path) = 0;
};

// The POSIX file system.
FileSystem* DefaultFileSystem();

// An exclusive lock on a run dir: flock(2) on <dir>/LOCK, held for the life
// of this object (and released by the kernel when the process dies, however
// it dies). The file carries the holder's pid, so a second coordinator is
// told whom it collided with. The dir must exist.
class RunDirLock {
 public:
  static absl::StatusOr<std::unique_ptr<RunDirLock>> Acquire(
      const std::string& dir);
  ~RunDirLock();
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;

 private:
  explicit RunDirLock(int fd) : fd_(fd) {}
  int fd_;
};

std::string EncodeCheckpoint(const v1::Checkpoint& ckpt);
absl::StatusOr<v1::Checkpoint> DecodeCheckpoint(const std::string& bytes);

class RunStore {
 public:
  RunStore(std::string dir, FileSystem* fs);

  absl::Status Init();
  const std::string& dir() const { return dir_; }

  absl::Status WriteConfig(const std::string& text);
  bool HasConfig() const { return fs_->Exists(dir_ + "/config.textproto"); }
  absl::Status AppendMetrics(const std::string& json_line);
  // Drops metrics lines of generations after `generation` (a resume replays
  // them, identically).
  absl::Status TruncateMetricsAfter(int generation);
  absl::Status SaveBest(int generation, const Genome& genome);
  absl::Status SaveChampion(const Genome& genome);
  absl::Status SaveCheckpoint(const v1::Checkpoint& ckpt);
  // The newest intact checkpoint; falls back to the previous one with a
  // warning when the newest is missing, torn or corrupt. NotFound if none.
  absl::StatusOr<v1::Checkpoint> LoadCheckpoint();

  std::string MetricsPath() const { return dir_ + "/metrics.jsonl"; }
  std::string CheckpointPath() const { return dir_ + "/checkpoint.pb"; }
  std::string PrevCheckpointPath() const {
    return dir_ + "/checkpoint.prev.pb";
  }
  std::string ChampionPath() const { return dir_ + "/champion.mlg"; }
  std::string BestPath(int generation) const;

 private:
  std::string dir_;
  FileSystem* fs_;
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_RUN_STORE_H_
