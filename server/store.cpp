#include "store.hpp"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <fstream>
#include <type_traits>
#include <utility>

#include <nlohmann/json.hpp>

#include "wetbed/random.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/core/message_text.hpp"

namespace wetbed {

bool StoreError::busy() const {
  const int primary = code_ & 0xff;
  return primary == SQLITE_BUSY || primary == SQLITE_LOCKED;
}

const char* job_state_name(JobState s) {
  switch (s) {
    case JobState::Queued: return "QUEUED";
    case JobState::Leased: return "LEASED";
    case JobState::Succeeded: return "SUCCEEDED";
    case JobState::Failed: return "FAILED";
    case JobState::Cancelled: return "CANCELLED";
  }
  return "?";
}

std::optional<JobState> parse_job_state(std::string_view name) {
  for (JobState s : {JobState::Queued, JobState::Leased, JobState::Succeeded, JobState::Failed, JobState::Cancelled})
    if (name == job_state_name(s)) return s;
  return std::nullopt;
}

bool is_terminal(JobState s) {
  return s == JobState::Succeeded || s == JobState::Failed || s == JobState::Cancelled;
}

int64_t StateCounts::of(JobState s) const {
  switch (s) {
    case JobState::Queued: return queued;
    case JobState::Leased: return leased;
    case JobState::Succeeded: return succeeded;
    case JobState::Failed: return failed;
    case JobState::Cancelled: return cancelled;
  }
  return 0;
}

std::string new_lease_id() { return random_hex(16); }

std::string cut_log_tail(const std::string& log) {
  if (log.size() <= kMaxLogTailBytes) return log;
  // The note is at most ~120 bytes; the rest is the log's end, from the
  // start of a line when one begins within the first 1000 bytes kept.
  constexpr size_t kNoteRoom = 160;
  size_t from = log.size() - (kMaxLogTailBytes - kNoteRoom);
  const size_t line = log.find('\n', from);
  if (line != std::string::npos && line + 1 < log.size() && line + 1 - from <= 1000) from = line + 1;
  const std::string note = "[the first " + std::to_string(from) + " of " + std::to_string(log.size()) +
                           " bytes of this log were cut: an attempt keeps at most " +
                           std::to_string(kMaxLogTailBytes) + "]\n";
  return note + log.substr(from);
}

namespace {

// ---- SQLite wrappers -------------------------------------------------------

[[noreturn]] void fail(sqlite3* db, int rc, const std::string& what) {
  const char* msg = db ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
  throw StoreError("database error: " + what + ": " + (msg ? msg : "?"), rc);
}

void exec(sqlite3* db, const char* sql) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db, sql, nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    const std::string msg = err ? err : sqlite3_errstr(rc);
    sqlite3_free(err);
    throw StoreError(std::string("database error: ") + sql + ": " + msg, rc);
  }
}

// Bytes bound as a BLOB (NULL when empty), not as text.
struct Blob {
  const std::string& bytes;
};

// One prepared statement. Parameters are bound in order with bind(...);
// columns are read in order with the next_* calls after a step() that
// returned a row.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db), sql_(sql) {
    const int rc = sqlite3_prepare_v2(db, sql, -1, &s_, nullptr);
    if (rc != SQLITE_OK) fail(db, rc, std::string("prepare ") + sql);
  }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  ~Stmt() { sqlite3_finalize(s_); }

  template <class... A>
  Stmt& bind(const A&... args) {
    (bind_one(args), ...);
    return *this;
  }

  // true: a row is ready; false: done.
  bool step() {
    col_ = 0;
    const int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    fail(db_, rc, std::string("step ") + sql_);
  }
  // Runs a statement that returns no rows; the number of rows changed.
  int64_t run() {
    while (step()) {
    }
    return sqlite3_changes64(db_);
  }

  bool next_is_null() const { return sqlite3_column_type(s_, col_) == SQLITE_NULL; }
  int64_t next_i64() { return sqlite3_column_int64(s_, col_++); }
  double next_real() { return sqlite3_column_double(s_, col_++); }
  bool next_bool() { return next_i64() != 0; }
  std::string next_text() {
    const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(s_, col_));
    const int n = sqlite3_column_bytes(s_, col_);
    ++col_;
    return p ? std::string(p, static_cast<size_t>(n)) : std::string();
  }
  std::optional<int64_t> next_opt_i64() {
    if (next_is_null()) {
      ++col_;
      return std::nullopt;
    }
    return next_i64();
  }
  // A BLOB (or TEXT) column's bytes; "" for NULL.
  std::string next_blob() {
    const auto* p = static_cast<const char*>(sqlite3_column_blob(s_, col_));
    const int n = sqlite3_column_bytes(s_, col_);
    ++col_;
    return p ? std::string(p, static_cast<size_t>(n)) : std::string();
  }
  std::optional<double> next_opt_real() {
    if (next_is_null()) {
      ++col_;
      return std::nullopt;
    }
    return next_real();
  }

 private:
  void check(int rc) {
    if (rc != SQLITE_OK) fail(db_, rc, std::string("bind ") + sql_);
  }
  void bind_one(int64_t v) { check(sqlite3_bind_int64(s_, ++param_, v)); }
  void bind_one(int v) { bind_one(static_cast<int64_t>(v)); }
  void bind_one(bool v) { bind_one(static_cast<int64_t>(v ? 1 : 0)); }
  void bind_one(double v) { check(sqlite3_bind_double(s_, ++param_, v)); }  // NaN is stored as NULL
  void bind_one(std::nullopt_t) { check(sqlite3_bind_null(s_, ++param_)); }
  void bind_one(const std::string& v) {
    check(sqlite3_bind_text64(s_, ++param_, v.data(), v.size(), SQLITE_TRANSIENT, SQLITE_UTF8));
  }
  void bind_one(const char* v) { bind_one(std::string(v)); }
  void bind_one(const Blob& v) {
    if (v.bytes.empty()) check(sqlite3_bind_null(s_, ++param_));
    else check(sqlite3_bind_blob64(s_, ++param_, v.bytes.data(), v.bytes.size(), SQLITE_TRANSIENT));
  }
  template <class T>
  void bind_one(const std::optional<T>& v) {
    if (v) bind_one(*v);
    else bind_one(std::nullopt);
  }

  sqlite3* db_;
  const char* sql_;
  sqlite3_stmt* s_ = nullptr;
  int param_ = 0;
  int col_ = 0;
};

// A transaction: BEGIN IMMEDIATE for writes (the write lock is taken up front,
// waiting up to the busy timeout, so a write never fails half way on a lock),
// BEGIN for reads (one snapshot). Rolled back unless committed.
class Txn {
 public:
  enum Kind { Read, Write };
  Txn(sqlite3* db, Kind kind) : db_(db) { exec(db, kind == Write ? "BEGIN IMMEDIATE" : "BEGIN"); }
  Txn(const Txn&) = delete;
  Txn& operator=(const Txn&) = delete;
  ~Txn() {
    if (!done_ && !sqlite3_get_autocommit(db_)) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
  }
  void commit() {
    exec(db_, "COMMIT");
    done_ = true;
  }

 private:
  sqlite3* db_;
  bool done_ = false;
};

// ---- schema ----------------------------------------------------------------

struct Migration {
  int64_t version;
  const char* sql;
};

