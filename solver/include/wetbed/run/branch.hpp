#pragma once
// Branching a run (docs/model.md, "Branching a run"): a restart from a
// checkpoint whose scene differs from the checkpoint's in numerical settings
// (time steps, sub-steps, drag correction, pressure tolerance, the grid) or
// in what the run samples and when it stops. The physics must be the
// checkpoint's: a scene that differs in a physical key is refused, naming
// the key and both values.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

// build_info: a branch needs a checkpoint of this solver_version, which
// callers that branch without run.hpp (the server) check first.
#include "wetbed/io/build_info.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/scene/scene.hpp"

namespace wetbed {

enum class BranchRole {
  Physical,   // must equal the checkpoint's: its state is a state of this physics
  Numerical,  // may change: dt_p, dt_g (and with them the sub-steps), drag_correction, c_wet,
              // pressure_tol, allow_large_dt and the grid (Nx, Ny, Nz, cell_size; same box)
  Run,        // may change: t_end, sem_tol, sem_min_time and the sampling keys
  Replicate,  // may change: branch_seed, branch_kick (the kick at the branch point)
};
BranchRole branch_role(const std::string& key);
// The keys of a role, in schema order, comma separated (for messages and docs).
std::string branch_keys(BranchRole role);

// One key whose value differs, both values as TOML text.
struct SceneChange {
  std::string key, from, to;
};

struct BranchPlan {
  // Every key that differs from the checkpoint's scene but t_end (a resume
  // may always run longer or shorter; with nothing else changed it is a
  // plain resume, bitwise equal to an uninterrupted run).
  std::vector<SceneChange> changes;
  bool branches() const { return !changes.empty(); }
  bool changed(const std::string& key) const;
  // Nx, Ny, Nz or cell_size: the gas is re-initialised from the particles.
  bool grid_changed() const;
  // The grid or a filtered-drag key: the samples before the branch are dropped.
  bool filters_changed() const;
  // "dt_p 1e-06 -> 5e-07, Nx 6 -> 3" ("" when nothing changed).
  std::string text() const;
};

// The changes from `checkpoint_scene` (the scene a checkpoint was written
// for) to `scene`. Throws SceneError, its message starting with `where`,
// naming every physical key that differs with the value here and the
// checkpoint's. The box (Lx, Ly, Lz) counts as equal within 1e-12 of its
// length: a grid given as cells of cell_size may tile it with other rounding.
BranchPlan plan_branch(const Scene& checkpoint_scene, const Scene& scene, const std::string& where);

// The step count of a branch at simulated time t with the step dt: the
// whole steps in t, and the rest, the time origin of the branch's step
// counts (0 when t is a whole number of steps to within 1e-9 of one).
std::pair<int64_t, double> steps_at(double t, double dt);
// Steps of dt from the time origin to t_end: round(t_end / dt) as for any
// run when the origin is 0, else the first step at or after t_end.
int64_t steps_to(double t_end, double origin, double dt);

// The kick of a replicate's branch (docs/model.md, "Replicates of a
// branch"): adds to every particle's velocity v[i] a Gaussian of rms `rms`
// (m/s) per component, drawn from Random(seed) in particle id order (id[i]
// is particle i's id, 0 .. N-1, so neither the particles' storage order nor
// the thread count matters), less the kicks' mean, so that the particles'
// total momentum stays (to round-off). Returns the rms per component of the
// kicks after the mean is removed.
double apply_branch_kick(std::vector<Vec3>& v, const std::vector<int32_t>& id, uint64_t seed, double rms);
// The refusal of a run with branch_seed != 0 that does not start from a
// checkpoint (the kick happens at a branch point; without one it would mean
// nothing): the message names the key, its value and what to do.
std::string branch_seed_without_checkpoint(int64_t branch_seed);

// Where a checkpoint stands: the scene_hash of the run that wrote it (its
// result's scene_hash; for a branched run the branched hash below) and its
// simulated time.
struct BranchPoint {
  std::string run_hash;
  double time_s = 0.0;
};
// From a checkpoint read whole (read_checkpoint; the header alone has no state).
BranchPoint branch_point(const Checkpoint& cp);

// The scene_hash of a run of `scene_toml` branched at `from`: the scene's
// text, the branch point and the solver version, so that it differs from an
// unbranched run of the same scene and from a branch at another point (the
// service reuses a result only for an equal hash).
std::string branched_scene_hash(const std::string& scene_toml, const BranchPoint& from);

}  // namespace wetbed
