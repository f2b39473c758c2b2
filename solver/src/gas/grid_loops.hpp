// The gas grid's cell loops: periodic neighbours, and the row-split loops
// every stencil of the gas solver runs in (the momentum terms, the pressure
// operator, the projection, the cell state the particles read).
//
// Header only, and the loop bodies always_inline: a body's arithmetic is
// then compiled in its caller's translation unit, inside the loop, so which
// a * b + c GCC fuses into one FMA (contraction is on for the gas sources)
// is decided there and nowhere else.
#pragma once

#include <cstdint>
#include <type_traits>
#include <vector>

#include "core/balanced_split.hpp"
#include "core/parallel.hpp"
#include "wetbed/gas/gas.hpp"

namespace wetbed::detail {

// Neighbour tables: plus[d][c] and minus[d][c] are the periodic neighbours of
// cell c along d. The stencil loops do not use them (CellNeighbours); the
// assembled pressure matrix's pattern and the momentum sums do.
struct Neighbours {
  std::vector<int32_t> plus[3], minus[3];
};

inline Neighbours build_neighbours(const GasGrid& g) {
  Neighbours nbs;
  const int64_t n = g.cells();
  for (int d = 0; d < 3; ++d) {
    nbs.plus[d].resize(static_cast<size_t>(n));
    nbs.minus[d].resize(static_cast<size_t>(n));
  }
  for (int k = 0; k < g.n[2]; ++k)
    for (int j = 0; j < g.n[1]; ++j)
      for (int i = 0; i < g.n[0]; ++i) {
        const int64_t c = g.index(i, j, k);
        const int q[3] = {i, j, k};
        for (int d = 0; d < 3; ++d) {
          int up[3] = {q[0], q[1], q[2]}, dn[3] = {q[0], q[1], q[2]};
          up[d] = (q[d] + 1) % g.n[d];
          dn[d] = (q[d] - 1 + g.n[d]) % g.n[d];
          nbs.plus[d][c] = static_cast<int32_t>(g.index(up[0], up[1], up[2]));
          nbs.minus[d][c] = static_cast<int32_t>(g.index(dn[0], dn[1], dn[2]));
        }
      }
  return nbs;
}

// Offsets from a cell to its periodic neighbours: c + lo[d] is the cell
// below c along axis d and c + hi[d] the one above (0 on a one-cell axis),
// the same cells as the tables of Neighbours.
struct CellNeighbours {
  int64_t lo[3], hi[3];
};

// Calls f(std::integral_constant<int, d>) for d = 0, 1, 2: an axis loop whose
// index is a compile-time constant in the body, so that stencil bodies have
// no inner loops left and the SIMD row loop of for_each_cell vectorizes.
template <class F>
__attribute__((always_inline)) inline void for_each_axis(F&& f) {
  f(std::integral_constant<int, 0>{});
  f(std::integral_constant<int, 1>{});
  f(std::integral_constant<int, 2>{});
}

// Calls body(c, nb) for every cell, with the neighbour offsets computed per
// row instead of loaded from the tables: the stencil loops then read only
// the fields. Rows (y, z) are split over the threads; every cell is written
// by its own call only, so the result does not depend on the split. The
// interior of a row has the constant offsets -1, +1 along x and is a SIMD
// loop (each call writes only its own cell, which is what makes that legal);
// for it to vectorize, a body is declared always_inline and its loops over
// the axes are fully unrolled (#pragma GCC unroll 3). Whether a cell takes
// the vector or the scalar path depends only on its place in its row, so
// the results still do not depend on the thread count.
//
// for_each_cell_in_team shares the rows out among the threads of the
// enclosing parallel region (the pressure solve runs in one); for_each_cell
// opens its own.
// Row r = z * ny + y of the grid, cell by cell.
template <class Body>
[[gnu::always_inline]] inline void for_each_cell_of_row(const GasGrid& g, int64_t r, Body& body) {
  const int nx = g.n[0], ny = g.n[1], nz = g.n[2];
  const int64_t sy = nx, sz = int64_t{nx} * ny;
  const int z = static_cast<int>(r / ny), y = static_cast<int>(r % ny);
  CellNeighbours nb;
  nb.lo[1] = y == 0 ? (ny - 1) * sy : -sy;
  nb.hi[1] = y == ny - 1 ? -(ny - 1) * sy : sy;
  nb.lo[2] = z == 0 ? (nz - 1) * sz : -sz;
  nb.hi[2] = z == nz - 1 ? -(nz - 1) * sz : sz;
  const int64_t row = r * nx;
  if (nx < 3) {
    for (int x = 0; x < nx; ++x) {
      nb.lo[0] = x == 0 ? nx - 1 : -1;
      nb.hi[0] = x == nx - 1 ? -(nx - 1) : 1;
      body(row + x, nb);
    }
    return;
  }
  nb.lo[0] = nx - 1;
  nb.hi[0] = 1;
  body(row, nb);
  nb.lo[0] = -1;
#pragma omp simd
  for (int x = 1; x < nx - 1; ++x) body(row + x, nb);
  nb.hi[0] = -(nx - 1);
  body(row + nx - 1, nb);
}

// The rows cut by a split's measured thread speeds (balanced_split.hpp; no
// cell depends on another's result in the same loop, so the cuts change no
// value): in the enclosing region, then a barrier.
template <class Body>
void for_each_cell_in_team(const GasGrid& g, BalancedSplit& split, Body&& body) {
  for_range_in_team(split, int64_t{g.n[1]} * g.n[2], 1,
                    [&](int64_t r) __attribute__((always_inline)) { for_each_cell_of_row(g, r, body); });
}

// The same in a team of its own (for_each_range).
template <class Body>
void for_each_cell(const GasGrid& g, BalancedSplit& split, Body&& body) {
  for_each_range(split, int64_t{g.n[1]} * g.n[2], 1, [&](int64_t first, int64_t end) {
    for (int64_t r = first; r < end; ++r) for_each_cell_of_row(g, r, body);
  });
}

}  // namespace wetbed::detail
