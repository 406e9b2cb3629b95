// libFuzzer: the HTTP server's request-head parser (http/http_server.h) on
// arbitrary bytes, cut where the server cuts them (the blank line, or its
// 8 KiB cap): it returns 0, 400 or 405 and never crashes; a parsed request
// has a path and only decoded parameters.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "http/http_server.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string head(reinterpret_cast<const char*>(data), size);
  const size_t end = head.find("\r\n\r\n");
  if (end != std::string::npos) head.resize(end);
  if (head.size() > 8192) head.resize(8192);
  mlin::HttpRequest req;
  const int status = mlin::ParseRequestHead(head, &req);
  if (status != 0 && status != 400 && status != 405) std::abort();
  if (status == 0) {
    if (head.compare(0, 5, "GET /") != 0) std::abort();
    mlin::HttpRequest again;
    if (mlin::ParseRequestHead(head, &again) != 0 || again.path != req.path ||
        again.params != req.params) {
      std::abort();  // deterministic
    }
    (void)mlin::IntParam(req, "since", 0, 0, 100000000);
  }
  return 0;
}
