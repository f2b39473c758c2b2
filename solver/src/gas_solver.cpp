// The gas solver: see gas.hpp for the discretisation and docs/gas-model.md
// for the reasoning behind each choice.
#include <Eigen/IterativeLinearSolvers>
#include <Eigen/SparseCore>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <cstdlib>
#include <memory>
#include <string>
#include <complex>
#include <fftw3.h>
#include <numbers>
#include <cmath>
#include <mutex>
#include <sstream>
#include <type_traits>

#include "dem_system.hpp"  // deterministic_sum
#include "wetbed/errors.hpp"
#include "wetbed/gas.hpp"

namespace wetbed {

using detail::deterministic_sum;

void GasExchange::resize(int64_t cells) {
  phi.assign(static_cast<size_t>(cells), 0.0);
  beta.assign(static_cast<size_t>(cells), 0.0);
  force.assign(static_cast<size_t>(cells), Vec3{});
}

namespace {

// FFTW's planner is not thread-safe (only fftw_execute is): plans are made
// and destroyed under this lock, so that several solvers may be built at
// once in one process (wetbed-bench accuracy --jobs).
std::mutex& fftw_planner_lock() {
  static std::mutex m;
  return m;
}

// FFTW_PATIENT wisdom for the preconditioner's transforms on common grids
// (made by `wetbed-bench fft-wisdom`, see docs/performance.md).
#include "pressure_fft_wisdom.inc"

struct FftwFree {
  void operator()(void* p) const { fftwf_free(p); }
};

// The preconditioner's two transforms for an nx x ny x nz grid, on arrays
// from fftwf_malloc (their alignment, which the plan depends on, is then
// always the same). Planning starts from the shipped wisdom alone, forgetting
// whatever earlier plans in the process left: a grid the wisdom covers gets
// the measured plan, any other grid FFTW_ESTIMATE's, and neither depends on
// timing or on what the process planned before, so results stay
// deterministic. Call under fftw_planner_lock().
struct PressureTransforms {
  enum class Planning { FromShippedWisdom, Measure };  // Measure: FFTW_PATIENT, for fft-wisdom only
  std::unique_ptr<float[], FftwFree> real;
  std::unique_ptr<std::complex<float>[], FftwFree> spec;
  size_t real_size = 0, spec_size = 0;
  fftwf_plan forward = nullptr, backward = nullptr;
  bool from_wisdom = false;

  PressureTransforms(const int n[3], Planning planning) {
    real_size = static_cast<size_t>(n[0]) * n[1] * n[2];
    spec_size = static_cast<size_t>(n[0] / 2 + 1) * n[1] * n[2];
    real.reset(fftwf_alloc_real(real_size));
    spec.reset(reinterpret_cast<std::complex<float>*>(fftwf_alloc_complex(spec_size)));
    auto* sp = reinterpret_cast<fftwf_complex*>(spec.get());
    // Row-major dims (z, y, x): x is the fastest index, as in GasGrid::index.
    const auto plan = [&](unsigned f) {
      forward = fftwf_plan_dft_r2c_3d(n[2], n[1], n[0], real.get(), sp, f);
      backward = fftwf_plan_dft_c2r_3d(n[2], n[1], n[0], sp, real.get(), f);
    };
    if (planning == Planning::Measure) {
      plan(FFTW_PATIENT);
    } else {
      fftwf_forget_wisdom();
      fftwf_import_wisdom_from_string(kPressureFftWisdom);
      plan(FFTW_ESTIMATE | FFTW_WISDOM_ONLY);
      from_wisdom = forward && backward;
      destroy();
      plan(FFTW_ESTIMATE);
      fftwf_forget_wisdom();
    }
    if (!forward || !backward) throw SolverError("FFTW could not plan the pressure preconditioner's transforms");
  }
  PressureTransforms(const PressureTransforms&) = delete;
  PressureTransforms& operator=(const PressureTransforms&) = delete;
  ~PressureTransforms() { destroy(); }
  void destroy() {
    if (forward) fftwf_destroy_plan(forward);
    if (backward) fftwf_destroy_plan(backward);
    forward = backward = nullptr;
  }
};

// Preconditioner for the pressure equation: the exact inverse of the
// constant-coefficient periodic operator (the coefficient a_f averaged per
// axis), applied with FFTs (PressureTransforms). The true coefficient
// eps_f^2 / A_f varies only as much as eps and the drag do, so CG needs few
// iterations whatever the grid size. Implements the interface Eigen's
// ConjugateGradient expects of a preconditioner.
class SpectralPreconditioner {
 public:
  using StorageIndex = int;
  enum { ColsAtCompileTime = Eigen::Dynamic, MaxColsAtCompileTime = Eigen::Dynamic };

  SpectralPreconditioner() = default;
  SpectralPreconditioner(const SpectralPreconditioner&) = delete;
  SpectralPreconditioner& operator=(const SpectralPreconditioner&) = delete;
  ~SpectralPreconditioner() {
    const std::lock_guard<std::mutex> lock(fftw_planner_lock());
    fft_.reset();
  }

