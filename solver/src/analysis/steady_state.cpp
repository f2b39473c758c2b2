// Steady-state statistics: MSER-m truncation, then batch means for the
// standard error (see steady_state.hpp for the method and its references).
#include "wetbed/analysis/steady_state.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace wetbed {

namespace {

// Batch sizes of at least this many integrated autocorrelation times: the
// batch means are then nearly independent and their variance is low by only
// about tau / (2 b) (10 % here, 5 % on the SEM).
constexpr double kMinBatchTau = 5.0;
// Fewer batch means than this give a uselessly noisy SEM (a t distribution
// with 4 degrees of freedom already has 2-sigma coverage of only 88 %).
constexpr int kMinBatches = 5;
// MSER is followed past half the series only while this many batch means
// remain (see mser_truncation).
constexpr size_t kMserTailBatches = 20;

// ---------------------------------------------------------------- checks

void check_options(const SteadyStateOptions& o) {
  auto fail = [](const char* key, int value, const char* allowed) {
    throw std::invalid_argument("analyse_steady_state: options." + std::string(key) + " = " +
                                std::to_string(value) + "; must be " + allowed);
  };
  if (o.mser_batch < 1) fail("mser_batch", o.mser_batch, ">= 1");
  if (o.min_window_samples < 2) fail("min_window_samples", o.min_window_samples, ">= 2");
  if (o.batches < kMinBatches) fail("batches", o.batches, ">= 5");
}

void check_input(const std::vector<double>& time, const std::vector<double>& x) {
  if (time.size() != x.size()) {
    throw std::invalid_argument("analyse_steady_state: time has " + std::to_string(time.size()) +
                                " samples but x has " + std::to_string(x.size()));
  }
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i])) {
      throw std::invalid_argument("analyse_steady_state: x[" + std::to_string(i) + "] = " +
                                  std::to_string(x[i]) + " is not finite");
    }
  }
}

// ---------------------------------------------------------------- moments

struct Moments {
  double mean = 0.0;
  double m2 = 0.0;  // sum of squared deviations from the mean
};

// Two passes over x - shift (see mean_and_std in the header for the shift).
Moments moments_about(std::span<const double> x, double shift) {
  Moments r;
  if (x.empty()) return r;
  double s = 0.0;
  for (double v : x) s += v - shift;
  const double d = s / static_cast<double>(x.size());
  for (double v : x) r.m2 += (v - shift - d) * (v - shift - d);
  r.mean = shift + d;
  return r;
}

// Shifted by the first value: a constant series gives its value exactly (the
// sum of the shifted values is 0), and a large offset such as a pressure in
// Pa does not cancel the fluctuations.
Moments moments(std::span<const double> x) { return moments_about(x, x.empty() ? 0.0 : x[0]); }

// Sample standard deviation (n-1); 0 for fewer than two values instead of 0/0.
double sample_std(const Moments& m, size_t n) {
  return n < 2 ? 0.0 : std::sqrt(m.m2 / static_cast<double>(n - 1));
}

// Means of consecutive batches, batch i covering [i n / B, (i+1) n / B): sizes
// differ by at most one sample and no sample is left out.
std::vector<double> batch_means(std::span<const double> x, size_t batches) {
  std::vector<double> y(batches);
  const size_t n = x.size();
  for (size_t i = 0; i < batches; ++i) {
    const size_t lo = i * n / batches;
    const size_t hi = (i + 1) * n / batches;
    y[i] = moments(x.subspan(lo, hi - lo)).mean;
  }
  return y;
}

// ---------------------------------------------------------------- SEM

struct BatchSem {
  double sem = std::numeric_limits<double>::infinity();
  int64_t batches = 0;
  double batch_size = 0.0;
};

