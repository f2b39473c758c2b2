#pragma once
// The statistics of the replicated speed-against-error ladder (wetbed-bench
// accuracy; docs/speed-vs-error.md, docs/analysis.md "Replicated ladder"):
// every run of a ladder row is a branch of the reference's developed bed,
// each replicate with its own branch_seed, and a row's standard error comes
// from the spread of its replicates' window means, independent runs, not
// from the batch means of one run.
#include <cstdint>
#include <vector>

namespace wetbed_bench {

// A run's mean of x over the samples with from < time <= to, and the bridge
// coordination number Z = 2 bridges / particles over the same samples
// (bridges may be empty: Z is then 0). samples = 0 (and NaN means) when no
// sample falls in the window.
struct WindowMean {
  double mean = 0.0, Z = 0.0;
  int64_t samples = 0;
};
WindowMean window_mean(const std::vector<double>& time, const std::vector<double>& x,
                       const std::vector<int64_t>& bridges, int64_t particles, double from, double to);

// Replicates of one setting combined: their mean, sample standard deviation
// (n - 1) and the standard error sd / sqrt(n); sd and se are NaN below two
// replicates (a spread needs two).
struct Replicated {
  int n = 0;
  double mean = 0.0, sd = 0.0, se = 0.0;
};
Replicated combine_replicates(const std::vector<double>& values);

// A row against its reference: error = row mean - reference mean, sigma =
// sqrt(se_row^2 + se_ref^2) (independent replicates), t = the two-sided 95 %
// Student t factor for the Welch-Satterthwaite degrees of freedom of that
// difference, and the verdict within = 1 when |error| <= se_ref and se_row <=
// se_ref (the row resolves differences that small and shows none), 0 when
// |error| - t sigma > se_ref (outside the reference's SEM beyond noise), -1
// (undecided) otherwise or when either has fewer than two replicates.
struct Verdict {
  double error = 0.0, sigma = 0.0, t = 0.0, dof = 0.0;
  int within = -1;
};
Verdict judge_row(const Replicated& row, const Replicated& ref);

}  // namespace wetbed_bench
