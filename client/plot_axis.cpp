#include "plot_axis.hpp"

#include <cctype>
#include <cmath>

#include "format.hpp"

namespace wetbed::client {

std::optional<std::vector<AxisFactor>> parse_axis(const std::string& s, std::string& error) {
  const size_t n = s.size();
  size_t i = 0;
  const auto fail = [&](size_t pos, const std::string& what) {
    error = what + (pos >= n ? std::string(" at the end") : " at character " + std::to_string(pos + 1) + " ('" + s.substr(pos) + "')");
    return std::optional<std::vector<AxisFactor>>();
  };
  const auto is_alpha = [](char ch) { return std::isalpha(static_cast<unsigned char>(ch)) || ch == '_'; };
  const auto is_digit = [](char ch) { return std::isdigit(static_cast<unsigned char>(ch)) != 0; };
  const auto skip_spaces = [&] {
    const size_t from = i;
    while (i < n && s[i] == ' ') ++i;
    return i > from;
  };
  std::vector<AxisFactor> factors;
  bool divide = false;
  skip_spaces();
  for (;;) {
    if (i >= n || !is_alpha(s[i])) return fail(i, "expected a swept key");
    AxisFactor f;
    const size_t key_start = i;
    while (i < n && (is_alpha(s[i]) || is_digit(s[i]))) ++i;
    f.key = s.substr(key_start, i - key_start);
    f.divide = divide;
    bool spaced = skip_spaces();
    const bool has_power = i < n && s[i] == '^';
    if (has_power) {
      ++i;
      skip_spaces();
      const bool paren = i < n && s[i] == '(';
      if (paren) {
        ++i;
        skip_spaces();
      }
      const size_t num_start = i;
      if (i < n && (s[i] == '+' || s[i] == '-')) ++i;
      size_t digits = 0;
      while (i < n && is_digit(s[i])) ++i, ++digits;
      if (i < n && s[i] == '.') {
        ++i;
        while (i < n && is_digit(s[i])) ++i, ++digits;
      }
      if (digits == 0) return fail(num_start, "expected a number after '^'");
      if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        size_t k = i + 1;
        if (k < n && (s[k] == '+' || s[k] == '-')) ++k;
        const size_t exp_digits_start = k;
        while (k < n && is_digit(s[k])) ++k;
        if (k > exp_digits_start) i = k;
      }
      const std::optional<double> power = parse_double(s.substr(num_start, i - num_start));
      if (!power || !std::isfinite(*power)) return fail(num_start, "the exponent is out of range");
      f.power = *power;
      if (paren) {
        skip_spaces();
        if (i >= n || s[i] != ')') return fail(i, "expected ')'");
        ++i;
      }
      spaced = skip_spaces();
    }
    factors.push_back(f);
    if (i >= n) return factors;
    if (s[i] == '*' || s[i] == '/') {
      divide = s[i] == '/';
      ++i;
      skip_spaces();
    } else if (spaced) {
      divide = false;
    } else {
      return fail(i, has_power ? "expected '*', '/' or a space" : "expected '*', '/', '^' or a space");
    }
  }
}

}  // namespace wetbed::client
