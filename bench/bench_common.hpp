#pragma once
// What the benchmark modes share: the options every mode takes and their
// parsing on CLI11 (bench_cli.cpp; bench/main.cpp dispatches; each mode may
// live in its own file).
#include <omp.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "wetbed/cli.hpp"

#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/errors.hpp"

namespace wetbed_bench {

// The usage text (bench/main.cpp): of one benchmark ("dem", "fluidized",
// "fft-wisdom", "accuracy": its synopsis and description), or of all ("").
std::string usage(const std::string& bench = "");
// Only the synopsis lines of one benchmark, for a usage error.
std::string synopsis(const std::string& bench);

// A cost ratio in words: "1.46x cheaper" for a setting that costs 1/1.46 of
// the reference, "1.39x dearer" for one that costs 1.39 times as much (a
// speedup of 0.72 is not "0.72x cheaper").
inline std::string relative_cost(double speedup) {
  char b[64];
  if (speedup >= 1.0 || !(speedup > 0.0)) std::snprintf(b, sizeof b, "%.2fx cheaper", speedup);
  else std::snprintf(b, sizeof b, "%.2fx dearer", 1.0 / speedup);
  return b;
}

inline double arg_double(const std::string& flag, const std::string& v) {
  try {
    size_t pos = 0;
    const double d = std::stod(v, &pos);
    if (pos != v.size()) throw std::invalid_argument("");
    return d;
  } catch (...) {
    throw wetbed::SceneError(flag + " expects a number, got '" + v + "'");
  }
}

inline std::string fmt_g(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", x);
  return b;
}

// A whole number in [lo, hi] ("2000", also "2e3"); anything else (2.5, nan,
// out of range) is refused naming the flag, the value and the range.
inline int64_t arg_int(const std::string& flag, const std::string& v, int64_t lo, int64_t hi) {
  double d = 0.0;
  try {
    d = arg_double(flag, v);
  } catch (const wetbed::SceneError&) {
    d = NAN;
  }
  if (!(d == std::trunc(d)) || d < static_cast<double>(lo) || d > static_cast<double>(hi))
    throw wetbed::SceneError(flag + " expects a whole number in " + std::to_string(lo) + ".." + std::to_string(hi) +
                             ", got '" + v + "'");
  return static_cast<int64_t>(d);
}

// Options every benchmark takes (BenchArgs::add_common).
struct CommonArgs {
  double phi = 0.05, Bo = 0.0, Lambda = 0.0;
  int64_t steps = 2000, warmup = 100, seed = 1;
  int threads = 0;
  bool quiet_flight = true;  // --no-quiet-flight: every particle through the pair pass
  // --pair-mode auto|lanes|one: how the pair pass evaluates the law (same results)
  wetbed::DemEngine::PairMode pair_mode = wetbed::DemEngine::PairMode::Auto;
};

// One benchmark's command line, on CLI11 by the rules every wetbed binary
// keeps (common/include/wetbed/cli.hpp): a value after its option or its
// '=', a flag without one, the last of a repeated option, a word nobody
// takes refused by name. Values are kept as text and converted after the
// parse (number, whole), so that a bad one is refused naming the flag, the
// value and the range. Every refusal is a wetbed::cli::UsageError, which
// main() reports with the benchmark's usage and exit code 2.
class BenchArgs {
 public:
  explicit BenchArgs(const std::string& bench);
  BenchArgs(const BenchArgs&) = delete;
  BenchArgs& operator=(const BenchArgs&) = delete;

  // --phi, --Bo, --Lambda, --steps, --warmup, --threads, --seed,
  // --no-quiet-flight, --pair-mode, into `c` once parsed (defaults: c's).
  void add_common(CommonArgs& c);
  // An option with a value; its text (empty unless given) once parsed.
  const std::string& value(const std::string& flag);
  // An option that may be given several times; its values in order.
  const std::vector<std::string>& values(const std::string& flag);
  // A flag (no value).
  void flag(const std::string& flag);
  // The text of an option added with value(), once parsed.
  const std::string& text(const std::string& flag) const { return text_.at(flag); }

  // Parses the benchmark's words. False when --help / -h printed the
  // benchmark's help (exit 0); throws UsageError otherwise. Sets the OpenMP
  // threads of --threads.
  bool parse(const std::vector<std::string>& words);
  bool given(const std::string& flag) const;
  // A given option's value as a number, or a whole number in [lo, hi]
  // (UsageError naming the flag, the value and the range).
  double number(const std::string& flag) const;
  int64_t whole(const std::string& flag, int64_t lo, int64_t hi) const;

 private:
  std::string bench_;
  CLI::App app_;
  std::map<std::string, std::string> text_;  // node-based: value() references stay valid
  std::map<std::string, std::vector<std::string>> lists_;
  CommonArgs* common_ = nullptr;
};

// wetbed-bench accuracy (bench/accuracy.cpp).
int bench_accuracy(const std::vector<std::string>& args);

}  // namespace wetbed_bench
