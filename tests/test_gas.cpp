// Gas solver alone: Taylor-Green decay and order, continuity, and the dense
// stationary bed that explicit drag cannot hold (docs/verification.md, gas table).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>
#include <algorithm>
#include <array>
#include <utility>

#include <omp.h>

#include "wetbed/coupling/drag.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/gas/gas.hpp"
#include "wetbed/core/load_balance.hpp"

using namespace wetbed;

namespace {

constexpr double kPi = std::numbers::pi;

// n x n cells in the x-y plane, nz along z (the 2-D vortex extruded along z).
GasSettings square_grid(int n, double L, double dt, int nz = 1) {
  GasSettings s;
  s.grid.n[0] = n;
  s.grid.n[1] = n;
  s.grid.n[2] = nz;
  s.grid.h = L / n;
  s.dt = dt;
  s.gravity = Vec3{};
  s.mean_pressure_gradient = Vec3{};
  s.pressure_tol = 1e-12;
  return s;
}

// 2-D Taylor-Green vortex u = U sin kx cos ky, v = -U cos kx sin ky, w = 0
// sampled on the staggered faces (discretely divergence-free), the same in
// every z-layer.
void set_taylor_green(GasSolver& gas, double U, double k, double t_factor) {
  const GasGrid& g = gas.grid();
  std::vector<double> u(static_cast<size_t>(g.cells())), v(u.size());
  for (int l = 0; l < g.n[2]; ++l)
    for (int j = 0; j < g.n[1]; ++j)
      for (int i = 0; i < g.n[0]; ++i) {
        const int64_t c = g.index(i, j, l);
        u[c] = U * t_factor * std::sin(k * i * g.h) * std::cos(k * (j + 0.5) * g.h);
        v[c] = -U * t_factor * std::cos(k * (i + 0.5) * g.h) * std::sin(k * j * g.h);
      }
  gas.set_face_velocity(0, u);
  gas.set_face_velocity(1, v);
}

// Relative 2-norm error of all three face components against the vortex
// scaled by factor (w must stay zero).
double taylor_green_error(const GasSolver& gas, double U, double k, double factor) {
  const GasGrid& g = gas.grid();
  double err2 = 0.0, ref2 = 0.0;
  for (int l = 0; l < g.n[2]; ++l)
    for (int j = 0; j < g.n[1]; ++j)
      for (int i = 0; i < g.n[0]; ++i) {
        const int64_t c = g.index(i, j, l);
        const double u = U * factor * std::sin(k * i * g.h) * std::cos(k * (j + 0.5) * g.h);
        const double v = -U * factor * std::cos(k * (i + 0.5) * g.h) * std::sin(k * j * g.h);
        err2 += std::pow(gas.face_velocity(0)[c] - u, 2) + std::pow(gas.face_velocity(1)[c] - v, 2) +
                std::pow(gas.face_velocity(2)[c], 2);
        ref2 += u * u + v * v;
      }
  return std::sqrt(err2 / ref2);
}

struct TaylorGreen {
  double L = 1e-3, U = 0.01, rho = 2.28, mu = 2.5e-5;
  // One period across the box along x and y: |k|^2 = 2 k^2, so the velocity
  // decays as exp(-2 nu k^2 t) and the energy as exp(-4 nu k^2 t).
  double k() const { return 2.0 * kPi / L; }
  double nu() const { return mu / rho; }
  double reynolds() const { return U * L / nu(); }
};

struct TaylorGreenDecay {
  double rate_ratio;      // measured energy decay rate over 4 nu k^2
  double field_error;     // relative error against the vortex decayed by exp(-2 nu k^2 t)
  double pressure_error;  // relative error of p' against -rho U^2 F^2 (cos 2kx + cos 2ky) / 4
};

TaylorGreenDecay run_taylor_green(const TaylorGreen& tg, int n, int nz, double dt, int steps) {
  GasSettings s = square_grid(n, tg.L, dt, nz);
  GasSolver gas(s, std::vector<double>(static_cast<size_t>(s.grid.cells()), 0.0), Vec3{});
  set_taylor_green(gas, tg.U, tg.k(), 1.0);
  const double e0 = gas.kinetic_energy();
  GasExchange ex;
  ex.resize(s.grid.cells());
  for (int step = 0; step < steps; ++step) gas.step(ex);
  const double t = steps * s.dt;
  const double exact = 4.0 * tg.nu() * tg.k() * tg.k();
  const double rate = -std::log(gas.kinetic_energy() / e0) / t;
  const double err = taylor_green_error(gas, tg.U, tg.k(), std::exp(-2.0 * tg.nu() * tg.k() * tg.k() * t));
  // p' has p'_0 = 0; the vortex's pressure p = rho U^2 F^2 (cos 2kx + cos 2ky) / 4,
  // F = exp(-2 nu k^2 t), at the cell centres, shifted likewise.
  const GasGrid& g = gas.grid();
  const double F2 = std::exp(-4.0 * tg.nu() * tg.k() * tg.k() * t);
  const auto p_exact = [&](int64_t c) {
    const double x = (static_cast<double>(c % g.n[0]) + 0.5) * g.h;
    const double y = (static_cast<double>((c / g.n[0]) % g.n[1]) + 0.5) * g.h;
    return 0.25 * tg.rho * tg.U * tg.U * F2 * (std::cos(2 * tg.k() * x) + std::cos(2 * tg.k() * y));
  };
  double pe2 = 0.0, pr2 = 0.0;
  for (int64_t c = 0; c < g.cells(); ++c) {
    const double pe = p_exact(c) - p_exact(0);
    pe2 += std::pow(gas.pressure()[c] - pe, 2);
    pr2 += pe * pe;
  }
  const double p_err = std::sqrt(pe2 / pr2);
  std::printf("Taylor-Green %d^2 x %d, Re %.3g: energy decay rate %.6g 1/s, exact %.6g, ratio %.5f; "
              "velocity error %.3e, pressure error %.3e\n",
              n, nz, tg.reynolds(), rate, exact, rate / exact, err, p_err);
  return {rate / exact, err, p_err};
}

}  // namespace