  void setup(const int n[3]) {
    for (int d = 0; d < 3; ++d) n_[d] = n[d];
    const int nxh = n[0] / 2 + 1;
    {
      const std::lock_guard<std::mutex> lock(fftw_planner_lock());
      fft_ = std::make_unique<PressureTransforms>(n, PressureTransforms::Planning::FromShippedWisdom);
    }
    // The 1D eigenvalue factors 2 - 2 cos(2 pi m / n) per axis, once: the
    // mean coefficients change every step, the factors never.
    const double two_pi = 2.0 * std::numbers::pi;
    for (int d = 0; d < 3; ++d) {
      const int modes = d == 0 ? nxh : n[d];
      factor_[d].resize(static_cast<size_t>(modes));
      for (int m = 0; m < modes; ++m) factor_[d][m] = 2.0 - 2.0 * std::cos(two_pi * m / n[d]);
    }
    lambda_.resize(fft_->spec_size);
    inv_lambda_.resize(fft_->spec_size);
  }

  // Mean coefficient per axis (a / h^2, as in the matrix).
  void set_coefficients(const double a[3]) {
    const int nxh = n_[0] / 2 + 1;
    std::vector<double>& lambda = lambda_;
    double lambda_min = INFINITY;
    for (int k = 0; k < n_[2]; ++k)
      for (int j = 0; j < n_[1]; ++j)
        for (int i = 0; i < nxh; ++i) {
          const double l = a[0] * factor_[0][i] + a[1] * factor_[1][j] + a[2] * factor_[2][k];
          lambda[(static_cast<size_t>(k) * n_[1] + j) * nxh + i] = l;
          if (l > 1e-300 * (a[0] + a[1] + a[2])) lambda_min = std::min(lambda_min, l);
        }
    // The constant mode, the operator's null space, is sent to zero.
    const double scale = 1.0 / static_cast<double>(fft_->real_size);
    for (size_t q = 0; q < lambda.size(); ++q)
      inv_lambda_[q] = lambda[q] > 0.5 * lambda_min ? static_cast<float>(scale / lambda[q]) : 0.0f;
  }

  template <class M>
  SpectralPreconditioner& analyzePattern(const M&) { return *this; }
  template <class M>
  SpectralPreconditioner& factorize(const M&) { return *this; }
  template <class M>
  SpectralPreconditioner& compute(const M&) { return *this; }
  Eigen::ComputationInfo info() const { return Eigen::Success; }

  // As Eigen's own preconditioners do: solve() returns an expression and CG's
  // assignment z = solve(r) calls _solve_impl(r, z), which writes z in place
  // (no temporary vector of the grid's size per iteration).
  template <class Rhs>
  Eigen::Solve<SpectralPreconditioner, Rhs> solve(const Eigen::MatrixBase<Rhs>& r) const {
    return Eigen::Solve<SpectralPreconditioner, Rhs>(*this, r.derived());
  }
  template <class Rhs, class Dest>
  void _solve_impl(const Rhs& r, Dest& z) const {
    float* real = fft_->real.get();
    std::complex<float>* spec = fft_->spec.get();
    const Eigen::Index n = static_cast<Eigen::Index>(fft_->real_size);
    for (Eigen::Index c = 0; c < n; ++c) real[c] = static_cast<float>(r.coeff(c));
    fftwf_execute(fft_->forward);
    for (size_t q = 0; q < fft_->spec_size; ++q) spec[q] *= inv_lambda_[q];
    fftwf_execute(fft_->backward);
    z.resize(n);
    for (Eigen::Index c = 0; c < n; ++c) z.coeffRef(c) = real[c];
  }
  Eigen::Index rows() const { return static_cast<Eigen::Index>(fft_->real_size); }
  Eigen::Index cols() const { return rows(); }

