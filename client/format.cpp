#include "format.hpp"

#include <locale.h>
#include <wchar.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace wetbed::client {

size_t utf8_sequence(std::string_view s, size_t i) {
  const auto b = [&](size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = b(i);
  if (c < 0x80) return 1;
  size_t n = c >= 0xf0 && c <= 0xf4 ? 4 : c >= 0xe0 ? (c < 0xf0 ? 3 : 0) : c >= 0xc2 ? 2 : 0;
  if (n == 0 || i + n > s.size()) return 0;
  for (size_t k = 1; k < n; ++k)
    if ((b(i + k) & 0xc0) != 0x80) return 0;
  if (n == 3 && ((c == 0xe0 && b(i + 1) < 0xa0) || (c == 0xed && b(i + 1) >= 0xa0))) return 0;  // overlong, surrogate
  if (n == 4 && ((c == 0xf0 && b(i + 1) < 0x90) || (c == 0xf4 && b(i + 1) >= 0x90))) return 0;  // overlong, > U+10FFFF
  return n;
}

namespace {

// The code point of the valid n-byte sequence at s[i].
char32_t decode(std::string_view s, size_t i, size_t n) {
  const auto b = [&](size_t k) { return static_cast<char32_t>(static_cast<unsigned char>(s[i + k])); };
  switch (n) {
    case 1: return b(0);
    case 2: return (b(0) & 0x1f) << 6 | (b(1) & 0x3f);
    case 3: return (b(0) & 0x0f) << 12 | (b(1) & 0x3f) << 6 | (b(2) & 0x3f);
    default: return (b(0) & 0x07) << 18 | (b(1) & 0x3f) << 12 | (b(2) & 0x3f) << 6 | (b(3) & 0x3f);
  }
}

// The C.UTF-8 locale (part of glibc), whatever the process's own locale is;
// null where it is missing, and then every code point counts 1.
locale_t utf8_locale() {
  static const locale_t loc = newlocale(LC_CTYPE_MASK, "C.UTF-8", static_cast<locale_t>(nullptr));
  return loc;
}

size_t code_point_width(char32_t cp) {
  if (cp < 0x80) return 1;  // ASCII (control characters too: they are not expected in names)
  const locale_t loc = utf8_locale();
  if (loc == nullptr) return 1;
  const locale_t old = uselocale(loc);
  const int w = wcwidth(static_cast<wchar_t>(cp));
  uselocale(old);
  return w < 0 ? 1 : static_cast<size_t>(w);
}

// Calls f(offset, length, width) for each code point (or invalid byte) of s.
template <class F>
void for_each_glyph(std::string_view s, F f) {
  for (size_t i = 0; i < s.size();) {
    const size_t n = utf8_sequence(s, i);
    const size_t len = n == 0 ? 1 : n;
    const size_t width = n == 0 ? 1 : code_point_width(decode(s, i, n));
    if (!f(i, len, width)) return;
    i += len;
  }
}

}  // namespace

size_t display_width(std::string_view s) {
  size_t width = 0;
  for_each_glyph(s, [&](size_t, size_t, size_t w) {
    width += w;
    return true;
  });
  return width;
}

std::string pad_right(std::string_view s, size_t width) {
  const size_t w = display_width(s);
  return std::string(s) + std::string(w < width ? width - w : 0, ' ');
}

std::string pad_left(std::string_view s, size_t width) {
  const size_t w = display_width(s);
  return std::string(w < width ? width - w : 0, ' ') + std::string(s);
}

std::string truncate_to_width(std::string_view s, size_t width) {
  if (display_width(s) <= width) return std::string(s);
  if (width == 0) return {};
  // Room for the ellipsis (one column).
  size_t used = 0, end = 0;
  for_each_glyph(s, [&](size_t offset, size_t len, size_t w) {
    if (used + w > width - 1) return false;
    used += w;
    end = offset + len;
    return true;
  });
  return std::string(s.substr(0, end)) + "\xE2\x80\xA6";
}

void TextTable::add_column(std::string header, Align align) {
  if (!rows_.empty()) throw std::invalid_argument("TextTable: columns must be added before rows");
  headers_.push_back(std::move(header));
  aligns_.push_back(align);
}

void TextTable::add_row(std::vector<std::string> cells) {
  if (cells.size() != headers_.size())
    throw std::invalid_argument("TextTable: a row of " + std::to_string(cells.size()) + " cells for " +
                                std::to_string(headers_.size()) + " columns");
  rows_.push_back(std::move(cells));
}

std::string TextTable::render(bool header) const {
  std::vector<size_t> widths(headers_.size(), 0);
  for (size_t c = 0; c < headers_.size(); ++c) {
    if (header) widths[c] = display_width(headers_[c]);
    for (const auto& row : rows_) widths[c] = std::max(widths[c], display_width(row[c]));
  }
  const auto line = [&](const std::vector<std::string>& cells) {
    std::string out;
    for (size_t c = 0; c < cells.size(); ++c) {
      if (c > 0) out += "  ";
      out += aligns_[c] == Align::right ? pad_left(cells[c], widths[c]) : pad_right(cells[c], widths[c]);
    }
    while (!out.empty() && out.back() == ' ') out.pop_back();
    return out + "\n";
  };
  std::string out = header ? line(headers_) : std::string();
  for (const auto& row : rows_) out += line(row);
  return out;
}

std::string csv_field(std::string_view s) {
  const bool quote = s.find_first_of(",\"\r\n") != std::string_view::npos ||
                     (!s.empty() && (s.front() == ' ' || s.back() == ' '));
  if (!quote) return std::string(s);
  std::string out = "\"";
  for (const char ch : s) out += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return out + "\"";
}

std::string shortest(double x) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

std::string table_number(double x) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return buf;
}

std::string count_noun(int64_t n, std::string_view noun) {
  return std::to_string(n) + " " + std::string(noun) + (n == 1 ? "" : "s");
}

std::string enum_word(std::string_view name, std::string_view prefix) {
  if (!prefix.empty() && name.substr(0, prefix.size()) == prefix) name.remove_prefix(prefix.size());
  std::string out;
  for (const char ch : name) out += ch == '_' ? ' ' : static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return out;
}

ReplicateStats combine_replicates(const std::vector<double>& values) {
  ReplicateStats s;
  double sum = 0.0;
  for (const double v : values) {
    if (!std::isfinite(v)) continue;
    sum += v;
    ++s.count;
  }
  if (s.count == 0) {
    s.mean = s.standard_error = std::nan("");
    return s;
  }
  const double n = static_cast<double>(s.count);
  s.mean = sum / n;
  if (s.count < 2) {
    s.standard_error = std::nan("");
    return s;
  }
  double squares = 0.0;
  for (const double v : values)
    if (std::isfinite(v)) squares += (v - s.mean) * (v - s.mean);
  s.standard_error = std::sqrt(squares / (n - 1.0)) / std::sqrt(n);
  return s;
}

std::optional<double> parse_double(const std::string& s) {
  if (s.empty()) return std::nullopt;
  char* end = nullptr;
  errno = 0;
  const double x = std::strtod(s.c_str(), &end);
  if (*end != '\0' || errno == ERANGE) return std::nullopt;
  return x;
}

}  // namespace wetbed::client
