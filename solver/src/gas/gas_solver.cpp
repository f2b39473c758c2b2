// The gas solver: see gas.hpp for the discretisation and docs/gas-model.md
// for the reasoning behind each choice.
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

GasStepReport GasSolver::step(const GasExchange& ex) {
  const GasGrid& g = s_.grid;
  const int64_t n = g.cells();
  const double dt = s_.dt, h = g.h, inv_h = 1.0 / h, rho = s_.rho_g;
  GasStepReport report;
  detail::LapTimer phase;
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
  phase_seconds_.explicit_terms += phase.lap();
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

  phase_seconds_.predictor += phase.lap();

  // Right-hand side b = div(eps_f u*) + d(eps)/dt, made compatible (zero mean).
  double* b = pressure_->rhs();
  mass_imbalance(ustar_, b);
  const double b_mean = deterministic_sum<double>(n, [&](int64_t c) { return b[c]; }) / static_cast<double>(n);
  detail::for_each_index(n, [&](int64_t c) { b[c] = -(b[c] - b_mean); });  // solve (-L) p = -b
  const double b_norm2 = deterministic_sum<double>(n, [&](int64_t c) { return b[c] * b[c]; });
  const double b_norm = std::sqrt(b_norm2);
  pressure_->set_coefficients(coef_, row_split_->split);

  // Warm start from the previous p'. A right-hand side at round-off level
  // (1e-10 1/s per cell: flux divergences of order u/h ~ 1e3 1/s carry
  // round-off near 1e-13) is not iterated on.
  const double b_floor = 1e-10 * std::sqrt(static_cast<double>(n));
  if (b_norm > b_floor) {
    const double tol = std::max(s_.pressure_tol, b_floor / b_norm);
    const CgOutcome o = pressure_->solve(p_, b_norm2, tol, s_.pressure_max_iterations);
    report.pressure_iterations = o.iterations;
    report.pressure_residual = o.relative_residual;
  } else {
    for (int64_t c = 0; c < n; ++c) p_[c] = 0.0;
  }

  phase_seconds_.pressure += phase.lap();

  // Projection, then the continuity check on the new field.
  for_each_cell(g, row_split_->split, [&](int64_t c, const CellNeighbours& nb) __attribute__((always_inline)) {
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
  phase_seconds_.projection += phase.lap();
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
