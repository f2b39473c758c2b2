#pragma once
// Steady-state statistics of a monitored time series (docs/model.md: "detect the
// end of the initial transient automatically (e.g. MSER or a moving-window
// test), then report mean and standard deviation over the steady window and
// the standard error of the mean with the autocorrelation accounted for").
//
// 1. End of the transient: MSER-m (White 1997, "An effective truncation
//    heuristic for bias reduction in simulation output"; MSER-5 of White,
//    Cobb & Spratt 2000). The series is cut into k batch means Y_j of m
//    consecutive samples; for each truncation d = 0 .. floor(k/2) batches
//      MSER(d) = sum_{j>d} (Y_j - Ybar_d)^2 / (k - d)^2
//    (the variance of the remaining batch means over the number left, i.e. a
//    bias + variance estimate of the truncated mean) and the truncation d* is
//    the first minimiser. Removing more of the start pays only while the
//    residual transient contributes more than the samples given up.
// 2. Steady when the minimiser lies inside the first half and at least
//    min_window_samples remain after start_index = d* m. Searching only
//    d <= k/2 cannot by itself tell a transient that ends there from one
//    still going on, so "inside" means: d* < floor(k/2) (a minimiser on the
//    edge is where a still falling statistic ends up), and, while at least
//    20 batch means remain, no d up to 3k/4 has a lower statistic (White: a
//    truncation beyond half the run means the run is too short). The
//    statistic is not followed further because the last few batch means can
//    lie close together by chance and dip it spuriously (the end effect of
//    MSER); for stationary data a dip by 3k/4 would need the last quarter's
//    variance to be 4 times below the whole series', which noise over 20 or
//    more batch means does not do.
// 3. Mean and standard deviation (n-1) over the window [start_index, end).
// 4. Standard error of the mean by non-overlapping batch means over the
//    window (the batch means of batches much longer than the correlation time
//    are nearly independent, so their spread gives the variance of the mean
//    without modelling the autocorrelation). Batch-size rule:
//      tau  = integrated autocorrelation time of the window in samples,
//             tau = 1 + 2 sum_{t=1}^{M} rho(t), with Sokal's automatic window
//             (the smallest M with M >= 5 tau(M), M <= window/4);
//      b_min = max(2, ceil(5 max(tau, 1))) samples per batch;
//      B     = min(options.batches, floor(window / b_min)) batches.
//    With b >= 5 tau the batch-means variance is low by about tau/(2 b) <= 10 %
//    for exponentially decaying correlations (SEM about 5 % low). The window is
//    split into B batches of floor or ceil(window / B) samples, so every sample
//    counts; SEM = std(batch means, n-1) / sqrt(B). If B < 5 the window is too
//    short for its own correlation time: the mean has no trustworthy
//    uncertainty, so the series is reported as not steady.
// 5. Drift: a straight line fitted by least squares to the B batch means
//    against their mean times. The batch means are nearly independent (4.),
//    so the slope's standard error follows from the residuals,
//    se = sqrt(sum r^2 / (B - 2)) / sqrt(sum (t_j - t_bar)^2), and the window
//    is drifting when |slope| > t_{0.975, B-2} se (a two-sided 95 % test).
//    A run stops on sem_tol only when it is steady and not drifting: MSER
//    finds where the start-up transient ends, but a mean that still rises
//    slowly over the window (a bed that is still developing) passes it.
//    What the test can see is bounded by the noise: over a window of span T
//    it detects drifts larger than about 7 SEM (slope T > 2 sqrt(12) SEM).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace wetbed {

struct SteadyStateOptions {
  int mser_batch = 5;          // MSER-m batch size (samples), >= 1
  int min_window_samples = 40; // fewer samples after the transient: not steady; >= 2
  int batches = 20;            // target number of batch means for the SEM (fewer if the window is short;
                               // at least 5 when steady); >= 5
};

// When steady is false, sem is inf and batches/batch_size are 0; start_index,
// mean, std and samples then describe the tail after the MSER truncation (the
// whole series when it is too short to analyse) for diagnostics only. An
// empty series gives the defaults below. No field is ever NaN.
struct SteadyStats {
  bool steady = false;        // a steady window was found
  size_t start_index = 0;     // first sample of the steady window
  double start_time = 0.0;    // time[start_index], s
  double mean = 0.0;          // mean over the window
  double std = 0.0;           // temporal standard deviation over the window (n-1); 0 for one sample
  double sem = INFINITY;      // standard error of the mean with autocorrelation accounted for
                              // (batch means); inf when not steady
  int64_t samples = 0;        // samples in the window
  int64_t batches = 0;        // batch means used for the SEM
  double batch_size = 0.0;    // samples per batch (window / batches; sizes differ by at most one sample)
  double tau_int = 0.0;       // integrated autocorrelation time over the window, samples (0: not estimated)
  double slope = 0.0;         // fitted trend over the window (item 5), units of x per s; 0 when not steady
  double slope_sem = INFINITY;  // its standard error; inf when not steady
  bool drifting = false;      // |slope| > t_{0.975, B-2} slope_sem: the mean still moves
};

// time and x: one entry per sample (time in s). Throws std::invalid_argument on time.size() != x.size() (naming both
// sizes), a non-finite x (naming the index) and options out of range (naming
// the option and its value).
//
// O(n M) time for the autocorrelation (M about 5 tau lags), O(n) memory.
SteadyStats analyse_steady_state(const std::vector<double>& time, const std::vector<double>& x,
                                 const SteadyStateOptions& options = {});

// The building blocks, exposed for tests and other diagnostics.

// MSER-m truncation in batches of m samples (see above): the minimiser over
// d = 0 .. candidates = floor(k/2), k = x.size() / m batch means (a partial
// last batch is left out); interior: d* < floor(k/2) and no d up to
// min(3k/4, k - 20) does better (item 2 above). Fewer than 2 batch means give
// {0, 0, false}. Throws std::invalid_argument on m = 0.
struct MserTruncation {
  size_t batches = 0;     // d*, the truncation in batches (start index d* m)
  size_t candidates = 0;  // floor(k/2)
  bool interior = false;  // the minimiser lies inside the first half
};
MserTruncation mser_truncation(std::span<const double> x, size_t m);

// Integrated autocorrelation time 1 + 2 sum rho(t) in samples, with Sokal's
// automatic window M >= window_factor tau(M) (capped at M = n/4). 1 for
// fewer than 2 samples or a constant series (no correlation to measure).
double integrated_autocorrelation_time(std::span<const double> x, double window_factor = 5.0);

// Least-squares line through (t_j, y_j) (item 5): slope, its standard error
// from the residuals (inf for fewer than 3 points or equal t), and whether
// |slope| exceeds the two-sided 95 % Student-t quantile with n - 2 degrees
// of freedom times the standard error.
struct TrendFit {
  double slope = 0.0;
  double slope_sem = INFINITY;
  bool significant = false;
};
TrendFit fit_trend(std::span<const double> t, std::span<const double> y);

// Two-sided 95 % quantile of Student's t with `dof` degrees of freedom (>= 1).
double student_t_975(int64_t dof);

// Mean and sample standard deviation (n-1; 0 for fewer than two values) of
// x, in two passes over x - shift. analyse_steady_state shifts by the first
// value: a constant series then gives its value exactly, and a large offset
// (a pressure in Pa) does not cancel the fluctuations. Shift 0 is the plain
// two-pass form. An empty x gives {0, 0}.
struct MeanStd {
  double mean = 0.0;
  double std = 0.0;
};
MeanStd mean_and_std(std::span<const double> x, double shift);

}  // namespace wetbed
