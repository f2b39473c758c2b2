#include "wetbed/random.hpp"

#include <sys/random.h>

#include <cerrno>
#include <fstream>
#include <stdexcept>

namespace wetbed {

std::string random_hex(size_t n_bytes) {
  std::string bytes(n_bytes, '\0');
  size_t got = 0;
  while (got < n_bytes) {
    const ssize_t r = getrandom(bytes.data() + got, n_bytes - got, 0);
    if (r > 0) {
      got += static_cast<size_t>(r);
    } else if (r < 0 && errno != EINTR) {
      break;
    }
  }
  if (got < n_bytes) {  // no getrandom (old kernel): read the device itself
    std::ifstream urandom("/dev/urandom", std::ios::binary);
    urandom.read(bytes.data() + got, static_cast<std::streamsize>(n_bytes - got));
    if (urandom.gcount() != static_cast<std::streamsize>(n_bytes - got))
      throw std::runtime_error("cannot read random bytes (getrandom and /dev/urandom failed)");
  }
  static const char* const kHex = "0123456789abcdef";
  std::string out;
  out.reserve(2 * n_bytes);
  for (unsigned char b : bytes) {
    out += kHex[b >> 4];
    out += kHex[b & 15];
  }
  return out;
}

}  // namespace wetbed
