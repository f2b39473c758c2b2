#pragma once
// Sweep files: a base scene plus axes, expanded into one validated scene per
// job. The server parses and expands what a client submits (docs/service.md,
// "Flow" 1), so every rule is checked here, never trusted from the client.
//
//   name = "bond-scan"
//   max_attempts = 3             # optional, 1..100
//   priority = 0                 # optional, -1000..1000
//   checkpoint_every = 10        # optional, minutes of wall time between checkpoint
//                                # uploads while a job runs; 0: none (issue 7)
//   reuse = true                 # optional: a job whose scene_hash matches a
//                                # succeeded job's takes that result without
//                                # running, and one without a checkpoint starts
//                                # from a same-hash job's; false runs every job
//                                # from t = 0 (issue 25)
//   start_from = "sweeps/3/jobs/0"  # optional: every job branches from that stored
//                                # job's latest checkpoint (issue 24; its physical
//                                # keys must match, docs/model.md "Branching a run";
//                                # its replicates differ by branch_seed)
//   [scene]                      # any scene key; preset required
//   preset = "fluidized"
//   [sweep]
//   mode = "cartesian"           # "zip" | "list" ([[sweep.points]])
//   Bo = [0, 5, 10, 25]          # or { linspace = [a, b, n] } / { logspace = [a, b, n] }
//   replicates = 1
//
// Expansion order: points in mode order (cartesian: first axis outermost),
// and each point's replicates next to each other: index = point * replicates + r.
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "wetbed/scene/scene.hpp"

namespace wetbed {

// A sweep file or spec that cannot be accepted; the message names the file,
// line and key (and, for an invalid expanded scene, the point and the
// solver's message).
class SweepError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The expansion would exceed the caller's job limit (the server answers
// RESOURCE_EXHAUSTED rather than INVALID_ARGUMENT).
class SweepTooLarge : public SweepError {
 public:
  using SweepError::SweepError;
};

// checkpoint_every (minutes): 0, or kCheckpointEveryMinMin..kCheckpointEveryMaxMin.
// The default balances lost work (at most 10 minutes per lost worker) against
// upload traffic (a study-size checkpoint is tens of MB).
inline constexpr double kCheckpointEveryDefaultMin = 10.0;
inline constexpr double kCheckpointEveryMinMin = 0.01, kCheckpointEveryMaxMin = 10080.0;

struct SweepAxis {
  std::string key;
  std::vector<SceneValue> values;
};

struct SweepSpec {
  std::string name;
  int64_t max_attempts = 3;
  int64_t priority = 0;
  // Wall-clock minutes between the checkpoints a worker uploads (0: none).
  double checkpoint_every_min = kCheckpointEveryDefaultMin;
  // Whether jobs may take the result (or a checkpoint) of an earlier job of
  // the same scene_hash instead of running (from t = 0).
  bool reuse = true;
  // A stored job, "sweeps/{sweep}/jobs/{job}", whose latest checkpoint every
  // job branches from; "" when the jobs start at t = 0. The server checks
  // that the job and its checkpoint exist and that the physical keys match.
  std::string start_from;
  Preset preset = Preset::Fluidized;
  std::map<std::string, SceneValue> base;  // [scene] values as given (without preset)
  std::string mode = "cartesian";
  std::vector<SweepAxis> axes;  // list mode: one axis per key, values per point
  int64_t replicates = 1;

  // Where things came from, for messages: `source` names the file, `lines`
  // maps dotted keys ("max_attempts", "scene", "scene.phi", "sweep",
  // "sweep.Bo", "sweep.points.2") to their line. Empty for a spec built in
  // code; messages then carry no line.
  std::string source = "sweep";
  std::map<std::string, int64_t> lines;
};

// A job whose estimated memory (estimate_resources) is above the caller's
// limit (the server's --max-job-memory; RESOURCE_EXHAUSTED). The message
// names the job (its index and point), the estimate and the limit.
class JobTooLarge : public SweepTooLarge {
 public:
  using SweepTooLarge::SweepTooLarge;
};

struct SweepJob {
  int64_t index = 0;                        // 0-based position in the expansion
  // Swept values (axis key -> value), plus when replicates > 1 "seed", or
  // "branch_seed" with start_from (the replicates of a branch share the seed).
  std::map<std::string, SceneValue> point;
  int64_t replicate = 0;                    // 0..replicates-1
  Scene scene;                              // validated, defaults filled
  std::string scene_toml;                   // scene.to_toml()
  std::string scene_hash;                   // wetbed::scene_hash(scene_toml) (run.hpp)
  ResourceEstimate estimate;                // estimate_resources(scene)
};

// Limits of the sweep-level fields (inclusive).
inline constexpr int64_t kMaxAttemptsMin = 1, kMaxAttemptsMax = 100;
inline constexpr int64_t kPriorityMin = -1000, kPriorityMax = 1000;
inline constexpr int64_t kReplicatesMin = 1, kReplicatesMax = 1000;
inline constexpr int64_t kSpaceCountMax = 100000;  // n of a linspace / logspace, and their sum over the file
inline constexpr size_t kNameMaxBytes = 200;

// Parses and checks a sweep file (structure, types, key names, ranges of the
// sweep fields). Scene values are checked when expanding. Throws SweepError.
SweepSpec parse_sweep(const std::string& toml_text, const std::string& source = "sweep");
SweepSpec load_sweep_file(const std::string& path);

// The number of jobs the spec expands to, computed without expanding
// (saturates at INT64_MAX). Throws SweepError for a spec that is not well formed.
int64_t sweep_job_count(const SweepSpec& spec);

// Every job with its validated scene and its resource estimate. Throws
// SweepTooLarge when the count exceeds max_jobs (checked first), SweepError
// for an invalid spec or a point whose scene the solver refuses, JobTooLarge
// for the first job whose estimated memory is above max_job_bytes.
std::vector<SweepJob> expand_sweep(const SweepSpec& spec, int64_t max_jobs = 10000,
                                   int64_t max_job_bytes = INT64_MAX);

// start_from's sweep and job ("sweeps/3/jobs/0": 3 and 0); false for any
// other text.
bool parse_start_from(const std::string& name, int64_t* sweep, int64_t* job);

// replicate_seed (replicate r's seed or branch_seed): wetbed/scene/scene.hpp,
// which the speed-against-error ladder shares.


}  // namespace wetbed
