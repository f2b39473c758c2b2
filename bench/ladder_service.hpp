#pragma once
// wetbed-bench accuracy --server: the ladder's runs as sweeps of the service
// (docs/speed-vs-error.md, "As a sweep"). The bench talks to the server
// through the `wetbed` client binary (submit, watch, download), the same
// commands a user types, so it needs no gRPC of its own; the sweep files it
// submits are written next to the report.
#include <map>
#include <string>
#include <vector>

#include "wetbed/scene/scene.hpp"

namespace wetbed_bench {

struct ServiceClient {
  std::string client;      // the wetbed binary
  std::string server;      // --server ADDR ("" : the client's default, $WETBED_SERVER)
  std::string token_file;  // --token-file FILE ("" : $WETBED_TOKEN)
};

// The wetbed client beside this executable (build/bin/wetbed), else "wetbed" on PATH.
std::string default_client_path();

// A scene value as TOML (floats always with a '.' or an exponent, so they stay floats).
std::string toml_value(const wetbed::SceneValue& v);

// A sweep file: `name`, optional start_from and replicates, the base scene's
// every key but those in `leave_out` under [scene], and (when `points` is not
// empty) a list sweep with one [[sweep.points]] per entry.
std::string sweep_file_text(const std::string& name, const std::string& start_from, int replicates,
                            const wetbed::Scene& base, const std::vector<std::string>& leave_out,
                            const std::vector<std::map<std::string, wetbed::SceneValue>>& points);

// Submits the file; returns the sweep's name (sweeps/N). Throws SolverError
// with the client's message when it refuses.
std::string submit_sweep(const ServiceClient& c, const std::string& path);
// Follows the sweep until every job has ended (`wetbed watch`, its lines on
// stderr); throws when a job failed or was cancelled.
void watch_sweep(const ServiceClient& c, const std::string& sweep);
// Downloads every result into dir; returns the file of each job index, in order.
std::vector<std::string> download_sweep(const ServiceClient& c, const std::string& sweep, const std::string& dir,
                                        int jobs);

}  // namespace wetbed_bench
