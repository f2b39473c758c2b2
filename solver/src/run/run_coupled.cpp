// The loop of the gas presets (sedimentation, fluidized): coupled steps and
// their samples, as the Work of the run skeleton (run_common.hpp), which
// adds progress, checkpoints and restarts.
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <type_traits>

#include "run/coupled_summary.hpp"
#include "run/run_common.hpp"
#include "wetbed/analysis/agglomerates.hpp"
#include "wetbed/analysis/averaging_window.hpp"
#include "wetbed/analysis/filtered_drag.hpp"
#include "wetbed/analysis/steady_state.hpp"
#include "wetbed/coupling/drag.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/presets.hpp"

namespace wetbed {
namespace {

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

// The coupled run's settings: the scene's, with the gas started at the
// homogeneous slip for a fluidized bed.
CfdDemSettings coupled_settings(const Scene& scene) {
  CfdDemSettings cs = scene.cfd_dem_settings();
  cs.initial_gas_velocity = initial_gas_velocity(scene, cs.drag_correction);
  return cs;
}

// The filtered-drag settings of a scene.
FilteredDragSettings filtered_drag_settings(const Scene& scene) {
  FilteredDragSettings fd;
  fd.filter_cells = scene.filter_cells();
  fd.bin_width = scene.real("filter_phi_bin");
  // The bins reach the scene's clamp (filtered phi cannot exceed it), so
  // that no phi above 0.65 is counted in the 0.65 bin.
  fd.phi_max = std::max(fd.phi_max, scene.real("phi_max"));
  return fd;
}

// The gas presets' steps, the Work of RunSkeleton::run: one gas step (its
// particle sub-steps included) at a time, with the time-series samples and
// the analysis samples (filtered drag, agglomerates, snapshots) on their
// periods. A checkpoint holds the coupled state, the time series and the
// analysis samples so far.
class CoupledRun {
 public:
  CoupledRun(const Scene& scene, RunSkeleton& skeleton, TimeSeries& ts)
      : cs_(coupled_settings(scene)),
        sim_(cs_, initial_state(scene)),
        skeleton_(skeleton),
        ts_(ts),
        dp_(cs_.dem.material.dp),
        v_t_(scene.terminal_velocity()),
        t_end_(scene.real("t_end")),
        total_(std::llround(t_end_ / cs_.gas.dt)),
        every_(scene.integer("output_every") / sim_.substeps()),
        sem_tol_(scene.real("sem_tol")),
        sem_min_time_(scene.real("sem_min_time")),
        fd_settings_(filtered_drag_settings(scene)),
        fd_law_{cs_.drag, GasProperties{cs_.gas.rho_g, cs_.gas.mu_g}, dp_},
        filtering_(!fd_settings_.filter_cells.empty() && sim_.dem().particle_count() > 0 &&
                   cs_.coupling == CouplingMode::TwoWay),
        filter_period_(filtering_ ? period_in_gas_steps(scene.real("filter_every"), cs_.gas.dt) : 0),
        // Agglomerates by default once per particle relaxation time v_t / g.
        agglomerate_period_(period_in_gas_steps(
            scene.real("agglomerate_every") > 0.0 ? scene.real("agglomerate_every") : v_t_ / scene.real("g"),
            cs_.gas.dt)),
        snapshot_period_(period_in_gas_steps(scene.real("snapshot_every"), cs_.gas.dt)) {}

  // A restart's state; a branch's (docs/model.md, "Branching a run") at the
  // step counts of the new dt_g and dt_p at its time. Filtered-drag samples
  // of another grid or filter set do not add up with this run's: the
  // analysis starts again at the branch.
  void load(RestartFrom& from) {
    if (from.plan.branches()) {
      load_branch(from);
      total_ = steps_to(t_end_, skeleton_.time_origin(), cs_.gas.dt);
    } else {
      sim_.load_state(from.cp.state);
    }
    ts_.load(from.cp.state);
    load_samples(from.cp.state, fd_samples_, agglomerate_samples_, snapshots_);
    if (from.plan.filters_changed()) fd_samples_.clear();
  }
  void first_sample() { sample(); }

  bool finished() const { return sim_.gas_steps() >= total_; }
  // The run's simulated time (the step counts start at the time origin).
  double time() const { return skeleton_.time_origin() + sim_.time(); }

  StepDone step() {
    sim_.step(1);
    const int64_t gs = sim_.gas_steps();
    bool steady = false;
    if (gs % every_ == 0 || gs == total_) {
      sample();
      steady = steady_enough();
    }
    if (filter_period_ > 0 && gs % filter_period_ == 0)
      fd_samples_.push_back(sample_filtered_drag(filtered_drag_particles(sim_), cs_.gas.grid, sim_.gas().cell_state(),
                                                 fd_law_, fd_settings_, time()));
    if (agglomerate_period_ > 0 && gs % agglomerate_period_ == 0) sample_agglomerates();
    if (snapshot_period_ > 0 && gs % snapshot_period_ == 0) snapshots_.push_back(take_snapshot(sim_, time()));
    return {1, steady ? "sem_tol" : nullptr};
  }

  Progress progress(double wall_seconds) const {
    Progress p{time(), t_end_, sim_.dem().steps_done(), wall_seconds, sim_.dem().particle_count()};
    if (!ts_.slip_over_vt.empty()) {
      p.has_slip = true;
      p.slip_over_vt = ts_.slip_over_vt.back();
      const SteadyStats st = analyse_steady_state(ts_.time, ts_.slip_over_vt);
      p.steady = st.steady;
      if (st.steady) p.slip_over_vt_sem = st.sem;
    }
    return p;
  }