// Applied in order, each in its own transaction together with the new
// user_version. Never edit a released migration; add the next one.
const Migration kMigrations[] = {
    {1, R"sql(
CREATE TABLE sweeps (
  id           INTEGER PRIMARY KEY AUTOINCREMENT,
  name         TEXT NOT NULL,
  request_id   TEXT UNIQUE,                 -- NULL: none given
  source_name  TEXT NOT NULL,
  sweep_toml   TEXT NOT NULL,
  preset       TEXT NOT NULL,
  priority     INTEGER NOT NULL,
  max_attempts INTEGER NOT NULL CHECK (max_attempts >= 1),
  job_count    INTEGER NOT NULL,
  created_at   INTEGER NOT NULL,            -- ms since the epoch
  cancelled    INTEGER NOT NULL DEFAULT 0 CHECK (cancelled IN (0, 1))
);

CREATE TABLE jobs (
  id                INTEGER PRIMARY KEY AUTOINCREMENT,
  sweep_id          INTEGER NOT NULL REFERENCES sweeps(id),
  job_index         INTEGER NOT NULL,
  priority          INTEGER NOT NULL,       -- the sweep's, copied for the queue index
  point_json        TEXT NOT NULL,
  replicate         INTEGER NOT NULL,
  seed              INTEGER,
  scene_toml        TEXT NOT NULL,
  scene_hash        TEXT NOT NULL,
  state             TEXT NOT NULL
                    CHECK (state IN ('QUEUED', 'LEASED', 'SUCCEEDED', 'FAILED', 'CANCELLED')),
  attempts          INTEGER NOT NULL DEFAULT 0,
  lease_id          TEXT UNIQUE,            -- set only while LEASED
  lease_expires_at  INTEGER,
  worker            TEXT,
  cancel_requested  INTEGER NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
  progress_sim_time REAL,
  progress_t_end    REAL,
  progress_fraction REAL,
  progress_slip     REAL,
  progress_slip_sem REAL,
  progress_at       INTEGER,
  failure_reason    TEXT,
  result_path       TEXT,
  result_size       INTEGER,
  result_sha256     TEXT,
  summary_json      TEXT,
  checkpoint_path   TEXT,
  checkpoint_sha256 TEXT,
  created_at        INTEGER NOT NULL,
  updated_at        INTEGER NOT NULL,
  finished_at       INTEGER,
  UNIQUE (sweep_id, job_index),
  CHECK ((state = 'LEASED') = (lease_id IS NOT NULL))
);
CREATE INDEX jobs_queue ON jobs (priority DESC, sweep_id, job_index) WHERE state = 'QUEUED';
CREATE INDEX jobs_leases ON jobs (lease_expires_at) WHERE state = 'LEASED';
CREATE INDEX jobs_sweep_state ON jobs (sweep_id, state);

CREATE TABLE attempts (
  id                  INTEGER PRIMARY KEY AUTOINCREMENT,
  job_id              INTEGER NOT NULL REFERENCES jobs(id),
  number              INTEGER NOT NULL,
  worker              TEXT NOT NULL,
  host                TEXT NOT NULL,
  slurm_job_id        TEXT,
  slurm_array_task_id INTEGER,
  lease_id            TEXT NOT NULL UNIQUE,
  started_at          INTEGER NOT NULL,
  ended_at            INTEGER,
  outcome             TEXT,                 -- NULL while running
  message             TEXT,
  sim_time_covered    REAL NOT NULL DEFAULT 0,
  UNIQUE (job_id, number)
);
)sql"},
    // Issue 7: checkpoints for resuming a job on another worker.
    {2, R"sql(
ALTER TABLE sweeps ADD COLUMN checkpoint_every_s REAL NOT NULL DEFAULT 600;  -- 0: none
ALTER TABLE jobs ADD COLUMN checkpoint_size INTEGER;
ALTER TABLE jobs ADD COLUMN checkpoint_sim_time REAL;                         -- s
ALTER TABLE jobs ADD COLUMN checkpoint_at INTEGER;                            -- ms since the epoch
ALTER TABLE attempts ADD COLUMN start_sim_time REAL NOT NULL DEFAULT 0;       -- s
ALTER TABLE attempts ADD COLUMN resumed INTEGER NOT NULL DEFAULT 0 CHECK (resumed IN (0, 1));
ALTER TABLE attempts ADD COLUMN checkpoints INTEGER NOT NULL DEFAULT 0;       -- uploaded in this attempt
)sql"},
    // Issue 25: each job's resource estimate (estimate_resources), so that a
    // worker is leased only jobs that fit its --max-memory. Jobs stored before
    // get theirs when the store is opened (backfill_estimates).
    {3, R"sql(
ALTER TABLE jobs ADD COLUMN estimate_particles INTEGER;
ALTER TABLE jobs ADD COLUMN estimate_cells INTEGER;
ALTER TABLE jobs ADD COLUMN estimate_bytes INTEGER;
)sql"},
    // Issue 25: result reuse. result_scene_hash is the hash a result declares
    // (its summary's texts.scene_hash): a result is reused only when that is
    // the job's scene_hash. Results stored before get theirs from the summary.
    {4, R"sql(
ALTER TABLE sweeps ADD COLUMN reuse INTEGER NOT NULL DEFAULT 1 CHECK (reuse IN (0, 1));
ALTER TABLE jobs ADD COLUMN result_scene_hash TEXT;
ALTER TABLE jobs ADD COLUMN reused_from INTEGER;      -- jobs.id of the job that computed the result
ALTER TABLE jobs ADD COLUMN checkpoint_from INTEGER;  -- jobs.id whose checkpoint it took
CREATE INDEX jobs_scene_hash ON jobs (scene_hash);
UPDATE jobs SET result_scene_hash = json_extract(summary_json, '$.texts.scene_hash')
  WHERE state = 'SUCCEEDED' AND json_valid(summary_json);
)sql"},
    // Issue 24: a sweep's start_from, the stored job whose checkpoint its
    // jobs branch from.
    {5, R"sql(
ALTER TABLE jobs ADD COLUMN start_from INTEGER;  -- jobs.id of the job whose checkpoint it branches from
)sql"},
    // The end of the worker's log of an attempt that failed or was given
    // back (FailJob / ReleaseJob log_tail), at most kMaxLogTailBytes.
    {6, R"sql(
ALTER TABLE attempts ADD COLUMN log_tail BLOB;  -- NULL: none sent
)sql"},
};

static_assert(sizeof kMigrations / sizeof kMigrations[0] == kSchemaVersion,
              "kSchemaVersion must be the last migration's version");

int64_t user_version(sqlite3* db) {
  Stmt q(db, "PRAGMA user_version");
  return q.step() ? q.next_i64() : 0;
}

void migrate(sqlite3* db, const std::string& path) {
  for (const Migration& m : kMigrations) {
    Txn t(db, Txn::Write);  // read the version under the write lock: two openers cannot both migrate
    const int64_t v = user_version(db);
    if (v > kSchemaVersion)
      throw StoreError(path + ": database schema version " + std::to_string(v) +
                       " is newer than this server's (" + std::to_string(kSchemaVersion) + ")");
    if (v >= m.version) continue;
    if (v != m.version - 1)
      throw StoreError(path + ": database schema version " + std::to_string(v) + " has no migration to " +
                       std::to_string(m.version));
    exec(db, m.sql);
    exec(db, ("PRAGMA user_version = " + std::to_string(m.version)).c_str());
    t.commit();
  }
}

// Jobs stored before migration 3 (or by a server that could not estimate
// them) get their estimate from their scene text. A scene this solver no
// longer accepts keeps none: a worker then checks it itself (and fails the
// job as a scene error).
void backfill_estimates(sqlite3* db) {
  std::vector<std::pair<int64_t, std::string>> todo;
  {
    Txn t(db, Txn::Read);
    Stmt q(db, "SELECT id, scene_toml FROM jobs WHERE estimate_bytes IS NULL AND state IN ('QUEUED', 'LEASED')");
    while (q.step()) {
      const int64_t id = q.next_i64();
      todo.emplace_back(id, q.next_text());
    }
  }
  if (todo.empty()) return;
  Txn t(db, Txn::Write);
  for (const auto& [id, toml] : todo) {
    try {
      const ResourceEstimate e = estimate_resources(parse_scene(toml, "job"));
      Stmt(db, "UPDATE jobs SET estimate_particles = ?, estimate_cells = ?, estimate_bytes = ? WHERE id = ?")
          .bind(e.particles, e.cells, e.bytes, id)
          .run();
    } catch (const SceneError&) {
    }
  }
  t.commit();
}

