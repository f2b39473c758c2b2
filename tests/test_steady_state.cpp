// Steady-state statistics (steady_state.hpp): MSER-5 truncation of a known
// exponential transient, coverage of the batch-means SEM on autocorrelated
// noise, and the degenerate inputs (constant, short, empty, mismatched).
//
// All series are deterministic: AR(1) noise from splitmix64 + Box-Muller with
// fixed seeds, so every number checked here is reproducible.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "wetbed/analysis/steady_state.hpp"

using namespace wetbed;

namespace {

// ---------------------------------------------------------------- generator

// splitmix64 (Steele, Lea & Flood 2014): tiny, full-period, good enough for
// test noise and identical on every platform (unlike std::normal_distribution).
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t next() {
    uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  // Uniform in (0, 1): the +0.5 keeps log() in Box-Muller finite.
  double uniform() { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }

 private:
  uint64_t state_;
};

// Standard normal by Box-Muller, both values of each pair used.
class Normal {
 public:
  explicit Normal(uint64_t seed) : rng_(seed) {}
  double operator()() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double r = std::sqrt(-2.0 * std::log(rng_.uniform()));
    const double angle = 2.0 * std::numbers::pi * rng_.uniform();
    spare_ = r * std::sin(angle);
    has_spare_ = true;
    return r * std::cos(angle);
  }

 private:
  SplitMix64 rng_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// ---------------------------------------------------------------- series

constexpr double kDt = 0.01;    // sample spacing, s
constexpr double kMu = 3.0;     // steady mean
constexpr double kSigma = 1.0;  // stationary standard deviation of the noise

struct Series {
  std::vector<double> time, x;
};

// x_i = mu + sigma e_i + a exp(-t_i / tau), e an AR(1) process
// e_i = phi e_{i-1} + sqrt(1 - phi^2) z_i started from its stationary
// distribution (so the noise itself has no transient). tau_samples in samples.
Series make_series(uint64_t seed, size_t n, double phi, double a = 0.0, double tau_samples = 1.0) {
  Normal z(seed * 0x2545f4914f6cdd1dULL + 1);
  Series s{std::vector<double>(n), std::vector<double>(n)};
  const double q = std::sqrt(1.0 - phi * phi);
  double e = z();
  for (size_t i = 0; i < n; ++i) {
    if (i > 0) e = phi * e + q * z();
    s.time[i] = static_cast<double>(i) * kDt;
    s.x[i] = kMu + kSigma * e + a * std::exp(-static_cast<double>(i) / tau_samples);
  }
  return s;
}

void expect_no_nan(const SteadyStats& r) {
  EXPECT_FALSE(std::isnan(r.start_time));
  EXPECT_FALSE(std::isnan(r.mean));
  EXPECT_FALSE(std::isnan(r.std));
  EXPECT_FALSE(std::isnan(r.sem));
  EXPECT_FALSE(std::isnan(r.batch_size));
  EXPECT_FALSE(std::isnan(r.tau_int));
}

void expect_not_steady(const SteadyStats& r) {
  EXPECT_FALSE(r.steady);
  EXPECT_TRUE(std::isinf(r.sem) && r.sem > 0.0);
  EXPECT_EQ(r.batches, 0);
  EXPECT_EQ(r.batch_size, 0.0);
  EXPECT_TRUE(std::isfinite(r.mean));
  EXPECT_TRUE(std::isfinite(r.std));
  expect_no_nan(r);
}

// ---------------------------------------------------------------- ensemble

// 200 seeds of strongly correlated AR(1) noise (phi = 0.95, integrated
// autocorrelation time (1 + phi) / (1 - phi) = 39 samples) with a transient of
// amplitude 10 sigma decaying over tau = 200 samples; 10000 samples (about
// 250 correlation times) per series. Analysed once, shared by the tests below.
constexpr double kPhi = 0.95;
constexpr double kAmplitude = 10.0 * kSigma;
constexpr double kTauSamples = 200.0;
constexpr size_t kN = 10000;
constexpr int kSeeds = 200;

const std::vector<SteadyStats>& ensemble() {
  static const std::vector<SteadyStats> results = [] {
    std::vector<SteadyStats> r;
    for (int seed = 0; seed < kSeeds; ++seed) {
      const Series s = make_series(static_cast<uint64_t>(seed), kN, kPhi, kAmplitude, kTauSamples);
      r.push_back(analyse_steady_state(s.time, s.x));
    }
    return r;
  }();
  return results;
}

// Standard deviation of a mean of m consecutive AR(1) samples of unit
// variance: (1/m^2) sum_{i,j} phi^|i-j|.
double batch_mean_std(double phi, int m) {
  double v = 0.0;
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j) v += std::pow(phi, std::abs(i - j));
  return std::sqrt(v) / m;
}

}  // namespace

