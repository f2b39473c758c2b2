// The pressure equation of a gas step (gas.hpp, "Pressure"):
//   -div(a_f grad p') = -b  on the periodic grid,
// a_f = eps_f^2 / A_f the predictor's face coefficients (m^3 s/kg), b the
// mass imbalance of u* (1/s), p' in Pa. PressureSolver owns the solves:
// the default, matrix free (StencilOperator, SpectralCg), and the two kept
// for comparison in the benchmarks (Eigen's CG with the incomplete Cholesky
// or the diagonal preconditioner), which need the assembled matrix. Eigen
// stays inside pressure_solver.cpp.
#pragma once

#include <memory>
#include <vector>

#include "core/balanced_split.hpp"
#include "gas/grid_loops.hpp"
#include "gas/pressure_cg.hpp"
#include "wetbed/gas/gas.hpp"

namespace wetbed::detail {

class PressureSolver {
 public:
  // Plans the FFTs of the spectral preconditioner and, for the assembled
  // solves, the matrix pattern with its value slots (the tables give the
  // neighbours).
  PressureSolver(const GasGrid& grid, PressurePreconditioner preconditioner, const Neighbours& neighbours);
  PressureSolver(const PressureSolver&) = delete;
  PressureSolver& operator=(const PressureSolver&) = delete;
  ~PressureSolver();

  // The right-hand side b, one value per cell, written by the caller before
  // solve(); compatible (zero mean), the periodic operator being singular.
  double* rhs();

  // This step's face coefficients a_f, read through coef until the solve:
  // the operator's, and for the assembled solves the matrix values (rows
  // cut by the split, as every stencil loop of the step).
  void set_coefficients(const std::vector<double> (&coef)[3], BalancedSplit& rows);

  // p' for the right-hand side in rhs() (|b|^2 = b_norm2) to the relative
  // residual tol, warm-started from the p' in p, and written back to p with
  // p'_0 = 0 (the periodic solution is known up to a constant).
  CgOutcome solve(std::vector<double>& p, double b_norm2, double tol, int max_iterations);

 private:
  struct Parts;  // the operator, the preconditioners, the matrix and the vectors (pressure_solver.cpp)
  GasGrid grid_;
  PressurePreconditioner preconditioner_;
  const double* coef_[3] = {nullptr, nullptr, nullptr};
  std::unique_ptr<Parts> parts_;
};

}  // namespace wetbed::detail
