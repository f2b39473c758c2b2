#include "wetbed/run/run.hpp"

#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <new>
#include <stdexcept>

#include "wetbed/core/errors.hpp"
#include "run/run_common.hpp"
#include "wetbed/scene/presets.hpp"

namespace wetbed {

void TimeSeries::append(double t, const DemDiagnostics& d, double dp) {
  time.push_back(t);
  kinetic_energy.push_back(d.kinetic_energy);
  rotational_energy.push_back(d.rotational_energy);
  elastic_energy.push_back(d.elastic_energy);
  momentum.push_back(d.momentum);
  contacts.push_back(d.contacts);
  bridges.push_back(d.bridges);
  liquid_total.push_back(d.liquid_free + d.liquid_bridges);
  max_overlap_over_dp.push_back(d.max_overlap / dp);
}

void Summary::set(const std::string& name, std::variant<double, int64_t, std::string> value, std::string units,
                  std::string description) {
  for (auto& it : items) {
    if (it.name == name) {
      it.value = std::move(value);
      return;
    }
  }
  items.push_back({name, std::move(value), std::move(units), std::move(description)});
}

const SummaryItem* Summary::find(const std::string& name) const {
  for (const auto& it : items)
    if (it.name == name) return &it;
  return nullptr;
}

double Summary::number(const std::string& name) const {
  const SummaryItem* it = find(name);
  if (!it) throw std::out_of_range("summary has no '" + name + "'");
  if (const auto* d = std::get_if<double>(&it->value)) return *d;
  if (const auto* i = std::get_if<int64_t>(&it->value)) return static_cast<double>(*i);
  throw std::out_of_range("summary '" + name + "' is not a number");
}

std::string Summary::text_or(const std::string& name, const std::string& fallback) const {
  const SummaryItem* it = find(name);
  if (!it) return fallback;
  if (const auto* t = std::get_if<std::string>(&it->value)) return *t;
  return fallback;
}

void TimeSeries::append_gas(const CoupledDiagnostics& d, const GasStepReport& r, double v_t) {
  slip.push_back(d.slip);
  slip_over_vt.push_back(d.slip.y / v_t);
  gas_velocity_favre.push_back(d.gas_favre);
  particle_velocity_mean.push_back(d.particle_mean);
  granular_temperature.push_back(d.granular_temperature);
  pressure_iterations.push_back(r.pressure_iterations);
  pressure_residual.push_back(r.pressure_residual);
  continuity_residual.push_back(r.continuity_residual);
  phi_clamped_cells.push_back(r.phi_clamped_cells);
}

template <class Archive, class Series>
void visit_columns(Archive& ar, Series& ts) {
  ar.items("ts/time", ts.time);
  ar.items("ts/kinetic_energy", ts.kinetic_energy);
  ar.items("ts/rotational_energy", ts.rotational_energy);
  ar.items("ts/elastic_energy", ts.elastic_energy);
  ar.items("ts/momentum", ts.momentum);
  ar.items("ts/contacts", ts.contacts);
  ar.items("ts/bridges", ts.bridges);
  ar.items("ts/liquid_total", ts.liquid_total);
  ar.items("ts/max_overlap_over_dp", ts.max_overlap_over_dp);
  ar.items("ts/slip", ts.slip);
  ar.items("ts/slip_over_vt", ts.slip_over_vt);
  ar.items("ts/gas_velocity_favre", ts.gas_velocity_favre);
  ar.items("ts/particle_velocity_mean", ts.particle_velocity_mean);
  ar.items("ts/granular_temperature", ts.granular_temperature);
  ar.items("ts/pressure_iterations", ts.pressure_iterations);
  ar.items("ts/pressure_residual", ts.pressure_residual);
  ar.items("ts/continuity_residual", ts.continuity_residual);
  ar.items("ts/phi_clamped_cells", ts.phi_clamped_cells);
}

void TimeSeries::save(StateBlobs& b) const {
  SaveArchive ar{b};
  visit_columns(ar, *this);
}

void TimeSeries::load(const StateBlobs& b) {
  // A checkpoint of an older build (taken with --restart-any-build) has no
  // clamped-cell column: its samples read -1, not recorded.
  StateBlobs patched;
  const StateBlobs* from = &b;
  if (!b.has("ts/phi_clamped_cells")) {
    patched = b;
    std::vector<double> gas_samples;  // one per gas sample (none for DEM-only series)
    b.get("ts/slip_over_vt", gas_samples);
    patched.put("ts/phi_clamped_cells", std::vector<int64_t>(gas_samples.size(), -1));
    from = &patched;
  }
  LoadArchive ar{*from};
  visit_columns(ar, *this);
}

namespace {

using Clock = std::chrono::steady_clock;

// Tracks a binary collision: contact start and end times (interpolated to
// the zero crossing of the surface gap), the approach and separation normal
// speeds, and whether the pair ended up held by its bridge.
struct CollisionTracker {
  double dp;
  Vec3 box;
  double approach_speed = 0.0;
  double prev_gap = 0.0, prev_time = 0.0;
  double contact_start = -1.0, contact_end = -1.0;
  bool separated = false;
  double separation_speed = 0.0;