// Re 0.9 (U = 0.01 m/s) on 48^2 cells, 300 steps of 2 us (energy down by
// e^-1.04). Measured: rate ratio 0.99857 (docs/gas-model.md: within 0.15 %),
// velocity error 7.4e-4 (that rate error over the run, 0.0014 x 2 nu k^2 t),
// pressure error 1.1e-3.
TEST(TaylorGreen, EnergyDecayRateWithinHalfAPercentOnAFineGrid) {
  const TaylorGreen tg;
  const TaylorGreenDecay d = run_taylor_green(tg, 48, 1, 2e-6, 300);
  EXPECT_NEAR(d.rate_ratio, 1.0, 0.005);
  EXPECT_LT(d.field_error, 2e-3);
  EXPECT_LT(d.pressure_error, 3e-3);
}

// Re 91 (U = 1 m/s): the advection term is 14 times the viscous one (U k
// against nu k^2) and only the pressure balances it, as it does for the
// analytic vortex, an exact Navier-Stokes solution. The velocity alone cannot
// tell (the vortex also solves the Stokes equations): the pressure, which is
// zero without advection, must be the vortex's. Also extruded along z (4
// cells) so that the third axis and the 3-D pressure solve take part (w must
// stay zero). Measured: the same ratio 0.99857, velocity error 7.4e-4 and
// pressure error 1.08e-3 as at Re 0.9, on both grids (the discrete advection
// of the sampled vortex is a discrete gradient, which the projection removes);
// against the vortex's pressure half a step and a step earlier the error is
// 2.8e-3 and 4.5e-3, so the bound also fixes the pressure's time level.
TEST(TaylorGreen, AdvectionDominatedVortexIsBalancedByThePressure) {
  TaylorGreen tg;
  tg.U = 1.0;
  ASSERT_GT(tg.reynolds(), 90.0);
  for (int nz : {1, 4}) {
    const TaylorGreenDecay d = run_taylor_green(tg, 48, nz, 2e-6, 300);
    EXPECT_NEAR(d.rate_ratio, 1.0, 0.005) << "nz " << nz;
    EXPECT_LT(d.field_error, 2e-3) << "nz " << nz;
    EXPECT_LT(d.pressure_error, 3e-3) << "nz " << nz;
  }
}

