#pragma once
// The one smooth kernel used both to deposit particle quantities on the gas
// grid and to interpolate gas fields to the particles (physics.md section 3):
// trilinear weights between cell centres, periodic. Using the same weights
// both ways makes the exchange momentum-consistent: what a particle receives
// is exactly what the cells give.
#include <cmath>
#include <cstdint>

#include "wetbed/gas.hpp"

namespace wetbed {

struct TrilinearKernel {
  // Where a point sits among the cell centres: the lower corner cell (`lo`)
  // and the fractional offset towards the upper one along each axis.
  struct Place {
    int lo[3], hi[3];  // the two cell layers along each axis (hi wraps; equal to lo on a 1-cell axis)
    double frac[3];
  };

  static Place place(const Vec3& x, const GasGrid& g) {
    Place p;
    const double inv_h = 1.0 / g.h;
    for (int d = 0; d < 3; ++d) {
      const double s = x[d] * inv_h - 0.5;
      double f = std::floor(s);
      int i = static_cast<int>(f);
      double frac = s - f;
      if (frac >= 1.0) frac = 0.0, ++i;  // s just below an integer rounds up
      // A point in the box (the engine wraps positions every step) needs at
      // most one shift (i = -1 below the first cell centre). The integer
      // division is kept for points given from further out; for every point
      // it would cost more than the whole place.
      if (i < 0) i += g.n[d];
      else if (i >= g.n[d]) i -= g.n[d];
      if (i < 0 || i >= g.n[d]) {
        i %= g.n[d];
        if (i < 0) i += g.n[d];
      }
      p.lo[d] = i;
      p.hi[d] = i + 1 == g.n[d] ? 0 : i + 1;
      p.frac[d] = frac;
    }
    return p;
  }

  // Weight of corner (a, b, c), each 0 (lower) or 1 (upper).
  static double weight(const Place& p, int a, int b, int c) {
    return (a ? p.frac[0] : 1.0 - p.frac[0]) * (b ? p.frac[1] : 1.0 - p.frac[1]) * (c ? p.frac[2] : 1.0 - p.frac[2]);
  }

  // Cell of corner (a, b, c).
  static int64_t corner_cell(const Place& p, const GasGrid& g, int a, int b, int c) {
    return g.index(a ? p.hi[0] : p.lo[0], b ? p.hi[1] : p.lo[1], c ? p.hi[2] : p.lo[2]);
  }

  // Calls f(cell, weight) for the eight corners, in a fixed order.
  template <class F>
  static void for_each_corner(const Place& p, const GasGrid& g, F&& f) {
    const int64_t nx = g.n[0], nxy = int64_t{g.n[0]} * g.n[1];
    const int64_t xs[2] = {p.lo[0], p.hi[0]}, ys[2] = {p.lo[1] * nx, p.hi[1] * nx}, zs[2] = {p.lo[2] * nxy, p.hi[2] * nxy};
    const double wx[2] = {1.0 - p.frac[0], p.frac[0]}, wy[2] = {1.0 - p.frac[1], p.frac[1]},
                 wz[2] = {1.0 - p.frac[2], p.frac[2]};
    for (int c = 0; c < 2; ++c)
      for (int b = 0; b < 2; ++b) {
        const double wyz = wy[b] * wz[c];
        const int64_t base = zs[c] + ys[b];
        for (int a = 0; a < 2; ++a) f(base + xs[a], wx[a] * wyz);
      }
  }
};

}  // namespace wetbed
