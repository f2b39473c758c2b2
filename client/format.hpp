// Text formatting for the wetbed client: display widths of UTF-8 text,
// aligned tables, CSV fields, number forms, counts, state words and the
// statistics of replicates. No gRPC here (library wetbed_client_format), so
// the pieces can be unit-tested (tests/test_client_format.cpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace wetbed::client {

// Length of the valid UTF-8 sequence at s[i] (1 to 4), or 0 when it is not
// one (a stray continuation byte, a truncated or overlong sequence, a
// surrogate, or above U+10FFFF).
size_t utf8_sequence(std::string_view s, size_t i);

// Terminal columns the text takes: per code point its width in the C.UTF-8
// locale (CJK and emoji 2, combining marks 0, others 1); a byte that starts
// no valid sequence counts 1. Never the byte count.
size_t display_width(std::string_view s);

// `s` followed (pad_right) or preceded (pad_left) by spaces up to `width`
// display columns; unchanged when it is as wide already.
std::string pad_right(std::string_view s, size_t width);
std::string pad_left(std::string_view s, size_t width);

// `s` cut to at most `width` display columns, ending in "…" when cut.
std::string truncate_to_width(std::string_view s, size_t width);

// Rows of cells in columns that line up by display width, two spaces
// between columns, text left-aligned and numbers right-aligned (per
// column), no trailing spaces.
class TextTable {
 public:
  enum class Align { left, right };
  void add_column(std::string header, Align align = Align::left);
  // A row of exactly as many cells as there are columns (throws
  // std::invalid_argument otherwise).
  void add_row(std::vector<std::string> cells);
  size_t rows() const { return rows_.size(); }
  // The header line (when `header`), then one line per row, each ending in
  // '\n'.
  std::string render(bool header = true) const;

 private:
  std::vector<std::string> headers_;
  std::vector<Align> aligns_;
  std::vector<std::vector<std::string>> rows_;
};

// One CSV field (RFC 4180): quoted, with quotes doubled, when it holds a
// comma, a quote, a CR or LF or starts or ends with a space; as is otherwise.
std::string csv_field(std::string_view s);

// The shortest text that reads back as the same double (3e-07, 0.1, 42;
// std::to_chars); "nan", "inf", "-inf" for those.
std::string shortest(double x);

// For tables: six significant digits (0.123457, 1.5e-07, 42).
std::string table_number(double x);

// "1 job", "2 jobs", "0 jobs".
std::string count_noun(int64_t n, std::string_view noun);

// An enum value's name as a word for people: the prefix dropped when the
// name starts with it, lower-case, '_' -> ' ' ("ATTEMPT_OUTCOME_LEASE_EXPIRED"
// with prefix "ATTEMPT_OUTCOME_" -> "lease expired", "SUCCEEDED" ->
// "succeeded").
std::string enum_word(std::string_view name, std::string_view prefix = {});

// Replicates of one point combined: the mean of their values, the standard
// error across them (sample standard deviation over sqrt(n); NaN for fewer
// than two) and how many there were. Non-finite values are left out.
struct ReplicateStats {
  double mean = 0.0;
  double standard_error = 0.0;
  size_t count = 0;
};
ReplicateStats combine_replicates(const std::vector<double>& values);

// Checked number parsing for options: the whole word must be the number
// (strtod's forms: "0.5", "1e-3", "inf", "nan"); nothing when it is not one
// or is out of double's range.
std::optional<double> parse_double(const std::string& s);

}  // namespace wetbed::client