TEST(TaylorGreen, SecondOrderInSpace) {
  const TaylorGreen tg;
  const double t_end = 2e-4;
  double errors[3];
  const int sizes[3] = {12, 24, 48};
  for (int r = 0; r < 3; ++r) {
    const double dt = 1e-6;  // small enough that the time error is far below the spatial one
    GasSettings s = square_grid(sizes[r], tg.L, dt);
    GasSolver gas(s, std::vector<double>(static_cast<size_t>(s.grid.cells()), 0.0), Vec3{});
    set_taylor_green(gas, tg.U, tg.k(), 1.0);
    GasExchange ex;
    ex.resize(s.grid.cells());
    const int steps = static_cast<int>(std::lround(t_end / dt));
    for (int n = 0; n < steps; ++n) gas.step(ex);
    errors[r] = taylor_green_error(gas, tg.U, tg.k(), std::exp(-2.0 * tg.nu() * tg.k() * tg.k() * t_end));
  }
  const double order1 = std::log2(errors[0] / errors[1]);
  const double order2 = std::log2(errors[1] / errors[2]);
  std::printf("Taylor-Green errors %.3e %.3e %.3e (12, 24, 48 cells): orders %.3f %.3f\n", errors[0], errors[1],
              errors[2], order1, order2);
  EXPECT_GT(order1, 1.8) << errors[0] << " " << errors[1];
  EXPECT_GT(order2, 1.8) << errors[1] << " " << errors[2];
  EXPECT_LT(errors[2], 1e-3);
}

namespace {

// A cubic grid with a moving bump of solids: the void fraction changes every
// step, so continuity has a source the pressure equation must balance.
GasExchange moving_bump(const GasGrid& g, double t, double amplitude) {
  GasExchange ex;
  ex.resize(g.cells());
  const Vec3 L = g.box();
  for (int k = 0; k < g.n[2]; ++k)
    for (int j = 0; j < g.n[1]; ++j)
      for (int i = 0; i < g.n[0]; ++i) {
        const double x = (i + 0.5) * g.h, y = (j + 0.5) * g.h, z = (k + 0.5) * g.h;
        ex.phi[g.index(i, j, k)] =
            0.2 + amplitude * std::sin(2 * kPi * (x / L.x - 50.0 * t)) * std::cos(2 * kPi * y / L.y) *
                      std::sin(2 * kPi * z / L.z + 0.3);
      }
  return ex;
}

// The two continuity tests' gas: an 8 x 12 x 6 grid, tight tolerance.
GasSettings continuity_settings() {
  GasSettings s;
  s.grid.n[0] = 8;
  s.grid.n[1] = 12;
  s.grid.n[2] = 6;
  s.grid.h = 1e-3 / 8;
  s.dt = 1e-5;
  s.pressure_tol = 1e-9;
  s.mean_pressure_gradient = s.gravity * 2.0;
  return s;
}

}  // namespace

TEST(GasContinuity, HeldToThePressureToleranceEveryStep) {
  const GasSettings s = continuity_settings();
  GasSolver gas(s, moving_bump(s.grid, 0.0, 0.1).phi, Vec3{0.0, 0.1, 0.0});
  for (int n = 1; n <= 40; ++n) {
    const GasStepReport r = gas.step(moving_bump(s.grid, n * s.dt, 0.1));
    ASSERT_GT(r.pressure_iterations, 0);
    // Recomputed from the new velocity field, independent of the solver's
    // own estimate: the two must agree, and both meet the tolerance. (A
    // pinned cell in the default solve left up to 7 times the solver's
    // residual there, unseen by the solver.) Measured: they differ by up to
    // 4.6e-4 of the residual (round-off of a defect near 1e-11 of the source
    // on the later steps), so 1e-4 would be too tight.
    EXPECT_LE(r.continuity_residual, 1.001 * s.pressure_tol) << "step " << n << " it " << r.pressure_iterations;
    EXPECT_LE(r.pressure_residual, s.pressure_tol) << "step " << n;
    EXPECT_NEAR(r.continuity_residual, r.pressure_residual, 1e-3 * r.pressure_residual) << "step " << n;
  }
}

