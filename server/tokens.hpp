#pragma once
// Bearer tokens of wetbed-server (docs/service.md, "Security"): one for clients
// (SweepService), one for workers (WorkerService).
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

namespace wetbed {

// 32 random bytes (getrandom, else /dev/urandom) as 64 lowercase hex digits.
std::string new_token();

// The token in `path`, created first when the file does not exist: a new
// token written with open(O_CREAT | O_EXCL, 0600), fsynced, the folder
// fsynced. An existing file is read (surrounding whitespace dropped). Throws
// std::runtime_error naming the file for an unreadable, empty or too short file.
std::string load_or_create_token(const std::filesystem::path& path);

// A token shorter than this is refused: a few bytes can be guessed by anyone
// who can reach the port (the server's own tokens are 64 hex digits).
constexpr size_t kMinTokenBytes = 16;

// The token in an existing file (given with --client-token-file / --worker-token-file).
// Throws std::runtime_error naming the file for one shorter than kMinTokenBytes.
std::string read_token(const std::filesystem::path& path);

// Equality in time that depends only on the lengths, not on where the bytes differ.
bool constant_time_equal(std::string_view a, std::string_view b);

enum class Role { Client, Worker };

// Which role an "authorization" metadata value grants: "Bearer <token>"
// (scheme case-insensitive) matching one of the tokens; nullopt otherwise.
std::optional<Role> role_of(std::string_view authorization, const std::string& client_token,
                            const std::string& worker_token);

}  // namespace wetbed