// ---- page tokens -----------------------------------------------------------------

// Opaque to clients: the hex of "<list>:<filter>:<last key>". A token is
// accepted only by the list (and filter) that issued it.
std::string make_token(const std::string& list, int64_t last_key) {
  const std::string plain = list + ":" + std::to_string(last_key);
  static const char* const kHex = "0123456789abcdef";
  std::string out;
  for (unsigned char c : plain) {
    out += kHex[c >> 4];
    out += kHex[c & 15];
  }
  return out;
}

// The last key of a token from `list`; nullopt for the empty token (the first page).
std::optional<int64_t> read_token(const std::string& token, const std::string& list) {
  if (token.empty()) return std::nullopt;
  const auto bad = [&] {
    return InvalidArgument("page_token '" + cut_for_message(token, 80) + "' is not a token of this list");
  };
  if (token.size() % 2) throw bad();
  std::string plain;
  for (size_t i = 0; i < token.size(); i += 2) {
    int byte = 0;
    const auto r = std::from_chars(token.data() + i, token.data() + i + 2, byte, 16);
    if (r.ec != std::errc() || r.ptr != token.data() + i + 2) throw bad();
    plain += static_cast<char>(byte);
  }
  const std::string prefix = list + ":";
  if (plain.compare(0, prefix.size(), prefix) != 0) throw bad();
  int64_t key = 0;
  const char* b = plain.data() + prefix.size();
  const char* e = plain.data() + plain.size();
  const auto r = std::from_chars(b, e, key);
  if (r.ec != std::errc() || r.ptr != e || b == e) throw bad();
  return key;
}

int64_t page_limit(int64_t page_size) {
  if (page_size < 0) throw InvalidArgument("page_size must be >= 0 (0: the default), got " + std::to_string(page_size));
  if (page_size == 0) return kDefaultPageSize;
  return std::min(page_size, kMaxPageSize);
}

void check_lease_ms(int64_t lease_ms) {
  if (lease_ms <= 0) throw InvalidArgument("lease duration must be > 0 ms, got " + std::to_string(lease_ms));
}

// ---- rows ------------------------------------------------------------------------

const char* const kSweepColumns =
    "SELECT id, name, request_id, source_name, sweep_toml, preset, priority, max_attempts, job_count, "
    "created_at, cancelled, checkpoint_every_s, reuse FROM sweeps ";

SweepRecord read_sweep(Stmt& q) {
  SweepRecord s;
  s.id = q.next_i64();
  s.name = q.next_text();
  s.request_id = q.next_text();
  s.source_name = q.next_text();
  s.sweep_toml = q.next_text();
  s.preset = q.next_text();
  s.priority = q.next_i64();
  s.max_attempts = q.next_i64();
  s.job_count = q.next_i64();
  s.created_at_ms = q.next_i64();
  s.cancelled = q.next_bool();
  s.checkpoint_every_s = q.next_real();
  s.reuse = q.next_bool();
  return s;
}

const char* const kJobColumns =
    "SELECT j.id, j.sweep_id, j.job_index, j.point_json, j.replicate, j.seed, j.scene_toml, j.scene_hash, "
    "j.priority, j.state, j.attempts, s.max_attempts, j.lease_id, j.lease_expires_at, j.worker, "
    "j.cancel_requested, j.progress_sim_time, j.progress_t_end, j.progress_fraction, j.progress_slip, "
    "j.progress_slip_sem, j.progress_at, j.failure_reason, j.result_path, j.result_size, j.result_sha256, "
    "j.summary_json, j.checkpoint_path, j.checkpoint_sha256, j.checkpoint_size, j.checkpoint_sim_time, "
    "j.checkpoint_at, s.checkpoint_every_s, "
    "(SELECT COUNT(*) FROM attempts a WHERE a.job_id = j.id AND a.resumed = 1), "
    "j.created_at, j.updated_at, j.finished_at, j.estimate_particles, j.estimate_cells, j.estimate_bytes, "
    "s.reuse, j.reused_from, rf.sweep_id, rf.job_index, j.checkpoint_from, cf.sweep_id, cf.job_index, "
    "j.start_from, sf.sweep_id, sf.job_index "
    "FROM jobs j JOIN sweeps s ON s.id = j.sweep_id LEFT JOIN jobs rf ON rf.id = j.reused_from "
    "LEFT JOIN jobs cf ON cf.id = j.checkpoint_from LEFT JOIN jobs sf ON sf.id = j.start_from ";

// Three columns: a job's id, sweep and index (all NULL for none).
std::optional<JobRef> read_job_ref(Stmt& q) {
  const auto id = q.next_opt_i64(), sweep = q.next_opt_i64(), index = q.next_opt_i64();
  if (!id || !sweep || !index) return std::nullopt;
  return JobRef{*id, *sweep, *index};
}

JobRecord read_job(Stmt& q) {
  JobRecord j;
  j.id = q.next_i64();
  j.sweep_id = q.next_i64();
  j.index = q.next_i64();
  j.point_json = q.next_text();
  j.replicate = q.next_i64();
  j.seed = q.next_opt_i64();
  j.scene_toml = q.next_text();
  j.scene_hash = q.next_text();
  j.priority = q.next_i64();
  const std::string state = q.next_text();
  const auto parsed = parse_job_state(state);
  if (!parsed) throw StoreError("database error: job " + std::to_string(j.id) + " has unknown state '" + state + "'");
  j.state = *parsed;
  j.attempts = q.next_i64();
  j.max_attempts = q.next_i64();
  j.lease_id = q.next_text();
  j.lease_expires_at_ms = q.next_opt_i64();
  j.worker = q.next_text();
  j.cancel_requested = q.next_bool();
  Progress p;
  p.sim_time = q.next_opt_real().value_or(0.0);
  p.t_end = q.next_opt_real().value_or(0.0);
  p.fraction = q.next_opt_real().value_or(0.0);
  p.slip = q.next_opt_real();
  p.slip_sem = q.next_opt_real();
  j.progress_at_ms = q.next_opt_i64();
  if (j.progress_at_ms) j.progress = p;
  j.failure_reason = q.next_text();
  j.result_path = q.next_text();
  j.result_size = q.next_opt_i64().value_or(0);
  j.result_sha256 = q.next_text();
  j.summary_json = q.next_text();
  {
    CheckpointRecord c;
    c.path = q.next_text();
    c.sha256 = q.next_text();
    c.size = q.next_opt_i64().value_or(0);
    c.sim_time = q.next_opt_real().value_or(0.0);
    c.at_ms = q.next_opt_i64().value_or(0);
    if (!c.path.empty()) j.checkpoint = c;
  }
  j.checkpoint_every_s = q.next_real();
  j.resumed_attempts = q.next_i64();
  j.created_at_ms = q.next_i64();
  j.updated_at_ms = q.next_i64();
  j.finished_at_ms = q.next_opt_i64();
  {
    const auto particles = q.next_opt_i64(), cells = q.next_opt_i64(), bytes = q.next_opt_i64();
    if (bytes) j.estimate = JobEstimate{particles.value_or(0), cells.value_or(0), *bytes};
  }
  j.reuse = q.next_bool();
  j.reused_from = read_job_ref(q);
  j.checkpoint_from = read_job_ref(q);
  j.start_from = read_job_ref(q);
  return j;
}

// The attempts' columns, their log tails only `with_logs` (their sizes always).
std::string attempt_columns(bool with_logs) {
  return std::string(
             "SELECT id, job_id, number, worker, host, slurm_job_id, slurm_array_task_id, lease_id, started_at, "
             "ended_at, outcome, message, sim_time_covered, start_sim_time, resumed, checkpoints, "
             "COALESCE(length(log_tail), 0), ") +
         (with_logs ? "log_tail" : "NULL") + " FROM attempts ";
}