// The continuity defect recomputed here from the public fields, not taken
// from the solver's report: (eps^{n+1} - eps^n) / dt + div(eps_f u^{n+1}),
// eps_f the mean of the two cells, over the same quantity for u*, as
// GasStepReport::continuity_residual is defined. Without drag (beta = 0)
// A_f = rho eps_f / dt, so the projection is u = u* - (dt / rho) grad p' and
// u* follows from u and p'.
TEST(GasContinuity, RecomputedDefectMeetsThePressureTolerance) {
  const GasSettings s = continuity_settings();
  const GasGrid& g = s.grid;
  const int64_t n = g.cells();
  GasSolver gas(s, moving_bump(g, 0.0, 0.1).phi, Vec3{0.0, 0.1, 0.0});
  const auto neighbour = [&](int64_t c, int d, int step) {
    int ijk[3] = {static_cast<int>(c % g.n[0]), static_cast<int>((c / g.n[0]) % g.n[1]),
                  static_cast<int>(c / (int64_t{g.n[0]} * g.n[1]))};
    ijk[d] = (ijk[d] + step + g.n[d]) % g.n[d];
    return g.index(ijk[0], ijk[1], ijk[2]);
  };
  double worst = 0.0, worst_vs_report = 0.0;
  for (int step = 1; step <= 40; ++step) {
    const std::vector<double> eps_old = gas.eps();
    const GasExchange ex = moving_bump(g, step * s.dt, 0.1);
    const GasStepReport r = gas.step(ex);
    const std::vector<double>& eps = gas.eps();
    const std::vector<double>& p = gas.pressure();
    for (int64_t c = 0; c < n; ++c) ASSERT_DOUBLE_EQ(eps[c], 1.0 - ex.phi[c]);  // no clamping
    std::vector<double> defect(static_cast<size_t>(n)), source(defect.size());
    double deps_dt2 = 0.0;
    for (int64_t c = 0; c < n; ++c) {
      double div_u = 0.0, div_ustar = 0.0;
      for (int d = 0; d < 3; ++d) {
        // Faces: the low d-face of c (velocity u[c]) and of its +d neighbour.
        const std::vector<double>& u = gas.face_velocity(d);
        const int64_t lo = neighbour(c, d, -1), hi = neighbour(c, d, +1);
        const double eps_lo = 0.5 * (eps[c] + eps[lo]), eps_hi = 0.5 * (eps[hi] + eps[c]);
        const double ustar_lo = u[c] + s.dt / s.rho_g * (p[c] - p[lo]) / g.h;
        const double ustar_hi = u[hi] + s.dt / s.rho_g * (p[hi] - p[c]) / g.h;
        div_u += (eps_hi * u[hi] - eps_lo * u[c]) / g.h;
        div_ustar += (eps_hi * ustar_hi - eps_lo * ustar_lo) / g.h;
      }
      const double deps_dt = (eps[c] - eps_old[c]) / s.dt;
      deps_dt2 += deps_dt * deps_dt;
      defect[c] = deps_dt + div_u;
      source[c] = deps_dt + div_ustar;
    }
    // The solver removes the mean of the source (a periodic box cannot
    // change its gas volume) from both; the bump keeps its mean at 0.2, so
    // that mean is round-off here (measured up to 4e-12 of the rms).
    double mean = 0.0;
    for (double b : source) mean += b / static_cast<double>(n);
    double defect2 = 0.0, source2 = 0.0;
    for (int64_t c = 0; c < n; ++c) {
      defect2 += std::pow(defect[c] - mean, 2);
      source2 += std::pow(source[c] - mean, 2);
    }
    const double rms_source = std::sqrt(source2 / static_cast<double>(n));
    ASSERT_LT(std::abs(mean), 1e-10 * rms_source) << "step " << step;
    // d(eps)/dt of the moving bump is 11 1/s rms; u*, predicted from the
    // last step's u, meets most of it and leaves a source of 0.34 1/s (18 on
    // the first step): far above round-off.
    ASSERT_GT(std::sqrt(deps_dt2 / static_cast<double>(n)), 5.0) << "step " << step;
    ASSERT_GT(rms_source, 0.1) << "step " << step;
    const double rel = std::sqrt(defect2 / source2);
    worst = std::max(worst, rel / s.pressure_tol);
    worst_vs_report = std::max(worst_vs_report, std::abs(rel - r.continuity_residual) / r.continuity_residual);
    // CG stops just below the tolerance (up to 0.997 of it on steps 4 to 7),
    // and the defect equals CG's residual to round-off (4.6e-4 of itself,
    // HeldToThePressureToleranceEveryStep): the same 1.001 as there. The
    // report computes this very quantity: measured agreement 8e-6.
    EXPECT_LE(rel, 1.001 * s.pressure_tol) << "step " << step << ", the solver reports " << r.continuity_residual;
    EXPECT_NEAR(rel, r.continuity_residual, 1e-4 * r.continuity_residual) << "step " << step;
  }
  std::printf("recomputed continuity defect: largest %.4g x pressure_tol; differs from the report by %.3g of itself\n",
              worst, worst_vs_report);
}

