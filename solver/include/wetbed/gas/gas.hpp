#pragma once
// Volume-averaged incompressible gas on a fully periodic grid of cubic cells
// (docs/model.md section 3, "model A": the pressure is shared by both phases).
//
// Discretisation (documented in docs/gas-model.md):
// - Staggered (MAC) grid: eps, phi and p at cell centres, the velocity
//   component d on the low d-face of each cell. Pressure and velocity are
//   coupled through the face gradient, which has no checkerboard mode.
// - Momentum in conservative flux form, central second-order fluxes for
//   advection and the full viscous stress div(eps tau), explicit with
//   Adams-Bashforth 2 (forward Euler on the first step). Every flux is a
//   difference of face or edge values, so the sums telescope and the discrete
//   gas momentum changes only by the body force, pressure and drag.
// - Drag implicit: the gas feels -S_avg - beta_f (u^{n+1} - u^n), S_avg being
//   the sub-step-averaged drag the particles received and beta_f the deposited
//   drag coefficient per volume. The correction term is given back to the
//   particles as an impulse (CfdDem), so momentum stays exactly conserved while
//   the gas-drag relaxation (microseconds in dense clusters) is unconditionally
//   stable.
// - Pressure: p = G.x + p', G = rho_mix g fixed; p' from the variable
//   coefficient equation div(eps_f^2 / A_f grad p') = div(eps_f u*) + d(eps)/dt,
//   A_f = rho_g eps_f / dt + beta_f, solved by conjugate gradients
//   warm-started from the previous p': by default our own, matrix-free, with
//   an FFT preconditioner (SpectralCg in solver/src/gas/pressure_cg.cpp);
//   Eigen's with the incomplete Cholesky or diagonal preconditioner on
//   request.
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "wetbed/io/state_blobs.hpp"
#include "wetbed/core/vec3.hpp"

namespace wetbed {

namespace detail {
class PressureSolver;
}

struct GasGrid {
  int n[3] = {18, 72, 18};  // cells along x, y, z
  double h = 0.008 / 18;    // cubic cell edge, m
  int64_t cells() const { return int64_t{n[0]} * n[1] * n[2]; }
  double cell_volume() const { return h * h * h; }
  Vec3 box() const { return {n[0] * h, n[1] * h, n[2] * h}; }
  int64_t index(int i, int j, int k) const { return (int64_t{k} * n[1] + j) * n[0] + i; }
};

// Spectral: FFT inverse of the mean-coefficient operator (the default);
// the others are kept for comparison in the benchmarks.
enum class PressurePreconditioner { Spectral, IncompleteCholesky, Diagonal };

struct GasSettings {
  GasGrid grid;
  double rho_g = 2.28;   // kg/m^3
  double mu_g = 2.5e-5;  // Pa s
  double dt = 1e-5;      // gas time step, s
  Vec3 gravity{0.0, -9.81, 0.0};  // m/s^2
  Vec3 mean_pressure_gradient;    // G, Pa/m (G = rho_mix g balances the suspension's weight)
  double phi_max = 0.64;          // deposited phi is clamped below this (random close packing)
  double pressure_tol = 1e-8;     // relative residual of the pressure equation
  int pressure_max_iterations = 1000;
  PressurePreconditioner preconditioner = PressurePreconditioner::Spectral;
  // false: drag fully explicit (the gas feels only -S_avg, and CfdDem gives
  // the particles no drag correction back). Exists to show in the tests why
  // the implicit treatment is required; never the default.
  bool implicit_drag = true;
};

// What the particles give the gas over one gas step, per cell.
struct GasExchange {
  std::vector<double> phi;   // solids fraction at the end of the step (unclamped)
  std::vector<double> beta;  // sum of the particles' K over the cell volume, kg/(m^3 s)
  std::vector<Vec3> force;   // sub-step-averaged drag on the particles per volume, N/m^3
  void resize(int64_t cells);
};

// Cell-centred values the particles interpolate (one record per cell so that
// the eight gathers of a trilinear interpolation touch eight cache lines).
struct GasCellState {
  Vec3 velocity;           // u, m/s
  Vec3 velocity_change;    // u^{n+1} - u^n of the last step, m/s
  Vec3 pressure_gradient;  // grad p' (periodic part), Pa/m
  double phi = 0.0;        // clamped solids fraction
};

// Wall seconds of the gas steps so far (this process), by phase. The phases
// follow one another without gaps: they add up to the steps' time, less the
// call itself (CfdDem::seconds_gas times the call from outside).
struct GasPhaseSeconds {
  double explicit_terms = 0.0;  // the void fraction clamp, face fluxes, advection and viscous terms
  double predictor = 0.0;       // u* with the implicit drag, and the pressure coefficients
  double pressure = 0.0;        // right-hand side, coefficients and the pressure solve
  double projection = 0.0;      // projection, continuity residual, next fluxes, the cell state
};

struct GasStepReport {
  int pressure_iterations = 0;
  double pressure_residual = 0.0;     // relative, as the solver reports it
  double continuity_residual = 0.0;   // |div(eps u) + d(eps)/dt| (2-norm) over the same for u*
  int64_t phi_clamped_cells = 0;
};

class GasSolver {
 public:
  GasSolver(const GasSettings& settings, const std::vector<double>& phi0, const Vec3& initial_velocity);
  ~GasSolver();
  GasSolver(const GasSolver&) = delete;
  GasSolver& operator=(const GasSolver&) = delete;

