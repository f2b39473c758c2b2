// wetbed/fast_math.hpp: the vectorizable exp and log of the drag loop agree
// with libm to a few units in the last place over the ranges the drag laws
// use, and a vectorized loop gives the same bits as scalar calls (so results
// cannot depend on how particles fall into vector lanes, i.e. on the thread
// count).
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "wetbed/coupling/drag.hpp"
#include "wetbed/core/fast_math.hpp"

using namespace wetbed;

namespace {

constexpr double kUlp = 2.220446049250313e-16;

// The scalar reference, kept out of any vector loop.
[[gnu::noinline]] double scalar_exp(double x) { return fast::exp(x); }
[[gnu::noinline]] double scalar_log(double x) { return fast::log(x); }
[[gnu::noinline]] double scalar_F(double phi, double re) { return BeetstraDrag::F(phi, re); }
[[gnu::noinline]] double scalar_wen_yu(double phi, double slip, double dp, GasProperties gas) {
  return WenYuDrag::coefficient(phi, slip, dp, gas);
}

}  // namespace

TEST(FastMath, ExpMatchesLibmWithinTwoUlp) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> x(-60.0, 60.0);
  double worst = 0.0;
  for (int k = 0; k < 200000; ++k) {
    const double v = x(rng);
    worst = std::max(worst, std::fabs(fast::exp(v) - std::exp(v)) / std::exp(v));
  }
  EXPECT_LE(worst, 2 * kUlp);
  EXPECT_EQ(fast::exp(0.0), 1.0);
  EXPECT_NEAR(fast::exp(1.0), std::numbers::e, 2 * kUlp * std::numbers::e);
  EXPECT_NEAR(fast::exp(-700.0) / std::exp(-700.0), 1.0, 4 * kUlp);
}

TEST(FastMath, LogMatchesLibmWithinTwoUlp) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> y(-60.0, 60.0);
  double worst_rel = 0.0, worst_abs_near_one = 0.0;
  for (int k = 0; k < 200000; ++k) {
    const double v = std::exp(y(rng));
    worst_rel = std::max(worst_rel, std::fabs(fast::log(v) - std::log(v)) / std::fabs(std::log(v)));
    const double w = 1.0 + (k - 100000) * 1e-9;  // around 1, where log -> 0
    worst_abs_near_one = std::max(worst_abs_near_one, std::fabs(fast::log(w) - std::log(w)));
  }
  EXPECT_LE(worst_rel, 2 * kUlp);
  EXPECT_LE(worst_abs_near_one, 1e-18);
  EXPECT_EQ(fast::log(1.0), 0.0);
  EXPECT_NEAR(fast::log(2.0), std::numbers::ln2, kUlp);
  EXPECT_NEAR(fast::log(1e-300), std::log(1e-300), 2 * kUlp * 690.8);
}

TEST(FastMath, AVectorLoopGivesTheBitsOfScalarCalls) {
  const int n = 1003;  // not a multiple of any vector width: a scalar remainder too
  std::vector<double> phi(n), re(n), e(n), l(n), f(n);
  std::mt19937_64 rng(9);
  for (int i = 0; i < n; ++i) {
    phi[i] = std::uniform_real_distribution<double>(0.0, 0.6)(rng);
    re[i] = std::exp(std::uniform_real_distribution<double>(-30.0, 7.0)(rng));
  }
  re[5] = 0.0;  // the Stokes limit
#pragma omp simd
  for (int i = 0; i < n; ++i) {
    e[i] = fast::exp(-0.343 * re[i]);
    l[i] = fast::log(re[i] + 1e-3);
    f[i] = BeetstraDrag::F(phi[i], re[i]);
  }
  for (int i = 0; i < n; ++i) {
    EXPECT_EQ(e[i], scalar_exp(-0.343 * re[i])) << i;
    EXPECT_EQ(l[i], scalar_log(re[i] + 1e-3)) << i;
    EXPECT_EQ(f[i], scalar_F(phi[i], re[i])) << i;
  }
  const double e5 = 1.0 - phi[5];
  EXPECT_EQ(f[5], 10.0 * phi[5] / (e5 * e5) + e5 * e5 * (1.0 + 1.5 * std::sqrt(phi[5])));
}

TEST(FastMath, TheWenYuLawInAVectorLoopGivesTheBitsOfScalarCalls) {
  // Both regimes (Re below and above 1000) and the Re floor (slip 0).
  const int n = 1003;
  const GasProperties gas;
  const double dp = 1.45e-4;
  std::vector<double> phi(n), slip(n), k(n);
  std::mt19937_64 rng(11);
  for (int i = 0; i < n; ++i) {
    phi[i] = std::uniform_real_distribution<double>(0.0, 0.6)(rng);
    slip[i] = std::exp(std::uniform_real_distribution<double>(-20.0, 6.0)(rng));  // Re up to ~5e3
  }
  slip[7] = 0.0;
#pragma omp simd
  for (int i = 0; i < n; ++i) k[i] = WenYuDrag::coefficient(phi[i], slip[i], dp, gas);
  int newton = 0;
  for (int i = 0; i < n; ++i) {
    EXPECT_EQ(k[i], scalar_wen_yu(phi[i], slip[i], dp, gas)) << i;
    newton += WenYuDrag::reynolds(phi[i], slip[i], dp, gas) >= 1000.0;
  }
  EXPECT_GT(newton, 10);  // the Newton regime was exercised
  EXPECT_GT(k[7], 0.0);   // the Stokes limit stays finite at zero slip
  EXPECT_TRUE(std::isfinite(k[7]));
}

TEST(FastMath, FloorAtAndSelectAreMaxAndConditional) {
  EXPECT_EQ(fast::floor_at(0.0, 1e-12), 1e-12);
  EXPECT_EQ(fast::floor_at(5e-13, 1e-12), 1e-12);
  EXPECT_EQ(fast::floor_at(3.5, 1e-12), 3.5);
  EXPECT_EQ(fast::floor_at(1e-12, 1e-12), 1e-12);
  EXPECT_EQ(fast::floor_at(std::nextafter(1e-12, 1.0), 1e-12), std::nextafter(1e-12, 1.0));
  EXPECT_EQ(fast::select(true, 1.5, -2.0), 1.5);
  EXPECT_EQ(fast::select(false, 1.5, -2.0), -2.0);
  EXPECT_TRUE(std::signbit(fast::select(false, 0.0, -0.0)));
}