AttemptRecord read_attempt(Stmt& q) {
  AttemptRecord a;
  a.id = q.next_i64();
  a.job_id = q.next_i64();
  a.number = q.next_i64();
  a.worker.worker = q.next_text();
  a.worker.host = q.next_text();
  a.worker.slurm_job_id = q.next_text();
  a.worker.slurm_array_task_id = q.next_opt_i64();
  a.lease_id = q.next_text();
  a.started_at_ms = q.next_i64();
  a.ended_at_ms = q.next_opt_i64();
  a.outcome = q.next_text();
  a.message = q.next_text();
  a.sim_time_covered = q.next_real();
  a.start_sim_time = q.next_real();
  a.resumed = q.next_bool();
  a.checkpoints = q.next_i64();
  a.log_tail_bytes = q.next_i64();
  a.log_tail = q.next_blob();
  return a;
}

std::optional<std::string> nonempty(const std::string& s) {
  if (s.empty()) return std::nullopt;
  return s;
}

// ---- queries used inside transactions ------------------------------------------------

SweepRecord sweep_by_id(sqlite3* db, int64_t id);

StateCounts counts_of(sqlite3* db, int64_t sweep_id) {
  StateCounts c;
  Stmt q(db, "SELECT state, COUNT(*) FROM jobs WHERE sweep_id = ? GROUP BY state");
  q.bind(sweep_id);
  while (q.step()) {
    const std::string state = q.next_text();
    const int64_t n = q.next_i64();
    switch (parse_job_state(state).value_or(JobState::Queued)) {
      case JobState::Queued: c.queued += n; break;
      case JobState::Leased: c.leased += n; break;
      case JobState::Succeeded: c.succeeded += n; break;
      case JobState::Failed: c.failed += n; break;
      case JobState::Cancelled: c.cancelled += n; break;
    }
  }
  return c;
}

SweepRecord sweep_by_id(sqlite3* db, int64_t id) {
  Stmt q(db, (std::string(kSweepColumns) + "WHERE id = ?").c_str());
  q.bind(id);
  if (!q.step()) throw NotFound("sweep " + std::to_string(id) + " not found");
  SweepRecord s = read_sweep(q);
  s.counts = counts_of(db, id);
  return s;
}

void require_sweep(sqlite3* db, int64_t id) {
  Stmt q(db, "SELECT 1 FROM sweeps WHERE id = ?");
  q.bind(id);
  if (!q.step()) throw NotFound("sweep " + std::to_string(id) + " not found");
}

JobRecord job_by_id(sqlite3* db, int64_t id) {
  Stmt q(db, (std::string(kJobColumns) + "WHERE j.id = ?").c_str());
  q.bind(id);
  if (!q.step()) throw NotFound("job " + std::to_string(id) + " not found");
  return read_job(q);
}

// The job and attempt a current, unexpired lease belongs to.
struct LeaseRow {
  int64_t job_id = 0;
  int64_t attempt_id = 0;
  int64_t attempts = 0;
  int64_t max_attempts = 0;
  bool cancel_requested = false;
};

LeaseRow current_lease(sqlite3* db, const std::string& lease_id, int64_t now_ms) {
  Stmt q(db,
         "SELECT j.id, j.lease_expires_at, j.attempts, s.max_attempts, j.cancel_requested, a.id "
         "FROM jobs j JOIN sweeps s ON s.id = j.sweep_id JOIN attempts a ON a.lease_id = j.lease_id "
         "WHERE j.lease_id = ? AND j.state = 'LEASED'");
  q.bind(lease_id);
  if (!q.step()) {
    // Say why: a lease that ended (completed, failed, expired, ...) or one never issued.
    Stmt a(db, "SELECT job_id, number, outcome FROM attempts WHERE lease_id = ?");
    a.bind(lease_id);
    if (!a.step()) throw StaleLease("unknown lease '" + lease_id + "'");
    const int64_t job = a.next_i64();
    const int64_t number = a.next_i64();
    const std::string outcome = a.next_text();
    throw StaleLease("lease '" + lease_id + "' of job " + std::to_string(job) + " (attempt " +
                     std::to_string(number) + ") is no longer current: " +
                     (outcome.empty() ? "superseded" : outcome));
  }
  LeaseRow r;
  r.job_id = q.next_i64();
  const int64_t expires = q.next_i64();
  r.attempts = q.next_i64();
  r.max_attempts = q.next_i64();
  r.cancel_requested = q.next_bool();
  r.attempt_id = q.next_i64();
  if (expires <= now_ms)
    throw StaleLease("lease '" + lease_id + "' of job " + std::to_string(r.job_id) + " expired at " +
                     std::to_string(expires) + " ms (now " + std::to_string(now_ms) + " ms)");
  return r;
}

void end_attempt(sqlite3* db, int64_t attempt_id, const std::string& outcome, const std::string& message,
                 int64_t now_ms, const std::string& log_tail = "") {
  const std::string log = cut_log_tail(log_tail);
  Stmt(db, "UPDATE attempts SET ended_at = ?, outcome = ?, message = ?, log_tail = ? WHERE id = ?")
      .bind(now_ms, outcome, nonempty(message), Blob{log}, attempt_id)
      .run();
}

// Back to the queue; the lease ends. `attempts_delta` -1 un-counts the attempt (a give-back).
void to_queued(sqlite3* db, int64_t job_id, const std::optional<std::string>& last_failure, int attempts_delta,
               int64_t now_ms) {
  Stmt(db,
       "UPDATE jobs SET state = 'QUEUED', lease_id = NULL, lease_expires_at = NULL, cancel_requested = 0, "
       "attempts = attempts + ?, failure_reason = COALESCE(?, failure_reason), updated_at = ? WHERE id = ?")
      .bind(attempts_delta, last_failure, now_ms, job_id)
      .run();
}

// FAILED or CANCELLED; the lease ends.
void to_final(sqlite3* db, int64_t job_id, JobState state, const std::string& reason, int64_t now_ms) {
  Stmt(db,
       "UPDATE jobs SET state = ?, lease_id = NULL, lease_expires_at = NULL, failure_reason = ?, "
       "updated_at = ?, finished_at = ? WHERE id = ?")
      .bind(job_state_name(state), nonempty(reason), now_ms, now_ms, job_id)
      .run();
}

// ---- reuse (issue 25) ----------------------------------------------------------------

// Whether the result file a job records is in the data folder with its recorded size.
bool result_file_present(const std::filesystem::path& data_dir, const JobRecord& j) {
  if (j.result_path.empty()) return false;
  std::error_code ec;
  const auto size = std::filesystem::file_size(data_dir / j.result_path, ec);
  return !ec && static_cast<int64_t>(size) == j.result_size;
}

// The oldest SUCCEEDED job other than `except_id` whose result declares
// `scene_hash` and whose file is in place; nullopt when there is none.
std::optional<JobRecord> result_twin(sqlite3* db, const std::filesystem::path& data_dir, const std::string& scene_hash,
                                     int64_t except_id) {
  Stmt q(db, (std::string(kJobColumns) +
              "WHERE j.scene_hash = ? AND j.state = 'SUCCEEDED' AND j.result_scene_hash = j.scene_hash AND j.id != ? "
              "ORDER BY j.id")
                 .c_str());
  q.bind(scene_hash, except_id);
  while (q.step()) {
    JobRecord twin = read_job(q);
    if (result_file_present(data_dir, twin)) return twin;
  }
  return std::nullopt;
}

