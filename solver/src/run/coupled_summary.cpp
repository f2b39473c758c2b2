#include "run/coupled_summary.hpp"

#include <algorithm>

namespace wetbed {

void record_gas_run(Summary& s, const CfdDem& sim, const CfdDemSettings& cs, const TimeSeries& ts, double v_t) {
  const double n = static_cast<double>(sim.dem().particle_count());
  const GasGrid& g = cs.gas.grid;
  const Vec3 box = g.box();
  s.set("v_t", v_t, "m/s", "single-particle terminal velocity of the scene's drag law (phi = 0)");
  s.set("slip_over_vt_final", ts.slip_over_vt.back(), "1", "vertical slip over v_t at the last sample");
  s.set("phi_actual", n * cs.dem.material.volume() / (box.x * box.y * box.z), "1",
        "solids fraction of the particles placed, N_p V_p / V_box");
  s.set("mean_pressure_gradient", sim.mean_pressure_gradient_y(), "Pa/m",
        "vertical mean pressure gradient G_y (rho_mix g; rho_g g for one-way coupling)");
  s.set("gas_cells", g.cells(), "1", "fluid cells Nx Ny Nz");
  s.set("cell_size_over_dp", g.h / cs.dem.material.dp, "1", "fluid cell edge over dp");
  s.set("substeps", int64_t{sim.substeps()}, "1", "particle steps per gas step, dt_g / dt_p");
  s.set("gas_steps", sim.gas_steps(), "1", "gas steps done");
}

void record_phase_seconds(Summary& s, const CfdDem& sim) {
  s.set("seconds_dem", sim.seconds_dem(), "s", "wall time in the DEM sub-steps (this process)");
  s.set("seconds_gas", sim.seconds_gas(), "s", "wall time in the gas solver (this process)");
  s.set("seconds_coupling", sim.seconds_coupling(), "s", "wall time in deposition and interpolation (this process)");
  // Where the gas and coupling time went (the parts add up to the two above).
  const GasPhaseSeconds& gas_phases = sim.gas().phase_seconds();
  s.set("seconds_gas_explicit", gas_phases.explicit_terms, "s",
        "of seconds_gas: void fraction, face fluxes, advection and viscous terms");
  s.set("seconds_gas_predictor", gas_phases.predictor, "s",
        "of seconds_gas: predicted velocity with the implicit drag, pressure coefficients");
  s.set("seconds_gas_pressure", gas_phases.pressure, "s", "of seconds_gas: pressure right-hand side and solve");
  s.set("seconds_gas_projection", gas_phases.projection, "s",
        "of seconds_gas: projection, continuity residual, next face fluxes, cell state for the particles");
  const CouplingPhaseSeconds& coupling_phases = sim.coupling_phase_seconds();
  s.set("seconds_deposit", coupling_phases.deposit, "s",
        "of seconds_coupling: kernel places, scatter of phi, beta and drag into the chunk grids");
  s.set("seconds_deposit_sums", coupling_phases.deposit_sums, "s", "of seconds_coupling: chunk grids summed per cell");
  s.set("seconds_gather", coupling_phases.gather, "s",
        "of seconds_coupling: pressure and drag kicks, interpolation to the particles, drag law");
}

void record_averaging_window(Summary& s, const AveragingWindow& w) {
  const SteadyStats& st = w.slip;
  s.set("steady", int64_t{st.steady ? 1 : 0}, "1",
        "1 when the end of the start-up transient was detected (MSER-5) with enough samples after it");
  s.set("steady_start_s", w.start_time, "s",
        "start of the averaging window: the detected end of the transient (or half the run when not steady)");
  s.set("slip_over_vt_mean", w.slip_over_vt.mean, "1", "mean vertical slip over v_t in the averaging window");
  s.set("slip_over_vt_std", w.slip_over_vt.std, "1",
        "temporal standard deviation of slip / v_t in the window (the study's error bars)");
  s.set("slip_over_vt_sem", st.steady ? st.sem : 0.0, "1",
        "standard error of the mean slip / v_t, autocorrelation accounted for by batch means (0 when not steady)");
  s.set("sem_batches", st.batches, "1", "batch means behind slip_over_vt_sem");
  s.set("slip_over_vt_slope", st.steady ? st.slope : 0.0, "1/s",
        "trend of slip / v_t over the window: least-squares slope of its batch means (0 when not steady)");
  s.set("slip_over_vt_slope_sem", st.steady ? st.slope_sem : 0.0, "1/s",
        "standard error of slip_over_vt_slope (0 when not steady)");
  s.set("slip_drifting", int64_t{st.drifting ? 1 : 0}, "1",
        "1 when the slope differs from 0 by more than its 95 % Student-t bound: the mean still moved over the "
        "window; a drifting run is not stopped by sem_tol");
  s.set("Z_mean", w.bridges_per_particle.mean, "1", "bridges per particle 2 N_b / N_p, mean over the window");
  s.set("Z_std", w.bridges_per_particle.std, "1", "temporal standard deviation of Z over the window");
}

void record_agglomerates(Summary& s, const AgglomerateWindow& agg) {
  s.set("agglomerate_mean_size", agg.mean_size, "1",
        "mean agglomerate size sum n_i / m (bridged particles only), averaged over the window's samples "
        "(the last sample when none fell in the window)");
  s.set("agglomerate_weighted_size", agg.weighted_size, "1",
        "weighted agglomerate size sum n_i^2 / sum n_i, averaged over the window's samples "
        "(the last sample when none fell in the window)");
  s.set("agglomerate_samples", agg.samples, "1",
        "agglomerate samples averaged (spaced agglomerate_every; 1, the last, when none fell in the window)");
  s.set("largest_spans_width", int64_t{agg.largest_spans_width ? 1 : 0}, "1",
        "1 when the largest agglomerate spanned the box width (x or z: connected to its own image) in the window "
        "(or in the last sample when none fell in it); docs/model.md's domain-limited test");
  s.set("domain_limited", int64_t{agg.domain_limited ? 1 : 0}, "1",
        "1 when an agglomerate spanned the periodic box (connected to its own image) in the window "
        "(or in the last sample when none fell in it)");
}

void record_gas_solver(Summary& s, const TimeSeries& ts) {
  double iters = 0.0;
  for (int64_t it : ts.pressure_iterations) iters += static_cast<double>(it);
  s.set("pressure_iterations_mean", ts.pressure_iterations.empty() ? 0.0 : iters / ts.pressure_iterations.size(), "1",
        "mean CG iterations of the sampled gas steps");
  // -1 when some samples were not recorded (resumed from an older build's checkpoint).
  int64_t clamped_max = 0;
  bool unrecorded = false;
  for (int64_t c : ts.phi_clamped_cells) {
    clamped_max = std::max(clamped_max, c);
    unrecorded = unrecorded || c < 0;
  }
  s.set("phi_clamped_cells_max", unrecorded ? int64_t{-1} : clamped_max, "1",
        "most cells clamped to phi_max in one sampled gas step (0: phi_max was never reached in a sample; -1: not "
        "recorded for every sample)");
}

}  // namespace wetbed
