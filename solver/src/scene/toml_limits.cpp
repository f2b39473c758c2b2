#include "wetbed/scene/toml_limits.hpp"

#include <vector>

namespace wetbed {
namespace {

// Where the scanner is in TOML's grammar.
enum class Expect {
  LineStart,  // a key or a table header (top level, start of a line)
  InlineKey,  // a key inside an inline table, or its closing brace
  Value,      // anything else: values, the rest of a header line
};

class Scanner {
 public:
  Scanner(std::string_view text, const TomlLimits& limits) : t_(text), limits_(limits) {}

  std::optional<TomlLimitBreach> run() {
    while (i_ < t_.size() && !breach_) step();
    if (!breach_ && nest_line_ > 0) report_nesting();
    return breach_;
  }

 private:
  char at(size_t k) const { return k < t_.size() ? t_[k] : '\0'; }

  void step() {
    const char c = t_[i_];
    if (c == '\n') {
      ++line_;
      ++i_;
      if (depth_ == 0) expect_ = Expect::LineStart;
      return;
    }
    if (c == ' ' || c == '\t' || c == '\r') {
      ++i_;
      return;
    }
    if (c == '#') {
      skip_comment();
      return;
    }
    switch (expect_) {
      case Expect::LineStart:
        if (c == '[') scan_header();
        else scan_key("key", false);
        expect_ = Expect::Value;
        break;
      case Expect::InlineKey:
        if (c == '}') {
          close();
        } else {
          scan_key("key", false);
          expect_ = Expect::Value;
        }
        break;
      case Expect::Value: scan_value_char(c); break;
    }
  }

  void scan_value_char(char c) {
    if (c == '"' || c == '\'') {
      skip_string();
    } else if (c == '[' || c == '{') {
      open(c);
      ++i_;
    } else if (c == ']' || c == '}') {
      close();
    } else {
      if (c == ',' && innermost() == '{') expect_ = Expect::InlineKey;
      ++i_;
    }
  }

  // ---- values nested in values ------------------------------------------------

  // The kind of the innermost open value ('[' or '{'); '\0' at depth 0. Only
  // the first max_nesting + 1 levels are kept (the scan reports beyond that).
  char innermost() const {
    if (depth_ == 0) return '\0';
    return depth_ <= static_cast<int64_t>(kinds_.size()) ? kinds_[static_cast<size_t>(depth_ - 1)] : '[';
  }

  void open(char kind) {
    ++depth_;
    if (depth_ <= limits_.max_nesting + 1) {
      kinds_.resize(static_cast<size_t>(depth_));
      kinds_.back() = kind;
    }
    if (kind == '{') expect_ = Expect::InlineKey;
    if (depth_ > limits_.max_nesting && nest_line_ == 0) nest_line_ = line_;
    if (depth_ > nest_peak_) nest_peak_ = depth_;
  }

  void close() {
    ++i_;
    if (depth_ > 0) --depth_;
    expect_ = Expect::Value;
    // The value that went too deep has ended: report it with its depth.
    if (depth_ == 0 && nest_line_ > 0) report_nesting();
  }

  void report_nesting() {
    breach_ = TomlLimitBreach{nest_line_, "value nests arrays and inline tables " + std::to_string(nest_peak_) +
                                              " deep, the limit is " + std::to_string(limits_.max_nesting)};
  }

  // ---- keys and headers --------------------------------------------------------

  // At '[': a [table] or [[array of tables]] header.
  void scan_header() {
    ++i_;
    if (at(i_) == '[') ++i_;
    while (i_ < t_.size() && (t_[i_] == ' ' || t_[i_] == '\t')) ++i_;
    scan_key("table header", true);
  }

  // A dotted key up to its '=' (a header's up to ']'), or the line's end on
  // bad syntax. Dots inside quoted parts are not separators.
  void scan_key(const char* what, bool header) {
    const size_t begin = i_;
    size_t end = i_;  // after the last character that is not blank
    int64_t parts = 1;
    while (i_ < t_.size()) {
      const char c = t_[i_];
      if (c == '=' || c == '\n' || c == '#' || (header && c == ']')) break;
      if (c == '"' || c == '\'') {
        skip_string();
        end = i_;
        continue;
      }
      if (c == '.') ++parts;
      ++i_;
      if (c != ' ' && c != '\t' && c != '\r') end = i_;
    }
    check_key(what, parts, static_cast<int64_t>(end - begin));
  }

  void check_key(const char* what, int64_t parts, int64_t bytes) {
    if (parts > limits_.max_key_parts)
      breach_ = TomlLimitBreach{line_, std::string(what) + " has " + std::to_string(parts) +
                                           " dotted parts, the limit is " + std::to_string(limits_.max_key_parts)};
    else if (bytes > limits_.max_key_bytes)
      breach_ = TomlLimitBreach{line_, std::string(what) + " is " + std::to_string(bytes) +
                                           " bytes long, the limit is " + std::to_string(limits_.max_key_bytes)};
  }

  // ---- strings and comments -----------------------------------------------------

  void skip_comment() {
    while (i_ < t_.size() && t_[i_] != '\n') ++i_;
  }

  // At a quote: a basic ("...", """...""") or literal ('...', '''...''')
  // string. Unterminated: up to the line's (single-line) or text's end.
  void skip_string() {
    const char q = t_[i_];
    const bool escapes = q == '"';
    if (at(i_ + 1) == q && at(i_ + 2) == q) {
      i_ += 3;
      skip_multiline_body(q, escapes);
    } else {
      ++i_;
      skip_line_body(q, escapes);
    }
  }

  void skip_line_body(char q, bool escapes) {
    while (i_ < t_.size() && t_[i_] != '\n') {
      const char c = t_[i_++];
      if (c == q) return;
      if (escapes && c == '\\' && i_ < t_.size() && t_[i_] != '\n') ++i_;
    }
  }

  void skip_multiline_body(char q, bool escapes) {
    while (i_ < t_.size()) {
      const char c = t_[i_];
      if (c == q && at(i_ + 1) == q && at(i_ + 2) == q) {
        i_ += 3;
        // Up to two quotes right before the closing three belong to the string.
        for (int k = 0; k < 2 && at(i_) == q; ++k) ++i_;
        return;
      }
      if (c == '\n') ++line_;
      ++i_;
      if (escapes && c == '\\' && i_ < t_.size()) {
        if (t_[i_] == '\n') ++line_;
        ++i_;
      }
    }
  }

  std::string_view t_;
  const TomlLimits& limits_;
  size_t i_ = 0;
  int64_t line_ = 1;
  Expect expect_ = Expect::LineStart;
  int64_t depth_ = 0;
  std::vector<char> kinds_;
  int64_t nest_line_ = 0;  // where a value first went deeper than the limit
  int64_t nest_peak_ = 0;
  std::optional<TomlLimitBreach> breach_;
};

}  // namespace

std::optional<TomlLimitBreach> find_toml_limit_breach(std::string_view text, const TomlLimits& limits) {
  return Scanner(text, limits).run();
}

}  // namespace wetbed
