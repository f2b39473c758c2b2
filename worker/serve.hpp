#pragma once
// `wetbed-worker serve`: leases jobs from a wetbed-server and runs them.
#include <string>
#include <vector>

namespace wetbed::worker {

int cmd_serve(const std::vector<std::string>& args);
extern const char* kServeUsage;

}  // namespace wetbed::worker