// Non-overlapping batch means (see the header for the rule). batches = 0 when
// the window cannot hold kMinBatches batches of the minimum size.
BatchSem batch_means_sem(std::span<const double> window, double tau, int target_batches) {
  BatchSem r;
  const size_t n = window.size();
  const double b_min = std::max(2.0, std::ceil(kMinBatchTau * std::max(tau, 1.0)));
  const double fit = std::floor(static_cast<double>(n) / b_min);  // double: tau may be huge
  const int64_t batches = static_cast<int64_t>(std::min(static_cast<double>(target_batches), fit));
  if (batches < kMinBatches) return r;
  const std::vector<double> y = batch_means(window, static_cast<size_t>(batches));
  r.sem = sample_std(moments(y), y.size()) / std::sqrt(static_cast<double>(batches));
  r.batches = batches;
  r.batch_size = static_cast<double>(n) / static_cast<double>(batches);
  return r;
}

}  // namespace

// ---------------------------------------------------------------- MSER

MserTruncation mser_truncation(std::span<const double> x, size_t m) {
  MserTruncation r;
  if (m == 0) throw std::invalid_argument("mser_truncation: batch size m = 0; must be >= 1");
  const size_t k = x.size() / m;  // a partial last batch is left out of the statistic
  if (k < 2) return r;
  std::vector<double> y(k);
  for (size_t j = 0; j < k; ++j) y[j] = moments(x.subspan(j * m, m)).mean;

  // The truncation is sought in the first half only: far into the series the
  // few remaining batch means can lie close together by chance and the
  // statistic dips spuriously (the known end effect of MSER). To tell whether
  // the minimiser really lies in the first half, and not merely at its edge
  // with the statistic still falling, the statistic is followed on to d =
  // 3k/4, but leaving at least kMserTailBatches: for stationary data a dip
  // there would need the variance of the last quarter (of at least 20 batch
  // means) to be 4 times smaller than the whole series', which noise does
  // not do (chi^2 with 19 degrees of freedom: p ~ 1e-4), while an unfinished
  // transient keeps the statistic falling. A minimiser on the edge d = k/2
  // itself does not count as inside (it is where a still falling statistic
  // ends up when the series is too short to follow it further).
  r.candidates = k / 2;
  const size_t check_to = std::max(r.candidates, std::min(3 * k / 4, k - std::min(k, kMserTailBatches)));
  // Welford's update run backwards gives the squared deviations of every
  // suffix y[d..k) in one pass, stably (no large sums that cancel).
  double mean = 0.0, m2 = 0.0;
  double best = std::numeric_limits<double>::infinity(), best_beyond = best;
  for (size_t j = k; j-- > 0;) {
    const double count = static_cast<double>(k - j);
    const double delta = y[j] - mean;
    mean += delta / count;
    m2 += delta * (y[j] - mean);
    const double stat = m2 / (count * count);
    if (j > check_to) continue;
    if (j > r.candidates) {
      best_beyond = std::min(best_beyond, stat);
    } else if (stat <= best) {
      // <=: running backwards, ties go to the smaller truncation (the first
      // minimiser), so a constant series is not truncated.
      best = stat;
      r.batches = j;
    }
  }
  r.interior = r.batches < r.candidates && best <= best_beyond;
  return r;
}

// ---------------------------------------------------------------- tau_int

double integrated_autocorrelation_time(std::span<const double> x, double window_factor) {
  const size_t n = x.size();
  if (n < 2) return 1.0;
  const Moments mo = moments(x);
  if (!(mo.m2 > 0.0)) return 1.0;
  std::vector<double> c(n);
  for (size_t i = 0; i < n; ++i) c[i] = x[i] - mo.mean;

  // rho(t) from the biased estimator C(t) = sum c_i c_{i+t} / n: its sum over
  // the window stays bounded where the 1/(n-t) one blows up at large lags.
  // Beyond about 5 tau the estimates are noise; Sokal's window stops there.
  const size_t max_lag = std::max<size_t>(1, n / 4);
  double tau = 1.0;
  for (size_t t = 1; t <= max_lag; ++t) {
    double ct = 0.0;
    for (size_t i = 0; i + t < n; ++i) ct += c[i] * c[i + t];
    tau += 2.0 * ct / mo.m2;
    if (static_cast<double>(t) >= window_factor * tau) break;
  }
  return tau;
}