// ---------------------------------------------------------------- transient

TEST(SteadyState, TransientEndDetectedWithinItsLength) {
  // Lower bound: at 1 tau the transient is still a/e = 3.7 sigma, far above
  // the batch-mean noise (0.96 sigma), so MSER must not stop there. Upper
  // bound: by 4 tau it is a e^-4 = 0.18 sigma, and truncating further mostly
  // throws samples away; 95 % of the seeds stop by then. The noise is
  // correlated over 39 samples (0.2 tau), and a positive excursion just after
  // the transient looks like more transient, so single seeds go later: hence
  // the hard limit of 6 tau (a e^-6 = 0.025 sigma). Over the 200 seeds the
  // detected start lies in 1.35 .. 5.1 tau, 95th percentile 3.6 tau.
  const double tau_s = kTauSamples * kDt;
  std::vector<double> starts;
  for (size_t i = 0; i < ensemble().size(); ++i) {
    const SteadyStats& r = ensemble()[i];
    ASSERT_TRUE(r.steady) << "seed " << i;
    starts.push_back(r.start_time / tau_s);
    EXPECT_GE(r.start_time, 1.0 * tau_s) << "seed " << i;
    EXPECT_LE(r.start_time, 6.0 * tau_s) << "seed " << i;
    EXPECT_DOUBLE_EQ(r.start_time, static_cast<double>(r.start_index) * kDt);
    EXPECT_EQ(r.start_index % 5, 0u);  // MSER-5 truncates whole batches
    EXPECT_EQ(r.samples, static_cast<int64_t>(kN - r.start_index));
  }
  std::sort(starts.begin(), starts.end());
  EXPECT_LE(starts[starts.size() * 95 / 100], 4.0);
  RecordProperty("start_over_tau_min", std::to_string(starts.front()));
  RecordProperty("start_over_tau_p95", std::to_string(starts[starts.size() * 95 / 100]));
  RecordProperty("start_over_tau_max", std::to_string(starts.back()));
}

TEST(SteadyState, MedianStartWhereTransientMeetsBatchNoise) {
  // MSER(d) = S(d)/(k-d)^2 with S(d) ~ (k-d) s_Y^2 + sum_{j>d} b_j^2 is
  // stationary in d where the residual transient b_d = a exp(-t/tau) equals
  // the batch-mean noise s_Y: t* = tau ln(a / s_Y). A statistic with another
  // power of (k-d), or batches of another size, would move the median.
  for (double phi : {0.95, 0.5}) {
    std::vector<double> starts;
    for (int seed = 0; seed < (phi == kPhi ? kSeeds : 50); ++seed) {
      const SteadyStats r =
          phi == kPhi ? ensemble()[seed]
                      : [&] {
                          const Series s = make_series(1000 + seed, kN, phi, kAmplitude, kTauSamples);
                          return analyse_steady_state(s.time, s.x);
                        }();
      ASSERT_TRUE(r.steady);
      starts.push_back(static_cast<double>(r.start_index) / kTauSamples);
    }
    std::nth_element(starts.begin(), starts.begin() + starts.size() / 2, starts.end());
    const double median = starts[starts.size() / 2];
    const double predicted = std::log(kAmplitude / (kSigma * batch_mean_std(phi, 5)));
    EXPECT_NEAR(median, predicted, 0.3) << "phi " << phi;  // 2.33 vs 2.34, 2.65 vs 2.71
  }
}

