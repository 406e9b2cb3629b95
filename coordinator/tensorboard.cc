#include "coordinator/tensorboard.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <memory>

#include "absl/strings/str_cat.h"

namespace mlin {

namespace {

const uint32_t* Crc32cTable() {
  static const auto* table = [] {
    auto* t = new uint32_t[256];
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (c & 1 ? 0x82F63B78u : 0);
      t[i] = c;
    }
    return t;
  }();
  return table;
}

void PutVarint(uint64_t v, std::string* out) {
  while (v >= 0x80) {
    out->push_back(static_cast<char>((v & 0x7f) | 0x80));
    v >>= 7;
  }
  out->push_back(static_cast<char>(v));
}

void PutFixed(const void* p, int n, std::string* out) {
  // Little-endian hosts only (every target mlin builds for).
  out->append(static_cast<const char*>(p), n);
}

void PutBytesField(int field, absl::string_view bytes, std::string* out) {
  PutVarint(static_cast<uint64_t>(field) << 3 | 2, out);
  PutVarint(bytes.size(), out);
  out->append(bytes.data(), bytes.size());
}

std::string EventHeader(double wall_time, int64_t step) {
  std::string e;
  PutVarint(1 << 3 | 1, &e);  // wall_time: fixed64 double
  PutFixed(&wall_time, 8, &e);
  if (step != 0) {
    PutVarint(2 << 3 | 0, &e);  // step: varint
    PutVarint(static_cast<uint64_t>(step), &e);
  }
  return e;
}

double Now() {
  return std::chrono::duration<double>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace

uint32_t Crc32c(absl::string_view data) {
  const uint32_t* t = Crc32cTable();
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : data) c = t[(c ^ b) & 0xff] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

uint32_t MaskedCrc32c(absl::string_view data) {
  const uint32_t c = Crc32c(data);
  return ((c >> 15) | (c << 17)) + 0xa282ead8u;
}

std::string TfRecord(absl::string_view data) {
  std::string out;
  const uint64_t n = data.size();
  std::string len;
  PutFixed(&n, 8, &len);
  const uint32_t len_crc = MaskedCrc32c(len);
  const uint32_t data_crc = MaskedCrc32c(data);
  out += len;
  PutFixed(&len_crc, 4, &out);
  out.append(data.data(), data.size());
  PutFixed(&data_crc, 4, &out);
  return out;
}

std::string ScalarEvent(double wall_time, int64_t step,
                        const std::vector<std::pair<std::string, float>>& v) {
  std::string summary;
  for (const auto& [tag, value] : v) {
    std::string val;
    PutBytesField(1, tag, &val);  // Summary.Value.tag
    PutVarint(2 << 3 | 5, &val);  // simple_value: fixed32 float
    PutFixed(&value, 4, &val);
    PutBytesField(1, val, &summary);  // Summary.value
  }
  std::string e = EventHeader(wall_time, step);
  PutBytesField(5, summary, &e);  // Event.summary
  return e;
}

std::string FileVersionEvent(double wall_time) {
  std::string e = EventHeader(wall_time, 0);
  PutBytesField(3, "brain.Event:2", &e);  // Event.file_version
  return e;
}

absl::StatusOr<std::unique_ptr<TensorBoardWriter>> TensorBoardWriter::Open(
    const std::string& dir) {
  if (dir.empty()) {
    return absl::InvalidArgumentError("--tensorboard_dir is empty");
  }
  std::string partial;
  for (size_t i = 0; i <= dir.size(); ++i) {
    if (i == dir.size() || dir[i] == '/') {
      if (!partial.empty() && ::mkdir(partial.c_str(), 0755) != 0 &&
          errno != EEXIST) {
        return absl::InvalidArgumentError(
            absl::StrCat("--tensorboard_dir=", dir, ": cannot create ", partial,
                         ": ", std::strerror(errno)));
      }
    }
    if (i < dir.size()) partial += dir[i];
  }
  char host[256] = "host";
  ::gethostname(host, sizeof host - 1);
  const double now = Now();
  const std::string path =
      absl::StrCat(dir, "/events.out.tfevents.", static_cast<int64_t>(now), ".",
                   host, ".", ::getpid());
  std::FILE* f = std::fopen(path.c_str(), "ab");
  if (!f) {
    return absl::InvalidArgumentError(absl::StrCat("--tensorboard_dir=", dir,
                                                   ": cannot write ", path,
                                                   ": ", std::strerror(errno)));
  }
  std::unique_ptr<TensorBoardWriter> w(new TensorBoardWriter(f, path));
  const std::string first = TfRecord(FileVersionEvent(now));
  if (std::fwrite(first.data(), 1, first.size(), f) != first.size() ||
      std::fflush(f) != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("--tensorboard_dir=", dir, ": cannot write ", path));
  }
  return w;
}

TensorBoardWriter::~TensorBoardWriter() { std::fclose(file_); }

absl::Status TensorBoardWriter::Write(
    int64_t step, const std::vector<std::pair<std::string, float>>& v) {
  const std::string rec = TfRecord(ScalarEvent(Now(), step, v));
  if (std::fwrite(rec.data(), 1, rec.size(), file_) != rec.size() ||
      std::fflush(file_) != 0) {
    return absl::UnavailableError(absl::StrCat("cannot append to ", path_));
  }
  return absl::OkStatus();
}

}  // namespace mlin