// A velocity that is not finite stops the step with an error that names the
// quantity, a cell and the step (the solver finds it from the continuity
// residual's sum, then scans the cells), whether it came in through the
// state or through the particles' exchange.
TEST(GasNaN, ANonFiniteVelocityOrExchangeStopsTheStepNamingCellAndStep) {
  GasSettings s;
  s.grid.n[0] = 6;
  s.grid.n[1] = 8;
  s.grid.n[2] = 5;
  s.grid.h = 1e-4;
  const int64_t n = s.grid.cells();
  GasExchange ex;
  ex.resize(n);
  std::fill(ex.phi.begin(), ex.phi.end(), 0.2);
  const auto message_of_step = [&](GasSolver& gas, const GasExchange& e) -> std::string {
    try {
      gas.step(e);
    } catch (const SolverError& err) {
      return err.what();
    }
    return "no error";
  };
  {
    GasSolver gas(s, std::vector<double>(n, 0.2), Vec3{0.0, 0.1, 0.0});
    EXPECT_EQ(message_of_step(gas, ex), "no error");
    std::vector<double> u = gas.face_velocity(2);
    u[s.grid.index(2, 3, 4)] = std::nan("");
    gas.set_face_velocity(2, u);
    const std::string m = message_of_step(gas, ex);
    EXPECT_NE(m.find("non-finite gas velocity"), std::string::npos) << m;
    EXPECT_NE(m.find("in cell ("), std::string::npos) << m;
    EXPECT_NE(m.find("at gas step 2"), std::string::npos) << m;
  }
  {
    GasSolver gas(s, std::vector<double>(n, 0.2), Vec3{});
    GasExchange bad = ex;
    bad.force[s.grid.index(5, 7, 0)].y = INFINITY;
    const std::string m = message_of_step(gas, bad);
    EXPECT_NE(m.find("non-finite gas"), std::string::npos) << m;
    EXPECT_NE(m.find("at gas step 1"), std::string::npos) << m;
  }
}

TEST(GasContinuity, UniformVoidFractionGivesADivergenceFreeField) {
  GasSettings s;
  s.grid.n[0] = 6;
  s.grid.n[1] = 6;
  s.grid.n[2] = 6;
  s.grid.h = 1e-4;
  s.dt = 1e-5;
  GasSolver gas(s, std::vector<double>(216, 0.3), Vec3{});
  // A non-solenoidal start: the first projection must remove its divergence.
  std::vector<double> u(216);
  for (int64_t c = 0; c < 216; ++c) u[c] = 0.01 * std::sin(0.7 * static_cast<double>(c));
  gas.set_face_velocity(0, u);
  GasExchange ex;
  ex.resize(216);
  std::fill(ex.phi.begin(), ex.phi.end(), 0.3);
  gas.step(ex);
  const GasGrid& g = gas.grid();
  double max_div = 0.0;
  for (int k = 0; k < 6; ++k)
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 6; ++i) {
        const int64_t c = g.index(i, j, k);
        const double div = (gas.face_velocity(0)[g.index((i + 1) % 6, j, k)] - gas.face_velocity(0)[c] +
                            gas.face_velocity(1)[g.index(i, (j + 1) % 6, k)] - gas.face_velocity(1)[c] +
                            gas.face_velocity(2)[g.index(i, j, (k + 1) % 6)] - gas.face_velocity(2)[c]) /
                           g.h;
        max_div = std::max(max_div, std::abs(div));
      }
  EXPECT_LT(max_div, 1e-6 * 0.01 / g.h);  // relative to the initial divergence scale
}

