// The gas solver's driver: GasSolver's state, step() as a sequence of named
// phases, and the momentum and mass passes they share. gas.hpp documents
// the discretisation, docs/gas-model.md the reasoning behind each choice.
// The pressure equation has rooms of its own (solver/src/gas/):
//   pressure_solver      the solves: matrix free by default, Eigen's for comparison
//   pressure_cg          the Krylov loop, SpectralCg
//   pressure_operator    the stencil -div(a_f grad .), header only
//   pressure_preconditioner_fft  FFT plans, the shipped wisdom, the spectral preconditioner
//   grid_loops           periodic neighbours and the row-split cell loops, header only
// GCC contracts a * b + c into FMAs in these files (its default): the
// loops' bodies are inlined where they are called, never split across
// files, so that which operations fuse stays what it was.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "core/balanced_split.hpp"
#include "core/lap_timer.hpp"
#include "core/parallel.hpp"
#include "gas/grid_loops.hpp"
#include "gas/pressure_solver.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/gas/gas.hpp"

namespace wetbed {

using detail::build_neighbours;
using detail::CellNeighbours;
using detail::CgOutcome;
using detail::deterministic_sum;
using detail::for_each_axis;
using detail::for_each_cell;
using detail::Neighbours;

void GasExchange::resize(int64_t cells) {
  phi.assign(static_cast<size_t>(cells), 0.0);
  beta.assign(static_cast<size_t>(cells), 0.0);
  force.assign(static_cast<size_t>(cells), Vec3{});
}

namespace {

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

struct GasSolver::RowSplit {
  detail::BalancedSplit split;
};

// The pressure equation's right-hand side b (pressure_right_hand_side) in numbers.
struct GasSolver::PressureRhs {
  double mean = 0.0;   // of div(eps_f u*) + d(eps)/dt, taken out of b, 1/s
  double norm2 = 0.0;  // |b|^2, 1/s^2
  double norm = 0.0;   // |b|, 1/s
  double floor = 0.0;  // below it, |b| is round-off and p' = 0, 1/s
};

GasSolver::GasSolver(const GasSettings& settings, const std::vector<double>& phi0, const Vec3& initial_velocity)
    : s_(settings), row_split_(std::make_unique<RowSplit>()) {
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
  pressure_ = std::make_unique<detail::PressureSolver>(g, s_.preconditioner, nbs);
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
  for (int d = 0; d < 3; ++d) out[d].resize(static_cast<size_t>(g.cells()));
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
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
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

// One gas step is a fractional step (docs/gas-model.md): explicit momentum
// terms at time n, a predicted velocity u* with the drag implicit, the
// pressure p' that makes eps_f u* conserve mass, and the projection of u*
// with its grad p'. Each phase below is one or two passes over the grid; the
// timer charges them to GasPhaseSeconds in that order.
GasStepReport GasSolver::step(const GasExchange& ex) {
  const int64_t n = s_.grid.cells();
  GasStepReport report;
  detail::LapTimer phase;
  if (static_cast<int64_t>(ex.phi.size()) != n || static_cast<int64_t>(ex.beta.size()) != n ||
      static_cast<int64_t>(ex.force.size()) != n)
    throw SolverError("gas exchange fields have the wrong size");

  report.phi_clamped_cells = clamp_void_fraction(ex.phi);  // eps_new_
  explicit_terms(explicit_now_);
  phase_seconds_.explicit_terms += phase.lap();

  predict_velocity(ex);  // ustar_ and coef_
  phase_seconds_.predictor += phase.lap();

  const PressureRhs b = pressure_right_hand_side();
  pressure_->set_coefficients(coef_, row_split_->split);
  solve_pressure(b, report);  // p_
  phase_seconds_.pressure += phase.lap();

  project_velocity();  // u_
  // The projected field's mass imbalance, measured against the one the
  // pressure removed: how well the solve met continuity.
  const double defect2 = continuity_defect2(b);
  report.continuity_residual = b.norm > b.floor ? std::sqrt(defect2) / b.norm : 0.0;
  advance_time_level();
  // A velocity that is not finite makes its cell's defect not finite (it
  // enters with a factor eps_f >= 1 - phi_max), and so does a pressure,
  // through the projection; the sum then is not finite either, so the cells
  // are only scanned when it is not (an overflow of the squares alone finds
  // none).
  if (!std::isfinite(defect2)) report_non_finite_cell();
  refresh_cell_state(/*keep_change=*/false);
  phase_seconds_.projection += phase.lap();
  return report;
}

// eps_new_ = 1 - phi from the particles' deposit, phi clamped at phi_max
// (random close packing); returns the cells clamped, which the result file
// counts because the mixture momentum is exact only without clamping
// (docs/gas-model.md, Kernel).
int64_t GasSolver::clamp_void_fraction(const std::vector<double>& deposited_phi) {
  const int64_t n = s_.grid.cells();
  eps_new_.resize(static_cast<size_t>(n));
  int64_t clamped = 0;
#pragma omp parallel for schedule(static) reduction(+ : clamped)
  for (int64_t c = 0; c < n; ++c) {
    double phi = deposited_phi[c];
    if (phi > s_.phi_max) {
      phi = s_.phi_max;
      ++clamped;
    }
    eps_new_[c] = 1.0 - phi;
  }
  return clamped;
}

// Predicted velocity u* (m/s) and the pressure coefficient a_f = eps_f^2 /
// A_f (m^3 s/kg) on every face, A_f = rho_g eps_f / dt + beta_f: momentum
// at n+1 without the pressure, Adams-Bashforth 2 on the explicit terms
// (forward Euler on the first step), the drag implicit.
void GasSolver::predict_velocity(const GasExchange& ex) {
  const GasGrid& g = s_.grid;
  const int64_t n = g.cells();
  const double dt = s_.dt, rho = s_.rho_g;
  const double ab_now = have_prev_ ? 1.5 : 1.0, ab_prev = have_prev_ ? -0.5 : 0.0;
  const Vec3 body = s_.gravity * rho - s_.mean_pressure_gradient;  // per unit eps, N/m^3
  for (int d = 0; d < 3; ++d) {
    ustar_[d].resize(static_cast<size_t>(n));
    coef_[d].resize(static_cast<size_t>(n));
  }
  const double rho_over_dt = rho / dt;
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
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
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

// b = div(eps_f u*) + d(eps)/dt (1/s) into the pressure solver's right-hand
// side, made compatible: the periodic operator's range is the mean-free
// fields, so the mean is taken out (and kept: the continuity defect is
// measured against it), and the sign turned for the positive operator.
GasSolver::PressureRhs GasSolver::pressure_right_hand_side() {
  const int64_t n = s_.grid.cells();
  PressureRhs r;
  double* const b = pressure_->rhs();
  mass_imbalance(ustar_, b);
  r.mean = deterministic_sum<double>(n, [&](int64_t c) { return b[c]; }) / static_cast<double>(n);
  const double b_mean = r.mean;
  detail::for_each_index(n, [&](int64_t c) { b[c] = -(b[c] - b_mean); });  // solve (-L) p = -b
  r.norm2 = deterministic_sum<double>(n, [&](int64_t c) { return b[c] * b[c]; });
  r.norm = std::sqrt(r.norm2);
  // A right-hand side at round-off level (1e-10 1/s per cell: flux
  // divergences of order u/h ~ 1e3 1/s carry round-off near 1e-13) is not
  // iterated on.
  r.floor = 1e-10 * std::sqrt(static_cast<double>(n));
  return r;
}

// p_ (Pa): warm-started from the previous p', to pressure_tol, or no closer
// than the round-off floor of b allows; zero when b is round-off.
void GasSolver::solve_pressure(const PressureRhs& b, GasStepReport& report) {
  if (b.norm > b.floor) {
    const double tol = std::max(s_.pressure_tol, b.floor / b.norm);
    const CgOutcome o = pressure_->solve(p_, b.norm2, tol, s_.pressure_max_iterations);
    report.pressure_iterations = o.iterations;
    report.pressure_residual = o.relative_residual;
  } else {
    const int64_t n = s_.grid.cells();
    for (int64_t c = 0; c < n; ++c) p_[c] = 0.0;
  }
}

// u = u* - a_f / eps_f grad p' on every face (m/s): the momentum equation's
// pressure term, A_f u = A_f u* - eps_f grad p', divided by A_f.
void GasSolver::project_velocity() {
  const GasGrid& g = s_.grid;
  const double inv_h = 1.0 / g.h;
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
#pragma GCC unroll 3
    for (int d = 0; d < 3; ++d) {
      const int64_t cm = c + nb.lo[d];
      const double grad = (p_[c] - p_[cm]) * inv_h;
      const double eps_f = 0.5 * (eps_new_[c] + eps_new_[cm]);
      u_[d][c] = ustar_[d][c] - coef_[d][c] / eps_f * grad;
    }
  });
}

// sum_c (r_c - b_mean)^2, 1/s^2, r the mass imbalance of the projected u:
// the closing face_fluxes pass gives it (and the next step's fluxes).
double GasSolver::continuity_defect2(const PressureRhs& b) {
  const int64_t n = s_.grid.cells();
  face_fluxes<true>(eps_new_);
  const double* const res = residual_.data();
  const double b_mean = b.mean;
  return deterministic_sum<double>(n, [&](int64_t c) {
    const double r = res[c] - b_mean;
    return r * r;
  });
}

// eps^{n+1} and the explicit terms become the next step's old ones.
void GasSolver::advance_time_level() {
  eps_.swap(eps_new_);
  for (int d = 0; d < 3; ++d) explicit_prev_[d].swap(explicit_now_[d]);
  have_prev_ = true;
  ++steps_;
}

// Throws for the first cell (in index order) whose velocity or pressure is
// not finite; returns if there is none.
void GasSolver::report_non_finite_cell() const {
  const GasGrid& g = s_.grid;
  const int64_t n = g.cells();
  for (int64_t c = 0; c < n; ++c) {
    for (int d = 0; d < 3; ++d)
      if (!std::isfinite(u_[d][c]))
        report_cell(g, c, d == 0 ? "velocity x" : d == 1 ? "velocity y" : "velocity z", u_[d][c], steps_);
    if (!std::isfinite(p_[c])) report_cell(g, c, "pressure", p_[c], steps_);
  }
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
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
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
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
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
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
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

}  // namespace wetbed
