#pragma once
// HDF5 result files (self-describing: every dataset and attribute carries
// `units` and `description`). Written to a temporary name, fsynced, renamed,
// so a reader never sees a half-written file.
#include <string>

#include "wetbed/run/run.hpp"

namespace wetbed {

void write_result_file(const std::string& path, const RunResult& result);

// Reads back what a program needs from a result file (a worker's, or one
// downloaded from the service): the scene (from the summary's scene_toml),
// every summary attribute with its units and description, every time-series
// column, /final and /filtered_drag; snapshots are not read. Throws
// SolverError naming the path for a file that is not a wetbed result.
RunResult read_result_file(const std::string& path);

}  // namespace wetbed
