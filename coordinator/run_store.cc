#include "coordinator/run_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "common/math/fnv.h"
#include "coordinator/crash_points.h"
#include "glog/logging.h"

namespace mlin {
namespace {

absl::Status Errno(const std::string& what) {
  return absl::InternalError(absl::StrCat(what, ": ", std::strerror(errno)));
}

absl::Status WriteAll(int fd, const std::string& data,
                      const std::string& path) {
  size_t off = 0;
  while (off < data.size()) {
    const ssize_t n = ::write(fd, data.data() + off, data.size() - off);
    if (n < 0) {
      if (errno == EINTR) continue;
      return Errno("write " + path);
    }
    off += static_cast<size_t>(n);
  }
  return absl::OkStatus();
}

std::string DirOf(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? "." : path.substr(0, slash);
}

absl::Status SyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return Errno("open dir " + dir);
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return Errno("fsync dir " + dir);
  return absl::OkStatus();
}

class PosixFileSystem : public FileSystem {
 public:
  absl::Status WriteAtomic(const std::string& path,
                           const std::string& data) override {
    const std::string tmp = path + ".tmp";
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0) return Errno("open " + tmp);
    absl::Status st = WriteAll(fd, data, tmp);
    if (st.ok() && ::fsync(fd) != 0) st = Errno("fsync " + tmp);
    ::close(fd);
    if (!st.ok()) return st;
    if (::rename(tmp.c_str(), path.c_str()) != 0) return Errno("rename " + tmp);
    return SyncDir(DirOf(path));
  }
  absl::Status Append(const std::string& path,
                      const std::string& data) override {
    const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd < 0) return Errno("open " + path);
    absl::Status st = WriteAll(fd, data, path);
    if (st.ok() && ::fsync(fd) != 0) st = Errno("fsync " + path);
    ::close(fd);
    return st;
  }
  absl::StatusOr<std::string> Read(const std::string& path) override {
    FILE* f = std::fopen(path.c_str(), "rb");
    if (!f) {
      if (errno == ENOENT) return absl::NotFoundError(path + " does not exist");
      return Errno("open " + path);
    }
    std::string out;
    char buf[1 << 16];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.append(buf, n);
    const bool err = std::ferror(f);
    std::fclose(f);
    if (err) return Errno("read " + path);
    return out;
  }
  absl::Status Rename(const std::string& from, const std::string& to) override {
    if (::rename(from.c_str(), to.c_str()) != 0) return Errno("rename " + from);
    return SyncDir(DirOf(to));
  }
  bool Exists(const std::string& path) override {
    struct stat st;
    return ::stat(path.c_str(), &st) == 0;
  }
  absl::Status MakeDirs(const std::string& path) override {
    std::string cur;
    for (absl::string_view part : absl::StrSplit(path, '/')) {
      if (part.empty()) {
        if (cur.empty()) cur = "/";
        continue;
      }
      if (!cur.empty() && cur.back() != '/') cur += '/';
      cur += std::string(part);
      if (::mkdir(cur.c_str(), 0755) != 0 && errno != EEXIST) {
        return Errno("mkdir " + cur);
      }
    }
    return absl::OkStatus();
  }
};

uint64_t Checksum(const std::string& s) {
  Fnv1a h;
  h.Mix(s.data(), s.size());
  return h.value();
}

void PutU64(uint64_t v, std::string* s) {
  for (int i = 0; i < 8; ++i)
    s->push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
uint64_t GetU64(const char* p) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i)
    v |= uint64_t{static_cast<unsigned char>(p[i])} << (8 * i);
  return v;
}

}  // namespace

FileSystem* DefaultFileSystem() {
  static PosixFileSystem* fs = new PosixFileSystem;
  return fs;
}

std::string EncodeCheckpoint(const v1::Checkpoint& ckpt) {
  const std::string body = ckpt.SerializeAsString();
  std::string out = "MLCK";
  PutU64(body.size(), &out);
  PutU64(Checksum(body), &out);
  out += body;
  return out;
}

