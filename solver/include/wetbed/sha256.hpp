#pragma once
// SHA-256 (FIPS 180-4) of a byte string, as 64 lowercase hex digits: the scene
// hash and, in the service, result-file checksums.
#include <cstddef>
#include <string>

namespace wetbed {

std::string sha256_hex(const void* data, size_t size);
inline std::string sha256_hex(const std::string& s) { return sha256_hex(s.data(), s.size()); }

}  // namespace wetbed