// The job (QUEUED) takes `twin`'s result without running: SUCCEEDED, the same
// file, size, SHA-256 and summary, reused from the job that computed it. Its
// own checkpoint, if any, is dropped: the caller deletes the file.
void take_result(sqlite3* db, int64_t job_id, const JobRecord& twin, int64_t now_ms) {
  const int64_t origin = twin.reused_from ? twin.reused_from->job_id : twin.id;
  Stmt(db,
       "UPDATE jobs SET state = 'SUCCEEDED', failure_reason = NULL, result_path = ?, result_size = ?, "
       "result_sha256 = ?, summary_json = ?, result_scene_hash = scene_hash, reused_from = ?, checkpoint_path = NULL, "
       "checkpoint_sha256 = NULL, checkpoint_size = NULL, checkpoint_sim_time = NULL, checkpoint_at = NULL, "
       "updated_at = ?, finished_at = ? WHERE id = ? AND state = 'QUEUED'")
      .bind(twin.result_path, twin.result_size, twin.result_sha256, twin.summary_json, origin, now_ms, now_ms, job_id)
      .run();
}

// Every QUEUED job of a reuse sweep with the just-completed job's hash takes
// its result, when the result declares that hash; their checkpoint files are
// appended to `freed`.
void satisfy_queued_twins(sqlite3* db, const JobRecord& done, int64_t now_ms, std::vector<std::string>& freed) {
  {
    Stmt own(db, "SELECT result_scene_hash = scene_hash FROM jobs WHERE id = ?");
    own.bind(done.id);
    if (!own.step() || own.next_is_null() || !own.next_bool()) return;
  }
  std::vector<std::pair<int64_t, std::string>> waiting;  // id, checkpoint path
  {
    Stmt q(db,
           "SELECT j.id, j.checkpoint_path FROM jobs j JOIN sweeps s ON s.id = j.sweep_id "
           "WHERE j.scene_hash = ? AND j.state = 'QUEUED' AND s.reuse = 1 AND j.id != ? ORDER BY j.id");
    q.bind(done.scene_hash, done.id);
    while (q.step()) {
      const int64_t id = q.next_i64();
      waiting.emplace_back(id, q.next_text());
    }
  }
  for (const auto& [id, checkpoint] : waiting) {
    take_result(db, id, done, now_ms);
    if (!checkpoint.empty()) freed.push_back(checkpoint);
  }
}

// A job of a reuse sweep without a checkpoint of its own takes the latest
// checkpoint of another job with its scene_hash, as a file of its own that
// `link` makes (nothing happens without `link`, or when it gives none).
void adopt_checkpoint(sqlite3* db, const JobRecord& j, const CheckpointLinker& link, int64_t now_ms) {
  if (!link || !j.reuse || j.checkpoint) return;
  int64_t from_id = 0;
  CheckpointRecord from;
  {
    Stmt q(db,
           "SELECT id, checkpoint_path, checkpoint_sha256, checkpoint_size, checkpoint_sim_time, checkpoint_at "
           "FROM jobs WHERE scene_hash = ? AND id != ? AND checkpoint_path IS NOT NULL "
           "ORDER BY checkpoint_sim_time DESC, checkpoint_at DESC, id LIMIT 1");
    q.bind(j.scene_hash, j.id);
    if (!q.step()) return;
    from_id = q.next_i64();
    from.path = q.next_text();
    from.sha256 = q.next_text();
    from.size = q.next_opt_i64().value_or(0);
    from.sim_time = q.next_opt_real().value_or(0.0);
    from.at_ms = q.next_opt_i64().value_or(0);
  }
  const std::optional<std::string> own = link(j, from);
  if (!own || own->empty()) return;
  Stmt(db,
       "UPDATE jobs SET checkpoint_path = ?, checkpoint_sha256 = ?, checkpoint_size = ?, checkpoint_sim_time = ?, "
       "checkpoint_at = ?, checkpoint_from = ?, updated_at = ? WHERE id = ?")
      .bind(*own, from.sha256, from.size, from.sim_time, now_ms, from_id, now_ms, j.id)
      .run();
}

}  // namespace

// ---- Store -----------------------------------------------------------------------------

struct Store::Impl {
  std::filesystem::path path;
  sqlite3* db = nullptr;
  std::mutex mu;

  ~Impl() {
    if (db) sqlite3_close_v2(db);
  }

  // Runs f(db) in one transaction under the Store's lock; commits if f returns.
  template <class F>
  auto in_txn(Txn::Kind kind, F&& f) {
    std::lock_guard lock(mu);
    Txn t(db, kind);
    if constexpr (std::is_void_v<decltype(f(db))>) {
      f(db);
      t.commit();
    } else {
      auto r = f(db);
      t.commit();
      return r;
    }
  }
  template <class F>
  auto write(F&& f) {
    return in_txn(Txn::Write, std::forward<F>(f));
  }
  template <class F>
  auto read(F&& f) {
    return in_txn(Txn::Read, std::forward<F>(f));
  }
};

Store::Store(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
namespace {

// The data folder holds the tokens, every scene and every result: created
// for its owner only (0700), whatever the umask; parents as the umask says.
// An existing folder keeps its mode (the operator's choice).
void make_private_dir(const std::filesystem::path& dir) {
  const std::filesystem::path d = dir.filename().empty() ? dir.parent_path() : dir;
  std::error_code ec;
  if (std::filesystem::is_directory(d, ec)) return;
  if (d.has_parent_path()) {
    std::filesystem::create_directories(d.parent_path(), ec);
    if (ec) throw StoreError("cannot create data folder " + d.string() + ": " + ec.message());
  }
  if (::mkdir(d.c_str(), 0700) != 0 && errno != EEXIST)
    throw StoreError("cannot create data folder " + d.string() + ": " + std::strerror(errno));
}

// The database made before SQLite opens it, so that it is 0600 (SQLite would
// make it 0644, and gives its -wal and -shm files the database's mode).
void create_private_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) throw StoreError("cannot create " + path + ": " + std::strerror(errno));
  ::close(fd);
}

}  // namespace

Store::Store(Store&&) noexcept = default;
Store& Store::operator=(Store&&) noexcept = default;
Store::~Store() = default;

Store Store::open(const std::filesystem::path& data_dir) {
  make_private_dir(data_dir);
  auto impl = std::make_unique<Impl>();
  impl->path = data_dir / "wetbed.sqlite";
  const std::string path = impl->path.string();
  create_private_file(path);
  const int rc = sqlite3_open_v2(path.c_str(), &impl->db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc != SQLITE_OK) fail(impl->db, rc, "open " + path);
  sqlite3* db = impl->db;
  sqlite3_extended_result_codes(db, 1);
  sqlite3_busy_timeout(db, kBusyTimeoutMs);
  {
    Stmt q(db, "PRAGMA journal_mode = WAL");
    const std::string mode = q.step() ? q.next_text() : "";
    if (mode != "wal") throw StoreError(path + ": cannot switch to WAL mode (journal mode is '" + mode + "')");
  }
  exec(db, "PRAGMA synchronous = FULL");
  exec(db, "PRAGMA foreign_keys = ON");
  migrate(db, path);
  backfill_estimates(db);
  return Store(std::move(impl));
}

const std::filesystem::path& Store::database_path() const { return impl_->path; }

int64_t Store::schema_version() const {
  std::lock_guard lock(impl_->mu);
  return user_version(impl_->db);
}