 private:
  int n_[3] = {1, 1, 1};
  std::unique_ptr<PressureTransforms> fft_;
  std::vector<float> inv_lambda_;
  std::vector<double> factor_[3], lambda_;
};

}  // namespace

namespace {

// Neighbour tables: plus[d][c] and minus[d][c] are the periodic neighbours of
// cell c along d, so that the stencil loops do no index arithmetic.
struct Neighbours {
  std::vector<int32_t> plus[3], minus[3];
};

Neighbours build_neighbours(const GasGrid& g) {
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
// the same cells as the tables plus_/minus_.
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
template <class Body>
void for_each_cell(const GasGrid& g, Body&& body) {
  const int nx = g.n[0], ny = g.n[1], nz = g.n[2];
  const int64_t sy = nx, sz = int64_t{nx} * ny;
#pragma omp parallel for schedule(static) collapse(2)
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y) {
      CellNeighbours nb;
      nb.lo[1] = y == 0 ? (ny - 1) * sy : -sy;
      nb.hi[1] = y == ny - 1 ? -(ny - 1) * sy : sy;
      nb.lo[2] = z == 0 ? (nz - 1) * sz : -sz;
      nb.hi[2] = z == nz - 1 ? -(nz - 1) * sz : sz;
      const int64_t row = z * sz + y * sy;
      if (nx < 3) {
        for (int x = 0; x < nx; ++x) {
          nb.lo[0] = x == 0 ? nx - 1 : -1;
          nb.hi[0] = x == nx - 1 ? -(nx - 1) : 1;
          body(row + x, nb);
        }
        continue;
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
}

// Cell c's face fluxes of eps_f u: on its low faces (flux_lo[d], the face
// mass flux per rho), their imbalance sum_d (flux(c + d) - flux(c)) / h, and
// the velocity divergence sum_d (u(c + d) - u(c)) (times 1/h by the caller).
// One definition for the pressure right-hand side, the continuity residual
// and the explicit terms' mass fluxes, so they stay the same expressions.
struct CellFluxes {
  double flux_lo[3];
  double imbalance = 0.0;
  double velocity_difference = 0.0;
};
[[gnu::always_inline]] inline CellFluxes cell_fluxes(int64_t c, const CellNeighbours& nb, const double* eps,
                                                     const double* const u[3], double inv_h) {
  CellFluxes f;
#pragma GCC unroll 3
  for (int d = 0; d < 3; ++d) {
    const int64_t cp = c + nb.hi[d];
    const double flux_hi = 0.5 * (eps[cp] + eps[c]) * u[d][cp];
    f.flux_lo[d] = 0.5 * (eps[c] + eps[c + nb.lo[d]]) * u[d][c];
    f.imbalance += (flux_hi - f.flux_lo[d]) * inv_h;
    f.velocity_difference += u[d][cp] - u[d][c];
  }
  return f;
}

[[noreturn]] void report_cell(const GasGrid& g, int64_t c, const char* what, double value, int64_t step) {
  std::ostringstream msg;
  msg << "non-finite gas " << what << " in cell (" << c % g.n[0] << ", " << (c / g.n[0]) % g.n[1] << ", "
      << c / (int64_t{g.n[0]} * g.n[1]) << ") at gas step " << step << " (value " << value << ")";
  throw SolverError(msg.str());
}

}  // namespace

namespace gas_detail {
class StencilOperator;
}
}  // namespace wetbed

namespace Eigen::internal {
template <>
struct traits<wetbed::gas_detail::StencilOperator> : public traits<SparseMatrix<double>> {};
}  // namespace Eigen::internal

namespace wetbed::gas_detail {

// -div(a_f grad .) applied cell by cell from the face coefficients, for
// Eigen's ConjugateGradient as a matrix-free operator (the default spectral
// preconditioner needs no assembled matrix):
//   y_c = sum_d [a_lo (x_c - x_{c-d}) + a_hi (x_c - x_{c+d})] / h^2,
// a_lo = a_f on the low d-face of c, a_hi on the high one (the next cell's
// low face), so the operator is symmetric. It is the singular operator
// itself, constants in its null space (no pinned cell, unlike the assembled
// matrix): CG solves the compatible system on the mean-free fields, the
// spectral preconditioner sending the constant mode to zero. Rows are split
// over the threads like every stencil loop; each y_c is one cell's own sum,
// so the result does not depend on the thread count.
class StencilOperator : public Eigen::EigenBase<StencilOperator> {
 public:
  using Scalar = double;
  using RealScalar = double;
  using StorageIndex = int;
  enum { ColsAtCompileTime = Eigen::Dynamic, MaxColsAtCompileTime = Eigen::Dynamic, IsRowMajor = false };

  Eigen::Index rows() const { return static_cast<Eigen::Index>(g_.cells()); }
  Eigen::Index cols() const { return rows(); }
  template <class Rhs>
  Eigen::Product<StencilOperator, Rhs, Eigen::AliasFreeProduct> operator*(const Eigen::MatrixBase<Rhs>& x) const {
    return Eigen::Product<StencilOperator, Rhs, Eigen::AliasFreeProduct>(*this, x.derived());
  }

  void set(const GasGrid& g, const std::vector<double> (&coef)[3]) {
    g_ = g;
    inv_h2_ = 1.0 / (g.h * g.h);
    for (int d = 0; d < 3; ++d) coef_[d] = g.n[d] == 1 ? nullptr : coef[d].data();
  }

  // y = alpha A x (accumulate: y += alpha A x).
  template <bool Accumulate>
  void apply(const double* x, double* y, double alpha) const {
    const double scale = alpha * inv_h2_;
    if (coef_[0] && coef_[1] && coef_[2]) apply_rows<Accumulate, true>(x, y, scale);
    else apply_rows<Accumulate, false>(x, y, scale);
  }