TEST(SteadyState, TransientLastingPastHalfIsNotSteady) {
  // Decay time half the series: past half the series MSER is still falling
  // (the transient would end at tau ln(a / s_Y) = 2.7 tau), so the minimiser
  // is not inside the first half and no steady window is claimed. The check
  // is on mser_truncation itself: the correlation-time rule alone might
  // also reject the window, for another reason.
  for (uint64_t seed = 0; seed < 20; ++seed) {
    const Series s = make_series(seed, 4000, 0.5, kAmplitude, 2000.0);
    const MserTruncation cut = mser_truncation(s.x, 5);
    EXPECT_EQ(cut.candidates, 400u);  // floor(k/2) of k = 800 batches
    EXPECT_FALSE(cut.interior) << "seed " << seed;
    expect_not_steady(analyse_steady_state(s.time, s.x));
  }
  // The same transient decaying over 200 samples ends well inside.
  const Series s = make_series(7, 4000, 0.5, kAmplitude, 200.0);
  EXPECT_TRUE(mser_truncation(s.x, 5).interior);
}

TEST(SteadyState, MserStatisticMinimiserOnSteps) {
  // Steps without noise, so MSER(d) is known exactly: a fraction p(d) of the
  // k - d remaining batch means is 1, the rest 0, and
  // MSER(d) = p (1 - p) / (k - d).
  // Step over 5 of k = 20 batches: 0 from d = 5 on, the first minimiser.
  std::vector<double> x(100, 0.0);
  std::fill(x.begin(), x.begin() + 25, 1.0);
  MserTruncation cut = mser_truncation(x, 5);
  EXPECT_EQ(cut.batches, 5u);
  EXPECT_EQ(cut.candidates, 10u);
  EXPECT_TRUE(cut.interior);
  // Step over 11 of 20: the minimum over d <= 10 is on the edge d = 10
  // (0.009, against 0.0124 at d = 0): not shown to end inside the first half.
  std::fill(x.begin(), x.begin() + 55, 1.0);
  cut = mser_truncation(x, 5);
  EXPECT_EQ(cut.batches, 10u);
  EXPECT_FALSE(cut.interior);
  // Step over 60 of k = 100: within the first half d = 0 is best (0.0024
  // against 0.0032 at d = 50), but the statistic drops to 0 at d = 60, which
  // following it on to 3k/4 finds: not interior.
  std::vector<double> y(500, 0.0);
  std::fill(y.begin(), y.begin() + 300, 1.0);
  cut = mser_truncation(y, 5);
  EXPECT_EQ(cut.batches, 0u);
  EXPECT_EQ(cut.candidates, 50u);
  EXPECT_FALSE(cut.interior);
  // Too few batch means, and a zero batch size.
  EXPECT_FALSE(mser_truncation(std::vector<double>(9, 1.0), 5).interior);
  EXPECT_THROW(mser_truncation(x, 0), std::invalid_argument);
}

// ---------------------------------------------------------------- SEM

TEST(SteadyState, BatchSemCoversTrueMean) {
  // Two standard errors should cover mu about 95 % of the time (t with 19
  // degrees of freedom: 94 %, a few % less from the small bias of batch
  // means); 0.85 .. 0.99 leaves room for the binomial spread of 200 seeds
  // (+- 1.6 %) and would fail for an SEM off by more than about 25 %.
  int covered = 0;
  for (const SteadyStats& r : ensemble()) covered += std::fabs(r.mean - kMu) < 2.0 * r.sem;
  const double fraction = static_cast<double>(covered) / kSeeds;
  EXPECT_GE(fraction, 0.85);
  EXPECT_LE(fraction, 0.99);
  RecordProperty("coverage", std::to_string(fraction));
}

