#pragma once
// Pieces shared by the DEM-only and the coupled run loops: summary entries,
// restart checks and when to checkpoint.
#include <chrono>
#include <string>
#include <utility>

#include "wetbed/run/branch.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/run/run.hpp"

namespace wetbed {

void record_common(Summary& s, const Scene& sc, const DemEngine& e, double wall, const std::string& stop);

// The builds a run resumed from when they were not its own (solver_build()):
// kept in its checkpoints, so that a chain of resumes keeps the record, and
// written to the summary (resumed_from_build), since such a result is not
// bitwise equal to an uninterrupted run.
struct BuildProvenance {
  std::string resumed_from;  // "; "-separated builds, "" when every resume was on this build
  void from_checkpoint(const Checkpoint& cp);
  void save(StateBlobs& b) const;
  void record(Summary& s) const;
};
void record_end_state(Summary& s, const TimeSeries& ts, double n);

// A run's branch record (docs/model.md, "Branching a run"): the time origin
// of its step counts and the checkpoints it branched from. Kept in its
// checkpoints (run/ items), so that a resumed branch, and a branch of a
// branch, keep it; written to the summary (branched_from, ...), whose
// scene_hash is then the branched hash (branch.hpp).
struct BranchRecord {
  // s: the run's simulated time is time_origin + steps x dt. 0 unless a
  // branch's checkpoint time was no whole number of the new steps.
  double time_origin = 0.0;
  std::string from;       // the latest branch's checkpoint (its path, or the job a sweep named); "" when none
  BranchPoint point;      // where that checkpoint stood
  std::string keys;       // what the branch changed (BranchPlan::text)
  std::string earlier;    // the branches before it, "; "-separated
  bool branched() const { return !from.empty(); }
  // The hash the result declares: scene_hash(scene_toml), or the branched hash.
  std::string run_hash(const std::string& scene_toml) const;
  // A resume: the record kept in the checkpoint (none in older checkpoints).
  void load(const StateBlobs& b);
  // A branch from checkpoint `cp`, called `label`, with `plan`; the
  // checkpoint's own record becomes `earlier`. time_origin is left as it is.
  void branch(const Checkpoint& cp, const std::string& label, const BranchPlan& plan);
  // Into a checkpoint taken at simulated time `time` of a run of scene_toml.
  void save(StateBlobs& b, const std::string& scene_toml, double time) const;
  void record(Summary& s, const std::string& scene_toml) const;
};


// The checkpoint a restart reads, with what it changes (run_scene's restart).
struct RestartFrom {
  Checkpoint cp;
  BranchPlan plan;
};
RestartFrom read_restart(const RunOptions& opt, const std::string& scene_toml);

// Calls write() when a checkpoint is due: the run is about to stop
// (stop_now), checkpoint_interval_s of wall time has passed since `last`,
// or checkpoint_requested() asks for one (asked only when neither holds, so
// a request is not consumed needlessly). `last` is then reset.
template <class Write>
void checkpoint_if_due(const RunOptions& opt, bool stop_now, std::chrono::steady_clock::time_point& last,
                       Write&& write) {
  using Clock = std::chrono::steady_clock;
  const bool timer = opt.checkpoint_interval_s > 0.0 &&
                     std::chrono::duration<double>(Clock::now() - last).count() >= opt.checkpoint_interval_s;
  if (stop_now || timer || (opt.checkpoint_requested && opt.checkpoint_requested())) {
    write();
    last = Clock::now();
  }
}

}  // namespace wetbed
