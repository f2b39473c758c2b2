// The replicated ladder's statistics (bench/ladder_stats.hpp) on synthetic
// inputs: the window mean, the replicates' mean and standard error, and the
// verdict, including its false-alarm and detection rates on Gaussian
// replicates drawn with a fixed seed.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "../bench/ladder_stats.hpp"
#include "wetbed/analysis/steady_state.hpp"

using namespace wetbed_bench;

TEST(LadderStats, WindowMeanTakesTheSamplesInsideTheHalfOpenWindow) {
  const std::vector<double> t = {0.0, 0.1, 0.2, 0.3, 0.4, 0.5};
  const std::vector<double> x = {9.0, 1.0, 2.0, 3.0, 4.0, 9.0};
  const std::vector<int64_t> bridges = {0, 10, 20, 30, 40, 0};
  // (0.1, 0.4]: 0.2, 0.3, 0.4, the sample at 0.1 itself left out.
  const WindowMean w = window_mean(t, x, bridges, 100, 0.1, 0.4);
  EXPECT_EQ(w.samples, 3);
  EXPECT_DOUBLE_EQ(w.mean, 3.0);
  EXPECT_DOUBLE_EQ(w.Z, 2.0 * 30.0 / 100.0);
  // No bridges column (a dry run's is zeros anyway): Z 0.
  EXPECT_DOUBLE_EQ(window_mean(t, x, {}, 100, 0.1, 0.4).Z, 0.0);
  const WindowMean none = window_mean(t, x, bridges, 100, 0.5, 0.9);
  EXPECT_EQ(none.samples, 0);
  EXPECT_TRUE(std::isnan(none.mean));
}

TEST(LadderStats, ReplicatesGiveTheMeanAndTheStandardErrorOfTheirSpread) {
  const Replicated r = combine_replicates({1.0, 2.0, 3.0, 6.0});
  EXPECT_EQ(r.n, 4);
  EXPECT_DOUBLE_EQ(r.mean, 3.0);
  EXPECT_NEAR(r.sd, std::sqrt(14.0 / 3.0), 1e-15);  // (4 + 1 + 0 + 9) / (n - 1)
  EXPECT_NEAR(r.se, std::sqrt(14.0 / 3.0) / 2.0, 1e-15);
  const Replicated one = combine_replicates({5.0});
  EXPECT_EQ(one.n, 1);
  EXPECT_DOUBLE_EQ(one.mean, 5.0);
  EXPECT_TRUE(std::isnan(one.se));  // one run has no spread
  EXPECT_EQ(combine_replicates({}).n, 0);
}

TEST(LadderStats, VerdictUsesTheWelchDegreesOfFreedom) {
  Replicated ref{4, 1.0, 0.02, 0.01};
  // Equal errors and counts: dof = 2 (n - 1) = 6.
  const Verdict same = judge_row({4, 1.0, 0.02, 0.01}, ref);
  EXPECT_DOUBLE_EQ(same.error, 0.0);
  EXPECT_NEAR(same.sigma, std::sqrt(2.0) * 0.01, 1e-15);
  EXPECT_NEAR(same.dof, 6.0, 1e-12);
  EXPECT_DOUBLE_EQ(same.t, wetbed::student_t_975(6));
  EXPECT_EQ(same.within, 1);
  // One error much larger than the other: dof tends to that one's n - 1.
  const Verdict wide = judge_row({4, 1.0, 0.2, 0.1}, ref);
  EXPECT_GT(wide.dof, 3.0);
  EXPECT_LT(wide.dof, 3.2);
  EXPECT_DOUBLE_EQ(wide.t, wetbed::student_t_975(3));
  EXPECT_EQ(wide.within, -1);  // its own SE is larger than the reference's: it cannot resolve it
  // Far outside: |error| - t sigma > SE_ref.
  const Verdict far = judge_row({4, 1.2, 0.02, 0.01}, ref);
  EXPECT_NEAR(far.error, 0.2, 1e-15);
  EXPECT_EQ(far.within, 0);
  // Just inside the "no" bound is undecided.
  const double bound = ref.se + same.t * same.sigma;
  EXPECT_EQ(judge_row({4, 1.0 + 0.99 * bound, 0.02, 0.01}, ref).within, -1);
  EXPECT_EQ(judge_row({4, 1.0 + 1.01 * bound, 0.02, 0.01}, ref).within, 0);
  // Fewer than two replicates on either side: no sigma, no verdict.
  const Verdict lone = judge_row({1, 1.5, NAN, NAN}, ref);
  EXPECT_TRUE(std::isnan(lone.sigma));
  EXPECT_EQ(lone.within, -1);
  EXPECT_EQ(judge_row({4, 1.5, 0.02, 0.01}, {1, 1.0, NAN, NAN}).within, -1);
}

// Rows with no true difference are almost never called "outside" (the
// test's false-alarm rate is at most its 5 %, less since the bound adds
// SE_ref), and rows 8 replicate-sigmas off almost always are.
TEST(LadderStats, VerdictRatesOnGaussianReplicates) {
  std::mt19937_64 rng(20261222);
  std::normal_distribution<double> noise(0.0, 0.02);
  const auto draw = [&](double mu, int n) {
    std::vector<double> v;
    for (int k = 0; k < n; ++k) v.push_back(mu + noise(rng));
    return combine_replicates(v);
  };
  int false_alarms = 0, detected = 0, within_null = 0;
  const int trials = 4000;
  for (int k = 0; k < trials; ++k) {
    const Replicated ref = draw(1.0, 4);
    const Verdict null = judge_row(draw(1.0, 4), ref);
    false_alarms += null.within == 0 ? 1 : 0;
    within_null += null.within == 1 ? 1 : 0;
    // 8 sigma of one replicate mean's SE (0.01): 0.08.
    detected += judge_row(draw(1.08, 4), ref).within == 0 ? 1 : 0;
  }
  EXPECT_LT(false_alarms, trials * 0.03) << false_alarms;
  EXPECT_GT(detected, trials * 0.85) << detected;
  // With equal noise, "yes" needs |error| <= SE_ref and SE <= SE_ref: about a quarter of null rows.
  EXPECT_GT(within_null, trials * 0.1) << within_null;
  EXPECT_LT(within_null, trials * 0.45) << within_null;
}