SubmitResult Store::submit_sweep(const std::string& request_id, const std::string& sweep_toml,
                                 const std::string& source_name, const std::function<NewSweep()>& plan,
                                 int64_t now_ms, bool no_reuse, const CheckpointLinker& link) {
  const std::string source = source_name.empty() ? "sweep" : source_name;
  // The plan, made once: it parses and expands the file (the expensive part).
  std::optional<NewSweep> planned;
  const auto the_plan = [&]() -> const NewSweep& {
    if (!planned) planned = plan();
    return *planned;
  };
  // The answer to a request id seen before (checked again under the write
  // lock); nullopt for a new one, and also, before the plan is made, when
  // the answer depends on the file's reuse setting: the plan is never made
  // under the lock, since it may read the store (a start_from's job), and
  // the check under the write lock has it.
  const auto previous = [&](sqlite3* db) -> std::optional<SubmitResult> {
    if (request_id.empty()) return std::nullopt;
    Stmt q(db, "SELECT id, job_count, sweep_toml, reuse FROM sweeps WHERE request_id = ?");
    q.bind(request_id);
    if (!q.step()) return std::nullopt;
    SubmitResult r{q.next_i64(), q.next_i64(), true};
    if (q.next_text() != sweep_toml)
      throw InvalidArgument("request_id '" + request_id + "' was already used for sweep " +
                            std::to_string(r.sweep_id) + " with a different sweep file");
    // The same file: the same reuse line, so only no_reuse can differ (and
    // matters only when the file allows reuse).
    const bool stored_reuse = q.next_bool();
    if (stored_reuse == !no_reuse) return r;
    if (!stored_reuse && !planned) return std::nullopt;
    if (!stored_reuse && !planned->reuse) return r;
    throw InvalidArgument("request_id '" + request_id + "' was already used for sweep " + std::to_string(r.sweep_id) +
                          (stored_reuse ? " with reuse on; this request has no_reuse"
                                        : " with no_reuse; this request has reuse on") +
                          " (give another request_id)");
  };
  if (auto r = impl_->read(previous)) return *r;

  // The plan outside the lock (then, under the write lock, `previous` has it).
  const NewSweep& spec = the_plan();
  const bool reuse = spec.reuse && !no_reuse;
  const std::filesystem::path data_dir = impl_->path.parent_path();

  return impl_->write([&](sqlite3* db) {
    if (auto r = previous(db)) return *r;
    Stmt(db,
         "INSERT INTO sweeps (name, request_id, source_name, sweep_toml, preset, priority, max_attempts, "
         "job_count, created_at, checkpoint_every_s, reuse) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")
        .bind(spec.name, nonempty(request_id), source, sweep_toml, spec.preset, spec.priority, spec.max_attempts,
              static_cast<int64_t>(spec.jobs.size()), now_ms, spec.checkpoint_every_s, reuse)
        .run();
    const int64_t sweep_id = sqlite3_last_insert_rowid(db);
    int64_t reused = 0;
    const std::optional<BranchStart>& start = spec.start;
    for (const NewJob& j : spec.jobs) {
      Stmt(db,
           "INSERT INTO jobs (sweep_id, job_index, priority, point_json, replicate, seed, scene_toml, "
           "scene_hash, state, created_at, updated_at, estimate_particles, estimate_cells, estimate_bytes) "
           "VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'QUEUED', ?, ?, ?, ?, ?)")
          .bind(sweep_id, j.index, spec.priority, j.point_json, j.replicate, j.seed, j.scene_toml, j.scene_hash,
                now_ms, now_ms, j.estimate.particles, j.estimate.cells, j.estimate.bytes)
          .run();
      const int64_t job_id = sqlite3_last_insert_rowid(db);
      if (start) Stmt(db, "UPDATE jobs SET start_from = ? WHERE id = ?").bind(start->from_job_id, job_id).run();
      if (reuse) {
        if (const auto twin = result_twin(db, data_dir, j.scene_hash, job_id)) {
          take_result(db, job_id, *twin, now_ms);
          ++reused;
          continue;
        }
      }
      if (!start) continue;
      // The branch's checkpoint, as a file of the job's own.
      JobRecord own;
      own.id = job_id;
      own.sweep_id = sweep_id;
      own.index = j.index;
      const std::optional<std::string> path = link ? link(own, start->checkpoint) : std::nullopt;
      if (!path || path->empty())
        throw StoreError("cannot give job " + std::to_string(j.index) + " the checkpoint of its start_from");
      Stmt(db,
           "UPDATE jobs SET checkpoint_path = ?, checkpoint_sha256 = ?, checkpoint_size = ?, checkpoint_sim_time = ?, "
           "checkpoint_at = ?, checkpoint_from = ? WHERE id = ?")
          .bind(*path, start->checkpoint.sha256, start->checkpoint.size, start->checkpoint.sim_time, now_ms,
                start->from_job_id, job_id)
          .run();
    }
    return SubmitResult{sweep_id, static_cast<int64_t>(spec.jobs.size()), false, reused};
  });
}

SweepRecord Store::get_sweep(int64_t sweep_id) {
  return impl_->read([&](sqlite3* db) { return sweep_by_id(db, sweep_id); });
}

StateCounts Store::count_jobs(int64_t sweep_id) {
  return impl_->read([&](sqlite3* db) {
    require_sweep(db, sweep_id);
    return counts_of(db, sweep_id);
  });
}

Page<SweepRecord> Store::list_sweeps(int64_t page_size, const std::string& page_token, bool newest_first) {
  const int64_t limit = page_limit(page_size);
  const char* const list = newest_first ? "sweeps-newest" : "sweeps";
  const int64_t after = read_token(page_token, list).value_or(newest_first ? INT64_MAX : 0);
  return impl_->read([&](sqlite3* db) {
    Page<SweepRecord> page;
    Stmt q(db, (std::string(kSweepColumns) +
                (newest_first ? "WHERE id < ? ORDER BY id DESC LIMIT ?" : "WHERE id > ? ORDER BY id LIMIT ?"))
                   .c_str());
    q.bind(after, limit + 1);
    while (q.step()) page.items.push_back(read_sweep(q));
    if (static_cast<int64_t>(page.items.size()) > limit) {
      page.items.pop_back();
      page.next_page_token = make_token(list, page.items.back().id);
    }
    for (SweepRecord& s : page.items) s.counts = counts_of(db, s.id);
    return page;
  });
}

Page<JobRecord> Store::list_jobs(int64_t sweep_id, std::optional<JobState> state, int64_t page_size,
                                 const std::string& page_token) {
  const int64_t limit = page_limit(page_size);
  const std::string list =
      "jobs:" + std::to_string(sweep_id) + ":" + (state ? job_state_name(*state) : "ALL");
  const int64_t after = read_token(page_token, list).value_or(-1);
  return impl_->read([&](sqlite3* db) {
    require_sweep(db, sweep_id);
    Page<JobRecord> page;
    Stmt q(db, (std::string(kJobColumns) +
                "WHERE j.sweep_id = ? AND j.job_index > ? AND (? IS NULL OR j.state = ?) "
                "ORDER BY j.job_index LIMIT ?")
                   .c_str());
    const std::optional<std::string> state_name =
        state ? std::optional<std::string>(job_state_name(*state)) : std::nullopt;
    q.bind(sweep_id, after, state_name, state_name, limit + 1);
    while (q.step()) page.items.push_back(read_job(q));
    if (static_cast<int64_t>(page.items.size()) > limit) {
      page.items.pop_back();
      page.next_page_token = make_token(list, page.items.back().index);
    }
    return page;
  });
}

JobRecord Store::get_job(int64_t job_id) {
  return impl_->read([&](sqlite3* db) { return job_by_id(db, job_id); });
}

JobRecord Store::get_job_at(int64_t sweep_id, int64_t index) {
  return impl_->read([&](sqlite3* db) {
    const SweepRecord s = sweep_by_id(db, sweep_id);  // NotFound
    Stmt q(db, (std::string(kJobColumns) + "WHERE j.sweep_id = ? AND j.job_index = ?").c_str());
    q.bind(sweep_id, index);
    if (!q.step())
      throw NotFound("sweep " + std::to_string(sweep_id) + " has no job " + std::to_string(index) + " (it has " +
                     std::to_string(s.job_count) + (s.job_count == 1 ? " job" : " jobs") + ", 0.." +
                     std::to_string(s.job_count - 1) + ")");
    return read_job(q);
  });
}

std::vector<AttemptRecord> Store::list_attempts(int64_t job_id, bool with_logs) {
  return impl_->read([&](sqlite3* db) {
    job_by_id(db, job_id);  // NotFound
    std::vector<AttemptRecord> out;
    Stmt q(db, (attempt_columns(with_logs) + "WHERE job_id = ? ORDER BY number").c_str());
    q.bind(job_id);
    while (q.step()) out.push_back(read_attempt(q));
    return out;
  });
}