  // Advances one gas step with the particles' exchange. Throws SolverError
  // naming the cell and quantity on NaN/Inf.
  GasStepReport step(const GasExchange& exchange);

  const GasSettings& settings() const { return s_; }
  const GasGrid& grid() const { return s_.grid; }
  const std::vector<GasCellState>& cell_state() const { return cells_; }
  // Face velocity component d (m/s) on the low d-face of each cell.
  const std::vector<double>& face_velocity(int d) const { return u_[d]; }
  void set_face_velocity(int d, const std::vector<double>& u);
  const std::vector<double>& eps() const { return eps_; }
  const std::vector<double>& pressure() const { return p_; }  // p', Pa
  int64_t steps_done() const { return steps_; }
  const GasPhaseSeconds& phase_seconds() const { return phase_seconds_; }

  // sum over faces of rho_g eps_f u_f V_cell, kg m/s
  Vec3 momentum() const;
  // Favre (mass-weighted) mean gas velocity: sum eps_f u_f / sum eps_f.
  Vec3 favre_velocity() const;
  double kinetic_energy() const;  // sum 1/2 rho_g eps_f u_f^2 V_cell, J

  StateBlobs save_state() const;
  void load_state(const StateBlobs& state);

 private:
  // The phases of step(), in order (gas_solver.cpp).
  struct PressureRhs;
  int64_t clamp_void_fraction(const std::vector<double>& deposited_phi);
  void explicit_terms(std::vector<double> (&out)[3]);
  void predict_velocity(const GasExchange& exchange);
  PressureRhs pressure_right_hand_side();
  void solve_pressure(const PressureRhs& b, GasStepReport& report);
  void project_velocity();
  double continuity_defect2(const PressureRhs& b);
  void advance_time_level();
  void report_non_finite_cell() const;
  void refresh_cell_state(bool keep_change);
  // Passes the phases share.
  void mass_imbalance(const std::vector<double> (&velocity)[3], double* out) const;
  template <bool Residual>
  void face_fluxes(const std::vector<double>& eps_now);

  GasSettings s_;
  std::vector<double> eps_;
  std::vector<double> u_[3];
  std::vector<double> p_;
  std::vector<double> explicit_prev_[3];
  bool have_prev_ = false;
  int64_t steps_ = 0;
  std::vector<GasCellState> cells_;
  std::vector<int32_t> plus_[3], minus_[3];  // periodic neighbours along each axis
  std::unique_ptr<detail::PressureSolver> pressure_;  // solver/src/gas/pressure_solver.hpp
  // Per-thread cell-row ranges of the step's stencil loops (solver/src/core/balanced_split.hpp).
  struct RowSplit;
  std::unique_ptr<RowSplit> row_split_;
  GasPhaseSeconds phase_seconds_;
  // scratch
  std::vector<double> eps_new_, explicit_now_[3], ustar_[3], coef_[3], mass_[3], div_, residual_;
  bool fluxes_current_ = false;  // mass_ and div_ are those of eps_ and u_ (face_fluxes)
};

// The pressure preconditioner's FFTs (gas/pressure_preconditioner_fft.cpp).
// Their plans come from FFTW wisdom shipped with the solver
// (pressure_fft_wisdom.inc) for the grids it covers, else from
// FFTW_ESTIMATE; either way no planning is timed, so results are
// deterministic.
// Plans the transforms of these grids (nx, ny, nz) with FFTW_PATIENT on this
// machine and returns the wisdom, in the form pressure_fft_wisdom.inc holds.
std::string measure_pressure_fft_wisdom(const std::vector<std::array<int, 3>>& grids);
// Whether this grid's transforms are planned from the shipped wisdom.
bool pressure_fft_from_shipped_wisdom(const GasGrid& grid);

}  // namespace wetbed
