// Tests that try bad input record each case and its answer here when
// MLIN_ROBUSTNESS_LOG names a file; analysis/make_robustness.sh turns the log
// into docs/ROBUSTNESS.md, so the document lists exactly what the tests try.
#ifndef MLIN_COMMON_TESTING_ROBUSTNESS_LOG_H_
#define MLIN_COMMON_TESTING_ROBUSTNESS_LOG_H_

#include <cstdlib>
#include <fstream>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"

namespace mlin {

// Printable ASCII only: other bytes as \xNN, table pipes escaped.
inline std::string Printable(const std::string& s) {
  std::string out;
  for (unsigned char c : s) {
    if (c == '|') {
      out += "\\|";
    } else if (c < 0x20 || c >= 0x7f) {
      out += absl::StrFormat("\\x%02x", c);
    } else {
      out += static_cast<char>(c);
    }
  }
  return out;
}

inline void RecordCase(const std::string& area, const std::string& what,
                       const absl::Status& answer) {
  const char* path = std::getenv("MLIN_ROBUSTNESS_LOG");
  if (!path) return;
  std::ofstream out(path, std::ios::app);
  std::string msg = Printable(std::string(answer.message()));
  if (msg.size() > 160) msg = msg.substr(0, 157) + "...";
  out << area << "\t" << Printable(what) << "\t"
      << absl::StatusCodeToString(answer.code()) << "\t" << msg << "\n";
}

}  // namespace mlin

#endif  // MLIN_COMMON_TESTING_ROBUSTNESS_LOG_H_
