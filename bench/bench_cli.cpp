// BenchArgs (bench_common.hpp): a benchmark's command line on CLI11.
#include <omp.h>

#include "bench_common.hpp"

namespace wetbed_bench {

BenchArgs::BenchArgs(const std::string& bench) : bench_(bench), app_("wetbed-bench " + bench, "wetbed-bench " + bench) {
  wetbed::cli::setup(app_);
}

void BenchArgs::add_common(CommonArgs& c) {
  common_ = &c;
  for (const char* f : {"--phi", "--Bo", "--Lambda", "--steps", "--warmup", "--threads", "--seed", "--pair-mode"})
    value(f);
  flag("--no-quiet-flight");
}

const std::string& BenchArgs::value(const std::string& flag) {
  std::string& v = text_[flag];
  app_.add_option(flag, v);
  return v;
}

const std::vector<std::string>& BenchArgs::values(const std::string& flag) {
  std::vector<std::string>& v = lists_[flag];
  app_.add_option(flag, v)->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  return v;
}

void BenchArgs::flag(const std::string& flag) { app_.add_flag(flag); }

bool BenchArgs::given(const std::string& flag) const { return app_.count(flag) > 0; }

double BenchArgs::number(const std::string& flag) const {
  try {
    return arg_double(flag, text_.at(flag));
  } catch (const wetbed::SceneError& e) {
    throw wetbed::cli::UsageError(e.what());
  }
}

int64_t BenchArgs::whole(const std::string& flag, int64_t lo, int64_t hi) const {
  try {
    return arg_int(flag, text_.at(flag), lo, hi);
  } catch (const wetbed::SceneError& e) {
    throw wetbed::cli::UsageError(e.what());
  }
}

bool BenchArgs::parse(const std::vector<std::string>& words) {
  try {
    wetbed::cli::parse(app_, words);
  } catch (const CLI::CallForHelp&) {
    std::cout << usage(bench_);
    return false;
  }
  if (!common_) return true;
  CommonArgs& c = *common_;
  if (given("--phi")) c.phi = number("--phi");
  if (given("--Bo")) c.Bo = number("--Bo");
  if (given("--Lambda")) c.Lambda = number("--Lambda");
  if (given("--steps")) c.steps = whole("--steps", 1, int64_t{1} << 40);
  if (given("--warmup")) c.warmup = whole("--warmup", 0, int64_t{1} << 40);
  if (given("--threads")) c.threads = static_cast<int>(whole("--threads", 0, 1024));  // 0: all cores
  if (given("--seed")) c.seed = whole("--seed", 0, int64_t{1} << 53);
  if (given("--no-quiet-flight")) c.quiet_flight = false;
  if (given("--pair-mode")) {
    const std::string& m = text_.at("--pair-mode");
    if (m == "auto") c.pair_mode = wetbed::DemEngine::PairMode::Auto;
    else if (m == "lanes") c.pair_mode = wetbed::DemEngine::PairMode::Lanes;
    else if (m == "one") c.pair_mode = wetbed::DemEngine::PairMode::OnePairAtATime;
    else throw wetbed::cli::UsageError("--pair-mode is '" + m + "'; allowed: auto, lanes, one");
  }
  if (c.threads > 0) omp_set_num_threads(c.threads);
  return true;
}

}  // namespace wetbed_bench