namespace {

// A uniform stationary bed (particles held at rest) at phi: the gas, pushed
// by the mean pressure gradient, must settle where drag balances it.
struct DenseBed {
  double phi = 0.55, dp = 1.45e-4, rho_p = 1600.0;
  GasProperties gp;
  double vp() const { return kPi / 6 * dp * dp * dp; }
};

double run_dense_bed(const DenseBed& b, bool implicit, int steps, double* final_u) {
  GasSettings s;
  s.grid.n[0] = 4;
  s.grid.n[1] = 4;
  s.grid.n[2] = 4;
  s.grid.h = 3.07 * b.dp;
  s.dt = 1e-5;
  s.implicit_drag = implicit;
  const double rho_mix = b.phi * b.rho_p + (1 - b.phi) * b.gp.rho_g;
  s.mean_pressure_gradient = s.gravity * rho_mix;
  const int64_t n = s.grid.cells();
  GasSolver gas(s, std::vector<double>(static_cast<size_t>(n), b.phi), Vec3{});
  double max_speed = 0.0;
  for (int step = 0; step < steps; ++step) {
    GasExchange ex;
    ex.resize(n);
    for (int64_t c = 0; c < n; ++c) {
      const Vec3 u = gas.cell_state()[c].velocity;
      const double K = BeetstraDrag::coefficient(b.phi, norm(u), b.dp, b.gp);
      ex.phi[c] = b.phi;
      ex.beta[c] = K * b.phi / b.vp();
      ex.force[c] = u * ex.beta[c];  // particles at rest: drag K (u - 0) per particle
    }
    try {
      gas.step(ex);
    } catch (const SolverError&) {
      return INFINITY;
    }
    for (int64_t c = 0; c < n; ++c) max_speed = std::max(max_speed, norm(gas.cell_state()[c].velocity));
    if (!std::isfinite(max_speed) || max_speed > 1e3) return INFINITY;
  }
  *final_u = gas.cell_state()[0].velocity.y;
  return max_speed;
}

}  // namespace

double steady_bed_velocity(const DenseBed& b) {
  // Steady state: eps (rho_mix - rho_g) g = beta(u) u, by fixed-point iteration.
  const double rho_mix = b.phi * b.rho_p + (1 - b.phi) * b.gp.rho_g;
  double u = 0.01;
  for (int it = 0; it < 100; ++it) {
    const double beta = BeetstraDrag::coefficient(b.phi, u, b.dp, b.gp) * b.phi / b.vp();
    u = (1 - b.phi) * (rho_mix - b.gp.rho_g) * 9.81 / beta;
  }
  return u;
}

// One explicit step multiplies a velocity disturbance by 1 - beta dt / (rho_g eps).
double explicit_factor(const DenseBed& b) {
  const double beta = BeetstraDrag::coefficient(b.phi, 0.0, b.dp, b.gp) * b.phi / b.vp();
  return 1.0 - beta * 1e-5 / (b.gp.rho_g * (1 - b.phi));
}

TEST(DenseBed, StableAtPhi055AndConvergesToTheDragBalance) {
  const DenseBed b;  // phi 0.55, dt_g = 1e-5
  double u_implicit = 0.0;
  const double max_speed = run_dense_bed(b, true, 2000, &u_implicit);
  ASSERT_TRUE(std::isfinite(max_speed));
  const double u = steady_bed_velocity(b);
  EXPECT_NEAR(u_implicit / u, 1.0, 1e-3) << "u " << u_implicit << " expected " << u;
  EXPECT_LE(max_speed, u * 1.001);  // monotone approach: no overshoot, no growth
}

TEST(DenseBed, ImplicitDragHoldsTheClusterThatExplicitDragCannot) {
  // At phi 0.55 the explicit factor is about -0.42 (oscillating but stable);
  // from phi 0.6 on, as in dense agglomerates, it is beyond -1.
  DenseBed b;
  b.phi = 0.62;
  ASSERT_LT(explicit_factor(b), -1.0);
  double u_explicit = 0.0, u_implicit = 0.0;
  EXPECT_FALSE(std::isfinite(run_dense_bed(b, false, 400, &u_explicit))) << "explicit drag should diverge";
  const double max_speed = run_dense_bed(b, true, 2000, &u_implicit);
  ASSERT_TRUE(std::isfinite(max_speed));
  const double u = steady_bed_velocity(b);
  EXPECT_NEAR(u_implicit / u, 1.0, 1e-3);
  EXPECT_LE(max_speed, u * 1.001);  // monotone here too (docs/gas-model.md says so)
}

