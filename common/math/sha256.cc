#include "common/math/sha256.h"

#include <openssl/evp.h>

#include <memory>

#include "glog/logging.h"

namespace mlin {

namespace {

// The algorithm is fetched once (a fetch per call would cost more than the
// hash), and each thread keeps one context.
const EVP_MD* Sha256Md() {
  static const EVP_MD* md = [] {
    const EVP_MD* m = EVP_MD_fetch(nullptr, "SHA256", nullptr);
    CHECK(m != nullptr) << "OpenSSL has no SHA256";
    return m;
  }();
  return md;
}

struct CtxDeleter {
  void operator()(EVP_MD_CTX* c) const { EVP_MD_CTX_free(c); }
};

}  // namespace

void Sha256(const uint8_t* data, size_t size, uint8_t digest[32]) {
  thread_local std::unique_ptr<EVP_MD_CTX, CtxDeleter> ctx(EVP_MD_CTX_new());
  unsigned int len = 0;
  CHECK(ctx && EVP_DigestInit_ex2(ctx.get(), Sha256Md(), nullptr) == 1 &&
        EVP_DigestUpdate(ctx.get(), data, size) == 1 &&
        EVP_DigestFinal_ex(ctx.get(), digest, &len) == 1 && len == 32)
      << "SHA-256 failed";
}

}  // namespace mlin
