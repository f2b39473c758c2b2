#include "wetbed/run/run.hpp"

#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <memory>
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

void record_collision(Summary& s, const CollisionTracker& tracker) {
  const bool captured = !tracker.separated;
  const double contact_time =
      tracker.contact_start >= 0.0 && tracker.contact_end >= 0.0 ? tracker.contact_end - tracker.contact_start : 0.0;
  const double e = captured || tracker.approach_speed <= 0.0 ? 0.0 : tracker.separation_speed / tracker.approach_speed;
  s.set("restitution", e, "1", "normal restitution: separation over approach normal speed (0 when captured)");
  s.set("contact_time_s", contact_time, "s",
        "duration of the first contact (surface gap < 0), interpolated to the gap's zero crossings");
  s.set("captured", int64_t{captured ? 1 : 0}, "1",
        "1 when the pair had not separated (contact or bridge held it) at the end");
  s.set("approach_speed", tracker.approach_speed, "m/s", "initial relative normal speed");
  s.set("separation_speed", tracker.separation_speed, "m/s", "relative normal speed after separation");
}

// The DEM-only presets' steps, the Work of RunSkeleton::run: chunks of steps
// up to the next time-series sample, or single steps for a binary collision,
// which watches its pair after every one and ends when the pair separates.
// A checkpoint holds the engine's whole state (particles, neighbour lists,
// pair history) and the time series so far.
class DemRun {
 public:
  DemRun(const Scene& scene, RunSkeleton& skeleton, TimeSeries& ts)
      : settings_(scene.dem_settings()),
        engine_(make_dem_engine(settings_, initial_state(scene))),
        skeleton_(skeleton),
        ts_(ts),
        dp_(settings_.material.dp),
        t_end_(scene.real("t_end")),
        total_steps_(std::llround(t_end_ / settings_.dt)),
        every_(scene.integer("output_every")),
        binary_(scene.preset == Preset::BinaryCollision),
        tracker_{dp_, settings_.box} {
    if (binary_) tracker_.start(*engine_);
  }

  // A restart's state. A branch (dt_p, the run keys) takes the step count of
  // the new dt_p at the checkpoint's time; nothing else in the state depends
  // on dt_p.
  void load(RestartFrom& from) {
    StateBlobs& state = from.cp.state;
    if (from.plan.branches()) {
      const int64_t steps = skeleton_.branch_steps(settings_.dt);
      state.set_value<int64_t>("steps", steps);
      state.set_value<double>("time", static_cast<double>(steps) * settings_.dt);
      total_steps_ = steps_to(t_end_, skeleton_.time_origin(), settings_.dt);
    }
    engine_->load_state(state);
    ts_.load(state);
  }
  void first_sample() { ts_.append(engine_->time(), engine_->diagnostics(), dp_); }

  bool finished() const { return engine_->steps_done() >= total_steps_; }
  // The run's simulated time (the engine counts steps from the time origin).
  double time() const { return skeleton_.time_origin() + engine_->time(); }

  StepDone step() {
    const int64_t done = engine_->steps_done();
    const int64_t chunk = binary_ ? 1 : std::min(every_ - done % every_, total_steps_ - done);
    engine_->step(chunk);
    const bool sample = engine_->steps_done() % every_ == 0 || engine_->steps_done() == total_steps_;
    if (!binary_) {
      if (sample) ts_.append(time(), engine_->diagnostics(), dp_);
      return {chunk};
    }
    const DemDiagnostics d = engine_->diagnostics();
    if (sample) ts_.append(engine_->time(), d, dp_);
    if (!tracker_.observe(*engine_, d.bridges)) return {chunk};
    if (!sample) ts_.append(engine_->time(), d, dp_);  // the separation is the last sample
    return {chunk, "separated"};
  }

  Progress progress(double wall_seconds) const {
    return {time(), t_end_, engine_->steps_done(), wall_seconds, engine_->particle_count()};
  }

  StateBlobs checkpoint_state() const {
    StateBlobs b = engine_->save_state();
    ts_.save(b);
    return b;
  }

  const DemEngine& engine() const { return *engine_; }
  bool binary() const { return binary_; }
  const CollisionTracker& tracker() const { return tracker_; }

 private:
  const DemSettings settings_;
  std::unique_ptr<DemEngine> engine_;
  RunSkeleton& skeleton_;
  TimeSeries& ts_;
  const double dp_, t_end_;
  int64_t total_steps_;
  const int64_t every_;
  const bool binary_;
  CollisionTracker tracker_;
};

RunResult run_scene_unguarded(const Scene& scene, const RunOptions& opt) {
  if (has_gas(scene.preset)) return run_coupled_scene(scene, opt);
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  RunResult res;
  res.scene = scene;
  RunSkeleton skeleton(opt, scene);
  DemRun run(scene, skeleton, res.timeseries);
  if (!skeleton.restart([&](RestartFrom& from) { run.load(from); })) run.first_sample();
  const RunEnd end = skeleton.run(run, opt.stop_after_steps);
  res.interrupted = end.interrupted;
  res.final_state = run.engine().snapshot();
  skeleton.record(res.summary, scene, run.engine(), end, res.timeseries, run.time());
  if (run.binary()) record_collision(res.summary, run.tracker());
  return res;
}

}  // namespace

}  // namespace wetbed
