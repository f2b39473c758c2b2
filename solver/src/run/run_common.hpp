#pragma once
// What the DEM-only and the coupled run loops share (run.cpp,
// run_coupled.cpp): the run skeleton (restart, checkpoints, progress reports
// and the stop between steps), the records a run keeps in its checkpoints,
// and the summary entries both write.
#include <chrono>
#include <cstdint>
#include <exception>
#include <string>

#include "wetbed/io/checkpoint.hpp"
#include "wetbed/run/branch.hpp"
#include "wetbed/run/run.hpp"

namespace wetbed {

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
  // The replicate kick this run's state had at a branch point (docs/model.md,
  // "Replicates of a branch"): kept through resumes and later branches, so
  // that no resume kicks again. kick_seed 0: none.
  int64_t kick_seed = 0;
  double kick_size = 0.0;    // branch_kick: the rms over v_t asked for
  double kick_rms = 0.0;     // m/s: the rms per component given
  double kick_time_s = 0.0;  // where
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
  std::string path;  // the file, for messages
  Checkpoint cp;
  BranchPlan plan;
};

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

// What one step of a run's loop did (the loop's Work::step, below).
struct StepDone {
  int64_t steps = 1;           // steps taken, in the unit of the loop's stop_after test hook
  const char* stop = nullptr;  // the run's own end ("separated", "sem_tol"); nullptr: go on
};

// How a run's loop ended.
struct RunEnd {
  std::string stop_reason = "t_end";  // t_end, interrupted, or the step's own
  bool interrupted = false;           // stopped on request; the checkpoint holds the state
  double wall_seconds = 0.0;          // since the skeleton was made
};

// The skeleton of a run, the same for every preset: the restart from a
// checkpoint, then steps until t_end, the run's own end or a stop request,
// with progress reports and checkpoints between them. What a step does and
// what a checkpoint holds are the loop's, its Work:
//   bool finished() const;               // t_end reached
//   StepDone step();                     // one step (or chunk), with its samples
//   double time() const;                 // the run's simulated time, s
//   Progress progress(double wall_s) const;
//   StateBlobs checkpoint_state() const; // the loop's part of a checkpoint
class RunSkeleton {
 public:
  // Starts the wall clock: make it before the engine, whose set-up is part
  // of the run's wall time.
  RunSkeleton(const RunOptions& opt, const Scene& scene);

  const std::string& scene_toml() const { return scene_toml_; }
  // The run's simulated time is time_origin() + the loop's steps x dt.
  double time_origin() const { return branch_.time_origin; }

  // With opt.restart_path: reads and checks the checkpoint, takes its branch
  // record (a resume) or starts a new one (a branch, from.plan.branches()),
  // then load(from) loads the loop's state from it; what load throws means
  // the state does not fit (UnusableCheckpoint). Returns false without a
  // restart: the loop then starts from its initial state.
  template <class Load>
  bool restart(Load&& load);
  // For load, in a branch: the step count with the step dt at the
  // checkpoint's time; what is left over becomes the time origin (steps_at).
  int64_t branch_steps(double dt);
  // For load, in a branch: whether the particles take the scene's
  // branch_seed kick now (branch_seed != 0 and the checkpoint's state has
  // not had this kick; a resume never does), and the record that they did.
  bool kick_due() const { return kick_due_; }
  int64_t branch_seed() const { return branch_seed_; }
  double branch_kick() const { return branch_kick_; }
  void kicked(double rms_m_s);

  template <class Work>
  RunEnd run(Work& work, int64_t stop_after_steps);

  // The summary entries of every run: record_common, the simulated time
  // reached, where it resumed or branched from, and the end state.
  void record(Summary& s, const Scene& sc, const DemEngine& e, const RunEnd& end, const TimeSeries& ts,
              double time) const;

 private:
  using Clock = std::chrono::steady_clock;
  RestartFrom read_restart() const;
  [[noreturn]] void unusable(const std::exception& e) const;
  void write_checkpoint(StateBlobs state, double time) const;
  double wall_seconds() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }

  const RunOptions& opt_;
  const std::string scene_toml_;
  const bool checkpoints_;  // the preset has them (has_checkpoints) and opt names a path
  const Clock::time_point start_;
  BuildProvenance provenance_;
  BranchRecord branch_;
  const int64_t branch_seed_;  // the scene's (0 where the preset has no such key)
  const double branch_kick_;
  bool kick_due_ = false;
};

template <class Load>
bool RunSkeleton::restart(Load&& load) {
  if (opt_.restart_path.empty()) return false;
  RestartFrom from = read_restart();
  try {
    if (from.plan.branches()) {
      branch_.branch(from.cp, opt_.restart_label.empty() ? opt_.restart_path : opt_.restart_label, from.plan);
      kick_due_ = branch_seed_ != 0 && !(branch_.kick_seed == branch_seed_ && branch_.kick_size == branch_kick_);
    } else {
      branch_.load(from.cp.state);
    }
    load(from);
  } catch (const std::exception& e) {
    unusable(e);
  }
  provenance_.from_checkpoint(from.cp);
  return true;
}

template <class Work>
RunEnd RunSkeleton::run(Work& work, int64_t stop_after_steps) {
  RunEnd end;
  auto last_report = Clock::now(), last_checkpoint = Clock::now();
  int64_t steps_here = 0;
  while (!work.finished()) {
    const StepDone done = work.step();
    steps_here += done.steps;
    if (done.stop) {
      end.stop_reason = done.stop;
      break;
    }
    if (opt_.progress && std::chrono::duration<double>(Clock::now() - last_report).count() >= opt_.progress_interval_s) {
      last_report = Clock::now();
      opt_.progress(work.progress(wall_seconds()));
    }
    // A stop request (cancel, SIGTERM in a worker) writes a checkpoint
    // first, as does the timer or a request (SIGUSR1); presets without
    // checkpoints (binary-collision) just end early.
    const bool stop_now =
        (opt_.stop_requested && opt_.stop_requested()) || (stop_after_steps >= 0 && steps_here >= stop_after_steps);
    checkpoint_if_due(opt_, stop_now, last_checkpoint, [&] {
      if (checkpoints_) write_checkpoint(work.checkpoint_state(), work.time());
    });
    if (stop_now && !work.finished()) {
      end.stop_reason = "interrupted";
      end.interrupted = true;
      break;
    }
  }
  if (!end.interrupted && opt_.checkpoint_at_end && checkpoints_) write_checkpoint(work.checkpoint_state(), work.time());
  end.wall_seconds = wall_seconds();
  if (opt_.progress) opt_.progress(work.progress(end.wall_seconds));
  return end;
}

}  // namespace wetbed
