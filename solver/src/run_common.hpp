#pragma once
// Pieces shared by the DEM-only and the coupled run loops: summary entries,
// restart checks and when to checkpoint.
#include <chrono>
#include <string>

#include "wetbed/checkpoint.hpp"
#include "wetbed/run.hpp"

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
