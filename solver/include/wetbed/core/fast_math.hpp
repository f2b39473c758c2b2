#pragma once
// exp and log for the drag loops, written so that the compiler can vectorize
// them (libm's scalar calls cannot be, and they took about 8 % of a coupled
// step: one log and two exps per particle per gas step, issue 3).
//
// Both are accurate to a few units in the last place over the range the drag
// laws use (tests/test_fast_math.cpp checks against libm). Every multiply-add
// is an explicit std::fma, so a lane of a vector loop and its scalar
// remainder compute the same bits: results do not depend on how the
// particles fall into vectors, hence not on the thread count.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <numbers>

namespace wetbed::fast {

// e^x for |x| < 700. Range reduction x = k ln2 + r, |r| <= ln2 / 2 (ln2 in two
// parts, Cody-Waite), then the Taylor series of e^r to r^13 (its remainder is
// below 4e-18 there), scaled by 2^k through the exponent bits.
[[gnu::always_inline]] inline double exp(double x) {
  constexpr double ln2_hi = 6.93147180369123816490e-01;  // 32 significant bits: k * ln2_hi is exact
  constexpr double ln2_lo = 1.90821492927058770002e-10;
  constexpr double inv_ln2 = std::numbers::log2e;
  const double k = std::nearbyint(x * inv_ln2);
  const double r = std::fma(-k, ln2_lo, std::fma(-k, ln2_hi, x));
  // Horner in r with the coefficients 1/n!, n = 13 .. 0.
  double p = 1.0 / 6227020800.0;
  p = std::fma(p, r, 1.0 / 479001600.0);
  p = std::fma(p, r, 1.0 / 39916800.0);
  p = std::fma(p, r, 1.0 / 3628800.0);
  p = std::fma(p, r, 1.0 / 362880.0);
  p = std::fma(p, r, 1.0 / 40320.0);
  p = std::fma(p, r, 1.0 / 5040.0);
  p = std::fma(p, r, 1.0 / 720.0);
  p = std::fma(p, r, 1.0 / 120.0);
  p = std::fma(p, r, 1.0 / 24.0);
  p = std::fma(p, r, 1.0 / 6.0);
  p = std::fma(p, r, 0.5);
  p = std::fma(p, r, 1.0);
  p = std::fma(p, r, 1.0);
  const int64_t biased = static_cast<int64_t>(k) + 1023;
  return p * std::bit_cast<double>(static_cast<uint64_t>(biased) << 52);
}

// ln x for normal positive x. x = m 2^e with m in [sqrt(1/2), sqrt(2)), then
// ln m = 2 atanh(s), s = (m - 1) / (m + 1), |s| < 0.1716: the odd series to
// s^23 (remainder below 2e-18).
[[gnu::always_inline]] inline double log(double x) {
  const uint64_t bits = std::bit_cast<uint64_t>(x);
  int64_t e = static_cast<int64_t>((bits >> 52) & 0x7ff) - 1023;
  uint64_t mant = (bits & 0x000fffffffffffffULL) | 0x3ff0000000000000ULL;  // m in [1, 2)
  // m >= sqrt(2): use m / 2 and e + 1 (0x3ff6a09e667f3bcd is sqrt(2)).
  const uint64_t high = mant >= 0x3ff6a09e667f3bcdULL;  // 0 or 1, no branch
  mant -= high << 52;
  e += static_cast<int64_t>(high);
  const double m = std::bit_cast<double>(mant);
  const double s = (m - 1.0) / (m + 1.0);
  const double s2 = s * s;
  double p = 2.0 / 23.0;
  p = std::fma(p, s2, 2.0 / 21.0);
  p = std::fma(p, s2, 2.0 / 19.0);
  p = std::fma(p, s2, 2.0 / 17.0);
  p = std::fma(p, s2, 2.0 / 15.0);
  p = std::fma(p, s2, 2.0 / 13.0);
  p = std::fma(p, s2, 2.0 / 11.0);
  p = std::fma(p, s2, 2.0 / 9.0);
  p = std::fma(p, s2, 2.0 / 7.0);
  p = std::fma(p, s2, 2.0 / 5.0);
  p = std::fma(p, s2, 2.0 / 3.0);
  // ln m = 2 s + s^3 p: the leading term kept apart for accuracy.
  const double ln_m = std::fma(s * s2, p, 2.0 * s);
  constexpr double ln2_hi = 6.93147180369123816490e-01;
  constexpr double ln2_lo = 1.90821492927058770002e-10;
  const double ed = static_cast<double>(e);
  return std::fma(ed, ln2_hi, std::fma(ed, ln2_lo, ln_m));
}

// x^y = e^(y ln x) for x > 0.
[[gnu::always_inline]] inline double pow(double x, double y) { return fast::exp(y * fast::log(x)); }

// max(x, floor) for x >= +0 and floor > 0, as an integer max on the bits
// (non-negative doubles order like their bits). Written as a floating-point
// select, GCC split a loop body on it (to fold functions of the constant
// floor), and a split body holding divisions is no longer vectorized.
[[gnu::always_inline]] inline double floor_at(double x, double floor) {
  return std::bit_cast<double>(std::max(std::bit_cast<uint64_t>(x), std::bit_cast<uint64_t>(floor)));
}

// c ? a : b with both a and b computed, as bit masks: GCC sinks the work of
// an arm used only by a ?: into a branch, which keeps the loop scalar.
[[gnu::always_inline]] inline double select(bool c, double a, double b) {
  const uint64_t mask = -static_cast<uint64_t>(c);
  return std::bit_cast<double>((std::bit_cast<uint64_t>(a) & mask) | (std::bit_cast<uint64_t>(b) & ~mask));
}

}  // namespace wetbed::fast