 private:
  // AllAxes: no one-cell axis, so the loop body has no test and vectorizes.
  template <bool Accumulate, bool AllAxes>
  void apply_rows(const double* x, double* y, double scale) const {
    for_each_cell(g_, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
      double s = 0.0;
#pragma GCC unroll 3
      for (int d = 0; d < 3; ++d) {
        if (!AllAxes && !coef_[d]) continue;
        const double a_lo = coef_[d][c], a_hi = coef_[d][c + nb.hi[d]];
        s += a_lo * (x[c] - x[c + nb.lo[d]]) + a_hi * (x[c] - x[c + nb.hi[d]]);
      }
      if constexpr (Accumulate) y[c] += scale * s;
      else y[c] = scale * s;
    });
  }
  GasGrid g_;
  double inv_h2_ = 1.0;
  const double* coef_[3] = {nullptr, nullptr, nullptr};
};

}  // namespace wetbed::gas_detail

// Eigen's hook for StencilOperator * vector (its matrix-free operator
// pattern): the product evaluates through StencilOperator::apply.
namespace Eigen::internal {
template <class Rhs>
struct generic_product_impl<wetbed::gas_detail::StencilOperator, Rhs, SparseShape, DenseShape, GemvProduct>
    : generic_product_impl_base<wetbed::gas_detail::StencilOperator, Rhs,
                                generic_product_impl<wetbed::gas_detail::StencilOperator, Rhs>> {
  template <class Dest>
  static void evalTo(Dest& dst, const wetbed::gas_detail::StencilOperator& op, const Rhs& rhs) {
    const Ref<const VectorXd> x(rhs);
    Ref<VectorXd> y(dst);
    op.apply<false>(x.data(), y.data(), 1.0);
  }
  template <class Dest>
  static void scaleAndAddTo(Dest& dst, const wetbed::gas_detail::StencilOperator& op, const Rhs& rhs, const double& alpha) {
    const Ref<const VectorXd> x(rhs);
    Ref<VectorXd> y(dst);
    op.apply<true>(x.data(), y.data(), alpha);
  }
};
}  // namespace Eigen::internal

namespace wetbed {

// The pressure equation's operator and solvers. The default (spectral
// preconditioner) works matrix-free on StencilOperator. The incomplete
// Cholesky and diagonal preconditioners, kept for comparison in the
// benchmarks, need the assembled matrix: -div(a_f grad .) on the fixed
// 7-point pattern, its values rewritten every step through precomputed
// slots, so the pattern and the symbolic analysis are built once.
using gas_detail::StencilOperator;

struct GasSolver::Pressure {
  using Matrix = Eigen::SparseMatrix<double, Eigen::RowMajor, int>;
  StencilOperator op;
  Matrix A;
  std::vector<double*> slot;  // 7 per row: diagonal, then -x, +x, -y, +y, -z, +z (null when unused)
  Eigen::ConjugateGradient<Matrix, Eigen::Lower | Eigen::Upper, Eigen::IncompleteCholesky<double>> cg_ic;
  Eigen::ConjugateGradient<Matrix, Eigen::Lower | Eigen::Upper, Eigen::DiagonalPreconditioner<double>> cg_diag;
  Eigen::ConjugateGradient<StencilOperator, Eigen::Lower | Eigen::Upper, SpectralPreconditioner> cg_spectral;
  bool analysed = false;
  Eigen::VectorXd rhs, sol;
};

GasSolver::GasSolver(const GasSettings& settings, const std::vector<double>& phi0, const Vec3& initial_velocity)
    : s_(settings), pressure_(std::make_unique<Pressure>()) {
  const GasGrid& g = s_.grid;
  const int64_t n = g.cells();
  if (static_cast<int64_t>(phi0.size()) != n) throw SolverError("initial phi field has the wrong size");
  eps_.resize(static_cast<size_t>(n));
  for (int64_t c = 0; c < n; ++c) eps_[c] = 1.0 - std::min(phi0[c], s_.phi_max);
  for (int d = 0; d < 3; ++d) {
    u_[d].assign(static_cast<size_t>(n), initial_velocity[d]);
    explicit_prev_[d].assign(static_cast<size_t>(n), 0.0);
  }
  p_.assign(static_cast<size_t>(n), 0.0);
  cells_.resize(static_cast<size_t>(n));

  const Neighbours nbs = build_neighbours(g);
  Pressure& P = *pressure_;
  if (s_.preconditioner != PressurePreconditioner::Spectral) {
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
  P.cg_spectral.preconditioner().setup(g.n);
  P.sol = Eigen::VectorXd::Zero(static_cast<int>(n));
  P.rhs = Eigen::VectorXd::Zero(static_cast<int>(n));
  for (int d = 0; d < 3; ++d) {
    plus_[d] = nbs.plus[d];
    minus_[d] = nbs.minus[d];
  }
  refresh_cell_state(/*keep_change=*/true);  // velocity_change stays zero
}

GasSolver::~GasSolver() = default;

void GasSolver::set_face_velocity(int d, const std::vector<double>& u) {
  if (u.size() != u_[d].size()) throw SolverError("face velocity field has the wrong size");
  u_[d] = u;
  fluxes_current_ = false;
  refresh_cell_state(/*keep_change=*/true);
}

// rho_g times the explicit momentum terms at every face, N/m^3:
// -rho_g div(eps u u_d) + div(eps tau)_d, with eps at time n.
void GasSolver::explicit_terms(std::vector<double> (&out)[3]) {
  const GasGrid& g = s_.grid;
  const double inv_h = 1.0 / g.h;
  const double rho = s_.rho_g, mu = s_.mu_g;
  const double* const eps = eps_.data();
  const double* const u[3] = {u_[0].data(), u_[1].data(), u_[2].data()};
  // Face mass flux per rho, M_e = eps_f u_e, and the cell divergence of u:
  // left by the last step's closing pass, else made here.
  if (!fluxes_current_) face_fluxes<false>(eps_);
  fluxes_current_ = false;  // out[] and the step's projection change u next
  const double* const mass[3] = {mass_[0].data(), mass_[1].data(), mass_[2].data()};
  const double* const div = div_.data();
  double* const o[3] = {out[0].data(), out[1].data(), out[2].data()};
  // The axes are compile-time constants (for_each_axis), so the body has no
  // inner loops or tests left and the row interior vectorizes; with runtime
  // axis loops GCC gave up on this loop ("two or more consecutive inner
  // loops") and ran it scalar.
  for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
    for_each_axis([&](auto D) __attribute__((always_inline)) {
      constexpr int d = D;
      const double* const ud = u[d];
      const double* const md = mass[d];
      // e == d: fluxes at the cell centres c and c - d.
      const int64_t cm = c + nb.lo[d], cp = c + nb.hi[d];
      const auto centre_adv = [&](int64_t q, int64_t qp) __attribute__((always_inline)) {
        return 0.5 * (md[q] + md[qp]) * 0.5 * (ud[q] + ud[qp]);
      };
      const auto centre_visc = [&](int64_t q, int64_t qp) __attribute__((always_inline)) {
        return eps[q] * mu * (2.0 * (ud[qp] - ud[q]) * inv_h - (2.0 / 3.0) * div[q]);
      };
      double adv = (centre_adv(c, cp) - centre_adv(cm, c)) * inv_h;
      double visc = (centre_visc(c, cp) - centre_visc(cm, c)) * inv_h;
      for_each_axis([&](auto E) __attribute__((always_inline)) {
        constexpr int e = E;
        if constexpr (e != d) {
          const double* const ue = u[e];
          const double* const me = mass[e];
          // Edge at the low e side of face (d, q): between faces q and q - e;
          // qd = q - d, qe = q - e, qde = q - d - e.
          const auto edge_adv = [&](int64_t q, int64_t qd, int64_t qe) __attribute__((always_inline)) {
            return 0.5 * (me[q] + me[qd]) * 0.5 * (ud[q] + ud[qe]);
          };
          const auto edge_visc = [&](int64_t q, int64_t qd, int64_t qe, int64_t qde) __attribute__((always_inline)) {
            const double eps_edge = 0.25 * (eps[q] + eps[qd] + eps[qe] + eps[qde]);
            return eps_edge * mu * ((ud[q] - ud[qe]) + (ue[q] - ue[qd])) * inv_h;
          };
          const int64_t ce = c + nb.hi[e], ced = ce + nb.lo[d];  // c + e, c + e - d
          const int64_t cle = c + nb.lo[e], cld = c + nb.lo[d], clde = cld + nb.lo[e];
          adv += (edge_adv(ce, ced, c) - edge_adv(c, cld, cle)) * inv_h;
          visc += (edge_visc(ce, ced, c, cld) - edge_visc(c, cld, cle, clde)) * inv_h;
        }
      });
      o[d][c] = -rho * adv + visc;
    });
  });
}

GasStepReport GasSolver::step(const GasExchange& ex) {
  const GasGrid& g = s_.grid;
  const int64_t n = g.cells();
  const double dt = s_.dt, h = g.h, inv_h = 1.0 / h, rho = s_.rho_g;
  GasStepReport report;
  if (static_cast<int64_t>(ex.phi.size()) != n || static_cast<int64_t>(ex.beta.size()) != n ||
      static_cast<int64_t>(ex.force.size()) != n)
    throw SolverError("gas exchange fields have the wrong size");

  // New void fraction, clamped.
  eps_new_.resize(static_cast<size_t>(n));
  int64_t clamped = 0;
#pragma omp parallel for schedule(static) reduction(+ : clamped)
  for (int64_t c = 0; c < n; ++c) {
    double phi = ex.phi[c];
    if (phi > s_.phi_max) {
      phi = s_.phi_max;
      ++clamped;
    }
    eps_new_[c] = 1.0 - phi;
  }
  report.phi_clamped_cells = clamped;

  for (int d = 0; d < 3; ++d) explicit_now_[d].resize(static_cast<size_t>(n));
  explicit_terms(explicit_now_);
  const double ab_now = have_prev_ ? 1.5 : 1.0, ab_prev = have_prev_ ? -0.5 : 0.0;

  // Predicted velocity u* and the pressure coefficient a_f = eps_f^2 / A_f.
  const Vec3 body = s_.gravity * rho - s_.mean_pressure_gradient;  // per unit eps, N/m^3
  for (int d = 0; d < 3; ++d) {
    ustar_[d].resize(static_cast<size_t>(n));
    coef_[d].resize(static_cast<size_t>(n));
  }
  const double rho_over_dt = rho / dt;
  {
    // Raw pointers and compile-time axes (for_each_axis): the loop then
    // vectorizes, which it did not through the vectors and Vec3::operator[].
    const double* const eps_old_c = eps_.data();
    const double* const eps_new_c = eps_new_.data();
    const double* const beta = ex.beta.data();
    static_assert(sizeof(Vec3) == 3 * sizeof(double));
    const double* const force = &ex.force[0].x;  // Vec3 is three packed doubles
    const double beta_on = s_.implicit_drag ? 1.0 : 0.0;
    const double* const u[3] = {u_[0].data(), u_[1].data(), u_[2].data()};
    const double* const e_now[3] = {explicit_now_[0].data(), explicit_now_[1].data(), explicit_now_[2].data()};
    const double* const e_prev[3] = {explicit_prev_[0].data(), explicit_prev_[1].data(), explicit_prev_[2].data()};
    double* const ustar[3] = {ustar_[0].data(), ustar_[1].data(), ustar_[2].data()};
    double* const coef[3] = {coef_[0].data(), coef_[1].data(), coef_[2].data()};
    const double body_d[3] = {body.x, body.y, body.z};
    for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
      for_each_axis([&](auto D) __attribute__((always_inline)) {
        constexpr int d = D;
        const int64_t cm = c + nb.lo[d];
        const double eps_old = 0.5 * (eps_old_c[c] + eps_old_c[cm]);
        const double eps_f = 0.5 * (eps_new_c[c] + eps_new_c[cm]);
        const double beta_f = beta_on * (0.5 * (beta[c] + beta[cm]));
        const double force_f = 0.5 * (force[3 * c + d] + force[3 * cm + d]);
        // One division per face: the rest multiplies by rho / dt and 1 / A.
        const double inv_A = 1.0 / (rho_over_dt * eps_f + beta_f);
        const double rhs = rho_over_dt * eps_old * u[d][c] + ab_now * e_now[d][c] + ab_prev * e_prev[d][c] +
                           eps_f * body_d[d] - force_f + beta_f * u[d][c];
        ustar[d][c] = rhs * inv_A;
        coef[d][c] = eps_f * eps_f * inv_A;
      });
    });
  }

  // Right-hand side b = div(eps_f u*) + d(eps)/dt, made compatible (zero mean).
  Pressure& Pr = *pressure_;
  double* b = Pr.rhs.data();
  mass_imbalance(ustar_, b);
  const double b_mean = deterministic_sum<double>(n, [&](int64_t c) { return b[c]; }) / static_cast<double>(n);
