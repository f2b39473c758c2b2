#pragma once
// Random tokens from the operating system's random source (random.cpp).
#include <cstddef>
#include <string>

namespace wetbed {

// n_bytes from the OS's random source as 2 n_bytes lowercase hex digits
// (getrandom, else /dev/urandom; std::runtime_error if neither gives them).
std::string random_hex(size_t n_bytes);

}  // namespace wetbed
