#pragma once
// HDF5 result files (self-describing: every dataset and attribute carries
// `units` and `description`). Written to a temporary name, fsynced, renamed,
// so a reader never sees a half-written file.
#include <string>

#include "wetbed/run/run.hpp"

namespace wetbed {

void write_result_file(const std::string& path, const RunResult& result);

}  // namespace wetbed
