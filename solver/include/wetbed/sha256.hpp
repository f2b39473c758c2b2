#pragma once
// SHA-256 (FIPS 180-4): the scene hash and result-file checksums. Files
// streamed in chunks (uploads, downloads) use Sha256Stream; a whole buffer
// can use sha256_hex. Both give 64 lowercase hex digits.
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>

namespace wetbed {

class Sha256Stream {
 public:
  Sha256Stream();
  void update(const void* data, size_t size);
  // The digest as 64 lowercase hex digits; the object is spent afterwards
  // (call reset() to reuse it).
  std::string hex_digest();
  void reset();
  uint64_t bytes() const { return total_; }

 private:
  void block(const unsigned char* p);
  std::array<uint32_t, 8> h_;
  std::array<unsigned char, 64> buf_;
  size_t used_ = 0;
  uint64_t total_ = 0;
};

std::string sha256_hex(const void* data, size_t size);
inline std::string sha256_hex(const std::string& s) { return sha256_hex(s.data(), s.size()); }

}  // namespace wetbed
