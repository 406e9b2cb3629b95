// TensorBoard event files of the per-generation scalars (--tensorboard_dir):
// the TFRecord framing (length, masked CRC-32C of the length, the record,
// its masked CRC-32C) around tensorflow.Event messages encoded here by hand
// (wall_time, step, file_version or a Summary of simple_value scalars). No
// TensorFlow needed to write them; TensorBoard reads them as any run's.
#ifndef MLIN_COORDINATOR_TENSORBOARD_H_
#define MLIN_COORDINATOR_TENSORBOARD_H_

#include <cstdint>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mlin {

// CRC-32C (Castagnoli), as TFRecord uses it, and its mask.
uint32_t Crc32c(absl::string_view data);
uint32_t MaskedCrc32c(absl::string_view data);

// One TFRecord around `data`.
std::string TfRecord(absl::string_view data);

// An Event with a Summary of scalars (tag, value) at `step`.
std::string ScalarEvent(double wall_time, int64_t step,
                        const std::vector<std::pair<std::string, float>>& v);
// The first Event of a file: file_version "brain.Event:2".
std::string FileVersionEvent(double wall_time);

class TensorBoardWriter {
 public:
  // Creates `dir` if needed and a new events file in it
  // (events.out.tfevents.<seconds>.<host>.<pid>); InvalidArgument names
  // --tensorboard_dir when it cannot.
  static absl::StatusOr<std::unique_ptr<TensorBoardWriter>> Open(
      const std::string& dir);
  ~TensorBoardWriter();

  // Appends one step's scalars and flushes. Errors are returned (the caller
  // logs them; a run does not stop for its TensorBoard file).
  absl::Status Write(int64_t step,
                     const std::vector<std::pair<std::string, float>>& v);
  const std::string& path() const { return path_; }

 private:
  TensorBoardWriter(std::FILE* f, std::string path)
      : file_(f), path_(std::move(path)) {}
  std::FILE* file_;
  std::string path_;
};

}  // namespace mlin

#endif  // MLIN_COORDINATOR_TENSORBOARD_H_