absl::StatusOr<v1::Checkpoint> DecodeCheckpoint(const std::string& bytes) {
  if (bytes.size() < 20 || bytes.compare(0, 4, "MLCK") != 0) {
    return absl::DataLossError("not an mlin checkpoint (bad header)");
  }
  const uint64_t len = GetU64(bytes.data() + 4);
  const uint64_t sum = GetU64(bytes.data() + 12);
  if (len != bytes.size() - 20) {
    return absl::DataLossError(
        absl::StrCat("checkpoint is torn: ", bytes.size() - 20,
                     " body bytes, header says ", len));
  }
  const std::string body = bytes.substr(20);
  if (Checksum(body) != sum)
    return absl::DataLossError("checkpoint checksum mismatch");
  v1::Checkpoint ckpt;
  if (!ckpt.ParseFromString(body)) {
    return absl::DataLossError("checkpoint body does not parse");
  }
  return ckpt;
}

RunStore::RunStore(std::string dir, FileSystem* fs)
    : dir_(std::move(dir)), fs_(fs) {}

absl::Status RunStore::Init() {
  absl::Status st = fs_->MakeDirs(dir_);
  if (!st.ok()) return st;
  st = fs_->MakeDirs(dir_ + "/best");
  if (!st.ok()) return st;
  struct stat id;
  if (::stat(dir_.c_str(), &id) != 0) return Errno("stat " + dir_);
  dev_ = static_cast<uint64_t>(id.st_dev);
  ino_ = static_cast<uint64_t>(id.st_ino);
  have_identity_ = true;
  return absl::OkStatus();
}

namespace {

// The pid that holds a flock on the file `fd` is open on, from the kernel's
// table (/proc/locks: "1: FLOCK  ADVISORY  WRITE <pid> <maj>:<min>:<inode>
// ..."); 0 when it cannot tell (no procfs, another pid namespace).
int FlockHolder(int fd) {
  struct stat st;
  if (::fstat(fd, &st) != 0) return 0;
  FILE* f = std::fopen("/proc/locks", "r");
  if (!f) return 0;
  int holder = 0;
  char line[256];
  while (holder == 0 && std::fgets(line, sizeof line, f)) {
    char kind[16] = {};
    int pid = 0;
    unsigned maj = 0, min = 0;
    unsigned long long ino = 0;  // NOLINT(runtime/int): sscanf's %llu
    // Waiters' lines ("1: -> FLOCK ...") fail the match on kind.
    if (std::sscanf(line, "%*d: %15s %*s %*s %d %x:%x:%llu", kind, &pid, &maj,
                    &min, &ino) == 5 &&
        std::strcmp(kind, "FLOCK") == 0 && ino == st.st_ino &&
        maj == major(st.st_dev) && min == minor(st.st_dev)) {
      holder = pid;
    }
  }
  std::fclose(f);
  return holder;
}

// Whom a refused Acquire collided with: the kernel's word for the lock that
// refused it, else the pid in <dir>/LOCK (which anyone could have deleted or
// rewritten), else "?".
std::string LockHolder(int locked_fd, const std::string& lock_path) {
  if (const int pid = FlockHolder(locked_fd); pid > 0) return absl::StrCat(pid);
  const int fd = ::open(lock_path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return "?";
  char buf[32] = {};
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  ::close(fd);
  std::string holder = n > 0 ? std::string(buf, n) : std::string();
  holder = holder.substr(0, holder.find('\n'));
  return holder.empty() ? "?" : holder;
}

absl::Status InUse(const std::string& dir, const std::string& holder) {
  return absl::FailedPreconditionError(absl::StrCat(
      "run dir ", dir, " is in use by another coordinator (pid ", holder,
      "); wait for it to end, or choose another --run_dir"));
}

// flock(2) on the run dir itself: its fd, or -1 where the file system cannot
// lock a directory (NFS emulates flock with byte-range locks, and an
// exclusive one needs a file open for writing, which a directory cannot be).
absl::StatusOr<int> LockDir(const std::string& dir,
                            const std::string& lock_path) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot open run dir ", dir, ": ", std::strerror(errno)));
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    const std::string holder = LockHolder(fd, lock_path);
    ::close(fd);
    if (err == EWOULDBLOCK) return InUse(dir, holder);
    if (err == EBADF || err == ENOLCK || err == EINVAL || err == EOPNOTSUPP) {
      LOG(WARNING) << "cannot lock the run dir " << dir << " itself ("
                   << std::strerror(err) << "; a network file system?): "
                   << "locking " << lock_path
                   << " only, which deleting it would unlock";
      return -1;
    }
    return absl::UnavailableError(
        absl::StrCat("cannot lock run dir ", dir, ": ", std::strerror(err)));
  }
  // The path could have been moved to another directory between the open
  // and the flock; the lock is only worth having on the one at the path.
  struct stat locked, at_path;
  if (::fstat(fd, &locked) != 0 || ::stat(dir.c_str(), &at_path) != 0 ||
      locked.st_dev != at_path.st_dev || locked.st_ino != at_path.st_ino) {
    ::close(fd);
    return absl::FailedPreconditionError(absl::StrCat(
        "run dir ", dir, " was replaced while it was being locked"));
  }
  return fd;
}

