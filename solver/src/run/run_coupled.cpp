// The loop of the gas presets (sedimentation, fluidized): coupled steps,
// time-series samples, progress, checkpoints and restart.
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <type_traits>

#include "run/coupled_summary.hpp"
#include "run/run_common.hpp"
#include "wetbed/analysis/agglomerates.hpp"
#include "wetbed/analysis/averaging_window.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/sha256.hpp"
#include "wetbed/analysis/steady_state.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/run/run.hpp"

namespace wetbed {
namespace {

using Clock = std::chrono::steady_clock;

Vec3 initial_gas_velocity(const Scene& sc, double drag_correction) {
  if (sc.preset != Preset::Fluidized) return Vec3{};
  // Gas at the homogeneous-suspension slip of the domain phi (docs/model.md section 3).
  const GasProperties gp{sc.real("rho_g"), sc.real("mu_g")};
  const double dp = sc.real("dp"), rho_p = sc.real("rho_p"), g = sc.real("g");
  const Vec3 box{sc.real("Lx"), sc.real("Ly"), sc.real("Lz")};
  const double phi =
      static_cast<double>(particle_count_for(sc.real("phi"), box, dp)) * sc.material().volume() / (box.x * box.y * box.z);
  // With a coarse-grid correction the particles feel factor x the law's drag
  // (CfdDem: drag_correction H_dry(phi)), and the balance is where that drag
  // is their buoyant weight.
  const double corrected = drag_correction * dry_filtered_drag_correction(phi);
  const double factor = corrected > 0.0 ? corrected : 1.0;
  const double slip = with_drag_law(sc.drag_law(), [&](auto law) {
    return homogeneous_slip<decltype(law)>(phi, dp, rho_p, g, gp, factor);
  });
  return {0.0, slip, 0.0};
}

// A sample at the run's simulated time t.
void sample(TimeSeries& ts, const CfdDem& sim, double t, double dp, double v_t) {
  const CoupledDiagnostics d = sim.diagnostics();
  ts.append(t, d.dem, dp);
  ts.append_gas(d, sim.last_gas_report(), v_t);
}

// Gas steps between events every `seconds` of simulated time (0: never).
int64_t period_in_gas_steps(double seconds, double dt_g) {
  return seconds > 0.0 ? std::max<int64_t>(1, std::llround(seconds / dt_g)) : 0;
}

Snapshot take_snapshot(const CfdDem& sim, double t) {
  Snapshot s;
  s.time = t;
  const ParticleSnapshot p = sim.dem().snapshot();
  s.position = p.position;
  s.velocity = p.velocity;
  s.bridge_count.assign(p.position.size(), 0);
  for (const BridgePair& b : sim.dem().bridge_list()) {
    s.bridge_a.push_back(b.a);
    s.bridge_b.push_back(b.b);
    s.bridge_volume.push_back(b.volume);
    ++s.bridge_count[static_cast<size_t>(b.a)];
    ++s.bridge_count[static_cast<size_t>(b.b)];
  }
  const GasGrid& g = sim.gas().grid();
  for (int d = 0; d < 3; ++d) s.cells[d] = g.n[d];
  s.cell_size = g.h;
  for (const GasCellState& c : sim.gas().cell_state()) {
    s.phi.push_back(c.phi);
    s.gas_velocity.push_back(c.velocity);
  }
  s.pressure = sim.gas().pressure();
  return s;
}

// The analysis samples taken so far, as checkpoint items (one list for
// saving and loading). Counts come first so that loading can size the lists.
template <class Archive, class Fd, class Ag, class Snaps>
void visit_samples(Archive& ar, Fd& fd, Ag& ag, Snaps& snaps) {
  ar.items("an/agglomerates", ag);
  int64_t nfd = static_cast<int64_t>(fd.size()), nsnap = static_cast<int64_t>(snaps.size());
  ar.value("an/filtered_count", nfd);
  ar.value("an/snapshot_count", nsnap);
  if constexpr (!std::is_const_v<Fd>) {
    fd.resize(static_cast<size_t>(nfd));
    snaps.resize(static_cast<size_t>(nsnap));
  }
  for (size_t k = 0; k < fd.size(); ++k) {
    auto& f = fd[k];
    const std::string p = "an/fd" + std::to_string(k) + "/";
    ar.value(p + "time", f.time);
    ar.items(p + "numerator", f.numerator);
    ar.items(p + "slip", f.slip);
    ar.items(p + "micro", f.micro);
    ar.items(p + "phi", f.phi);
    ar.items(p + "count", f.count);
    ar.items(p + "near_zero", f.near_zero);
    ar.optional_items(p + "ratio_sum", f.ratio_sum);
    ar.optional_items(p + "ratio_count", f.ratio_count);
  }
  for (size_t k = 0; k < snaps.size(); ++k) {
    auto& s = snaps[k];
    const std::string p = "an/snap" + std::to_string(k) + "/";
    ar.value(p + "time", s.time);
    ar.items(p + "position", s.position);
    ar.items(p + "velocity", s.velocity);
    ar.items(p + "bridge_count", s.bridge_count);
    ar.items(p + "bridge_a", s.bridge_a);
    ar.items(p + "bridge_b", s.bridge_b);
    ar.items(p + "bridge_volume", s.bridge_volume);
    for (int d = 0; d < 3; ++d) ar.value(p + "cells" + std::to_string(d), s.cells[d]);
    ar.value(p + "cell_size", s.cell_size);
    ar.items(p + "phi", s.phi);
    ar.items(p + "gas_velocity", s.gas_velocity);
    ar.items(p + "pressure", s.pressure);
  }
}

void save_samples(StateBlobs& b, const std::vector<FilteredDragSample>& fd, const std::vector<AgglomerateSample>& ag,
                  const std::vector<Snapshot>& snaps) {
  SaveArchive ar{b};
  visit_samples(ar, fd, ag, snaps);
}

void load_samples(const StateBlobs& b, std::vector<FilteredDragSample>& fd, std::vector<AgglomerateSample>& ag,
                  std::vector<Snapshot>& snaps) {
  LoadArchive ar{b};
  visit_samples(ar, fd, ag, snaps);
}

// The Favre-averaged gas velocity of a checkpoint's gas (its gas/ items on
// the grid of its scene).
Vec3 checkpoint_gas_velocity(const Checkpoint& cp, const std::string& path) {
  const GasSettings gs = parse_scene(cp.scene_toml, path + " (the checkpoint's scene)").cfd_dem_settings().gas;
  GasSolver gas(gs, std::vector<double>(static_cast<size_t>(gs.grid.cells()), 0.0), Vec3{});
  StateBlobs items;
  for (const auto& [name, bytes] : cp.state.items)
    if (name.rfind("gas/", 0) == 0) items.items.emplace_back(name.substr(4), bytes);
  gas.load_state(items);
  return gas.favre_velocity();
}

// A branch (docs/model.md, "Branching a run"): the checkpoint's state, its
// step counts those of the new dt_g and dt_p at its time, loaded into sim;
// with a new grid the gas starts afresh from the particles.
void load_branch(CfdDem& sim, const CfdDemSettings& cs, const RunOptions& opt, RestartFrom& from,
                 BranchRecord& branch) {
  Checkpoint& cp = from.cp;
  branch.branch(cp, opt.restart_label.empty() ? opt.restart_path : opt.restart_label, from.plan);
  const auto [gas_steps, origin] = steps_at(branch.point.time_s, cs.gas.dt);
  branch.time_origin = origin;
  StateBlobs& st = cp.state;
  const int64_t dem_steps = gas_steps * sim.substeps();
  st.set_value<int64_t>("gas_steps", gas_steps);
  st.set_value<int64_t>("gas/steps", gas_steps);
  st.set_value<int64_t>("dem/steps", dem_steps);
  st.set_value<double>("dem/time", static_cast<double>(dem_steps) * cs.dem.dt);
  // Adams-Bashforth's previous explicit terms belong to the old dt_g: the
  // first step after the branch is a forward Euler step, as a run's first.
  if (from.plan.changed("dt_g")) st.set_value<int>("gas/have_prev", 0);
  if (from.plan.grid_changed()) {
    sim.load_particle_state(st, checkpoint_gas_velocity(cp, opt.restart_path));
  } else {
    sim.load_state(st);
    sim.refresh_coupling();  // the drag and start offsets with the new dt_p and drag_correction
  }
}

}  // namespace

RunResult run_coupled_scene(const Scene& scene, const RunOptions& opt) {
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  RunResult res;
  res.scene = scene;
  const auto t0 = Clock::now();
  CfdDemSettings cs = scene.cfd_dem_settings();
  cs.initial_gas_velocity = initial_gas_velocity(scene, cs.drag_correction);
  CfdDem sim(cs, initial_state(scene));
  const double dp = cs.dem.material.dp;
  const double v_t = scene.terminal_velocity();
  const double t_end = scene.real("t_end");
  int64_t total = std::llround(t_end / cs.gas.dt);
  const int64_t every = scene.integer("output_every") / sim.substeps();
  const std::string scene_toml = scene.to_toml();
  const double sem_tol = scene.real("sem_tol");
  const double sem_min_time = scene.real("sem_min_time");
  FilteredDragSettings fd_settings;
  fd_settings.filter_cells = scene.filter_cells();
  fd_settings.bin_width = scene.real("filter_phi_bin");
  // The bins reach the scene's clamp (filtered phi cannot exceed it), so
  // that no phi above 0.65 is counted in the 0.65 bin.
  fd_settings.phi_max = std::max(fd_settings.phi_max, scene.real("phi_max"));
  FilteredDragLaw fd_law{cs.drag, GasProperties{cs.gas.rho_g, cs.gas.mu_g}, dp};
  const bool filtering = !fd_settings.filter_cells.empty() && sim.dem().particle_count() > 0 &&
                         cs.coupling == CouplingMode::TwoWay;
  const int64_t filter_period = filtering ? period_in_gas_steps(scene.real("filter_every"), cs.gas.dt) : 0;
  const double relaxation_time = v_t / scene.real("g");
  const int64_t agglomerate_period = period_in_gas_steps(
      scene.real("agglomerate_every") > 0.0 ? scene.real("agglomerate_every") : relaxation_time, cs.gas.dt);
  const int64_t snapshot_period = period_in_gas_steps(scene.real("snapshot_every"), cs.gas.dt);
  std::vector<FilteredDragSample> fd_samples;
  std::vector<AgglomerateSample> agglomerate_samples;
  std::vector<Snapshot> snapshots;
  const Vec3 box_m = cs.gas.grid.box();
  BranchRecord branch;
  // The run's simulated time (the step counts start at the time origin).
  const auto now = [&] { return branch.time_origin + sim.time(); };
  const auto sample_agglomerates = [&] {
    const ParticleSnapshot p = sim.dem().snapshot();
    agglomerate_samples.push_back(
        {now(), analyse_agglomerates(sim.dem().particle_count(), sim.dem().bridge_list(), p.position, box_m)});
  };

  BuildProvenance provenance;
  if (!opt.restart_path.empty()) {
    RestartFrom from = read_restart(opt, scene_toml);
    const Checkpoint& cp = from.cp;
    provenance.from_checkpoint(cp);
    try {
      if (from.plan.branches()) {
        load_branch(sim, cs, opt, from, branch);
        total = steps_to(t_end, branch.time_origin, cs.gas.dt);
      } else {
        branch.load(cp.state);
        sim.load_state(cp.state);
      }
      res.timeseries.load(cp.state);
      load_samples(cp.state, fd_samples, agglomerate_samples, snapshots);
      // Filtered-drag samples of another grid or filter set do not add up
      // with this run's: the analysis starts again at the branch.
      if (from.plan.filters_changed()) fd_samples.clear();
    } catch (const std::exception& e) {
      throw UnusableCheckpoint(opt.restart_path + ": its state does not fit this solver (" + e.what() + ")");
    }
  } else {
    sample(res.timeseries, sim, now(), dp, v_t);
  }

  const auto checkpoint = [&] {
    if (opt.checkpoint_path.empty()) return;
    StateBlobs b = sim.save_state();
    res.timeseries.save(b);
    provenance.save(b);
    branch.save(b, scene_toml, now());
    save_samples(b, fd_samples, agglomerate_samples, snapshots);
    write_checkpoint(opt.checkpoint_path, scene_toml, b);
    if (opt.checkpoint_written) opt.checkpoint_written(opt.checkpoint_path, now());
  };
  auto last_report = Clock::now(), last_checkpoint = Clock::now();
  std::string stop = "t_end";
  int64_t steps_here = 0;
  const auto progress = [&](double wall) {
    Progress p{now(), t_end, sim.dem().steps_done(), wall, sim.dem().particle_count()};
    const TimeSeries& ts = res.timeseries;
    if (!ts.slip_over_vt.empty()) {
      p.has_slip = true;
      p.slip_over_vt = ts.slip_over_vt.back();
      const SteadyStats st = analyse_steady_state(ts.time, ts.slip_over_vt);
      p.steady = st.steady;
      if (st.steady) p.slip_over_vt_sem = st.sem;
    }
    opt.progress(p);
  };
  while (sim.gas_steps() < total) {
    sim.step(1);
    ++steps_here;
    const int64_t gs = sim.gas_steps();
    bool steady_enough = false;
    if (gs % every == 0 || gs == total) {
      sample(res.timeseries, sim, now(), dp, v_t);
      if (sem_tol > 0.0 && now() >= sem_min_time) {
        const SteadyStats st = analyse_steady_state(res.timeseries.time, res.timeseries.slip_over_vt);
        // A mean that still moves is not steady enough however small its SEM.
        steady_enough = st.steady && !st.drifting && st.sem < sem_tol;
      }
    }
    if (filter_period > 0 && gs % filter_period == 0)
      fd_samples.push_back(sample_filtered_drag(filtered_drag_particles(sim), cs.gas.grid, sim.gas().cell_state(),
                                                fd_law, fd_settings, now()));
    if (agglomerate_period > 0 && gs % agglomerate_period == 0) sample_agglomerates();
    if (snapshot_period > 0 && gs % snapshot_period == 0) snapshots.push_back(take_snapshot(sim, now()));
    if (steady_enough) {
      stop = "sem_tol";
      break;
    }
    const auto now = Clock::now();
    if (opt.progress && std::chrono::duration<double>(now - last_report).count() >= opt.progress_interval_s) {
      last_report = now;
      progress(std::chrono::duration<double>(now - t0).count());
    }
    const bool stop_now = (opt.stop_requested && opt.stop_requested()) ||
                          (opt.stop_after_gas_steps >= 0 && steps_here >= opt.stop_after_gas_steps);
    checkpoint_if_due(opt, stop_now, last_checkpoint, checkpoint);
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
  provenance.record(s);
  branch.record(s, scene_toml);
  const TimeSeries& ts = res.timeseries;
  const double n = static_cast<double>(sim.dem().particle_count());
  record_end_state(s, ts, n);
  s.set("t_end_s", now(), "s", "simulated time reached");
  record_gas_run(s, sim, cs, ts, v_t);
  record_phase_seconds(s, sim);
  const AveragingWindow window = averaging_window(ts.time, ts.slip_over_vt, ts.bridges, n);
  record_averaging_window(s, window);
  record_agglomerates(s, average_agglomerates(agglomerate_samples, window.start_time));
  if (filtering) {
    res.has_filtered_drag = true;
    res.filtered_drag = reduce_filtered_drag(fd_samples, window.start_time, fd_settings, cs.gas.grid, dp);
    s.set("filtered_drag_snapshots", res.filtered_drag.snapshots, "1", "filtered-drag samples in the window");
  }
  res.snapshots = std::move(snapshots);
  record_gas_solver(s, ts);
  return res;
}

}  // namespace wetbed
