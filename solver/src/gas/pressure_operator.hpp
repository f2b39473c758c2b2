// The pressure equation's operator, matrix free: -div(a_f grad .) on the
// gas grid, the product the conjugate gradients of pressure_cg.cpp take
// every iteration.
//
// Header only: apply_rows's stencil is compiled where the CG calls it,
// inlined into its row loop (grid_loops.hpp), as it always was.
#pragma once

#include <cstdint>
#include <vector>

#include "core/balanced_split.hpp"
#include "gas/grid_loops.hpp"
#include "wetbed/gas/gas.hpp"

namespace wetbed::detail {

// -div(a_f grad .) applied cell by cell from the face coefficients, matrix
// free (the default spectral preconditioner needs no assembled matrix):
//   y_c = sum_d [a_lo (x_c - x_{c-d}) + a_hi (x_c - x_{c+d})] / h^2,
// a_lo = a_f on the low d-face of c, a_hi on the high one (the next cell's
// low face), so the operator is symmetric. It is the singular operator
// itself, constants in its null space (no pinned cell, unlike the assembled
// matrix): CG solves the compatible system on the mean-free fields, the
// spectral preconditioner sending the constant mode to zero. Rows are split
// over the threads like every stencil loop; each y_c is one cell's own sum,
// so the result does not depend on the thread count.
class StencilOperator {
 public:
  void set(const GasGrid& g, const std::vector<double> (&coef)[3]) {
    g_ = g;
    inv_h2_ = 1.0 / (g.h * g.h);
    for (int d = 0; d < 3; ++d) coef_[d] = g.n[d] == 1 ? nullptr : coef[d].data();
  }

  int64_t rows() const { return int64_t{g_.n[1]} * g_.n[2]; }

  // y = A x, by the threads of the enclosing parallel region.
  void apply_in_team(const double* x, double* y, detail::BalancedSplit& split) const {
    if (coef_[0] && coef_[1] && coef_[2]) apply_rows<true>(x, y, split);
    else apply_rows<false>(x, y, split);
  }

 private:
  // AllAxes: no one-cell axis, so the loop body has no test and vectorizes.
  template <bool AllAxes>
  void apply_rows(const double* x, double* y, detail::BalancedSplit& split) const {
    const double scale = inv_h2_;
    for_each_cell_in_team(g_, split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
      double s = 0.0;
#pragma GCC unroll 3
      for (int d = 0; d < 3; ++d) {
        if (!AllAxes && !coef_[d]) continue;
        const double a_lo = coef_[d][c], a_hi = coef_[d][c + nb.hi[d]];
        s += a_lo * (x[c] - x[c + nb.lo[d]]) + a_hi * (x[c] - x[c + nb.hi[d]]);
      }
      y[c] = scale * s;
    });
  }
  GasGrid g_;
  double inv_h2_ = 1.0;
  const double* coef_[3] = {nullptr, nullptr, nullptr};
};

}  // namespace wetbed::detail
