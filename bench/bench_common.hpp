#pragma once
// What the benchmark modes share: the options every mode takes and their
// parsing (bench/main.cpp dispatches; each mode may live in its own file).
#include <omp.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/errors.hpp"

namespace wetbed_bench {

// The whole usage text (bench/main.cpp), printed by --help in any mode.
const char* usage();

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

// Options every benchmark takes; `extra` handles a benchmark's own flags
// (it gets the flag and a function returning its value) and returns false
// for a flag it does not know. Returns false when --help was printed.
struct CommonArgs {
  double phi = 0.05, Bo = 0.0, Lambda = 0.0;
  int64_t steps = 2000, warmup = 100, seed = 1;
  int threads = 0;
  bool quiet_flight = true;  // --no-quiet-flight: every particle through the pair pass
  // --pair-mode auto|lanes|one: how the pair pass evaluates the law (same results)
  wetbed::DemEngine::PairMode pair_mode = wetbed::DemEngine::PairMode::Auto;
};

template <class Extra>
bool parse_args(const std::vector<std::string>& args, CommonArgs& c, Extra&& extra) {
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= args.size()) throw wetbed::SceneError(a + " needs a value");
      return args[++i];
    };
    if (a == "--phi") c.phi = arg_double(a, next());
    else if (a == "--Bo") c.Bo = arg_double(a, next());
    else if (a == "--Lambda") c.Lambda = arg_double(a, next());
    else if (a == "--steps") c.steps = arg_int(a, next(), 1, int64_t{1} << 40);
    else if (a == "--warmup") c.warmup = arg_int(a, next(), 0, int64_t{1} << 40);
    else if (a == "--threads") c.threads = static_cast<int>(arg_int(a, next(), 0, 1024));  // 0: all cores
    else if (a == "--seed") c.seed = arg_int(a, next(), 0, int64_t{1} << 53);
    else if (a == "--no-quiet-flight") c.quiet_flight = false;
    else if (a == "--pair-mode") {
      const std::string m = next();
      if (m == "auto") c.pair_mode = wetbed::DemEngine::PairMode::Auto;
      else if (m == "lanes") c.pair_mode = wetbed::DemEngine::PairMode::Lanes;
      else if (m == "one") c.pair_mode = wetbed::DemEngine::PairMode::OnePairAtATime;
      else throw wetbed::SceneError("--pair-mode is '" + m + "'; allowed: auto, lanes, one");
    }
    else if (a == "--help" || a == "-h") {
      std::cout << usage();
      return false;
    } else if (!extra(a, next)) throw wetbed::SceneError("unknown option '" + a + "'");
  }
  if (c.threads > 0) omp_set_num_threads(c.threads);
  return true;
}

// wetbed-bench accuracy (bench/accuracy.cpp).
int bench_accuracy(const std::vector<std::string>& args);

}  // namespace wetbed_bench
