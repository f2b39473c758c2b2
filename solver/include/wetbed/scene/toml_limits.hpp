#pragma once
// Limits on TOML text, checked before the text reaches the TOML parser.
//
// toml++ builds nested tables and values recursively: a key of 50,000 dotted
// parts (`z.z.z... = 1`, 100 KB), a `[t.t.t...]` header of as many parts or
// 50,000 nested arrays overflow the stack and kill the process (the server
// under `validate_only`, or `wetbed-worker run`). A linear scan of the text
// without recursion refuses such input first, naming the line, what is too
// deep or too long, and the limit. Every place that parses TOML (scene files,
// sweep files) calls it.
//
// The limits are far above what a scene or a sweep file needs: scene keys
// have one part and at most about 25 bytes, sweep files use headers of two
// parts ([[sweep.points]]) and nest values two deep
// (`Bo = { linspace = [0, 10, 5] }`).
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace wetbed {

struct TomlLimits {
  int64_t max_key_parts = 16;   // dotted parts of one key or table header
  int64_t max_key_bytes = 256;  // bytes of one key or table header as written
  int64_t max_nesting = 16;     // arrays and inline tables inside each other
};

// The first limit the text breaks: its line (1-based) and what broke it
// ("key has 50000 dotted parts, the limit is 16").
struct TomlLimitBreach {
  int64_t line = 0;
  std::string what;
};

// Scans the text as TOML's lexical rules go (strings, comments, keys, table
// headers, arrays, inline tables) without checking its syntax, which is left
// to the parser. Linear in the text's size, constant stack.
std::optional<TomlLimitBreach> find_toml_limit_breach(std::string_view text, const TomlLimits& limits = {});

}  // namespace wetbed
