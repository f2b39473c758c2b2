#pragma once
// The server's persistent job store: sweeps, jobs, leases, attempts and
// results in SQLite (docs/service.md, "Storage"). No gRPC in here; the gRPC layer
// maps the exceptions below to status codes.
//
// The database is DATA_DIR/wetbed.sqlite, opened in WAL mode with
// synchronous=FULL (a commit is on disk before the call returns, so nothing
// acknowledged is lost if the process dies), a busy timeout and foreign keys.
// Every call that changes state is one BEGIN IMMEDIATE ... COMMIT transaction
// (rolled back on any error); reads run in one read transaction (one
// snapshot). The schema is versioned with PRAGMA user_version; migrations are
// applied in order, each in its own transaction.
//
// Times are milliseconds since the epoch passed in by the caller (the clock
// stays outside, so tests control it). A lease is valid while now < expiry:
// a lease whose expiry has passed is stale for heartbeat / complete / fail /
// release even before expire_leases() has requeued its job, so the outcome
// does not depend on when the reaper runs. The server calls expire_leases()
// periodically (and before a long-poll lease).
//
// Job states and transitions:
//   QUEUED    --lease_job-->                  LEASED   (attempts + 1, a new attempt row)
//   LEASED    --complete_job-->               SUCCEEDED
//   LEASED    --fail_job(retryable), attempts < max_attempts--> QUEUED
//   LEASED    --fail_job otherwise-->         FAILED (the worker's reason)
//   LEASED    --release_job-->                QUEUED   (attempts - 1: a give-back does not count)
//   LEASED    --expire_leases, attempts < max_attempts--> QUEUED
//   LEASED    --expire_leases otherwise-->    FAILED ("lease expired N times (max_attempts M)")
//   QUEUED    --cancel_job / cancel_sweep-->  CANCELLED
//   LEASED    --cancel_job / cancel_sweep-->  LEASED with cancel_requested: heartbeats answer
//             cancelled; the worker's fail / release (or the lease's expiry) then -> CANCELLED;
//             a completion that still arrives is accepted (SUCCEEDED: the work is done)
//   FAILED | CANCELLED --retry_job-->         QUEUED   (attempts reset to 0: a fresh budget;
//             the attempt history is kept)
//
// Checkpoints (issue 7): record_checkpoint keeps the latest per job (only with
// the current lease, so a lost worker cannot overwrite its successor's). A
// lease of a job with a checkpoint starts a resumed attempt at the
// checkpoint's simulated time. The checkpoint survives requeues, releases,
// failures and retries, and success (issue 24: a succeeded job can be
// branched from, and a same-hash job whose result is gone resumes from it;
// each succeeded job that checkpointed keeps one file on disk). Only a job
// that takes another job's result (reuse) drops its own.
//
// Reuse (issue 25): in a sweep with reuse on (the default), a job whose
// scene_hash (canonical scene plus solver version) matches a SUCCEEDED job's
// is never run: it becomes SUCCEEDED with that job's result (`reused_from`,
// no attempts) at submission, when the other job completes while this one
// is QUEUED, or when lease_job would otherwise lease it. Only a result whose
// summary declares that very hash (texts.scene_hash, written by the solver
// that made the file) counts, so a result of another solver version is never
// taken; at submission and lease the file must also be there with its
// recorded size. The reused job records the same file (result_path), not a
// copy: result files are never deleted. A job of a reuse sweep that has no
// checkpoint of its own takes, when leased, the latest checkpoint of a job
// with its scene_hash (`checkpoint_from`), as a file of its own made by the
// caller's CheckpointLinker (a hard link), so that either job may drop its
// checkpoint without touching the other's; the lease is then a resumed one.
// A sweep submitted without reuse neither takes results nor checkpoints,
// but its results and checkpoints serve later sweeps.
//
// Twins are not run side by side: lease_job passes over a QUEUED job of a
// reuse sweep while another job with its scene_hash, also of a reuse sweep,
// is running (LEASED with a lease still valid at `now`, and no cancel
// requested), and leases the next job instead (or none). The passed-over job
// stays QUEUED: when the running one completes it takes that result
// (complete_job, above); when it fails, is released, is cancelled or its
// lease expires (even before expire_leases() has run: an expired lease no
// longer counts), it is leasable again and may take that job's checkpoint.
// So no job waits longer than one lease of its twin, and jobs of other
// hashes are not held up. Jobs of sweeps without reuse neither wait nor
// make others wait.
//
// Logs: fail_job and release_job store, with the attempt, the end of the
// worker's log that it sent (cut_log_tail: at most kMaxLogTailBytes, the
// beginning dropped and said so). list_attempts reads them only when asked.
//
// `JobRecord::attempts` counts the attempts that count against max_attempts;
// `AttemptRecord::number` numbers every lease of a job (1, 2, ...), released
// ones included.
//
// A Store is safe to use from several threads (its calls are serialized on
// one connection); several Stores (connections, processes) on one file are
// safe too (SQLite locking; a writer waits up to the busy timeout).
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace wetbed {

// ---- errors --------------------------------------------------------------

// Any store failure; thrown as is for a database error (gRPC: INTERNAL, or
// UNAVAILABLE when `busy()`: the database stayed locked past the busy timeout).
class StoreError : public std::runtime_error {
 public:
  explicit StoreError(const std::string& what, int sqlite_code = 0)
      : std::runtime_error(what), code_(sqlite_code) {}
  int sqlite_code() const { return code_; }
  bool busy() const;

 private:
  int code_;
};

// No sweep / job with that id (gRPC: NOT_FOUND).
class NotFound : public StoreError {
 public:
  using StoreError::StoreError;
};

// The lease id is unknown, expired, ended or superseded (gRPC: FAILED_PRECONDITION).
// The job is unchanged.
class StaleLease : public StoreError {
 public:
  using StoreError::StoreError;
};

// The operation does not apply to the job's state, e.g. retrying a job that
// succeeded (gRPC: FAILED_PRECONDITION).
class WrongState : public StoreError {
 public:
  using StoreError::StoreError;
};

// A malformed argument: a page token not from this list, a negative page
// size, a request id reused for a different sweep file (gRPC: INVALID_ARGUMENT).
class InvalidArgument : public StoreError {
 public:
  using StoreError::StoreError;
};

// ---- records -------------------------------------------------------------

enum class JobState { Queued, Leased, Succeeded, Failed, Cancelled };

// "QUEUED", "LEASED", "SUCCEEDED", "FAILED", "CANCELLED" (as stored).
const char* job_state_name(JobState s);
std::optional<JobState> parse_job_state(std::string_view name);
bool is_terminal(JobState s);  // SUCCEEDED, FAILED, CANCELLED

struct StateCounts {
  int64_t queued = 0, leased = 0, succeeded = 0, failed = 0, cancelled = 0;
  int64_t total() const { return queued + leased + succeeded + failed + cancelled; }
  int64_t of(JobState s) const;
  bool operator==(const StateCounts&) const = default;
};

struct SweepRecord {
  int64_t id = 0;
  std::string name;         // the sweep file's `name`
  std::string request_id;   // "" when none was given
  std::string source_name;  // the file name the client gave, for messages
  std::string sweep_toml;   // the sweep file as submitted
  std::string preset;
  int64_t priority = 0;
  int64_t max_attempts = 0;
  int64_t job_count = 0;
  int64_t created_at_ms = 0;
  bool cancelled = false;  // cancel_sweep was called
  double checkpoint_every_s = 600.0;  // wall seconds between checkpoint uploads (0: none)
  bool reuse = true;       // jobs may take earlier results and checkpoints (see "Reuse" above)
  StateCounts counts;      // jobs by state, at the time of the read
};

// What a worker last reported (heartbeat).
struct Progress {
  double sim_time = 0.0;  // simulated time reached, s
  double t_end = 0.0;     // simulated time to reach, s (0: unknown)
  double fraction = 0.0;  // 0..1
  std::optional<double> slip;      // current slip estimate, m/s
  std::optional<double> slip_sem;  // its standard error, m/s
};

// The latest checkpoint (restart file) a worker uploaded for a job.
struct CheckpointRecord {
  std::string path;  // relative to the data folder
  int64_t size = 0;  // bytes
  std::string sha256;
  double sim_time = 0.0;  // simulated time it holds, s
  int64_t at_ms = 0;      // when it was stored
};

// What a job needs (wetbed::estimate_resources of its scene, at submission).
struct JobEstimate {
  int64_t particles = 0, cells = 0, bytes = 0;
  bool operator==(const JobEstimate&) const = default;
};

// Another job, by id and by its place in its sweep.
struct JobRef {
  int64_t job_id = 0, sweep_id = 0, index = 0;
  bool operator==(const JobRef&) const = default;
};

struct JobRecord {
  int64_t id = 0;
  int64_t sweep_id = 0;
  int64_t index = 0;       // position in the sweep's expansion
  std::string point_json;  // the swept values, {"Bo": 5.0, "seed": 7} (keys sorted)
  int64_t replicate = 0;
  std::optional<int64_t> seed;  // the scene's seed, for presets that have one
  std::string scene_toml;       // canonical scene text, defaults filled
  std::string scene_hash;
  int64_t priority = 0;  // the sweep's
  JobState state = JobState::Queued;
  int64_t attempts = 0;  // counted attempts so far
  int64_t max_attempts = 0;  // the sweep's
  std::string lease_id;  // the current lease ("" unless LEASED)
  std::optional<int64_t> lease_expires_at_ms;
  std::string worker;    // the current or last worker
  bool cancel_requested = false;  // cancelled while leased; the worker is told
  std::optional<Progress> progress;  // since the current / last lease
  std::optional<int64_t> progress_at_ms;
  std::string failure_reason;  // FAILED: why; QUEUED after a failure: the last failure
  std::string result_path;     // SUCCEEDED: the result file, relative to the data folder
  int64_t result_size = 0;
  std::string result_sha256;
  std::string summary_json;
  std::optional<CheckpointRecord> checkpoint;  // the latest; kept when the job succeeds
  double checkpoint_every_s = 600.0;           // the sweep's
  int64_t resumed_attempts = 0;                // attempts that started from a checkpoint
  std::optional<JobEstimate> estimate;         // none for a scene the solver no longer accepts
  bool reuse = true;                           // the sweep's
  std::optional<JobRef> reused_from;           // SUCCEEDED with this job's result, without running
  std::optional<JobRef> checkpoint_from;       // its checkpoint came from this job's
  std::optional<JobRef> start_from;            // it branches from this job's checkpoint (its sweep's start_from)
  int64_t created_at_ms = 0;
  int64_t updated_at_ms = 0;
  std::optional<int64_t> finished_at_ms;  // when it reached a terminal state
};

// Who runs a job (the lease request).
struct WorkerInfo {
  std::string worker;  // worker name / id
  std::string host;
  std::string slurm_job_id;                       // "" outside Slurm
  std::optional<int64_t> slurm_array_task_id;     // array jobs only
  std::optional<int64_t> max_memory_bytes;        // lease only jobs whose estimate fits (none: any job)
};

struct AttemptRecord {
  int64_t id = 0;
  int64_t job_id = 0;
  int64_t number = 0;  // 1, 2, ... per job
  WorkerInfo worker;
  std::string lease_id;
  int64_t started_at_ms = 0;
  std::optional<int64_t> ended_at_ms;
  // "" while running; "succeeded", "failed", "released", "lease expired", "cancelled"
  std::string outcome;
  std::string message;  // the worker's failure reason, when there is one
  double sim_time_covered = 0.0;  // the last reported simulated time, s
  double start_sim_time = 0.0;    // where it started: 0, or its checkpoint's time when resumed, s
  bool resumed = false;           // started from a checkpoint of an earlier attempt
  int64_t checkpoints = 0;        // checkpoints it uploaded
  int64_t log_tail_bytes = 0;     // the size of the stored log tail (0: none)
  std::string log_tail;           // the end of the worker's log (list_attempts with_logs only)
};

// A sweep's start_from (issue 24): the job named, its checkpoint (the file
// to link for each job, relative to the data folder) and where that
// checkpoint stands (branch.hpp's BranchPoint: the hash of the run that
// wrote it and its simulated time).
struct BranchStart {
  int64_t from_job_id = 0;
  CheckpointRecord checkpoint;
  std::string run_hash;
  double time_s = 0.0;
};

// One job of a sweep to store: parsed, validated and expanded by the
// caller (server/submission.hpp), so the store does not read sweep files.
struct NewJob {
  int64_t index = 0;            // 0-based position in the expansion
  std::string point_json;       // the swept values as JSON, keys sorted
  int64_t replicate = 0;
  std::optional<int64_t> seed;  // the scene's seed, for presets that have one
  std::string scene_toml;       // canonical scene text, defaults filled
  std::string scene_hash;       // for a branch (NewSweep::start), the branched hash (branch.hpp)
  JobEstimate estimate;
};

// A sweep to store, with every job.
struct NewSweep {
  std::string name;    // the display name
  std::string preset;  // its name ("fluidized")
  int64_t priority = 0;
  int64_t max_attempts = 3;
  double checkpoint_every_s = 600.0;
  bool reuse = true;  // the file's setting (the request's no_reuse is apart)
  std::optional<BranchStart> start;  // its start_from, resolved and checked (server/services.cpp)
  std::vector<NewJob> jobs;
};

struct SubmitResult {
  int64_t sweep_id = 0;
  int64_t job_count = 0;
  bool existing = false;  // true: the request id was seen before; nothing was created
  int64_t reused = 0;     // jobs that took an earlier job's result (SUCCEEDED at once)
};

// Gives `job` a checkpoint file of its own with the content of `from` (a
// same-hash job's latest): its path relative to the data folder, or nullopt
// when that cannot be done (the job then starts without one). Called inside
// lease_job's (or submit_sweep's) transaction; should that transaction fail,
// the caller removes the files it made.
using CheckpointLinker = std::function<std::optional<std::string>(const JobRecord& job, const CheckpointRecord& from)>;

struct Lease {
  std::string lease_id;  // 32 hex digits (128 random bits)
  int64_t expires_at_ms = 0;
  int64_t attempt_number = 0;
  JobRecord job;  // as leased (state LEASED)
};

// A lease that expire_leases() ended, and its job.
struct ExpiredLease {
  int64_t sweep_id = 0, index = 0;
  std::string lease_id;
};

struct HeartbeatReply {
  bool cancelled = false;  // stop: the job or its sweep was cancelled
  int64_t expires_at_ms = 0;
};

struct CancelResult {
  int64_t cancelled = 0;  // jobs now CANCELLED (were queued)
  int64_t requested = 0;  // leased jobs flagged: their worker is told at the next heartbeat
};

template <class T>
struct Page {
  std::vector<T> items;
  std::string next_page_token;  // "" on the last page
};

// ---- the store -----------------------------------------------------------

inline constexpr int64_t kSchemaVersion = 6;
// The most of a worker's log an attempt keeps (its end).
inline constexpr size_t kMaxLogTailBytes = 64 * 1024;

// `log` as an attempt keeps it: unchanged when it has at most
// kMaxLogTailBytes; else its end, from the start of a line when one begins
// near the cut, after a first line that says how many bytes were cut and
// the limit, all of it at most kMaxLogTailBytes.
std::string cut_log_tail(const std::string& log);
inline constexpr int64_t kDefaultPageSize = 50;
inline constexpr int64_t kMaxPageSize = 1000;  // larger sizes are reduced to this
inline constexpr int kBusyTimeoutMs = 5000;

class Store {
 public:
  // Opens (creating the folder and the database if needed) DIR/wetbed.sqlite
  // and migrates it to kSchemaVersion. Throws StoreError, also for a database
  // whose schema is newer than this code knows.
  static Store open(const std::filesystem::path& data_dir);

  Store(Store&&) noexcept;
  Store& operator=(Store&&) noexcept;
  ~Store();

  const std::filesystem::path& database_path() const;
  int64_t schema_version() const;

  // Stores a sweep and all its jobs (QUEUED) in one transaction. `plan`
  // gives them, parsed and expanded (server/submission.hpp makes it from a
  // sweep file); it is called at most once, outside the store's lock (so it
  // may read the store), and what it throws propagates with nothing stored. A non-empty request id seen
  // before returns the first answer (existing = true) and creates nothing;
  // the same id with a different sweep file is refused (InvalidArgument).
  // The sweep reuses results unless its plan says reuse = false or
  // `no_reuse` is given (see "Reuse" above); a request id seen before with
  // the other setting is refused (InvalidArgument).
  // With a plan's `start` (the sweep's start_from, resolved and checked by
  // the caller, who also gave each job the branched scene_hash), every job
  // records start_from and, unless it takes a result, gets its own
  // checkpoint made by `link` from start->checkpoint (checkpoint_from the
  // same job); a link that fails refuses the whole sweep (StoreError), and
  // the caller removes the files it made.
  SubmitResult submit_sweep(const std::string& request_id, const std::string& sweep_toml,
                            const std::string& source_name, const std::function<NewSweep()>& plan, int64_t now_ms,
                            bool no_reuse = false, const CheckpointLinker& link = {});

  // Reads. NotFound for an unknown id. Lists are in id / index order; a page
  // token continues after the last item returned, so a list read page by page
  // gives every item once even while other sweeps are added. page_size 0 means
  // kDefaultPageSize; negative page sizes and foreign tokens: InvalidArgument.
  SweepRecord get_sweep(int64_t sweep_id);
  StateCounts count_jobs(int64_t sweep_id);
  // newest_first lists by descending id (the API's order); its tokens are
  // not accepted by the oldest-first list and vice versa.
  Page<SweepRecord> list_sweeps(int64_t page_size, const std::string& page_token, bool newest_first = false);
  Page<JobRecord> list_jobs(int64_t sweep_id, std::optional<JobState> state, int64_t page_size,
                            const std::string& page_token);
  JobRecord get_job(int64_t job_id);
  // The job at `index` of the sweep's expansion (the API's "sweeps/{sweep}/jobs/{index}").
  // NotFound names the sweep or the index and the sweep's job count.
  JobRecord get_job_at(int64_t sweep_id, int64_t index);
  // Every attempt of the job, oldest first; their log tails only `with_logs`
  // (log_tail_bytes always).
  std::vector<AttemptRecord> list_attempts(int64_t job_id, bool with_logs = false);

  // The queued job of the highest priority, oldest first (ties: sweep id, then
  // job index), leased to the worker until now + lease_ms; with
  // worker.max_memory_bytes, the first whose estimate fits it. nullopt when no
  // such job is queued. A job of a reuse sweep is passed over while a
  // same-hash job of a reuse sweep runs ("Twins are not run side by side"
  // above), and is first satisfied from a succeeded same-hash job if there
  // is one (and the next one picked); one without a checkpoint gets a
  // same-hash job's latest through `link` (none without it).
  // `freed_checkpoints`, when given, receives the checkpoint files of jobs
  // satisfied here, which the caller deletes after the call.
  std::optional<Lease> lease_job(const WorkerInfo& worker, int64_t now_ms, int64_t lease_ms,
                                 const CheckpointLinker& link = {},
                                 std::vector<std::string>* freed_checkpoints = nullptr);

  // Extends the lease to now + lease_ms and stores the progress. StaleLease
  // when the lease is not the job's current, unexpired lease.
  HeartbeatReply heartbeat(const std::string& lease_id, const Progress& progress, int64_t now_ms,
                           int64_t lease_ms);

  // Records the result: SUCCEEDED, the attempt "succeeded". Only with the
  // current lease, so only once (the lease ends here); StaleLease otherwise,
  // the job unchanged. The hash the result declares (summary_json's
  // texts.scene_hash) is kept; when it is the job's scene_hash, every QUEUED
  // job with that hash in a reuse sweep takes this result at once (their
  // checkpoint files go to `freed_checkpoints`, for the caller to delete).
  JobRecord complete_job(const std::string& lease_id, const std::string& result_path, int64_t result_size,
                         const std::string& result_sha256, const std::string& summary_json, int64_t now_ms,
                         std::vector<std::string>* freed_checkpoints = nullptr);

  // The worker could not run the job: retryable and attempts < max_attempts
  // -> QUEUED (reason kept as the last failure), otherwise FAILED with the
  // reason. A cancel-requested job becomes CANCELLED. StaleLease as above.
  // `log_tail` (the end of the worker's log, cut_log_tail) is kept with the attempt.
  JobRecord fail_job(const std::string& lease_id, const std::string& reason, bool retryable, int64_t now_ms,
                     const std::string& log_tail = "");

  // The worker gives the job back unfinished (e.g. SIGTERM): QUEUED, the
  // attempt "released", and it does not count against max_attempts. A
  // cancel-requested job becomes CANCELLED. StaleLease as above. `log_tail`
  // as for fail_job.
  JobRecord release_job(const std::string& lease_id, int64_t now_ms, const std::string& reason = "",
                        const std::string& log_tail = "");

  // Stores a checkpoint uploaded under the current lease as the job's latest
  // (the attempt's checkpoint count and covered time go up). Returns the path
  // of the checkpoint it replaces ("" if none or the same) for the caller to
  // delete after the commit. StaleLease as above; InvalidArgument for a
  // checkpoint older (in simulated time) than the stored one.
  std::string record_checkpoint(const std::string& lease_id, const CheckpointRecord& checkpoint, int64_t now_ms);

  // Every LEASED job whose lease expired (expiry <= now): the attempt "lease
  // expired"; requeued while attempts < max_attempts, else FAILED ("lease
  // expired N times (max_attempts M)"); CANCELLED if a cancel was requested.
  // Returns how many leases expired; `expired`, when given, receives them
  // (their uploads are of no further use: the caller deletes them).
  int64_t expire_leases(int64_t now_ms, std::vector<ExpiredLease>* expired = nullptr);
  // Every LEASED job's lease runs at least until `until_ms`: called at start,
  // so that workers that kept running while the server was down can
  // heartbeat (and deliver) before their leases are judged. Returns how many
  // leases were extended.
  int64_t extend_leases(int64_t until_ms);

  // Queued jobs -> CANCELLED at once; leased jobs flagged (see above); jobs in
  // a terminal state are left alone. NotFound for an unknown id. Cancelling
  // again is harmless.
  CancelResult cancel_sweep(int64_t sweep_id, int64_t now_ms);
  CancelResult cancel_job(int64_t job_id, int64_t now_ms);

  // FAILED or CANCELLED -> QUEUED with attempts reset to 0 and the failure
  // cleared (the attempt history stays). WrongState for other states.
  JobRecord retry_job(int64_t job_id, int64_t now_ms);

 private:
  struct Impl;
  explicit Store(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// A new lease id: 32 lowercase hex digits (128 random bits).
std::string new_lease_id();

}  // namespace wetbed