#pragma omp parallel for schedule(static)
  for (int64_t c = 0; c < n; ++c) b[c] = -(b[c] - b_mean);  // solve (-L) p = -b
  const double b_norm = std::sqrt(deterministic_sum<double>(n, [&](int64_t c) { return b[c] * b[c]; }));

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
  const double inv_h2 = inv_h * inv_h;
  const bool assembled = s_.preconditioner != PressurePreconditioner::Spectral;
  if (assembled) std::fill(Pr.A.valuePtr(), Pr.A.valuePtr() + Pr.A.nonZeros(), 0.0);
  // Each row writes only its own entries (merged neighbours share a slot of the same row).
  if (assembled) for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) {
    double diag = 0.0;
    for (int d = 0; d < 3; ++d) {
      if (g.n[d] == 1) continue;
      const double a_lo = coef_[d][c] * inv_h2, a_hi = coef_[d][c + nb.hi[d]] * inv_h2;
      *Pr.slot[7 * c + 1 + 2 * d] -= a_lo;
      *Pr.slot[7 * c + 2 + 2 * d] -= a_hi;
      diag += a_lo + a_hi;
    }
    *Pr.slot[7 * c] += diag;
  });
  if (assembled) *Pr.slot[0] *= 2.0;
  else Pr.op.set(g, coef_);

  // Warm start from the previous p'. A right-hand side at round-off level
  // (1e-10 1/s per cell: flux divergences of order u/h ~ 1e3 1/s carry
  // round-off near 1e-13) is not iterated on.
  const double b_floor = 1e-10 * std::sqrt(static_cast<double>(n));
  if (b_norm > b_floor) {
    const double tol = std::max(s_.pressure_tol, b_floor / b_norm);
    const double p0 = p_[0];
#pragma omp parallel for schedule(static)
    for (int64_t c = 0; c < n; ++c) Pr.sol[c] = p_[c] - p0;
    const auto run = [&](auto& cg, const auto& A) {
      cg.setTolerance(tol);
      cg.setMaxIterations(s_.pressure_max_iterations);
      if (!Pr.analysed) cg.analyzePattern(A);
      Pr.analysed = true;
      cg.factorize(A);
      Pr.sol = cg.solveWithGuess(Pr.rhs, Pr.sol);
      report.pressure_iterations = static_cast<int>(cg.iterations());
      report.pressure_residual = cg.error();
    };
    switch (s_.preconditioner) {
      case PressurePreconditioner::Spectral: {
        double mean[3];
        for (int d = 0; d < 3; ++d) {
          mean[d] = g.n[d] == 1 ? 0.0
                                : deterministic_sum<double>(n, [&](int64_t c) { return coef_[d][c]; }) /
                                      static_cast<double>(n) * inv_h2;
        }
        Pr.cg_spectral.preconditioner().set_coefficients(mean);
        run(Pr.cg_spectral, Pr.op);
        break;
      }
      case PressurePreconditioner::IncompleteCholesky: run(Pr.cg_ic, Pr.A); break;
      case PressurePreconditioner::Diagonal: run(Pr.cg_diag, Pr.A); break;
    }
    // p'_0 = 0 whichever the solve: the unpinned solution is known up to a constant.
    const double sol0 = Pr.sol[0];
    for (int64_t c = 0; c < n; ++c) p_[c] = Pr.sol[c] - sol0;
  } else {
    for (int64_t c = 0; c < n; ++c) p_[c] = 0.0;
  }

  // Projection, then the continuity check on the new field.
  for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