std::optional<Lease> Store::lease_job(const WorkerInfo& worker, int64_t now_ms, int64_t lease_ms,
                                     const CheckpointLinker& link, std::vector<std::string>* freed_checkpoints) {
  check_lease_ms(lease_ms);
  const std::filesystem::path data_dir = impl_->path.parent_path();
  std::vector<std::string> freed;  // reported once committed
  std::optional<Lease> leased = impl_->write([&](sqlite3* db) -> std::optional<Lease> {
    int64_t job_id = 0;
    for (;;) {
      // A worker that says how much memory it has gets only the jobs that fit
      // (a job without an estimate goes to any worker, which checks it itself).
      // A job of a reuse sweep waits (is passed over) while a same-hash job of
      // a reuse sweep runs: LEASED, its lease valid (now < expiry, whether or
      // not expire_leases has run) and not asked to cancel. Its success
      // satisfies the waiting job (satisfy_queued_twins); its failure, release,
      // cancellation or expiry makes it leasable again.
      Stmt pick(db,
                "SELECT j.id FROM jobs j JOIN sweeps s ON s.id = j.sweep_id WHERE j.state = 'QUEUED' AND "
                "(? IS NULL OR j.estimate_bytes IS NULL OR j.estimate_bytes <= ?) AND NOT (s.reuse = 1 AND EXISTS ("
                "SELECT 1 FROM jobs r JOIN sweeps rs ON rs.id = r.sweep_id WHERE r.scene_hash = j.scene_hash AND "
                "r.state = 'LEASED' AND r.lease_expires_at > ? AND r.cancel_requested = 0 AND rs.reuse = 1)) "
                "ORDER BY j.priority DESC, j.sweep_id, j.job_index LIMIT 1");
      pick.bind(worker.max_memory_bytes, worker.max_memory_bytes, now_ms);
      if (!pick.step()) return std::nullopt;
      job_id = pick.next_i64();
      const JobRecord candidate = job_by_id(db, job_id);
      if (!candidate.reuse) break;
      // A same-hash job succeeded since this one was queued: its result, and the next job.
      const auto twin = result_twin(db, data_dir, candidate.scene_hash, candidate.id);
      if (!twin) {
        adopt_checkpoint(db, candidate, link, now_ms);
        break;
      }
      take_result(db, candidate.id, *twin, now_ms);
      if (candidate.checkpoint) freed.push_back(candidate.checkpoint->path);
    }
    Lease lease;
    lease.lease_id = new_lease_id();
    lease.expires_at_ms = now_ms + lease_ms;
    Stmt(db,
         "UPDATE jobs SET state = 'LEASED', attempts = attempts + 1, lease_id = ?, lease_expires_at = ?, "
         "worker = ?, cancel_requested = 0, progress_sim_time = NULL, progress_t_end = NULL, "
         "progress_fraction = NULL, progress_slip = NULL, progress_slip_sem = NULL, progress_at = NULL, "
         "updated_at = ? WHERE id = ?")
        .bind(lease.lease_id, lease.expires_at_ms, worker.worker, now_ms, job_id)
        .run();
    Stmt num(db, "SELECT COALESCE(MAX(number), 0) + 1 FROM attempts WHERE job_id = ?");
    num.bind(job_id);
    num.step();
    lease.attempt_number = num.next_i64();
    lease.job = job_by_id(db, job_id);
    // A resumed attempt starts at its checkpoint's simulated time.
    const double start = lease.job.checkpoint ? lease.job.checkpoint->sim_time : 0.0;
    Stmt(db,
         "INSERT INTO attempts (job_id, number, worker, host, slurm_job_id, slurm_array_task_id, lease_id, "
         "started_at, start_sim_time, sim_time_covered, resumed) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")
        .bind(job_id, lease.attempt_number, worker.worker, worker.host, nonempty(worker.slurm_job_id),
              worker.slurm_array_task_id, lease.lease_id, now_ms, start, start,
              int64_t{lease.job.checkpoint ? 1 : 0})
        .run();
    lease.job = job_by_id(db, job_id);  // with this attempt counted
    return lease;
  });
  if (freed_checkpoints) *freed_checkpoints = std::move(freed);
  return leased;
}

HeartbeatReply Store::heartbeat(const std::string& lease_id, const Progress& progress, int64_t now_ms,
                                int64_t lease_ms) {
  check_lease_ms(lease_ms);
  return impl_->write([&](sqlite3* db) {
    const LeaseRow l = current_lease(db, lease_id, now_ms);
    HeartbeatReply reply{l.cancel_requested, now_ms + lease_ms};
    Stmt(db,
         "UPDATE jobs SET lease_expires_at = ?, progress_sim_time = ?, progress_t_end = ?, "
         "progress_fraction = ?, progress_slip = ?, progress_slip_sem = ?, progress_at = ?, updated_at = ? "
         "WHERE id = ?")
        .bind(reply.expires_at_ms, progress.sim_time, progress.t_end, progress.fraction, progress.slip,
              progress.slip_sem, now_ms, now_ms, l.job_id)
        .run();
    Stmt(db, "UPDATE attempts SET sim_time_covered = ? WHERE id = ?")
        .bind(std::isfinite(progress.sim_time) ? progress.sim_time : 0.0, l.attempt_id)
        .run();
    return reply;
  });
}

JobRecord Store::complete_job(const std::string& lease_id, const std::string& result_path, int64_t result_size,
                              const std::string& result_sha256, const std::string& summary_json, int64_t now_ms,
                              std::vector<std::string>* freed_checkpoints) {
  std::vector<std::string> freed;  // reported once committed
  JobRecord done = impl_->write([&](sqlite3* db) {
    const LeaseRow l = current_lease(db, lease_id, now_ms);
    Stmt(db,
         "UPDATE jobs SET state = 'SUCCEEDED', lease_id = NULL, lease_expires_at = NULL, failure_reason = NULL, "
         "result_path = ?, result_size = ?, result_sha256 = ?, summary_json = ?, "
         "result_scene_hash = CASE WHEN json_valid(?) THEN json_extract(?, '$.texts.scene_hash') END, "
         "updated_at = ?, finished_at = ? WHERE id = ?")
        .bind(result_path, result_size, result_sha256, summary_json, summary_json, summary_json, now_ms, now_ms,
              l.job_id)
        .run();
    end_attempt(db, l.attempt_id, "succeeded", "", now_ms);
    const JobRecord j = job_by_id(db, l.job_id);
    satisfy_queued_twins(db, j, now_ms, freed);
    return j;
  });
  if (freed_checkpoints) *freed_checkpoints = std::move(freed);
  return done;
}

JobRecord Store::fail_job(const std::string& lease_id, const std::string& reason, bool retryable, int64_t now_ms,
                          const std::string& log_tail) {
  return impl_->write([&](sqlite3* db) {
    const LeaseRow l = current_lease(db, lease_id, now_ms);
    if (l.cancel_requested) {
      end_attempt(db, l.attempt_id, "cancelled", reason, now_ms, log_tail);
      to_final(db, l.job_id, JobState::Cancelled, "", now_ms);
    } else if (retryable && l.attempts < l.max_attempts) {
      end_attempt(db, l.attempt_id, "failed", reason, now_ms, log_tail);
      to_queued(db, l.job_id, reason, 0, now_ms);
    } else {
      end_attempt(db, l.attempt_id, "failed", reason, now_ms, log_tail);
      const std::string final_reason =
          retryable ? reason + " (attempt " + std::to_string(l.attempts) + " of max_attempts " +
                          std::to_string(l.max_attempts) + ")"
                    : reason;
      to_final(db, l.job_id, JobState::Failed, final_reason, now_ms);
    }
    return job_by_id(db, l.job_id);
  });
}