// The pressure preconditioner's FFT plans: measured plans shipped as wisdom
// for the study's grid, FFTW_ESTIMATE elsewhere, and in either case a plan
// that does not depend on what the process planned before.
namespace {

GasSettings default_grid_settings() {
  GasSettings s;  // 18 x 72 x 18 cells of 0.008 / 18 m, the fluidized default
  s.dt = 1e-5;
  s.pressure_tol = 1e-9;
  s.mean_pressure_gradient = s.gravity * 2.0;
  return s;
}

std::vector<double> pressure_after_steps(const GasSettings& s, int steps) {
  GasSolver gas(s, moving_bump(s.grid, 0.0, 0.1).phi, Vec3{0.0, 0.1, 0.0});
  for (int n = 1; n <= steps; ++n) gas.step(moving_bump(s.grid, n * s.dt, 0.1));
  return gas.pressure();
}

}  // namespace

TEST(PressureFft, TheDefaultGridIsPlannedFromTheShippedWisdomAndAnOddGridIsNot) {
  EXPECT_TRUE(pressure_fft_from_shipped_wisdom(default_grid_settings().grid))
      << "solver/src/gas/pressure_fft_wisdom.inc does not apply on this machine (FFTW build or CPU differ): "
         "regenerate it with wetbed-bench fft-wisdom";
  GasGrid odd;
  odd.n[0] = 7;
  odd.n[1] = 21;
  odd.n[2] = 5;
  EXPECT_FALSE(pressure_fft_from_shipped_wisdom(odd));
}

TEST(PressureFft, ResultsDoNotDependOnWhatWasPlannedBefore) {
  const GasSettings s = default_grid_settings();
  const std::vector<double> first = pressure_after_steps(s, 3);
  // Plans for other grids and freshly measured wisdom in between.
  GasSettings other = s;
  other.grid.n[0] = 7;
  other.grid.n[1] = 21;
  other.grid.n[2] = 5;
  pressure_after_steps(other, 1);
  const std::string measured = measure_pressure_fft_wisdom({{4, 8, 4}});
  EXPECT_EQ(measured.rfind("(fftw-3", 0), 0u) << measured.substr(0, 80);
  const std::vector<double> again = pressure_after_steps(s, 3);
  ASSERT_EQ(first.size(), again.size());
  size_t differing = 0;
  for (size_t c = 0; c < first.size(); ++c) differing += first[c] != again[c];
  EXPECT_EQ(differing, 0u) << "cells whose pressure differs between two identical runs";
  double p_scale = 0.0;
  for (double p : first) p_scale = std::max(p_scale, std::abs(p));
  EXPECT_GT(p_scale, 0.0);  // the bump drives a pressure field: the comparison is not of zeros
}

// The default solve is matrix-free (StencilOperator, SpectralCg); the
// incomplete Cholesky and diagonal preconditioners run on the assembled
// matrix with Eigen's CG. The same steps must give the same pressure and
// velocity whichever is used, down to the solver tolerance: the stencil and
// the matrix are the same operator. Two grids, one for each way the
// preconditioner's FFT runs: 8 x 12 x 2 is split into planes and column
// blocks (and has a two-cell axis, whose two neighbours the matrix merges
// and the stencil counts both); 7 x 9 x 3 (7 * 9 not a multiple of 4) takes
// the single 3D plan.
namespace {

GasSettings bump_settings(int nx, int ny, int nz) {
  GasSettings s;
  s.grid.n[0] = nx;
  s.grid.n[1] = ny;
  s.grid.n[2] = nz;
  s.grid.h = 1e-3 / 8;
  s.dt = 1e-5;
  s.pressure_tol = 1e-13;
  s.pressure_max_iterations = 2000;
  s.mean_pressure_gradient = s.gravity * 2.0;
  return s;
}

std::pair<std::vector<double>, std::vector<double>> bump_steps(const GasSettings& s, PressurePreconditioner pc) {
  GasSettings t = s;
  t.preconditioner = pc;
  GasSolver gas(t, moving_bump(t.grid, 0.0, 0.1).phi, Vec3{0.0, 0.1, 0.0});
  for (int n = 1; n <= 5; ++n) gas.step(moving_bump(t.grid, n * t.dt, 0.1));
  return std::make_pair(gas.pressure(), gas.face_velocity(1));
}

}  // namespace