#pragma GCC unroll 3
    for (int d = 0; d < 3; ++d) {
      const int64_t cm = c + nb.lo[d];
      const double grad = (p_[c] - p_[cm]) * inv_h;
      const double eps_f = 0.5 * (eps_new_[c] + eps_new_[cm]);
      u_[d][c] = ustar_[d][c] - coef_[d][c] / eps_f * grad;
    }
  });
  // The same imbalance of the projected field, then its squares summed.
  face_fluxes<true>(eps_new_);
  const double* const res = residual_.data();
  const double r2 = deterministic_sum<double>(n, [&](int64_t c) {
    const double r = res[c] - b_mean;
    return r * r;
  });
  report.continuity_residual = b_norm > b_floor ? std::sqrt(r2) / b_norm : 0.0;

  eps_.swap(eps_new_);
  for (int d = 0; d < 3; ++d) explicit_prev_[d].swap(explicit_now_[d]);
  have_prev_ = true;
  ++steps_;
  // A velocity that is not finite makes its cell's residual not finite (it
  // enters with a factor eps_f >= 1 - phi_max), and so does a pressure, through
  // the projection; the sum then is not finite either, so the cells are only
  // scanned when it is not (an overflow of the squares alone finds none).
  if (!std::isfinite(r2)) {
    for (int64_t c = 0; c < n; ++c) {
      for (int d = 0; d < 3; ++d)
        if (!std::isfinite(u_[d][c]))
          report_cell(g, c, d == 0 ? "velocity x" : d == 1 ? "velocity y" : "velocity z", u_[d][c], steps_);
      if (!std::isfinite(p_[c])) report_cell(g, c, "pressure", p_[c], steps_);
    }
  }
  refresh_cell_state(/*keep_change=*/false);
  return report;
}

