// PressureSolver (pressure_solver.hpp): the matrix-free spectral solve and
// the assembled ones with Eigen.
#include "gas/pressure_solver.hpp"

#include <Eigen/IterativeLinearSolvers>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cstdint>

#include "core/parallel.hpp"
#include "gas/pressure_operator.hpp"
#include "gas/pressure_preconditioner_fft.hpp"
#include "wetbed/core/vec3.hpp"

namespace wetbed::detail {

// The default (spectral preconditioner) works matrix-free on
// StencilOperator. The incomplete Cholesky and diagonal preconditioners need
// the assembled matrix: -div(a_f grad .) on the fixed 7-point pattern, its
// values rewritten every step through precomputed slots, so the pattern and
// the symbolic analysis are built once.
struct PressureSolver::Parts {
  using Matrix = Eigen::SparseMatrix<double, Eigen::RowMajor, int>;
  StencilOperator op;
  Matrix A;
  std::vector<double*> slot;  // 7 per row: diagonal, then -x, +x, -y, +y, -z, +z (null when unused)
  Eigen::ConjugateGradient<Matrix, Eigen::Lower | Eigen::Upper, Eigen::IncompleteCholesky<double>> cg_ic;
  Eigen::ConjugateGradient<Matrix, Eigen::Lower | Eigen::Upper, Eigen::DiagonalPreconditioner<double>> cg_diag;
  SpectralPreconditioner spectral;
  SpectralCg cg_spectral;
  bool analysed = false;
  Eigen::VectorXd rhs, sol;
};

PressureSolver::PressureSolver(const GasGrid& g, PressurePreconditioner preconditioner, const Neighbours& nbs)
    : grid_(g), preconditioner_(preconditioner), parts_(std::make_unique<Parts>()) {
  const int64_t n = g.cells();
  Parts& P = *parts_;
  if (preconditioner_ != PressurePreconditioner::Spectral) {
    // Matrix pattern with duplicate neighbours merged (grids of 1 or 2 cells
    // along an axis), then one value slot per (row, stencil position).
    std::vector<Eigen::Triplet<double, int>> trip;
    trip.reserve(static_cast<size_t>(7 * n));
    for (int64_t c = 0; c < n; ++c) {
      trip.emplace_back(static_cast<int>(c), static_cast<int>(c), 1.0);
      for (int d = 0; d < 3; ++d) {
        if (g.n[d] == 1) continue;
        trip.emplace_back(static_cast<int>(c), nbs.minus[d][c], 1.0);
        trip.emplace_back(static_cast<int>(c), nbs.plus[d][c], 1.0);
      }
    }
    P.A.resize(static_cast<int>(n), static_cast<int>(n));
    P.A.setFromTriplets(trip.begin(), trip.end());
    P.A.makeCompressed();
    P.slot.assign(static_cast<size_t>(7 * n), nullptr);
    for (int64_t c = 0; c < n; ++c) {
      P.slot[7 * c] = &P.A.coeffRef(static_cast<int>(c), static_cast<int>(c));
      for (int d = 0; d < 3; ++d) {
        if (g.n[d] == 1) continue;
        P.slot[7 * c + 1 + 2 * d] = &P.A.coeffRef(static_cast<int>(c), nbs.minus[d][c]);
        P.slot[7 * c + 2 + 2 * d] = &P.A.coeffRef(static_cast<int>(c), nbs.plus[d][c]);
      }
    }
  }
  P.spectral.setup(g.n);
  P.sol = Eigen::VectorXd::Zero(static_cast<int>(n));
  P.rhs = Eigen::VectorXd::Zero(static_cast<int>(n));
}

PressureSolver::~PressureSolver() = default;

double* PressureSolver::rhs() { return parts_->rhs.data(); }

void PressureSolver::set_coefficients(const std::vector<double> (&coef)[3], BalancedSplit& rows) {
  const GasGrid& g = grid_;
  Parts& P = *parts_;
  for (int d = 0; d < 3; ++d) coef_[d] = coef[d].data();
  // Matrix values (the incomplete Cholesky and diagonal preconditioners): row
  // c of -L is sum_f a_f p_c - a_f p_nb over its faces. Cell 0 is pinned by
  // doubling its diagonal: the system becomes positive definite and, the
  // right-hand side being compatible, the solution is the singular system's
  // with p'_0 = 0. The default matrix-free solve is not pinned: with the pin,
  // the spectral preconditioner's constant mode (the pinned matrix's lowest
  // eigenvalue, about a/N) did not match, CG spent about 3 more iterations
  // per step on it (5 against 8.4 in a developed bed, 2.1 against 5 from
  // rest), and what it left showed as a continuity residual at cell 0 up to
  // 7 times the solver's own (StencilOperator).
  const double inv_h = 1.0 / g.h;
  const double inv_h2 = inv_h * inv_h;
  const bool assembled = preconditioner_ != PressurePreconditioner::Spectral;
  if (assembled) std::fill(P.A.valuePtr(), P.A.valuePtr() + P.A.nonZeros(), 0.0);
  // Each row writes only its own entries (merged neighbours share a slot of the same row).
  if (assembled) for_each_cell(g, rows, [&](int64_t c, const CellNeighbours& nb) {
    double diag = 0.0;
    for (int d = 0; d < 3; ++d) {
      if (g.n[d] == 1) continue;
      const double a_lo = coef[d][c] * inv_h2, a_hi = coef[d][c + nb.hi[d]] * inv_h2;
      *P.slot[7 * c + 1 + 2 * d] -= a_lo;
      *P.slot[7 * c + 2 + 2 * d] -= a_hi;
      diag += a_lo + a_hi;
    }
    *P.slot[7 * c] += diag;
  });
  if (assembled) *P.slot[0] *= 2.0;
  else P.op.set(g, coef);
}

CgOutcome PressureSolver::solve(std::vector<double>& p, double b_norm2, double tol, int max_iterations) {
  const GasGrid& g = grid_;
  const int64_t n = g.cells();
  const double inv_h = 1.0 / g.h;
  const double inv_h2 = inv_h * inv_h;
  Parts& P = *parts_;
  CgOutcome out;
  const double p0 = p[0];
  for_each_index(n, [&](int64_t c) { P.sol[c] = p[c] - p0; });
  const auto run = [&](auto& cg, const auto& A) {
    cg.setTolerance(tol);
    cg.setMaxIterations(max_iterations);
    if (!P.analysed) cg.analyzePattern(A);
    P.analysed = true;
    cg.factorize(A);
    P.sol = cg.solveWithGuess(P.rhs, P.sol);
    out.iterations = static_cast<int>(cg.iterations());
    out.relative_residual = cg.error();
  };
  switch (preconditioner_) {
    case PressurePreconditioner::Spectral: {
      // The three sums in one pass: each component is summed in the same
      // chunks and lanes as a sum of its own.
      const double* const* const coef = coef_;
      const Vec3 sums = deterministic_sum<Vec3>(n, [&](int64_t c) { return Vec3{coef[0][c], coef[1][c], coef[2][c]}; });
      double mean[3];
      for (int d = 0; d < 3; ++d) mean[d] = g.n[d] == 1 ? 0.0 : sums[d] / static_cast<double>(n) * inv_h2;
      P.spectral.set_coefficients(mean);
      out = P.cg_spectral.solve(P.op, P.spectral, P.rhs.data(), b_norm2, P.sol.data(), tol, max_iterations);
      break;
    }
    case PressurePreconditioner::IncompleteCholesky: run(P.cg_ic, P.A); break;
    case PressurePreconditioner::Diagonal: run(P.cg_diag, P.A); break;
  }
  // p'_0 = 0 whichever the solve: the unpinned solution is known up to a constant.
  const double sol0 = P.sol[0];
  for_each_index(n, [&](int64_t c) { p[c] = P.sol[c] - sol0; });
  return out;
}

}  // namespace wetbed::detail