// ---------------------------------------------------------------- trend

double student_t_975(int64_t dof) {
  if (dof < 1) throw std::invalid_argument("student_t_975: " + std::to_string(dof) + " degrees of freedom; must be >= 1");
  // Tabulated quantiles (any statistics table) up to 30 degrees of freedom,
  // then the normal value plus the first term of the Cornish-Fisher
  // expansion, (z^3 + z) / (4 dof), good to 0.002 there.
  static constexpr double kTable[] = {12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
                                      2.201,  2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
                                      2.080,  2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042};
  if (dof <= 30) return kTable[dof - 1];
  const double z = 1.959964;
  return z + (z * z * z + z) / (4.0 * static_cast<double>(dof));
}

TrendFit fit_trend(std::span<const double> t, std::span<const double> y) {
  TrendFit r;
  const size_t n = std::min(t.size(), y.size());
  if (n < 3) return r;
  const Moments mt = moments(t.first(n)), my = moments(y.first(n));
  if (!(mt.m2 > 0.0)) return r;
  double sxy = 0.0;
  for (size_t j = 0; j < n; ++j) sxy += (t[j] - mt.mean) * (y[j] - my.mean);
  r.slope = sxy / mt.m2;
  double rss = 0.0;
  for (size_t j = 0; j < n; ++j) {
    const double res = y[j] - my.mean - r.slope * (t[j] - mt.mean);
    rss += res * res;
  }
  r.slope_sem = std::sqrt(rss / static_cast<double>(n - 2)) / std::sqrt(mt.m2);
  r.significant = std::abs(r.slope) > student_t_975(static_cast<int64_t>(n) - 2) * r.slope_sem;
  return r;
}

// ---------------------------------------------------------------- mean and std

MeanStd mean_and_std(std::span<const double> x, double shift) {
  const Moments m = moments_about(x, shift);
  return {m.mean, sample_std(m, x.size())};
}

// ---------------------------------------------------------------- analysis

SteadyStats analyse_steady_state(const std::vector<double>& time, const std::vector<double>& x,
                                 const SteadyStateOptions& options) {
  check_options(options);
  check_input(time, x);
  SteadyStats r;
  if (x.empty()) return r;

  const std::span<const double> all(x);
  const size_t min_window = static_cast<size_t>(options.min_window_samples);
  // Too short for any window: report the whole series for diagnostics.
  bool steady = all.size() >= min_window;
  if (steady) {
    const MserTruncation cut = mser_truncation(all, static_cast<size_t>(options.mser_batch));
    r.start_index = cut.batches * static_cast<size_t>(options.mser_batch);
    steady = cut.interior && all.size() - r.start_index >= min_window;
  }

  const std::span<const double> window = all.subspan(r.start_index);
  const Moments mo = moments(window);
  r.start_time = time[r.start_index];
  r.mean = mo.mean;
  r.std = sample_std(mo, window.size());
  r.samples = static_cast<int64_t>(window.size());
  if (!steady) return r;

  r.tau_int = integrated_autocorrelation_time(window);
  const BatchSem b = batch_means_sem(window, r.tau_int, options.batches);
  if (b.batches == 0) return r;  // window too short for its correlation time
  r.steady = true;
  r.sem = b.sem;
  r.batches = b.batches;
  r.batch_size = b.batch_size;
  const std::span<const double> window_time = std::span<const double>(time).subspan(r.start_index);
  const TrendFit trend = fit_trend(batch_means(window_time, static_cast<size_t>(b.batches)),
                                   batch_means(window, static_cast<size_t>(b.batches)));
  r.slope = trend.slope;
  r.slope_sem = trend.slope_sem;
  r.drifting = trend.significant;
  return r;
}

}  // namespace wetbed