// out_c = div(eps_f velocity)_c + (eps^{n+1}_c - eps^n_c) / dt, 1/s: the
// pressure equation's right-hand side for u* and the continuity residual for
// the projected u. A stencil loop (vectorized, no neighbour tables).
void GasSolver::mass_imbalance(const std::vector<double> (&velocity)[3], double* out) const {
  const GasGrid& g = s_.grid;
  const double inv_h = 1.0 / g.h, dt = s_.dt;
  const double* const eps_new = eps_new_.data();
  const double* const eps_old = eps_.data();
  const double* const v[3] = {velocity[0].data(), velocity[1].data(), velocity[2].data()};
  for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
    out[c] = cell_fluxes(c, nb, eps_new, v, inv_h).imbalance + (eps_new[c] - eps_old[c]) / dt;
  });
}

// mass_ and div_ for the void fraction eps and the face velocity u_: the
// explicit terms' first pass. With Residual (the closing pass of a step, eps
// = eps_new_ before it becomes eps_), the same loop also gives the continuity
// residual, mass_imbalance of u_, into residual_: one pass over the projected
// field for both.
template <bool Residual>
void GasSolver::face_fluxes(const std::vector<double>& eps_now) {
  const GasGrid& g = s_.grid;
  const int64_t n = g.cells();
  const double inv_h = 1.0 / g.h, dt = s_.dt;
  for (auto& m : mass_) m.resize(static_cast<size_t>(n));
  div_.resize(static_cast<size_t>(n));
  if constexpr (Residual) residual_.resize(static_cast<size_t>(n));
  double* const res = residual_.data();
  const double* const eps = eps_now.data();
  const double* const eps_old = eps_.data();
  const double* const u[3] = {u_[0].data(), u_[1].data(), u_[2].data()};
  double* const mass[3] = {mass_[0].data(), mass_[1].data(), mass_[2].data()};
  double* const div = div_.data();
  for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
    const CellFluxes f = cell_fluxes(c, nb, eps, u, inv_h);
#pragma GCC unroll 3
    for (int d = 0; d < 3; ++d) mass[d][c] = f.flux_lo[d];
    div[c] = f.velocity_difference * inv_h;
    if constexpr (Residual) res[c] = f.imbalance + (eps[c] - eps_old[c]) / dt;
  });
  fluxes_current_ = Residual;
}