// flock(2) on <dir>/LOCK, which then gets this process's pid: its fd.
absl::StatusOr<int> LockPidFile(const std::string& dir,
                                const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot open ", path, ": ", std::strerror(errno)));
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    const std::string holder = LockHolder(fd, path);
    ::close(fd);
    if (err == EWOULDBLOCK) return InUse(dir, holder);
    return absl::UnavailableError(
        absl::StrCat("cannot lock ", path, ": ", std::strerror(err)));
  }
  // The pid first, then the length: a reader never sees a pid torn by the
  // truncation (it reads up to the newline).
  const std::string pid = absl::StrCat(::getpid(), "\n");
  if (::pwrite(fd, pid.data(), pid.size(), 0) !=
          static_cast<ssize_t>(pid.size()) ||
      ::ftruncate(fd, static_cast<off_t>(pid.size())) != 0) {
    LOG(WARNING) << "cannot record the pid in " << path;
  }
  return fd;
}

}  // namespace

absl::StatusOr<std::unique_ptr<RunDirLock>> RunDirLock::Acquire(
    const std::string& dir) {
  const std::string path = dir + "/LOCK";
  // The directory first: a refusal leaves LOCK as it found it.
  auto dir_fd = LockDir(dir, path);
  if (!dir_fd.ok()) return dir_fd.status();
  auto file_fd = LockPidFile(dir, path);
  if (!file_fd.ok()) {
    if (*dir_fd >= 0) ::close(*dir_fd);
    return file_fd.status();
  }
  return std::unique_ptr<RunDirLock>(new RunDirLock(*dir_fd, *file_fd));
}

RunDirLock::~RunDirLock() {
  ::close(file_fd_);
  if (dir_fd_ >= 0) ::close(dir_fd_);
}

absl::Status RunStore::CheckSameDir() const {
  if (!have_identity_) return absl::OkStatus();
  struct stat st;
  if (::stat(dir_.c_str(), &st) != 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("run dir ", dir_, " is gone (", std::strerror(errno),
                     "); stopping rather than writing elsewhere"));
  }
  if (static_cast<uint64_t>(st.st_dev) != dev_ ||
      static_cast<uint64_t>(st.st_ino) != ino_) {
    return absl::FailedPreconditionError(absl::StrCat(
        "run dir ", dir_,
        " was replaced by another directory since this coordinator opened "
        "it; stopping rather than writing into another run"));
  }
  return absl::OkStatus();
}