TEST(SteadyState, NaiveSemUnderCoversCorrelatedNoise) {
  // std/sqrt(n) ignores the correlation: it is low by sqrt(tau_int) =
  // sqrt(39) = 6.2 for phi = 0.95, so two naive standard errors cover mu only
  // about P(|Z| < 2/6.2) = 25 % of the time.
  int covered = 0;
  double ratio_sum = 0.0, ratio_min = INFINITY;
  for (const SteadyStats& r : ensemble()) {
    const double naive = r.std / std::sqrt(static_cast<double>(r.samples));
    covered += std::fabs(r.mean - kMu) < 2.0 * naive;
    ratio_sum += r.sem / naive;
    ratio_min = std::min(ratio_min, r.sem / naive);
  }
  const double fraction = static_cast<double>(covered) / kSeeds;
  const double ratio = ratio_sum / kSeeds;
  EXPECT_LT(fraction, 0.5);
  EXPECT_GT(ratio_min, 3.0);
  EXPECT_NEAR(ratio, std::sqrt((1.0 + kPhi) / (1.0 - kPhi)), 1.0);
  RecordProperty("naive_coverage", std::to_string(fraction));
  RecordProperty("sem_ratio", std::to_string(ratio));
}

TEST(SteadyState, BatchesFollowTheSizeRule) {
  for (const SteadyStats& r : ensemble()) {
    EXPECT_GE(r.batches, 5);
    EXPECT_LE(r.batches, 20);
    EXPECT_GE(r.batch_size, 5.0 * r.tau_int);  // at least 5 correlation times per batch
    EXPECT_DOUBLE_EQ(r.batch_size * static_cast<double>(r.batches), static_cast<double>(r.samples));
  }
  // The estimate is noisy (relative error about sqrt(2 (2M + 1) / n) = 30 %
  // at M ~ 5 tau, n ~ 9500) but centred on the true (1 + phi) / (1 - phi) = 39.
  std::vector<double> tau;
  for (const SteadyStats& r : ensemble()) tau.push_back(r.tau_int);
  std::nth_element(tau.begin(), tau.begin() + tau.size() / 2, tau.end());
  EXPECT_NEAR(tau[tau.size() / 2], (1.0 + kPhi) / (1.0 - kPhi), 4.0);
}

TEST(SteadyState, IntegratedAutocorrelationTimeOfAr1) {
  // Sokal: relative error about sqrt(2 (2M + 1) / n) = 4 % for phi = 0.9
  // (M ~ 100) over 200000 samples.
  for (double phi : {0.0, 0.5, 0.9}) {
    const Series s = make_series(42, 200000, phi);
    const double expected = (1.0 + phi) / (1.0 - phi);
    EXPECT_NEAR(integrated_autocorrelation_time(s.x), expected, 0.15 * expected) << "phi " << phi;
  }
}

TEST(SteadyState, WindowTooShortForItsCorrelationIsNotSteady) {
  // phi = 0.995: tau_int ~ 400 samples, so 4000 samples hold fewer than 5
  // batches of 5 tau. No trustworthy SEM exists; the series is not steady.
  const Series s = make_series(3, 4000, 0.995);
  expect_not_steady(analyse_steady_state(s.time, s.x));
}

// ---------------------------------------------------------------- no transient

TEST(SteadyState, PureNoiseStartsNearZero) {
  for (double phi : {0.0, 0.5, 0.95}) {
    for (int seed = 0; seed < 20; ++seed) {
      const Series s = make_series(500 + seed, kN, phi);
      const SteadyStats r = analyse_steady_state(s.time, s.x);
      ASSERT_TRUE(r.steady) << "phi " << phi << " seed " << seed;
      EXPECT_LT(r.start_index, kN / 10) << "phi " << phi << " seed " << seed;
    }
  }
}