// keep_change: leave velocity_change as it is (a field set from outside is
// not a step); otherwise it becomes new minus previous cell velocity.
void GasSolver::refresh_cell_state(bool keep_change) {
  const GasGrid& g = s_.grid;
  const double inv_2h = 0.5 / g.h;
  for_each_cell(g, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
    GasCellState& cs = cells_[c];
    const Vec3 old = cs.velocity;
#pragma GCC unroll 3
    for (int d = 0; d < 3; ++d) {
      // The centre value is the mean of the two faces and the centre pressure
      // gradient the mean of the two face gradients: with phi deposited by the
      // same kernel, the particles then receive exactly what the faces lose.
      cs.velocity[d] = 0.5 * (u_[d][c] + u_[d][c + nb.hi[d]]);
      cs.pressure_gradient[d] = (p_[c + nb.hi[d]] - p_[c + nb.lo[d]]) * inv_2h;
    }
    if (!keep_change) cs.velocity_change = cs.velocity - old;
    cs.phi = 1.0 - eps_[c];
  });
}

Vec3 GasSolver::momentum() const {
  const int64_t n = s_.grid.cells();
  const auto& M = minus_;
  const double scale = s_.rho_g * s_.grid.cell_volume();
  return deterministic_sum<Vec3>(n, [&](int64_t c) {
           Vec3 m;
           for (int d = 0; d < 3; ++d) m[d] = 0.5 * (eps_[c] + eps_[M[d][c]]) * u_[d][c];
           return m;
         }) *
         scale;
}

Vec3 GasSolver::favre_velocity() const {
  const int64_t n = s_.grid.cells();
  const double total_eps = deterministic_sum<double>(n, [&](int64_t c) { return eps_[c]; });
  return momentum() * (1.0 / (s_.rho_g * s_.grid.cell_volume() * total_eps));
}

double GasSolver::kinetic_energy() const {
  const int64_t n = s_.grid.cells();
  const auto& M = minus_;
  return 0.5 * s_.rho_g * s_.grid.cell_volume() * deterministic_sum<double>(n, [&](int64_t c) {
           double e = 0.0;
           for (int d = 0; d < 3; ++d) e += 0.5 * (eps_[c] + eps_[M[d][c]]) * u_[d][c] * u_[d][c];
           return e;
         });
}

StateBlobs GasSolver::save_state() const {
  StateBlobs b;
  b.put("eps", eps_);
  for (int d = 0; d < 3; ++d) {
    b.put("u" + std::to_string(d), u_[d]);
    b.put("explicit_prev" + std::to_string(d), explicit_prev_[d]);
  }
  b.put("p", p_);
  b.put("cells", cells_);
  b.put_value("have_prev", static_cast<int>(have_prev_));
  b.put_value("steps", steps_);
  return b;
}

void GasSolver::load_state(const StateBlobs& b) {
  const size_t n = static_cast<size_t>(s_.grid.cells());
  b.get("eps", eps_);
  if (eps_.size() != n) throw SolverError("checkpoint gas grid does not match the scene's grid");
  for (int d = 0; d < 3; ++d) {
    b.get("u" + std::to_string(d), u_[d]);
    b.get("explicit_prev" + std::to_string(d), explicit_prev_[d]);
  }
  b.get("p", p_);
  b.get("cells", cells_);
  fluxes_current_ = false;
  have_prev_ = b.get_value<int>("have_prev") != 0;
  steps_ = b.get_value<int64_t>("steps");
}

std::string measure_pressure_fft_wisdom(const std::vector<std::array<int, 3>>& grids) {
  const std::lock_guard<std::mutex> lock(fftw_planner_lock());
  fftwf_forget_wisdom();
  for (const auto& n : grids) {
    const int dims[3] = {n[0], n[1], n[2]};
    const PressureTransforms measured(dims, PressureTransforms::Planning::Measure);
  }
  char* text = fftwf_export_wisdom_to_string();
  std::string wisdom = text ? text : "";
  std::free(text);
  fftwf_forget_wisdom();
  return wisdom;
}

bool pressure_fft_from_shipped_wisdom(const GasGrid& grid) {
  const std::lock_guard<std::mutex> lock(fftw_planner_lock());
  return PressureTransforms(grid.n, PressureTransforms::Planning::FromShippedWisdom).from_wisdom;
}

}  // namespace wetbed
