#pragma once
// SHA-256 (FIPS 180-4) by OpenSSL's EVP interface: the scene hash and
// result-file checksums. Files streamed in chunks (uploads, downloads) use
// Sha256Stream; a whole buffer can use sha256_hex. Both give 64 lowercase hex
// digits.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

struct evp_md_ctx_st;  // OpenSSL's EVP_MD_CTX

namespace wetbed {

class Sha256Stream {
 public:
  Sha256Stream();
  ~Sha256Stream();
  Sha256Stream(const Sha256Stream&) = delete;
  Sha256Stream& operator=(const Sha256Stream&) = delete;
  void update(const void* data, size_t size);
  // The digest as 64 lowercase hex digits; the object is spent afterwards
  // (call reset() to reuse it).
  std::string hex_digest();
  void reset();
  uint64_t bytes() const { return total_; }

 private:
  struct FreeContext {
    void operator()(evp_md_ctx_st* c) const;
  };
  std::unique_ptr<evp_md_ctx_st, FreeContext> ctx_;
  uint64_t total_ = 0;
};

std::string sha256_hex(const void* data, size_t size);
inline std::string sha256_hex(const std::string& s) { return sha256_hex(s.data(), s.size()); }

}  // namespace wetbed