TEST(SteadyState, LargeOffsetDoesNotCancel) {
  // A monitored pressure of ~1e5 Pa with fluctuations of 1: the same
  // statistics as the series without the offset.
  Series s = make_series(11, kN, 0.5);
  const SteadyStats base = analyse_steady_state(s.time, s.x);
  for (double& v : s.x) v += 1e5;
  const SteadyStats shifted = analyse_steady_state(s.time, s.x);
  ASSERT_TRUE(base.steady && shifted.steady);
  EXPECT_EQ(shifted.start_index, base.start_index);
  EXPECT_NEAR(shifted.mean - 1e5, base.mean, 1e-9);
  EXPECT_NEAR(shifted.std, base.std, 1e-9 * base.std);
  EXPECT_NEAR(shifted.sem, base.sem, 1e-6 * base.sem);
}

// ---------------------------------------------------------------- degenerate

TEST(SteadyState, ConstantSeries) {
  // 0.1 is not a binary fraction: a plain sum / n would miss it by rounding.
  const std::vector<double> x(500, 0.1);
  std::vector<double> t(x.size());
  for (size_t i = 0; i < t.size(); ++i) t[i] = static_cast<double>(i) * kDt;
  const SteadyStats r = analyse_steady_state(t, x);
  ASSERT_TRUE(r.steady);
  EXPECT_EQ(r.start_index, 0u);
  EXPECT_EQ(r.mean, 0.1);
  EXPECT_EQ(r.std, 0.0);
  EXPECT_EQ(r.sem, 0.0);
  EXPECT_EQ(r.samples, 500);
  EXPECT_EQ(r.batches, 20);
  EXPECT_EQ(r.batch_size, 25.0);
  expect_no_nan(r);
}

TEST(SteadyState, TooShortSeriesIsNotSteady) {
  for (size_t n : {1u, 2u, 10u, 39u}) {
    const Series s = make_series(5, n, 0.5);
    const SteadyStats r = analyse_steady_state(s.time, s.x);
    expect_not_steady(r);
    EXPECT_EQ(r.samples, static_cast<int64_t>(n));
    if (n == 1) {
      EXPECT_EQ(r.std, 0.0);
    }
  }
}

TEST(SteadyState, EmptySeries) {
  const SteadyStats r = analyse_steady_state({}, {});
  expect_not_steady(r);
  EXPECT_EQ(r.samples, 0);
  EXPECT_EQ(r.start_index, 0u);
}

TEST(SteadyState, MismatchedLengthsThrowNamingSizes) {
  const std::vector<double> t(10, 0.0), x(9, 1.0);
  try {
    analyse_steady_state(t, x);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("10"), std::string::npos) << what;
    EXPECT_NE(what.find("9"), std::string::npos) << what;
  }
}

TEST(SteadyState, NonFiniteSampleThrowsNamingIndex) {
  Series s = make_series(1, 100, 0.5);
  s.x[37] = NAN;
  try {
    analyse_steady_state(s.time, s.x);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("x[37]"), std::string::npos) << e.what();
  }
}

TEST(SteadyState, BadOptionsThrow) {
  const Series s = make_series(1, 100, 0.5);
  EXPECT_THROW(analyse_steady_state(s.time, s.x, {.mser_batch = 0}), std::invalid_argument);
  EXPECT_THROW(analyse_steady_state(s.time, s.x, {.min_window_samples = 1}), std::invalid_argument);
  EXPECT_THROW(analyse_steady_state(s.time, s.x, {.batches = 4}), std::invalid_argument);
}

// ---------------------------------------------------------------- drift

TEST(SteadyState, StudentQuantilesAndTheirLargeSampleLimit) {
  EXPECT_DOUBLE_EQ(student_t_975(1), 12.706);
  EXPECT_DOUBLE_EQ(student_t_975(18), 2.101);
  EXPECT_DOUBLE_EQ(student_t_975(30), 2.042);
  EXPECT_NEAR(student_t_975(40), 2.021, 0.002);
  EXPECT_NEAR(student_t_975(120), 1.980, 0.002);
  EXPECT_NEAR(student_t_975(int64_t{1} << 40), 1.95996, 1e-4);
  EXPECT_THROW(student_t_975(0), std::invalid_argument);
}

