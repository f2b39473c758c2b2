#pragma once
// Incremental SHA-256 (FIPS 180-4) for files streamed in chunks (uploads,
// downloads). Gives the same digest as wetbed::sha256_hex of the whole buffer.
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

// SHA-256 of a file's bytes (hex); throws std::runtime_error if it cannot be read.
std::string sha256_file_hex(const std::string& path);

// True for 64 lowercase hex digits.
bool is_sha256_hex(const std::string& s);

}  // namespace wetbed
