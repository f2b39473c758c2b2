#pragma once
// The axis expressions of `wetbed plot --x` (plot_axis.cpp): a swept key, or
// a product of powers of swept keys.
#include <optional>
#include <string>
#include <vector>

namespace wetbed::client {

// plot --x: a product of powers of swept keys, "Bo*Lambda^0.25",
// "Bo Lambda^0.25" (a space multiplies), "Bo/phi^-0.5". A factor is a key
// ([A-Za-z_][A-Za-z0-9_]*) with an optional exponent '^' NUMBER (sign,
// decimals and an e-exponent allowed, optionally in parentheses); '/'
// divides by the next factor. A plain key is the one-factor case.
struct AxisFactor {
  std::string key;
  double power = 1.0;  // as written
  bool divide = false;
};

// The factors, or nothing with `error` saying what is wrong where.
std::optional<std::vector<AxisFactor>> parse_axis(const std::string& s, std::string& error);

}  // namespace wetbed::client