TEST(SteadyState, TrendFitOfExactLinesAndDegenerateInputs) {
  const std::vector<double> t = {0.0, 1.0, 2.0, 4.0};
  const std::vector<double> rising = {1.0, 1.5, 2.0, 3.0};
  const TrendFit up = fit_trend(t, rising);
  EXPECT_DOUBLE_EQ(up.slope, 0.5);
  EXPECT_NEAR(up.slope_sem, 0.0, 1e-15);
  EXPECT_TRUE(up.significant);
  const TrendFit flat = fit_trend(t, std::vector<double>(4, 2.0));
  EXPECT_EQ(flat.slope, 0.0);
  EXPECT_FALSE(flat.significant) << "a constant is not a trend";
  // Residuals of +-1 around a line of slope 1 over t = 0, 1, 2, 3:
  // sum (t - 1.5)^2 = 5, slope of (0, 2, 2, 4) = 1.2; residual sum of squares
  // = 0.8 over 2 degrees of freedom, se = sqrt(0.4 / 5).
  const TrendFit noisy = fit_trend(std::vector<double>{0, 1, 2, 3}, std::vector<double>{0, 2, 2, 4});
  EXPECT_NEAR(noisy.slope, 1.2, 1e-12);
  EXPECT_NEAR(noisy.slope_sem, std::sqrt(0.4 / 5.0), 1e-12);
  EXPECT_EQ(noisy.significant, 1.2 > 4.303 * std::sqrt(0.4 / 5.0));
  EXPECT_FALSE(fit_trend(std::vector<double>{0, 1}, std::vector<double>{0, 1}).significant) << "two points";
  EXPECT_TRUE(std::isinf(fit_trend(std::vector<double>{1, 1, 1}, std::vector<double>{0, 1, 2}).slope_sem));
}

// Stationary noise after the transient (the shared ensemble): the 95 % test
// calls about 5 % of the windows drifting (binomial spread of 200 seeds:
// 1.5 %), and the slope's error is honest (|slope| / se follows Student's t).
TEST(SteadyState, DriftTestRarelyFiresOnStationaryNoise) {
  int drifting = 0, within_3se = 0;
  for (const SteadyStats& r : ensemble()) {
    ASSERT_TRUE(r.steady);
    ASSERT_TRUE(std::isfinite(r.slope_sem) && r.slope_sem > 0.0);
    drifting += r.drifting;
    within_3se += std::fabs(r.slope) < 3.0 * r.slope_sem;
  }
  const double fraction = static_cast<double>(drifting) / kSeeds;
  EXPECT_GE(fraction, 0.01);
  EXPECT_LE(fraction, 0.12);
  EXPECT_GE(within_3se, kSeeds * 9 / 10);
  RecordProperty("false_drift_fraction", std::to_string(fraction));
}

// The same noise with a linear trend added: a rise of 1.5 sigma over the
// 100 s series (about 30 SEM) is seen in nearly every seed, and the fitted
// slope brackets the true one.
TEST(SteadyState, DriftTestFindsATrendAndItsSlope) {
  const double true_slope = 1.5 * kSigma / (static_cast<double>(kN) * kDt);  // per s
  int drifting = 0, bracketed = 0, steady = 0;
  for (int seed = 0; seed < 50; ++seed) {
    Series s = make_series(static_cast<uint64_t>(1000 + seed), kN, kPhi);
    for (size_t i = 0; i < kN; ++i) s.x[i] += true_slope * s.time[i];
    const SteadyStats r = analyse_steady_state(s.time, s.x);
    if (!r.steady) continue;
    ++steady;
    drifting += r.drifting;
    bracketed += std::fabs(r.slope - true_slope) < 3.0 * r.slope_sem;
  }
  // MSER calls part of the trending series unsteady (a trend looks like a
  // transient that has not ended); the drift test must catch the rest.
  ASSERT_GE(steady, 10) << "the test needs steady windows";
  RecordProperty("steady_windows", std::to_string(steady));
  EXPECT_GE(drifting, steady * 9 / 10);
  EXPECT_GE(bracketed, steady * 9 / 10);
}
