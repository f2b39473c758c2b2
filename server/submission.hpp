#pragma once
// A sweep file made into what the store keeps: parsed, checked and expanded
// (server/sweep.hpp), each job with its point as JSON and its estimate.
// Between the sweep-file domain (wetbed_sweep) and persistence (wetbed_store),
// neither of which knows the other.
#include <cstdint>
#include <string>

#include "store.hpp"
#include "sweep.hpp"

namespace wetbed {

// The sweep and its jobs as the store keeps them.
NewSweep to_new_sweep(const SweepSpec& spec, const std::vector<SweepJob>& jobs);

// Parses and expands a sweep file (SweepError, SweepTooLarge and JobTooLarge
// propagate; see expand_sweep).
NewSweep plan_sweep(const std::string& sweep_toml, const std::string& source_name, int64_t max_jobs,
                    int64_t max_job_bytes = INT64_MAX);

// Store::submit_sweep with plan_sweep as its plan: the file is parsed and
// expanded only when the request id is new (or its reuse setting must be
// known), and nothing is stored when that fails.
SubmitResult submit_sweep_file(Store& store, const std::string& request_id, const std::string& sweep_toml,
                               const std::string& source_name, int64_t max_jobs, int64_t now_ms,
                               int64_t max_job_bytes = INT64_MAX, bool no_reuse = false);

}  // namespace wetbed
