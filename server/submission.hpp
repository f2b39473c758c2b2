#pragma once
// A sweep file made into what the store keeps: parsed, checked and expanded
// (server/sweep.hpp), each job with its point as JSON and its estimate.
// Between the sweep-file domain (wetbed_sweep) and persistence (wetbed_store),
// neither of which knows the other.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "store.hpp"
#include "sweep.hpp"

namespace wetbed {

// A sweep's start_from (issue 24) resolved against the store and checked
// against every expanded job (the stored job exists and has a checkpoint
// this solver reads, no job changes a physical key): the server's part
// (services.cpp), since it reads and links the checkpoint file. What it
// throws propagates and nothing is stored.
using StartResolver = std::function<BranchStart(const SweepSpec& spec, const std::vector<SweepJob>& jobs)>;

// The sweep and its jobs as the store keeps them. With `start`, the plan
// branches: it keeps `start` and every job's scene_hash is the branched
// hash at start's branch point (branch.hpp), so that reuse only ever
// matches the same branch.
NewSweep to_new_sweep(const SweepSpec& spec, const std::vector<SweepJob>& jobs,
                      const std::optional<BranchStart>& start = std::nullopt);

// Parses and expands a sweep file (SweepError, SweepTooLarge and JobTooLarge
// propagate; see expand_sweep), then resolves its start_from, if it has
// one, with `resolve` (a file with start_from and no resolver: SweepError).
NewSweep plan_sweep(const std::string& sweep_toml, const std::string& source_name, int64_t max_jobs,
                    int64_t max_job_bytes = INT64_MAX, const StartResolver& resolve = {});

// Store::submit_sweep with plan_sweep as its plan: the file is parsed and
// expanded (and its start_from resolved) only when the request id is new
// (or its reuse setting must be known), and nothing is stored when that
// fails. `link` gives each job of a branch its checkpoint (Store::submit_sweep).
SubmitResult submit_sweep_file(Store& store, const std::string& request_id, const std::string& sweep_toml,
                               const std::string& source_name, int64_t max_jobs, int64_t now_ms,
                               int64_t max_job_bytes = INT64_MAX, bool no_reuse = false,
                               const StartResolver& resolve = {}, const CheckpointLinker& link = {});

}  // namespace wetbed
