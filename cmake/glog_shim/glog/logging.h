// A minimal stand-in for glog's CHECK and LOG, for builds of the core where
// glog is not installed for the target (the aarch64 cross build of
// scripts/numerics_aarch64.sh: Debian's arm64 glog cannot be installed
// beside the amd64 one). CMake option MLIN_GLOG_SHIM; never used by the
// normal build.
#ifndef MLIN_CMAKE_GLOG_SHIM_GLOG_LOGGING_H_
#define MLIN_CMAKE_GLOG_SHIM_GLOG_LOGGING_H_

#include <cstdlib>
#include <iostream>
#include <sstream>

namespace mlin_glog_shim {

class Message {
 public:
  Message(const char* file, int line, bool fatal) : fatal_(fatal) {
    s_ << file << ":" << line << ": ";
  }
  ~Message() {
    std::cerr << s_.str() << std::endl;
    if (fatal_) std::abort();
  }
  std::ostream& stream() { return s_; }

 private:
  bool fatal_;
  std::ostringstream s_;
};

struct Voidify {
  void operator&(std::ostream&) {}
};

}  // namespace mlin_glog_shim

#define MLIN_SHIM_CHECK(cond)                                             \
  (cond) ? (void)0                                                        \
         : mlin_glog_shim::Voidify() &                                    \
               mlin_glog_shim::Message(__FILE__, __LINE__, true).stream() \
                   << "Check failed: " #cond " "
#define CHECK(c) MLIN_SHIM_CHECK(c)
#define CHECK_EQ(a, b) MLIN_SHIM_CHECK((a) == (b))
#define CHECK_NE(a, b) MLIN_SHIM_CHECK((a) != (b))
#define CHECK_LE(a, b) MLIN_SHIM_CHECK((a) <= (b))
#define CHECK_LT(a, b) MLIN_SHIM_CHECK((a) < (b))
#define CHECK_GE(a, b) MLIN_SHIM_CHECK((a) >= (b))
#define CHECK_GT(a, b) MLIN_SHIM_CHECK((a) > (b))
#define LOG(severity)                                                          \
  mlin_glog_shim::Message(__FILE__, __LINE__, false).stream() << #severity ":" \
                                                                           " "

#endif  // MLIN_CMAKE_GLOG_SHIM_GLOG_LOGGING_H_