TEST(PressureOperator, MatrixFreeAndAssembledSolvesAgree) {
  for (const auto& n : {std::array<int, 3>{8, 12, 2}, std::array<int, 3>{7, 9, 3}}) {
    const GasSettings s = bump_settings(n[0], n[1], n[2]);
    const auto spectral = bump_steps(s, PressurePreconditioner::Spectral);
    for (const auto pc : {PressurePreconditioner::IncompleteCholesky, PressurePreconditioner::Diagonal}) {
      const auto other = bump_steps(s, pc);
      double p_scale = 0.0, p_diff = 0.0, u_diff = 0.0;
      for (size_t c = 0; c < spectral.first.size(); ++c) {
        p_scale = std::max(p_scale, std::abs(spectral.first[c]));
        p_diff = std::max(p_diff, std::abs(spectral.first[c] - other.first[c]));
        u_diff = std::max(u_diff, std::abs(spectral.second[c] - other.second[c]));
      }
      ASSERT_GT(p_scale, 0.0);
      // At pressure_tol 1e-13 the pressures differ by up to 4.6e-10 of their
      // largest value (the diagonal preconditioner on 8 x 12 x 2; a residual
      // of 1e-13 bounds the error only up to the condition number) and the
      // velocities by up to 2.9e-14 m/s (the pressure difference times dt /
      // rho_g over h): bounds 1e-9 and 1e-12 m/s.
      EXPECT_LT(p_diff, 1e-9 * p_scale) << n[0] << "x" << n[1] << "x" << n[2] << ", preconditioner " << static_cast<int>(pc);
      EXPECT_LT(u_diff, 1e-12) << n[0] << "x" << n[1] << "x" << n[2] << ", preconditioner " << static_cast<int>(pc);
    }
  }
}

// The pressure solve shares its vector passes, its dot products and its
// FFT pieces out among the threads in pieces fixed by the grid alone, so
// one and two threads must give the same bits, on the split FFT (8 x 14 x 6:
// 6 planes, 70 columns in 8 blocks of 8 and a tail block of 6 with a plan of
// its own) and on the 3D plan (7 x 9 x 3).
TEST(PressureOperator, TheSpectralSolveDoesNotDependOnTheThreadCount) {
  for (const auto& n : {std::array<int, 3>{8, 14, 6}, std::array<int, 3>{7, 9, 3}}) {
    GasSettings s = bump_settings(n[0], n[1], n[2]);
    s.pressure_tol = 1e-10;
    omp_set_num_threads(1);
    const auto one = bump_steps(s, PressurePreconditioner::Spectral);
    omp_set_num_threads(2);
    const auto two = bump_steps(s, PressurePreconditioner::Spectral);
    // The rows, sum chunks, FFT pieces and vector loops are cut by measured
    // thread speeds (wetbed/load_balance.hpp): lopsided cuts, the same bits.
    wetbed::set_fixed_thread_shares({0.8, 0.2});
    const auto lopsided = bump_steps(s, PressurePreconditioner::Spectral);
    wetbed::set_fixed_thread_shares({});
    omp_set_num_threads(1);
    double p_scale = 0.0;
    for (double p : one.first) p_scale = std::max(p_scale, std::abs(p));
    EXPECT_GT(p_scale, 0.0);
    EXPECT_EQ(one.first, two.first) << n[0] << "x" << n[1] << "x" << n[2];
    EXPECT_EQ(one.second, two.second) << n[0] << "x" << n[1] << "x" << n[2];
    EXPECT_EQ(one.first, lopsided.first) << n[0] << "x" << n[1] << "x" << n[2] << ", thread 0's share 0.8";
    EXPECT_EQ(one.second, lopsided.second) << n[0] << "x" << n[1] << "x" << n[2] << ", thread 0's share 0.8";
  }
}
