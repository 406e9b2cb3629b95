// Test helpers for the run directory: a temporary directory, and a file
// system that injects write failures (leveldb-style fault injection through
// the file layer). Tests only.
#ifndef MLIN_COORDINATOR_FAULTY_FILE_SYSTEM_H_
#define MLIN_COORDINATOR_FAULTY_FILE_SYSTEM_H_

#include <unistd.h>

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "coordinator/run_store.h"

namespace mlin {

// A fresh directory under /tmp, named prefix + a unique suffix.
inline std::string MakeTempDir(const std::string& prefix) {
  std::string tmpl = "/tmp/" + prefix + "XXXXXX";
  return std::string(mkdtemp(tmpl.data()));
}

// Passes everything to the real file system, except that atomic writes
// whose path contains `fail_substring` fail: every one of them when
// `fail_nth` is 0, else only the fail_nth-th (1-based).
class FaultyFileSystem : public FileSystem {
 public:
  std::string fail_substring;
  int fail_nth = 0;
  // Atomic writes so far whose path contained `fail_substring`.
  int matching_writes() const { return matching_writes_; }

  absl::Status WriteAtomic(const std::string& p,
                           const std::string& d) override {
    if (!fail_substring.empty() &&
        p.find(fail_substring) != std::string::npos) {
      ++matching_writes_;
      if (fail_nth == 0 || matching_writes_ == fail_nth) {
        return absl::InternalError("injected write failure: " + p);
      }
    }
    return base()->WriteAtomic(p, d);
  }
  absl::Status Append(const std::string& p, const std::string& d) override {
    return base()->Append(p, d);
  }
  absl::StatusOr<std::string> Read(const std::string& p) override {
    return base()->Read(p);
  }
  absl::Status Rename(const std::string& a, const std::string& b) override {
    return base()->Rename(a, b);
  }
  bool Exists(const std::string& p) override { return base()->Exists(p); }
  absl::Status MakeDirs(const std::string& p) override {
    return base()->MakeDirs(p);
  }

 private:
  static FileSystem* base() { return DefaultFileSystem(); }
  int matching_writes_ = 0;
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_FAULTY_FILE_SYSTEM_H_