  Vec3 delta(const DemEngine& e) const {
    Vec3 d = e.position_of(1) - e.position_of(0);
    for (int k = 0; k < 3; ++k) d[k] -= box[k] * std::nearbyint(d[k] / box[k]);
    return d;
  }
  double normal_speed(const DemEngine& e) const {  // > 0: approaching
    const Vec3 d = delta(e);
    return dot(e.velocity_of(0) - e.velocity_of(1), d * (1.0 / norm(d)));
  }
  void start(const DemEngine& e) {
    approach_speed = normal_speed(e);
    prev_gap = norm(delta(e)) - dp;
    prev_time = e.time();
  }
  // Returns true when the pair has separated for good (contact over and no
  // bridge holding it).
  bool observe(const DemEngine& e, int64_t bridges) {
    const double gap = norm(delta(e)) - dp;
    const double t = e.time();
    const auto crossing = [&] { return prev_time + (t - prev_time) * prev_gap / (prev_gap - gap); };
    if (contact_start < 0.0 && prev_gap > 0.0 && gap <= 0.0) contact_start = crossing();
    if (contact_start >= 0.0 && contact_end < 0.0 && prev_gap <= 0.0 && gap > 0.0) contact_end = crossing();
    prev_gap = gap;
    prev_time = t;
    if (contact_end >= 0.0 && gap > 0.0 && bridges == 0 && normal_speed(e) < 0.0) {
      separated = true;
      separation_speed = -normal_speed(e);
    }
    return separated;
  }
};

}  // namespace

void record_end_state(Summary& s, const TimeSeries& ts, double n) {
  s.set("kinetic_energy_initial", ts.kinetic_energy.front(), "J", "translational kinetic energy at t = 0");
  s.set("kinetic_energy_final", ts.kinetic_energy.back(), "J", "translational kinetic energy at the end");
  s.set("contacts_final", ts.contacts.back(), "1", "pairs in contact at the end");
  s.set("bridges_final", ts.bridges.back(), "1", "liquid bridges at the end");
  s.set("Z_final", n > 0 ? 2.0 * static_cast<double>(ts.bridges.back()) / n : 0.0, "1",
        "bridges per particle at the end, 2 N_bridges / N_p");
}

void record_common(Summary& s, const Scene& sc, const DemEngine& e, double wall, const std::string& stop) {
  s.set("stop_reason", stop, "",
        "why the run ended: t_end, sem_tol (steady, not drifting, and the standard error below sem_tol), separated (binary "
        "collision) or interrupted (checkpoint written)");
  s.set("t_end_s", e.time(), "s", "simulated time reached");
  s.set("wall_seconds", wall, "s", "wall-clock time of the run");
  s.set("particle_steps", e.particle_count() * e.steps_done(), "1", "particles times particle steps");
  s.set("particles", e.particle_count(), "1", "number of particles");
  s.set("steps", e.steps_done(), "1", "particle steps done");
  s.set("neighbor_rebuilds", e.neighbor_rebuilds(), "1", "Verlet list rebuilds");
  s.set("collision_time_s", collision_time(sc.material()), "s", "dry binary collision time t_c");
  s.set("restitution_theory", restitution_coefficient(sc.material()), "1",
        "normal restitution of the linear spring-dashpot, exp(-zeta t_c)");
  s.set("physics_variant", e.variant(), "", "compiled DEM kernel");
  s.set("threads", static_cast<int64_t>(omp_get_max_threads()), "1", "OpenMP threads");
  s.set("solver_version", solver_version(), "", "wetbed solver version");
  s.set("solver_build", solver_build(), "", "the build that ran it: version+commit.config-hash, and the CPU's vector level");
  s.set("scene_toml", sc.to_toml(), "", "the full scene as run, defaults filled in");
  s.set("scene_hash", scene_hash(sc.to_toml()), "", "SHA-256 of the canonical scene text plus the solver version");
}

void BuildProvenance::from_checkpoint(const Checkpoint& cp) {
  resumed_from.clear();
  if (cp.state.has("run/resumed_from_build")) {
    std::vector<char> text;
    cp.state.get("run/resumed_from_build", text);
    resumed_from.assign(text.begin(), text.end());
  }
  if (cp.solver_build != solver_build()) {
    const std::string other = cp.solver_build.empty() ? "unrecorded" : cp.solver_build;
    resumed_from += (resumed_from.empty() ? "" : "; ") + other;
  }
}

void BuildProvenance::save(StateBlobs& b) const {
  b.put("run/resumed_from_build", std::vector<char>(resumed_from.begin(), resumed_from.end()));
}

void BuildProvenance::record(Summary& s) const {
  if (!resumed_from.empty())
    s.set("resumed_from_build", resumed_from, "",
          "builds of checkpoints this run resumed from that were not its own: the result is not bitwise equal to "
          "an uninterrupted run of either");
}

namespace {

// Scenes match for a restart when they differ at most in t_end.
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

}  // namespace

Checkpoint read_restart_checkpoint(const std::string& path, const std::string& scene_toml, bool any_build,
                                   BranchPlan* plan) {
  Checkpoint cp = read_checkpoint(path);
  if (cp.solver_version != solver_version())
    throw SolverError(path + ": written by solver " + cp.solver_version + ", this is " + solver_version() +
                      "; restart with the same version");
  if (!any_build && cp.solver_build != solver_build())
    throw SolverError(path + ": written by build '" + (cp.solver_build.empty() ? "unrecorded" : cp.solver_build) +
                      "', this is '" + solver_build() +
                      "'; a resumed run is bitwise equal to an uninterrupted one only on the same build and CPU "
                      "type (accept it anyway with --restart-any-build)");
  // Equal but for t_end: a resume. Otherwise a branch, which may change only
  // the numerical and run keys.
  BranchPlan changes;
  if (without_t_end(cp.scene_toml) != without_t_end(scene_toml))
    changes = plan_branch(parse_scene(cp.scene_toml, path + " (the checkpoint's scene)"),
                          parse_scene(scene_toml, "scene"), path + ": ");
  if (plan) *plan = changes;
  return cp;
}

namespace {

std::string text_item(const StateBlobs& b, const std::string& name) {
  if (!b.has(name)) return "";
  std::vector<char> text;
  b.get(name, text);
  return std::string(text.begin(), text.end());
}

void put_text(StateBlobs& b, const std::string& name, const std::string& text) {
  b.put(name, std::vector<char>(text.begin(), text.end()));
}

std::string describe_branch(const std::string& from, const BranchPoint& p, const std::string& keys) {
  char t[40];
  std::snprintf(t, sizeof t, "%.17g", p.time_s);
  return from + " (scene_hash " + p.run_hash + ", t = " + t + " s: " + keys + ")";
}

}  // namespace

std::string BranchRecord::run_hash(const std::string& scene_toml) const {
  return branched() ? branched_scene_hash(scene_toml, point) : scene_hash(scene_toml);
}

void BranchRecord::load(const StateBlobs& b) {
  *this = BranchRecord{};
  if (b.has("run/time_origin")) time_origin = b.get_value<double>("run/time_origin");
  from = text_item(b, "run/branched_from");
  if (branched()) {
    point.run_hash = text_item(b, "run/branched_from_scene_hash");
    point.time_s = b.get_value<double>("run/branched_from_time_s");
    keys = text_item(b, "run/branched_keys");
  }
  earlier = text_item(b, "run/branched_earlier");
}

void BranchRecord::branch(const Checkpoint& cp, const std::string& label, const BranchPlan& plan) {
  BranchRecord before;
  before.load(cp.state);
  earlier = before.earlier;
  if (before.branched())
    earlier += (earlier.empty() ? "" : "; ") + describe_branch(before.from, before.point, before.keys);
  from = label;
  point = branch_point(cp);
  keys = plan.text();
}

void BranchRecord::save(StateBlobs& b, const std::string& scene_toml, double time) const {
  b.put_value("run/time", time);
  b.put_value("run/time_origin", time_origin);
  put_text(b, "run/scene_hash", run_hash(scene_toml));
  if (branched()) {
    put_text(b, "run/branched_from", from);
    put_text(b, "run/branched_from_scene_hash", point.run_hash);
    b.put_value("run/branched_from_time_s", point.time_s);
    put_text(b, "run/branched_keys", keys);
  }
  if (!earlier.empty()) put_text(b, "run/branched_earlier", earlier);
}

void BranchRecord::record(Summary& s, const std::string& scene_toml) const {
  if (!branched()) return;
  for (SummaryItem& it : s.items)
    if (it.name == "scene_hash") {
      it.value = run_hash(scene_toml);
      it.description =
          "SHA-256 of the canonical scene text, the branch point (branched_from_scene_hash, branched_from_time_s) "
          "and the solver version: a branched run's differs from an unbranched run's of the same scene";
    }
  s.set("branched_from", from, "",
        "the checkpoint this run branched from: its path, or the stored job a sweep's start_from named");
  s.set("branched_from_scene_hash", point.run_hash, "", "scene_hash of the run that wrote that checkpoint");
  s.set("branched_from_time_s", point.time_s, "s", "simulated time of that checkpoint, where this run branched");
  s.set("branched_keys", keys, "", "the scene keys the branch changed: key, the checkpoint's value -> this run's");
  if (!earlier.empty())
    s.set("branched_earlier", earlier, "",
          "earlier branches of the run that checkpoint belongs to, oldest first: checkpoint (scene_hash, time: keys)");
}

RestartFrom read_restart(const RunOptions& opt, const std::string& scene_toml) {
  RestartFrom r;
  r.cp = read_restart_checkpoint(opt.restart_path, scene_toml, opt.restart_any_build, &r.plan);
  return r;
}

namespace {
RunResult run_scene_unguarded(const Scene& scene, const RunOptions& opt);
}

// An allocation that fails anywhere in a run (std::bad_alloc, or a size a
// vector refuses) becomes OutOfMemory naming the scene's estimate and the
// machine's memory: nothing else in the run allocates in a way that would
// succeed when tried again.
RunResult run_scene(const Scene& scene, const RunOptions& opt) {
  const auto out_of_memory = [&](const char* what) {
    const ResourceEstimate e = estimate_resources(scene);
    const int64_t phys = physical_memory_bytes(), avail = available_memory_bytes();
    std::string m = std::string("out of memory (") + what + "): the scene needs " + describe(e) +
                    " by the solver's estimate; this machine has " +
                    (phys > 0 ? format_bytes(phys) : std::string("an unknown amount of")) + " of physical memory";
    if (avail > 0) m += ", " + format_bytes(avail) + " available now";
    rlimit as{};
    if (::getrlimit(RLIMIT_AS, &as) == 0 && as.rlim_cur != RLIM_INFINITY)
      m += "; this process may use at most " + format_bytes(static_cast<int64_t>(as.rlim_cur)) +
           " of address space (ulimit -v)";
    return OutOfMemory(m);
  };
  try {
    return run_scene_unguarded(scene, opt);
  } catch (const std::bad_alloc&) {
    throw out_of_memory("an allocation failed");
  } catch (const std::length_error&) {
    throw out_of_memory("an array larger than the address space");
  }
}

namespace {
RunResult run_scene_unguarded(const Scene& scene, const RunOptions& opt) {
  if (has_gas(scene.preset)) return run_coupled_scene(scene, opt);
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  RunResult res;
  res.scene = scene;
  const DemSettings settings = scene.dem_settings();
  const auto t0 = Clock::now();
  auto engine = make_dem_engine(settings, initial_state(scene));
  const double dp = settings.material.dp;
  const double t_end = scene.real("t_end");
  int64_t total_steps = std::llround(t_end / settings.dt);
  const int64_t every = scene.integer("output_every");
  const bool binary = scene.preset == Preset::BinaryCollision;

  CollisionTracker tracker{dp, settings.box};
  if (binary) tracker.start(*engine);
  // Checkpoints (not for binary-collision, which lasts a fraction of a
  // second): the engine's whole state (particles, neighbour lists, pair
  // history) and the time series so far, as in the coupled loop.
  const bool checkpoints = has_checkpoints(scene.preset);
  const std::string scene_toml = scene.to_toml();
  BuildProvenance provenance;
  BranchRecord branch;
  // The run's simulated time (the engine counts steps from the time origin).
  const auto now = [&] { return branch.time_origin + engine->time(); };
  if (!opt.restart_path.empty()) {
    if (!checkpoints)
      throw SceneError(opt.restart_path + ": " + preset_name(scene.preset) + " scenes have no checkpoints to restart from");
    RestartFrom from = read_restart(opt, scene_toml);
    Checkpoint& cp = from.cp;
    try {
      if (from.plan.branches()) {
        // A branch (dt_p, the run keys): the step count of the new dt_p at
        // the checkpoint's time; nothing else in the state depends on dt_p.
        branch.branch(cp, opt.restart_label.empty() ? opt.restart_path : opt.restart_label, from.plan);
        const auto [steps, origin] = steps_at(branch.point.time_s, settings.dt);
        branch.time_origin = origin;
        cp.state.set_value<int64_t>("steps", steps);
        cp.state.set_value<double>("time", static_cast<double>(steps) * settings.dt);
        total_steps = steps_to(t_end, origin, settings.dt);
      } else {
        branch.load(cp.state);
      }
      engine->load_state(cp.state);
      res.timeseries.load(cp.state);
    } catch (const std::exception& e) {
      throw UnusableCheckpoint(opt.restart_path + ": its state does not fit this solver (" + e.what() + ")");
    }
    provenance.from_checkpoint(cp);
  } else {
    res.timeseries.append(engine->time(), engine->diagnostics(), dp);
  }
  const auto checkpoint = [&] {
    if (!checkpoints || opt.checkpoint_path.empty()) return;
    StateBlobs b = engine->save_state();
    res.timeseries.save(b);
    provenance.save(b);
    branch.save(b, scene_toml, now());
    write_checkpoint(opt.checkpoint_path, scene_toml, b);
    if (opt.checkpoint_written) opt.checkpoint_written(opt.checkpoint_path, now());
  };
  auto last_report = Clock::now(), last_checkpoint = Clock::now();
  std::string stop = "t_end";
  int64_t steps_here = 0;
  while (engine->steps_done() < total_steps) {
    const int64_t chunk = binary ? 1 : std::min(every - engine->steps_done() % every, total_steps - engine->steps_done());
    engine->step(chunk);
    steps_here += chunk;
    const bool sample = engine->steps_done() % every == 0 || engine->steps_done() == total_steps;
    if (binary) {
      const DemDiagnostics d = engine->diagnostics();
      if (sample) res.timeseries.append(engine->time(), d, dp);
      if (tracker.observe(*engine, d.bridges)) {
        if (!sample) res.timeseries.append(engine->time(), d, dp);
        stop = "separated";
        break;
      }
    } else if (sample) {
      res.timeseries.append(now(), engine->diagnostics(), dp);
    }
    if (opt.progress && std::chrono::duration<double>(Clock::now() - last_report).count() >= opt.progress_interval_s) {
      last_report = Clock::now();
      opt.progress({now(), t_end, engine->steps_done(),
                    std::chrono::duration<double>(Clock::now() - t0).count(), engine->particle_count()});
    }
    // A stop request (cancel, SIGTERM in a worker) writes a checkpoint
    // first, as does the timer or a request (SIGUSR1); binary-collision
    // scenes just end early.
    const bool stop_now = (opt.stop_requested && opt.stop_requested()) ||
                          (opt.stop_after_steps >= 0 && steps_here >= opt.stop_after_steps);
    checkpoint_if_due(opt, stop_now, last_checkpoint, checkpoint);
    if (stop_now && engine->steps_done() < total_steps) {
      stop = "interrupted";
      res.interrupted = true;
      break;
    }
  }
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  if (opt.progress) opt.progress({now(), t_end, engine->steps_done(), wall, engine->particle_count()});

  res.final_state = engine->snapshot();
  record_common(res.summary, scene, *engine, wall, stop);
  res.summary.set("t_end_s", now(), "s", "simulated time reached");
  provenance.record(res.summary);
  branch.record(res.summary, scene_toml);
  const TimeSeries& ts = res.timeseries;
  const double n = static_cast<double>(engine->particle_count());
  record_end_state(res.summary, ts, n);
  if (binary) {
    const bool captured = !tracker.separated;
    const double contact_time =
        tracker.contact_start >= 0.0 && tracker.contact_end >= 0.0 ? tracker.contact_end - tracker.contact_start : 0.0;
    const double e = captured || tracker.approach_speed <= 0.0 ? 0.0 : tracker.separation_speed / tracker.approach_speed;
    res.summary.set("restitution", e, "1",
                    "normal restitution: separation over approach normal speed (0 when captured)");
    res.summary.set("contact_time_s", contact_time, "s",
                    "duration of the first contact (surface gap < 0), interpolated to the gap's zero crossings");
    res.summary.set("captured", int64_t{captured ? 1 : 0}, "1",
                    "1 when the pair had not separated (contact or bridge held it) at the end");
    res.summary.set("approach_speed", tracker.approach_speed, "m/s", "initial relative normal speed");
    res.summary.set("separation_speed", tracker.separation_speed, "m/s", "relative normal speed after separation");
  }
  return res;
}
}  // namespace

}  // namespace wetbed