JobRecord Store::release_job(const std::string& lease_id, int64_t now_ms, const std::string& reason,
                             const std::string& log_tail) {
  return impl_->write([&](sqlite3* db) {
    const LeaseRow l = current_lease(db, lease_id, now_ms);
    if (l.cancel_requested) {
      end_attempt(db, l.attempt_id, "cancelled", reason, now_ms, log_tail);
      to_final(db, l.job_id, JobState::Cancelled, "", now_ms);
    } else {
      end_attempt(db, l.attempt_id, "released", reason, now_ms, log_tail);
      to_queued(db, l.job_id, std::nullopt, -1, now_ms);
    }
    return job_by_id(db, l.job_id);
  });
}

int64_t Store::extend_leases(int64_t until_ms) {
  return impl_->write([&](sqlite3* db) {
    return Stmt(db, "UPDATE jobs SET lease_expires_at = ? WHERE state = 'LEASED' AND lease_expires_at < ?")
        .bind(until_ms, until_ms)
        .run();
  });
}

int64_t Store::expire_leases(int64_t now_ms, std::vector<ExpiredLease>* ended) {
  // Reported only once committed: a lease whose expiry did not commit is
  // still current, and its upload still needed.
  std::vector<ExpiredLease> done = impl_->write([&](sqlite3* db) {
    struct Expired {
      int64_t job_id, attempts, max_attempts;
      bool cancel_requested;
      std::string lease_id;
      int64_t sweep_id, index;
    };
    std::vector<Expired> expired;
    {
      Stmt q(db,
             "SELECT j.id, j.attempts, s.max_attempts, j.cancel_requested, j.lease_id, j.sweep_id, j.job_index "
             "FROM jobs j JOIN sweeps s ON s.id = j.sweep_id "
             "WHERE j.state = 'LEASED' AND j.lease_expires_at <= ? ORDER BY j.id");
      q.bind(now_ms);
      while (q.step()) {
        Expired e;
        e.job_id = q.next_i64();
        e.attempts = q.next_i64();
        e.max_attempts = q.next_i64();
        e.cancel_requested = q.next_bool();
        e.lease_id = q.next_text();
        e.sweep_id = q.next_i64();
        e.index = q.next_i64();
        expired.push_back(std::move(e));
      }
    }
    for (const Expired& e : expired) {
      Stmt(db, "UPDATE attempts SET ended_at = ?, outcome = 'lease expired' WHERE lease_id = ?")
          .bind(now_ms, e.lease_id)
          .run();
      if (e.cancel_requested) {
        to_final(db, e.job_id, JobState::Cancelled, "", now_ms);
      } else if (e.attempts < e.max_attempts) {
        to_queued(db, e.job_id, std::string("lease expired"), 0, now_ms);
      } else {
        // The expiries among the attempts that used up this budget: the
        // last `attempts` counted ones (a release does not count, and a
        // retry started the budget again).
        Stmt n(db,
               "SELECT COUNT(*) FROM (SELECT outcome FROM attempts WHERE job_id = ? AND outcome != 'released' "
               "ORDER BY number DESC LIMIT ?) WHERE outcome = 'lease expired'");
        n.bind(e.job_id, e.attempts);
        n.step();
        const int64_t times = n.next_i64();
        const std::string max = std::to_string(e.max_attempts);
        to_final(db, e.job_id, JobState::Failed,
                 times >= e.attempts ? "lease expired " + std::to_string(times) + (times == 1 ? " time" : " times") +
                                           " (max_attempts " + max + ")"
                                     : "lease expired on the last of " + max + " attempts (" + std::to_string(times) +
                                           " expired, the others failed; max_attempts " + max + ")",
                 now_ms);
      }
    }
    std::vector<ExpiredLease> out;
    for (const Expired& e : expired) out.push_back({e.sweep_id, e.index, e.lease_id});
    return out;
  });
  const auto count = static_cast<int64_t>(done.size());
  if (ended) *ended = std::move(done);
  return count;
}

std::string Store::record_checkpoint(const std::string& lease_id, const CheckpointRecord& c, int64_t now_ms) {
  if (c.path.empty() || c.size < 0 || !std::isfinite(c.sim_time) || c.sim_time < 0.0)
    throw InvalidArgument("a checkpoint needs a path, a size >= 0 and a finite simulated time >= 0");
  return impl_->write([&](sqlite3* db) {
    const LeaseRow l = current_lease(db, lease_id, now_ms);
    // The current lease's checkpoint replaces the stored one even when it is
    // earlier: a worker that could not use the stored one (damaged, another
    // solver version) starts again from t = 0, and refusing its checkpoints
    // would hand the unusable one to every later lease.
    const JobRecord j = job_by_id(db, l.job_id);
    Stmt(db,
         "UPDATE jobs SET checkpoint_path = ?, checkpoint_sha256 = ?, checkpoint_size = ?, checkpoint_sim_time = ?, "
         "checkpoint_at = ?, updated_at = ? WHERE id = ?")
        .bind(c.path, c.sha256, c.size, c.sim_time, now_ms, now_ms, l.job_id)
        .run();
    Stmt(db, "UPDATE attempts SET checkpoints = checkpoints + 1, sim_time_covered = MAX(sim_time_covered, ?) WHERE id = ?")
        .bind(c.sim_time, l.attempt_id)
        .run();
    return j.checkpoint && j.checkpoint->path != c.path ? j.checkpoint->path : std::string();
  });
}

CancelResult Store::cancel_sweep(int64_t sweep_id, int64_t now_ms) {
  return impl_->write([&](sqlite3* db) {
    require_sweep(db, sweep_id);
    Stmt(db, "UPDATE sweeps SET cancelled = 1 WHERE id = ?").bind(sweep_id).run();
    CancelResult r;
    r.cancelled = Stmt(db,
                       "UPDATE jobs SET state = 'CANCELLED', failure_reason = NULL, updated_at = ?, finished_at = ? "
                       "WHERE sweep_id = ? AND state = 'QUEUED'")
                      .bind(now_ms, now_ms, sweep_id)
                      .run();
    r.requested = Stmt(db,
                       "UPDATE jobs SET cancel_requested = 1, updated_at = ? "
                       "WHERE sweep_id = ? AND state = 'LEASED'")
                      .bind(now_ms, sweep_id)
                      .run();
    return r;
  });
}

CancelResult Store::cancel_job(int64_t job_id, int64_t now_ms) {
  return impl_->write([&](sqlite3* db) {
    const JobRecord j = job_by_id(db, job_id);
    CancelResult r;
    if (j.state == JobState::Queued) {
      to_final(db, job_id, JobState::Cancelled, "", now_ms);
      r.cancelled = 1;
    } else if (j.state == JobState::Leased) {
      Stmt(db, "UPDATE jobs SET cancel_requested = 1, updated_at = ? WHERE id = ?").bind(now_ms, job_id).run();
      r.requested = 1;
    }
    return r;
  });
}

JobRecord Store::retry_job(int64_t job_id, int64_t now_ms) {
  return impl_->write([&](sqlite3* db) {
    const JobRecord j = job_by_id(db, job_id);
    if (j.state != JobState::Failed && j.state != JobState::Cancelled)
      throw WrongState("job " + std::to_string(job_id) + " is " + job_state_name(j.state) +
                       "; only FAILED or CANCELLED jobs can be retried");
    Stmt(db,
         "UPDATE jobs SET state = 'QUEUED', attempts = 0, cancel_requested = 0, failure_reason = NULL, "
         "progress_sim_time = NULL, progress_t_end = NULL, progress_fraction = NULL, progress_slip = NULL, "
         "progress_slip_sem = NULL, progress_at = NULL, finished_at = NULL, updated_at = ? WHERE id = ?")
        .bind(now_ms, job_id)
        .run();
    // A job retried in a cancelled sweep runs: the sweep's state follows its
    // jobs again (the others stay CANCELLED, so it ends CANCELLED unless all
    // of them are retried and succeed).
    Stmt(db, "UPDATE sweeps SET cancelled = 0 WHERE id = ?").bind(j.sweep_id).run();
    return job_by_id(db, job_id);
  });
}

}  // namespace wetbed
