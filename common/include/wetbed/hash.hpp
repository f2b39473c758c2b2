#pragma once
// SHA-256 of buffers (wetbed/sha256.hpp: sha256_hex, Sha256Stream) and of
// files (hash.cpp), as 64 lowercase hex digits.
#include <string>

#include "wetbed/sha256.hpp"

namespace wetbed {

// SHA-256 of a file's bytes (hex); throws std::runtime_error if it cannot be read.
std::string sha256_file_hex(const std::string& path);

// True for 64 lowercase hex digits.
bool is_sha256_hex(const std::string& s);

}  // namespace wetbed
