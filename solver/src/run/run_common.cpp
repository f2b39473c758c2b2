// The run skeleton and the records both run loops keep (run_common.hpp).
#include "run/run_common.hpp"

#include <omp.h>

#include <cstdio>
#include <exception>

#include "wetbed/core/errors.hpp"
#include "wetbed/io/build_info.hpp"

namespace wetbed {
namespace {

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

}  // namespace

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
  if (b.has("run/branch_kick_seed")) {
    kick_seed = b.get_value<int64_t>("run/branch_kick_seed");
    kick_size = b.get_value<double>("run/branch_kick");
    kick_rms = b.get_value<double>("run/branch_kick_rms");
    kick_time_s = b.get_value<double>("run/branch_kick_time_s");
  }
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
  kick_seed = before.kick_seed;
  kick_size = before.kick_size;
  kick_rms = before.kick_rms;
  kick_time_s = before.kick_time_s;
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
  if (kick_seed != 0) {
    b.put_value("run/branch_kick_seed", kick_seed);
    b.put_value("run/branch_kick", kick_size);
    b.put_value("run/branch_kick_rms", kick_rms);
    b.put_value("run/branch_kick_time_s", kick_time_s);
  }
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
  if (kick_seed != 0) {
    s.set("branch_seed", kick_seed, "1",
          "seed of the velocity kick the particles had at a branch point, which makes replicates branched from one "
          "checkpoint differ (docs/model.md, \"Replicates of a branch\")");
    s.set("branch_kick", kick_size, "1", "rms per component of that kick asked for, over v_t");
    s.set("branch_kick_rms", kick_rms, "m/s",
          "rms per component of the kick given (its mean removed: the particles' momentum unchanged)");
    s.set("branch_kick_time_s", kick_time_s, "s", "simulated time of the kick (the branch point)");
  }
}


RunSkeleton::RunSkeleton(const RunOptions& opt, const Scene& scene)
    : opt_(opt),
      scene_toml_(scene.to_toml()),
      checkpoints_(has_checkpoints(scene.preset) && !opt.checkpoint_path.empty()),
      start_(Clock::now()),
      branch_seed_(scene.has("branch_seed") ? scene.integer("branch_seed") : 0),
      branch_kick_(scene.has("branch_kick") ? scene.real("branch_kick") : 0.0) {
  if (!opt.restart_path.empty() && !has_checkpoints(scene.preset))
    throw SceneError(opt.restart_path + ": " + preset_name(scene.preset) + " scenes have no checkpoints to restart from");
  if (branch_seed_ != 0 && opt.restart_path.empty()) throw SceneError(branch_seed_without_checkpoint(branch_seed_));
}

void RunSkeleton::kicked(double rms_m_s) {
  branch_.kick_seed = branch_seed_;
  branch_.kick_size = branch_kick_;
  branch_.kick_rms = rms_m_s;
  branch_.kick_time_s = branch_.point.time_s;
  kick_due_ = false;
}

RestartFrom RunSkeleton::read_restart() const {
  RestartFrom r;
  r.path = opt_.restart_path;
  r.cp = read_restart_checkpoint(opt_.restart_path, scene_toml_, opt_.restart_any_build, &r.plan);
  return r;
}

void RunSkeleton::unusable(const std::exception& e) const {
  throw UnusableCheckpoint(opt_.restart_path + ": its state does not fit this solver (" + e.what() + ")");
}

int64_t RunSkeleton::branch_steps(double dt) {
  const auto [steps, origin] = steps_at(branch_.point.time_s, dt);
  branch_.time_origin = origin;
  return steps;
}

// The loop's items first, then the run's records (provenance, branch).
void RunSkeleton::write_checkpoint(StateBlobs state, double time) const {
  provenance_.save(state);
  branch_.save(state, scene_toml_, time);
  wetbed::write_checkpoint(opt_.checkpoint_path, scene_toml_, state);
  if (opt_.checkpoint_written) opt_.checkpoint_written(opt_.checkpoint_path, time);
}

void RunSkeleton::record(Summary& s, const Scene& sc, const DemEngine& e, const RunEnd& end, const TimeSeries& ts,
                         double time) const {
  record_common(s, sc, e, end.wall_seconds, end.stop_reason);
  // The run's time, not the engine's: a branch counts its steps from its time origin.
  s.set("t_end_s", time, "s", "simulated time reached");
  provenance_.record(s);
  branch_.record(s, scene_toml_);
  record_end_state(s, ts, static_cast<double>(e.particle_count()));
}

}  // namespace wetbed
