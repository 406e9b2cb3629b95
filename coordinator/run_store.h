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
//   LOCK                  the running coordinator's pid (RunDirLock)
//
// All file I/O goes through `FileSystem`, so tests can inject failures (the
// leveldb Env pattern); the lock and the dir's identity (below) are the
// kernel's, by POSIX calls. Not thread-safe: one writer (the evolution loop).
#ifndef MLIN_COORDINATOR_RUN_STORE_H_
#define MLIN_COORDINATOR_RUN_STORE_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "common/nn/genome.h"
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

// An exclusive lock on a run dir, held for the life of this object (and
// released by the kernel when the process dies, however it dies): flock(2)
// on the directory itself, which no one can unlink from under its holder as
// anyone can a lock file, so deleting <dir>/LOCK frees nothing. LOCK carries
// the holder's pid, for the message a second coordinator gets, and is
// flocked too, which only refuses more: it is the whole lock of a
// coordinator built before the directory lock, and of one on a file system
// that cannot lock a directory (NFS), where Acquire warns. The dir must
// exist.
class RunDirLock {
 public:
  static absl::StatusOr<std::unique_ptr<RunDirLock>> Acquire(
      const std::string& dir);
  ~RunDirLock();
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;

 private:
  RunDirLock(int dir_fd, int file_fd) : dir_fd_(dir_fd), file_fd_(file_fd) {}
  int dir_fd_;   // the lock; -1 where the file system has none for a dir
  int file_fd_;  // <dir>/LOCK
};

std::string EncodeCheckpoint(const v1::Checkpoint& ckpt);
absl::StatusOr<v1::Checkpoint> DecodeCheckpoint(const std::string& bytes);

// Every write first checks that the run dir is still the directory Init
// found at its path (device and inode, by stat(2) directly rather than
// through FileSystem, as RunDirLock locks the directory itself): one moved
// away and replaced by another holds another run, which must not get this
// one's generations.
class RunStore {
 public:
  RunStore(std::string dir, FileSystem* fs);

  // Makes the dir (and best/) and records its identity.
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
  // FailedPrecondition unless dir_ is the directory Init found (OK before
  // Init).
  absl::Status CheckSameDir() const;

  std::string dir_;
  FileSystem* fs_;
  bool have_identity_ = false;  // set by Init
  uint64_t dev_ = 0, ino_ = 0;
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_RUN_STORE_H_
