#pragma once
// Summary pieces shared by the DEM-only and the coupled run loops.
#include <string>

#include "wetbed/checkpoint.hpp"
#include "wetbed/run.hpp"

namespace wetbed {

void record_common(Summary& s, const Scene& sc, const DemEngine& e, double wall, const std::string& stop);
void record_end_state(Summary& s, const TimeSeries& ts, double n);
// The checkpoint at `path`, refused (SceneError, SolverError) unless it was
// written by this solver version for this scene; only t_end may differ (a
// run may be extended).
Checkpoint read_restart_checkpoint(const std::string& path, const std::string& scene_toml);

}  // namespace wetbed
