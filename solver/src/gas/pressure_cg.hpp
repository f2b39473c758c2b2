// The pressure equation's Krylov solver: preconditioned conjugate gradients
// on the matrix-free operator (pressure_operator.hpp) with the spectral
// preconditioner (pressure_preconditioner_fft.hpp), every loop of an
// iteration in one parallel region.
#pragma once

#include <cstdint>
#include <vector>

#include "core/balanced_split.hpp"
#include "gas/pressure_operator.hpp"
#include "gas/pressure_preconditioner_fft.hpp"

namespace wetbed::detail {

struct CgOutcome {
  int iterations = 0;
  double relative_residual = 0.0;  // |b - A x| / |b|, from the recursively updated residual
};

// Preconditioned conjugate gradients for A x = b with the spectral
// preconditioner, x holding the initial guess. The algorithm, its stopping
// test (|r|^2 < tol^2 |b|^2) and its iteration count (the completed
// direction updates, the last step that converges not counted) are those
// of Eigen's ConjugateGradient, which the solve used before; per iteration
// the product A p, then the vector operations fused into four passes (p.Ap;
// x, r, |r|^2 and the preconditioner's single-precision input; r.z; p), run in
// one parallel region, where Eigen ran them one by one on one thread, and
// the dot products are team_sum's fixed-chunk sums, so the iterates do not
// depend on the thread count. The FFTs are shared out the same way
// (PressureTransforms).
struct SpectralCg {
  std::vector<double> r, p, q, partial[2];
  detail::BalancedSplit split;  // every loop of the solve is cut by it

  // b: the right-hand side, b_norm2 = |b|^2; x: the initial guess in, the
  // solution out; tol: the relative residual to reach.
  CgOutcome solve(const StencilOperator& A, SpectralPreconditioner& M, const double* b, double b_norm2, double* x,
                  double tol, int max_iterations);
};

}  // namespace wetbed::detail
