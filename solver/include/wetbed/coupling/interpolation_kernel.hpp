#pragma once
// The one smooth kernel used both to deposit particle quantities on the gas
// grid and to interpolate gas fields to the particles (docs/model.md section 3):
// trilinear weights between cell centres, periodic. Using the same weights
// both ways makes the exchange momentum-consistent: what a particle receives
// is exactly what the cells give.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "wetbed/gas/gas.hpp"

namespace wetbed {

struct TrilinearKernel {
  // Where a point sits among the cell centres: the lower corner cell and the
  // fractional offset towards the upper one along each axis. 32 bytes: the
  // coupling keeps one per particle from the deposit to the gather, and the
  // place streams through memory twice per gas step.
  struct Place {
    double frac[3];
    int32_t lo_cell;  // index of the lower corner cell (GasGrid::index)
    uint16_t lo_z;    // its z layer
    // Bit d: the upper layer along d wraps to layer 0 (always on a one-cell
    // axis). Not a char type: a char store may alias anything, and the
    // compiler would reload every loop invariant after storing a place.
    uint16_t wraps;
  };

  // The grid constants a placement needs, loaded once for a loop of places.
  struct Placer {
    double inv_h;
    int n[3];
    int64_t nx, nxy;
    explicit Placer(const GasGrid& g)
        : inv_h(1.0 / g.h), n{g.n[0], g.n[1], g.n[2]}, nx(g.n[0]), nxy(int64_t{g.n[0]} * g.n[1]) {}

    // Along axis d: the lower cell index after at most one periodic shift,
    // and the fraction towards the upper one. The index is still outside
    // [0, n) only for a point more than a shift outside the box.
    [[gnu::always_inline]] int near_lower(double coord, int d, double& frac) const {
      const double s = coord * inv_h - 0.5;
      const double f = std::floor(s);
      int i = static_cast<int>(f);
      frac = s - f;
      // s just below an integer rounds up; selects, not branches, so that
      // the placement loop over particles has no unpredictable jumps.
      const bool up = frac >= 1.0;
      frac = up ? 0.0 : frac;
      i += up;
      // A point in the box (the engine wraps positions every step) needs
      // at most one shift (i = -1 below the first cell centre).
      i = i < 0 ? i + n[d] : i;
      return i >= n[d] ? i - n[d] : i;
    }

    // The place of lower indices in [0, n) and their fractions.
    [[gnu::always_inline]] Place pack(const int lo[3], const double frac[3]) const {
      Place p;
      unsigned wraps = 0;
      for (int d = 0; d < 3; ++d) {
        wraps |= static_cast<unsigned>(lo[d] + 1 == n[d]) << d;
        p.frac[d] = frac[d];
      }
      p.lo_cell = static_cast<int32_t>(lo[2] * nxy + lo[1] * nx + lo[0]);
      p.lo_z = static_cast<uint16_t>(lo[2]);
      p.wraps = static_cast<uint16_t>(wraps);
      return p;
    }

    [[gnu::always_inline]] Place operator()(const Vec3& x) const {
      int lo[3];
      double frac[3];
      for (int d = 0; d < 3; ++d) {
        int i = near_lower(x[d], d, frac[d]);
        // The integer division is kept for points given from further out;
        // for every point it would cost more than the whole place.
        if (i < 0 || i >= n[d]) [[unlikely]] {
          i %= n[d];
          if (i < 0) i += n[d];
        }
        lo[d] = i;
      }
      return pack(lo, frac);
    }
  };

  // The places of n points, out[i] = Placer(g)(x[i]) bit for bit, in
  // blocks: the fractions and cell indices in a branch-free loop over short
  // arrays, which the compiler vectorizes (the one-point placer has a branch
  // for far-out points and mixed-type stores, and runs scalar), then the
  // places packed. Points that need more than one periodic shift go through
  // the one-point placer.
  static void place_all(const Placer& placer, const Vec3* x, int64_t n, Place* out) {
    constexpr int64_t kBlock = 64;
    for (int64_t begin = 0; begin < n; begin += kBlock) {
      const int64_t count = std::min(kBlock, n - begin);
      const Vec3* const xb = x + begin;
      double frac[3][kBlock];
      int lo[3][kBlock];
      int far = 0;
#pragma omp simd reduction(| : far)
      for (int64_t j = 0; j < count; ++j) {
#pragma GCC unroll 3
        for (int d = 0; d < 3; ++d) {
          const int i = placer.near_lower(xb[j][d], d, frac[d][j]);
          far |= (i < 0) | (i >= placer.n[d]);
          lo[d][j] = i;
        }
      }
      for (int64_t j = 0; j < count; ++j) {
        const int lo_j[3] = {lo[0][j], lo[1][j], lo[2][j]};
        const double frac_j[3] = {frac[0][j], frac[1][j], frac[2][j]};
        out[begin + j] = placer.pack(lo_j, frac_j);
      }
      if (far) [[unlikely]]
        for (int64_t j = 0; j < count; ++j) out[begin + j] = placer(xb[j]);
    }
  }

  static Place place(const Vec3& x, const GasGrid& g) { return Placer(g)(x); }

  // The upper layer of a place along z (equal to lo_z on a one-cell axis).
  static int hi_z(const Place& p) { return (p.wraps & 4) ? 0 : p.lo_z + 1; }

  // Calls f(cell, weight) for the eight corners, in a fixed order (x fastest,
  // lower corner first).
  template <class F>
  static void for_each_corner(const Place& p, const GasGrid& g, F&& f) {
    const int64_t nx = g.n[0], nxy = int64_t{g.n[0]} * g.n[1];
    // Offset from a lower layer to the upper one along each axis: one stride,
    // or back to layer 0 from the last layer.
    const int64_t step_x = (p.wraps & 1) ? 1 - nx : 1;
    const int64_t step_y = (p.wraps & 2) ? nx - nxy : nx;
    const int64_t step_z = (p.wraps & 4) ? nxy - g.cells() : nxy;
    const int64_t xs[2] = {0, step_x}, ys[2] = {0, step_y}, zs[2] = {0, step_z};
    const double wx[2] = {1.0 - p.frac[0], p.frac[0]}, wy[2] = {1.0 - p.frac[1], p.frac[1]},
                 wz[2] = {1.0 - p.frac[2], p.frac[2]};
    for (int c = 0; c < 2; ++c)
      for (int b = 0; b < 2; ++b) {
        const double wyz = wy[b] * wz[c];
        const int64_t base = p.lo_cell + zs[c] + ys[b];
        for (int a = 0; a < 2; ++a) f(base + xs[a], wx[a] * wyz);
      }
  }
};

}  // namespace wetbed
