#pragma once
// Input quoted in error messages.
#include <cstddef>
#include <string>
#include <string_view>

namespace wetbed {

// The most bytes of one piece of input (a value, a token, a name) that a
// message quotes: enough to recognise it, short enough that a message about a
// 1 MiB value stays a few hundred bytes (the server sends messages in gRPC
// trailers, which the client limits to 8 KiB).
constexpr size_t kMaxEchoBytes = 200;

// At most `max_bytes` of `s`, cut before a UTF-8 continuation byte (messages
// travel in proto3 strings, which must stay valid UTF-8) and marked with the
// size of the whole.
std::string cut_for_message(std::string_view s, size_t max_bytes = kMaxEchoBytes);

}  // namespace wetbed
