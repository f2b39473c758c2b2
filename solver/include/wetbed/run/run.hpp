#pragma once
// Runs one scene to its end and collects what a job reports.
#include <cstdint>
#include <functional>
#include <string>
#include <variant>
#include <vector>

#include "wetbed/run/branch.hpp"
#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/io/build_info.hpp"  // the builds read_restart_checkpoint compares, for its callers too
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/analysis/filtered_drag.hpp"
#include "wetbed/scene/scene.hpp"

namespace wetbed {

struct TimeSeries {
  std::vector<double> time;               // s
  std::vector<double> kinetic_energy;     // J, translational
  std::vector<double> rotational_energy;  // J
  std::vector<double> elastic_energy;     // J, contact springs
  std::vector<Vec3> momentum;             // kg m/s
  std::vector<int64_t> contacts;
  std::vector<int64_t> bridges;
  std::vector<double> liquid_total;       // m^3, free + bridges
  std::vector<double> max_overlap_over_dp;
  // Gas presets only (empty otherwise).
  std::vector<Vec3> slip;                    // m/s, Favre gas mean minus particle mean
  std::vector<double> slip_over_vt;          // vertical slip over v_t
  std::vector<Vec3> gas_velocity_favre;      // m/s
  std::vector<Vec3> particle_velocity_mean;  // m/s
  std::vector<double> granular_temperature;  // m^2/s^2
  std::vector<int64_t> pressure_iterations;  // CG iterations of the last gas step
  std::vector<double> pressure_residual;     // relative residual of the last gas step
  std::vector<double> continuity_residual;   // relative continuity defect of the last gas step
  // Cells whose deposited phi passed phi_max and was clamped, in the sampled
  // gas step (-1: not recorded, a run resumed from an older build's checkpoint).
  std::vector<int64_t> phi_clamped_cells;

  void append(double t, const DemDiagnostics& d, double dp);
  void append_gas(const CoupledDiagnostics& d, const GasStepReport& r, double v_t);
  size_t size() const { return time.size(); }
  // Byte images of every column, for checkpoints.
  void save(StateBlobs& out) const;
  void load(const StateBlobs& in);
};

// One summary attribute with its units and meaning (the result file is
// self-describing).
struct SummaryItem {
  std::string name;
  std::variant<double, int64_t, std::string> value;
  std::string units;
  std::string description;
};

struct Summary {
  std::vector<SummaryItem> items;
  void set(const std::string& name, std::variant<double, int64_t, std::string> value, std::string units,
           std::string description);
  const SummaryItem* find(const std::string& name) const;
  double number(const std::string& name) const;  // double or int as double; throws if missing
  std::string text_or(const std::string& name, const std::string& fallback) const;
};

struct Progress {
  double time = 0.0;      // s simulated
  double t_end = 0.0;     // s
  int64_t steps = 0;
  double wall_seconds = 0.0;
  int64_t particles = 0;
  // Gas presets: the latest slip / v_t and, once steady, its standard error.
  bool has_slip = false;
  double slip_over_vt = 0.0;
  bool steady = false;
  double slip_over_vt_sem = 0.0;
};

struct RunOptions {
  int threads = 0;  // 0: OpenMP default
  std::function<void(const Progress&)> progress;  // called about every progress_interval_s
  double progress_interval_s = 1.0;
  // Checkpoints (every preset but binary-collision, has_checkpoints):
  // written atomically to checkpoint_path every checkpoint_interval_s of
  // wall time (0: never on a timer), whenever checkpoint_requested() returns
  // true, and when stop_requested() does (the run then ends with stop_reason
  // "interrupted").
  std::string checkpoint_path;
  double checkpoint_interval_s = 0.0;
  std::function<bool()> checkpoint_requested;
  std::function<bool()> stop_requested;
  // Called after each checkpoint is in place (path, simulated time in s),
  // e.g. to upload it; the file stays until the next checkpoint replaces it.
  std::function<void(const std::string&, double)> checkpoint_written;
  // Also write one when the run reaches its end (t_end or its own stop, such
  // as sem_tol), not interrupted: the end state, pair history and gas
  // included, which a branch of the finished run starts from (a job's
  // result holds only positions and velocities). Workers set it, so that a
  // succeeded job can be named in start_from however short it ran.
  bool checkpoint_at_end = false;
  // Continue from this checkpoint instead of the initial state. Its scene
  // may differ in t_end (a resume) and in the numerical and run keys
  // (branch.hpp; a branch, recorded in the summary as branched_from ...);
  // a physical key that differs is refused.
  std::string restart_path;
  // The name a branch records for that checkpoint (summary branched_from):
  // "" for restart_path itself; a worker names the stored job a sweep's
  // start_from named, instead of its download's path.
  std::string restart_label;
  // Accept a checkpoint of another build of the same solver version (another
  // commit, compiler, flags or CPU type): the run continues, but its result
  // is then not bitwise equal to an uninterrupted run of either build.
  bool restart_any_build = false;
  // Test hook: stop (as if interrupted) after this many gas steps in this process.
  int64_t stop_after_gas_steps = -1;
  // The same for DEM-only scenes: after at least this many particle steps
  // (runs stop between output samples).
  int64_t stop_after_steps = -1;
};

// One snapshot of a coupled run (docs/model.md section 4, "Snapshots").
struct Snapshot {
  double time = 0.0;                   // s
  std::vector<Vec3> position, velocity;  // by particle id
  std::vector<int64_t> bridge_count;   // bridges per particle
  std::vector<int64_t> bridge_a, bridge_b;  // bridge list (ids, a < b)
  std::vector<double> bridge_volume;   // m^3
  int cells[3] = {0, 0, 0};
  double cell_size = 0.0;              // m
  std::vector<double> phi;             // per cell
  std::vector<Vec3> gas_velocity;      // per cell (centre), m/s
  std::vector<double> pressure;        // periodic part p', Pa
};

struct RunResult {
  Scene scene;
  TimeSeries timeseries;
  ParticleSnapshot final_state;
  Summary summary;
  bool has_filtered_drag = false;
  FilteredDragTable filtered_drag;
  std::vector<Snapshot> snapshots;
  bool interrupted = false;  // stopped on request; the checkpoint holds the state
};

RunResult run_scene(const Scene& scene, const RunOptions& options = {});
// The checkpoint at `path`, refused (SceneError, SolverError) unless it was
// written by this solver version and build (solver_build(); any build of
// the version with `any_build`) for this scene: t_end may differ (a run may
// be extended), and so may the numerical and run keys (a branch,
// branch.hpp), listed in *plan when given; a physical key that differs is
// refused, named with both values. run_scene reads a restart file through
// it; a worker checks a downloaded checkpoint with it before resuming.
Checkpoint read_restart_checkpoint(const std::string& path, const std::string& scene_toml, bool any_build = false,
                                   BranchPlan* plan = nullptr);
// The gas presets' loop (run_scene dispatches to it).
RunResult run_coupled_scene(const Scene& scene, const RunOptions& options);

}  // namespace wetbed
