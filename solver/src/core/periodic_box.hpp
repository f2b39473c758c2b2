#pragma once
// The periodic box's two operations on one coordinate: the minimum-image
// separation and the wrap of a position back into [0, L).
#include <cmath>

namespace wetbed::detail {

inline double wrap_delta(double d, double L, double half_L) {
  if (d > half_L) return d - L;
  if (d < -half_L) return d + L;
  return d;
}

inline double wrap_position(double x, double L) {
  if (x >= L) {
    x -= L;
    if (x >= L) x = std::fmod(x, L);
  } else if (x < 0.0) {
    x += L;
    if (x < 0.0) x = std::fmod(x, L) + L;
    if (x >= L) x = 0.0;  // -tiny + L rounds to L
  }
  return x;
}

}  // namespace wetbed::detail