absl::Status RunStore::WriteConfig(const std::string& text) {
  if (absl::Status st = CheckSameDir(); !st.ok()) return st;
  return fs_->WriteAtomic(dir_ + "/config.textproto", text);
}

absl::Status RunStore::AppendMetrics(const std::string& json_line) {
  if (absl::Status st = CheckSameDir(); !st.ok()) return st;
  return fs_->Append(MetricsPath(), json_line + "\n");
}

absl::Status RunStore::TruncateMetricsAfter(int generation) {
  if (absl::Status st = CheckSameDir(); !st.ok()) return st;
  if (!fs_->Exists(MetricsPath())) return absl::OkStatus();
  auto text = fs_->Read(MetricsPath());
  if (!text.ok()) return text.status();
  std::string kept;
  for (absl::string_view line :
       absl::StrSplit(*text, '\n', absl::SkipEmpty())) {
    int g = -1;
    const std::string l(line);
    if (l.back() != '}' ||
        std::sscanf(l.c_str(), "{\"generation\":%d", &g) != 1) {
      continue;  // torn
    }
    if (g <= generation) absl::StrAppend(&kept, line, "\n");
  }
  return fs_->WriteAtomic(MetricsPath(), kept);
}

std::string RunStore::BestPath(int generation) const {
  return absl::StrFormat("%s/best/gen_%06d.mlg", dir_, generation);
}

absl::Status RunStore::SaveBest(int generation, const Genome& genome) {
  if (absl::Status st = CheckSameDir(); !st.ok()) return st;
  return fs_->WriteAtomic(BestPath(generation), SerializeGenome(genome));
}

absl::Status RunStore::SaveChampion(const Genome& genome) {
  if (absl::Status st = CheckSameDir(); !st.ok()) return st;
  return fs_->WriteAtomic(ChampionPath(), SerializeGenome(genome));
}

absl::Status RunStore::SaveCheckpoint(const v1::Checkpoint& ckpt) {
  absl::Status st = CheckSameDir();
  if (!st.ok()) return st;
  const std::string tmp = CheckpointPath() + ".new";
  st = fs_->WriteAtomic(tmp, EncodeCheckpoint(ckpt));
  if (!st.ok()) return st;
  if (fs_->Exists(CheckpointPath())) {
    st = fs_->Rename(CheckpointPath(), PrevCheckpointPath());
    if (!st.ok()) return st;
    CrashPoint(ckpt.generation(), "between_renames");
  }
  st = fs_->Rename(tmp, CheckpointPath());
  if (!st.ok()) return st;
  return absl::OkStatus();
}

absl::StatusOr<v1::Checkpoint> RunStore::LoadCheckpoint() {
  bool any_exists = false;
  for (const std::string& path : {CheckpointPath(), PrevCheckpointPath()}) {
    if (!fs_->Exists(path)) continue;
    any_exists = true;
    auto bytes = fs_->Read(path);
    if (!bytes.ok()) {
      LOG(WARNING) << "cannot read " << path << ": " << bytes.status();
      continue;
    }
    auto ckpt = DecodeCheckpoint(*bytes);
    if (ckpt.ok()) {
      if (path == PrevCheckpointPath()) {
        LOG(WARNING)
            << "newest checkpoint unusable; resuming from the previous "
               "one, "
            << path;
      }
      return ckpt;
    }
    LOG(WARNING) << path << ": " << ckpt.status();
  }
  if (any_exists) {
    // Never fall back to a fresh start over a run whose checkpoints exist
    // but cannot be used: that would erase the run.
    return absl::DataLossError(
        absl::StrCat("checkpoints in ", dir_,
                     " exist but none is usable (see the warnings); "
                     "refusing to start over"));
  }
  return absl::NotFoundError(absl::StrCat("no checkpoint in ", dir_));
}

}  // namespace mlin