  StateBlobs checkpoint_state() const {
    StateBlobs b = sim_.save_state();
    ts_.save(b);
    save_samples(b, fd_samples_, agglomerate_samples_, snapshots_);
    return b;
  }

  const CfdDem& sim() const { return sim_; }

  // The coupled entries of the summary, after the skeleton's, and the
  // analysis results over the averaging window.
  void report(RunResult& res) {
    Summary& s = res.summary;
    record_gas_run(s, sim_, cs_, ts_, v_t_);
    record_phase_seconds(s, sim_);
    const AveragingWindow window =
        averaging_window(ts_.time, ts_.slip_over_vt, ts_.bridges, static_cast<double>(sim_.dem().particle_count()));
    record_averaging_window(s, window);
    record_agglomerates(s, average_agglomerates(agglomerate_samples_, window.start_time));
    if (filtering_) {
      res.has_filtered_drag = true;
      res.filtered_drag = reduce_filtered_drag(fd_samples_, window.start_time, fd_settings_, cs_.gas.grid, dp_);
      s.set("filtered_drag_snapshots", res.filtered_drag.snapshots, "1", "filtered-drag samples in the window");
    }
    res.snapshots = std::move(snapshots_);
    record_gas_solver(s, ts_);
  }

 private:
  void sample() {
    const CoupledDiagnostics d = sim_.diagnostics();
    ts_.append(time(), d.dem, dp_);
    ts_.append_gas(d, sim_.last_gas_report(), v_t_);
  }

  // sem_tol's test, after a sample: a mean that still moves is not steady
  // enough however small its SEM.
  bool steady_enough() const {
    if (!(sem_tol_ > 0.0 && time() >= sem_min_time_)) return false;
    const SteadyStats st = analyse_steady_state(ts_.time, ts_.slip_over_vt);
    return st.steady && !st.drifting && st.sem < sem_tol_;
  }

  void sample_agglomerates() {
    const ParticleSnapshot p = sim_.dem().snapshot();
    agglomerate_samples_.push_back(
        {time(), analyse_agglomerates(sim_.dem().particle_count(), sim_.dem().bridge_list(), p.position, cs_.gas.grid.box())});
  }

  // The checkpoint's state with its step counts those of the new dt_g and
  // dt_p at its time, loaded into the simulation; with a new grid the gas
  // starts afresh from the particles.
  void load_branch(RestartFrom& from) {
    const int64_t gas_steps = skeleton_.branch_steps(cs_.gas.dt);
    StateBlobs& st = from.cp.state;
    const int64_t dem_steps = gas_steps * sim_.substeps();
    st.set_value<int64_t>("gas_steps", gas_steps);
    st.set_value<int64_t>("gas/steps", gas_steps);
    st.set_value<int64_t>("dem/steps", dem_steps);
    st.set_value<double>("dem/time", static_cast<double>(dem_steps) * cs_.dem.dt);
    // Adams-Bashforth's previous explicit terms belong to the old dt_g: the
    // first step after the branch is a forward Euler step, as a run's first.
    if (from.plan.changed("dt_g")) st.set_value<int>("gas/have_prev", 0);
    // A replicate's kick (docs/model.md, "Replicates of a branch"), before
    // the coupling is evaluated: the start offsets x - v dt_p see it.
    if (skeleton_.kick_due()) {
      std::vector<Vec3> v;
      std::vector<int32_t> id;
      st.get("dem/v", v);
      st.get("dem/id", id);
      const double rms = apply_branch_kick(v, id, static_cast<uint64_t>(skeleton_.branch_seed()),
                                           skeleton_.branch_kick() * v_t_);
      st.set("dem/v", v);
      skeleton_.kicked(rms);
    }
    if (from.plan.grid_changed()) {
      sim_.load_particle_state(st, checkpoint_gas_velocity(from.cp, from.path));
    } else {
      sim_.load_state(st);
      sim_.refresh_coupling();  // the drag and start offsets with the new dt_p and drag_correction
    }
  }

  const CfdDemSettings cs_;
  CfdDem sim_;
  RunSkeleton& skeleton_;
  TimeSeries& ts_;
  const double dp_, v_t_, t_end_;
  int64_t total_;
  const int64_t every_;
  const double sem_tol_, sem_min_time_;
  const FilteredDragSettings fd_settings_;
  const FilteredDragLaw fd_law_;
  const bool filtering_;
  const int64_t filter_period_, agglomerate_period_, snapshot_period_;
  std::vector<FilteredDragSample> fd_samples_;
  std::vector<AgglomerateSample> agglomerate_samples_;
  std::vector<Snapshot> snapshots_;
};

}  // namespace

RunResult run_coupled_scene(const Scene& scene, const RunOptions& opt) {
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  RunResult res;
  res.scene = scene;
  RunSkeleton skeleton(opt, scene);
  CoupledRun run(scene, skeleton, res.timeseries);
  if (!skeleton.restart([&](RestartFrom& from) { run.load(from); })) run.first_sample();
  const RunEnd end = skeleton.run(run, opt.stop_after_gas_steps);
  res.interrupted = end.interrupted;
  res.final_state = run.sim().dem().snapshot();
  skeleton.record(res.summary, scene, run.sim().dem(), end, res.timeseries, run.time());
  run.report(res);
  return res;
}

}  // namespace wetbed
