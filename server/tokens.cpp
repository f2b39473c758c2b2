#include "tokens.hpp"

#include "wetbed/random.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace wetbed {

namespace {

std::string trim(const std::string& s) {
  const char* ws = " \t\r\n";
  const size_t b = s.find_first_not_of(ws);
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(ws) - b + 1);
}

void fsync_dir(const std::filesystem::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

}  // namespace

std::string new_token() { return random_hex(32); }

std::string read_token(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read token file " + path.string() + ": " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  const std::string token = trim(text.str());
  if (token.empty()) throw std::runtime_error("token file " + path.string() + " is empty");
  if (token.find_first_of(" \t\r\n") != std::string::npos)
    throw std::runtime_error("token file " + path.string() + " holds more than one word");
  if (token.size() < kMinTokenBytes)
    throw std::runtime_error("token file " + path.string() + " holds a token of " + std::to_string(token.size()) +
                             " bytes, the minimum is " + std::to_string(kMinTokenBytes) +
                             " (the server writes 64 random hex digits)");
  return token;
}

// The token is written under a temporary name, fsynced, and then linked to
// its name (link fails if another start made one meanwhile): a crash at any
// point leaves either no token file or a complete one, never an empty one
// that would stop every later start.
std::string load_or_create_token(const std::filesystem::path& path) {
  if (std::filesystem::exists(path)) return read_token(path);
  const std::string token = new_token();
  const std::string tmp = path.string() + ".tmp." + random_hex(8);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) throw std::runtime_error("cannot create token file " + tmp + ": " + std::strerror(errno));
  const auto fail = [&](const char* what) {
    const int err = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw std::runtime_error(std::string("cannot ") + what + " token file " + path.string() + ": " +
                             std::strerror(err));
  };
  ::fchmod(fd, 0600);  // whatever the umask
  size_t done = 0;
  while (done < token.size()) {
    const ssize_t n = ::write(fd, token.data() + done, token.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail("write");
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) fail("fsync");
  ::close(fd);
  const int linked = ::link(tmp.c_str(), path.c_str());
  const int link_errno = errno;
  ::unlink(tmp.c_str());
  if (linked != 0) {
    if (link_errno == EEXIST) return read_token(path);  // another start was first
    throw std::runtime_error("cannot create token file " + path.string() + ": " + std::strerror(link_errno));
  }
  fsync_dir(path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path());
  return token;
}

bool constant_time_equal(std::string_view a, std::string_view b) {
  // Every byte of `a` is compared (against a byte of b, or against itself
  // when b is shorter), so the time does not tell where they differ.
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < a.size(); ++i) {
    const unsigned char x = static_cast<unsigned char>(a[i]);
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : static_cast<unsigned char>(~x);
    diff |= static_cast<unsigned char>(x ^ y);
  }
  return diff == 0;
}

std::optional<Role> role_of(std::string_view authorization, const std::string& client_token,
                            const std::string& worker_token) {
  constexpr std::string_view kScheme = "bearer ";
  if (authorization.size() <= kScheme.size()) return std::nullopt;
  for (size_t i = 0; i < kScheme.size(); ++i) {
    char c = authorization[i];
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
    if (c != kScheme[i]) return std::nullopt;
  }
  std::string_view token = authorization.substr(kScheme.size());
  while (!token.empty() && (token.front() == ' ' || token.front() == '\t')) token.remove_prefix(1);
  while (!token.empty() && (token.back() == ' ' || token.back() == '\t')) token.remove_suffix(1);
  // Both comparisons always run.
  const bool client = constant_time_equal(token, client_token);
  const bool worker = constant_time_equal(token, worker_token);
  if (client) return Role::Client;
  if (worker) return Role::Worker;
  return std::nullopt;
}

}  // namespace wetbed
