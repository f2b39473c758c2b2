// The loop of the gas presets (sedimentation, fluidized): coupled steps,
// time-series samples, progress, checkpoints and restart.
#include <omp.h>

#include <chrono>
#include <cmath>

#include "run_common.hpp"
#include "wetbed/checkpoint.hpp"
#include "wetbed/errors.hpp"
#include "wetbed/presets.hpp"
#include "wetbed/run.hpp"

namespace wetbed {
namespace {

using Clock = std::chrono::steady_clock;

// Scenes match for a restart when they differ at most in t_end (a run may be
// extended).
std::string without_t_end(const std::string& toml) {
  std::string out;
  size_t pos = 0;
  while (pos < toml.size()) {
    size_t end = toml.find('\n', pos);
    if (end == std::string::npos) end = toml.size();
    const std::string line = toml.substr(pos, end - pos);
    if (line.rfind("t_end = ", 0) != 0) out += line + "\n";
    pos = end + 1;
  }
  return out;
}

Vec3 initial_gas_velocity(const Scene& sc) {
  if (sc.preset != Preset::Fluidized) return Vec3{};
  // Gas at the homogeneous-suspension slip of the domain phi (physics.md section 3).
  const GasProperties gp{sc.real("rho_g"), sc.real("mu_g")};
  const double dp = sc.real("dp"), rho_p = sc.real("rho_p"), g = sc.real("g");
  const Vec3 box{sc.real("Lx"), sc.real("Ly"), sc.real("Lz")};
  const double phi =
      static_cast<double>(particle_count_for(sc.real("phi"), box, dp)) * sc.material().volume() / (box.x * box.y * box.z);
  const double slip = sc.text("drag_law") == "beetstra" ? homogeneous_slip<BeetstraDrag>(phi, dp, rho_p, g, gp)
                                                        : homogeneous_slip<WenYuDrag>(phi, dp, rho_p, g, gp);
  return {0.0, slip, 0.0};
}

void sample(TimeSeries& ts, const CfdDem& sim, double dp, double v_t) {
  const CoupledDiagnostics d = sim.diagnostics();
  ts.append(sim.time(), d.dem, dp);
  ts.append_gas(d, sim.last_gas_report(), v_t);
}

}  // namespace

RunResult run_coupled_scene(const Scene& scene, const RunOptions& opt) {
  check_time_step(scene);
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  RunResult res;
  res.scene = scene;
  const auto t0 = Clock::now();
  CfdDemSettings cs = scene.cfd_dem_settings();
  cs.initial_gas_velocity = initial_gas_velocity(scene);
  CfdDem sim(cs, initial_state(scene));
  const double dp = cs.dem.material.dp;
  const double v_t = scene.terminal_velocity();
  const double t_end = scene.real("t_end");
  const int64_t total = std::llround(t_end / cs.gas.dt);
  const int64_t every = scene.integer("output_every") / sim.substeps();
  const std::string scene_toml = scene.to_toml();

  if (!opt.restart_path.empty()) {
    const Checkpoint cp = read_checkpoint(opt.restart_path);
    if (without_t_end(cp.scene_toml) != without_t_end(scene_toml))
      throw SceneError(opt.restart_path + ": the checkpoint belongs to another scene (only t_end may differ)");
    if (cp.solver_version != solver_version())
      throw SolverError(opt.restart_path + ": written by solver " + cp.solver_version + ", this is " +
                        solver_version() + "; restart with the same version");
    sim.load_state(cp.state);
    res.timeseries.load(cp.state);
  } else {
    sample(res.timeseries, sim, dp, v_t);
  }

  const auto checkpoint = [&] {
    if (opt.checkpoint_path.empty()) return;
    StateBlobs b = sim.save_state();
    res.timeseries.save(b);
    write_checkpoint(opt.checkpoint_path, scene_toml, b);
  };
  auto last_report = Clock::now(), last_checkpoint = Clock::now();
  std::string stop = "t_end";
  int64_t steps_here = 0;
  const auto progress = [&](double wall) {
    opt.progress({sim.time(), t_end, sim.dem().steps_done(), wall, sim.dem().particle_count()});
  };
  while (sim.gas_steps() < total) {
    sim.step(1);
    ++steps_here;
    if (sim.gas_steps() % every == 0 || sim.gas_steps() == total) sample(res.timeseries, sim, dp, v_t);
    const auto now = Clock::now();
    if (opt.progress && std::chrono::duration<double>(now - last_report).count() >= opt.progress_interval_s) {
      last_report = now;
      progress(std::chrono::duration<double>(now - t0).count());
    }
    const bool stop_now = (opt.stop_requested && opt.stop_requested()) ||
                          (opt.stop_after_gas_steps >= 0 && steps_here >= opt.stop_after_gas_steps);
    const bool timer = opt.checkpoint_interval_s > 0.0 &&
                       std::chrono::duration<double>(now - last_checkpoint).count() >= opt.checkpoint_interval_s;
    if (stop_now || timer || (opt.checkpoint_requested && opt.checkpoint_requested())) {
      checkpoint();
      last_checkpoint = Clock::now();
    }
    if (stop_now && sim.gas_steps() < total) {
      stop = "interrupted";
      res.interrupted = true;
      break;
    }
  }
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  if (opt.progress) progress(wall);

  res.final_state = sim.dem().snapshot();
  Summary& s = res.summary;
  record_common(s, scene, sim.dem(), wall, stop);
  const TimeSeries& ts = res.timeseries;
  const double n = static_cast<double>(sim.dem().particle_count());
  record_end_state(s, ts, n);
  const GasGrid& g = cs.gas.grid;
  const Vec3 box = g.box();
  s.set("t_end_s", sim.time(), "s", "simulated time reached");
  s.set("v_t", v_t, "m/s", "single-particle terminal velocity of the scene's drag law (phi = 0)");
  s.set("slip_over_vt_final", ts.slip_over_vt.back(), "1", "vertical slip over v_t at the last sample");
  s.set("phi_actual", n * cs.dem.material.volume() / (box.x * box.y * box.z), "1",
        "solids fraction of the particles placed, N_p V_p / V_box");
  s.set("mean_pressure_gradient", sim.mean_pressure_gradient_y(), "Pa/m",
        "vertical mean pressure gradient G_y (rho_mix g; rho_g g for one-way coupling)");
  s.set("gas_cells", g.cells(), "1", "fluid cells Nx Ny Nz");
  s.set("cell_size_over_dp", g.h / dp, "1", "fluid cell edge over dp");
  s.set("substeps", int64_t{sim.substeps()}, "1", "particle steps per gas step, dt_g / dt_p");
  s.set("gas_steps", sim.gas_steps(), "1", "gas steps done");
  s.set("seconds_dem", sim.seconds_dem(), "s", "wall time in the DEM sub-steps (this process)");
  s.set("seconds_gas", sim.seconds_gas(), "s", "wall time in the gas solver (this process)");
  s.set("seconds_coupling", sim.seconds_coupling(), "s", "wall time in deposition and interpolation (this process)");
  double iters = 0.0;
  for (int64_t it : ts.pressure_iterations) iters += static_cast<double>(it);
  s.set("pressure_iterations_mean", ts.pressure_iterations.empty() ? 0.0 : iters / ts.pressure_iterations.size(), "1",
        "mean CG iterations of the sampled gas steps");
  return res;
}

}  // namespace wetbed
