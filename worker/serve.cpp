// The worker's service loop (docs/service.md "Flow", steps 2-5): lease a job
// (long poll), run it with the solver while a second thread heartbeats the
// progress, upload the result file in chunks with its SHA-256, complete.
// A solver or scene error fails the job with the solver's message (not
// retried). A cancelled job stops at the next gas step and is given back,
// which the server records as cancelled. SIGTERM/SIGINT/SIGUSR1: the running
// job is stopped, checkpointed, given back with a last heartbeat, and the
// worker exits (SIGUSR1 is the walltime warning a Slurm batch script asks
// for with --signal).
//
// Checkpoints (issue 7): every lease says how often to checkpoint (the
// sweep's checkpoint_every). The solver writes its restart file at that wall
// interval and when stopped; each one is uploaded with the current lease
// before the run goes on. A lease that carries a checkpoint is resumed from
// it: downloaded, its SHA-256 checked, and passed to the solver as the
// restart file, so the result equals an uninterrupted run's (bitwise for the
// same thread count). A checkpoint that cannot be used (damaged, or written
// by another solver version, or of another scene) is reported and the job
// starts from t = 0. A checkpoint is written on a stop even when the sweep
// asks for none at intervals.
//
// Logs: the worker's stderr is teed (attempt_log.hpp); FailJob and
// ReleaseJob carry its last 64 KiB since the lease (log_tail), which the
// server keeps with the attempt for `wetbed bundle`.
//
// A finished result stays on disk until the server has it: the upload and
// the completion are tried again on transient errors (about four minutes,
// the heartbeats keeping the lease), and a result that still cannot be
// delivered is left in the work folder with its path in the log. I/O errors
// (a full disk) fail the job as retryable. The next start of a worker on the
// same folder offers a result left by a killed worker to the server
// (offer_kept_results).
#include "serve.hpp"

#include "attempt_log.hpp"

#include <grpcpp/grpcpp.h>
#include <omp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cctype>
#include <condition_variable>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <new>
#include <thread>

#include "wetbed/core/errors.hpp"
#include "wetbed/io/result_file.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/sha256.hpp"
#include "wetbed/cli.hpp"
#include "wetbed/v1/wetbed.grpc.pb.h"

namespace wetbed::worker {

const char* kServeUsage = R"(wetbed-worker serve: lease and run jobs from a wetbed-server

Usage:
  wetbed-worker serve [--server ADDR] [--token TOKEN | --token-file FILE] [--threads N]
                      [--work-dir DIR] [--worker-id ID] [--tls-ca FILE] [--once] [--idle-exit SECONDS]
                      [--max-memory BYTES]

  --server ADDR       server address (default $WETBED_SERVER, else 127.0.0.1:50051)
  --token TOKEN       worker token (default $WETBED_WORKER_TOKEN, else $WETBED_TOKEN);
  --token-file FILE   or read it from a file (e.g. DATA_DIR/worker.token; keeps it off the
                      command line)
  --threads N         OpenMP threads per job (default: all cores)
  --work-dir DIR      where result files are written before upload (default: a temporary folder,
                      removed at exit when empty); a folder given here is never removed, only
                      the worker's own files in it
  --worker-id ID      name recorded in each attempt (default host:pid)
  --tls-ca FILE       the server uses TLS: verify it with this PEM CA certificate (or the
                      server's own certificate); default $WETBED_TLS_CA. Without it: plaintext.
  --once              exit after one job
  --max-memory N      lease only jobs whose estimated memory (wetbed status JOB) is at most N
                      bytes (suffix K, M, G, T: binary units; default: this machine's physical
                      memory); a bigger job is left to other workers and costs no attempt
  --idle-exit S       exit after S seconds without a job (default: never)

Checkpoints: a job is checkpointed every checkpoint_every minutes (a sweep setting) and at
the end of its run, and each checkpoint is uploaded to the server; a job leased with a
checkpoint resumes from it, and a finished job's last one is a branch point (start_from).
Logs: what the worker writes to stderr while it runs a job goes with the job's failure or
give-back to the server (its last 64 KiB), where `wetbed bundle JOB` finds it.
Signals: SIGTERM, SIGINT and SIGUSR1 (Slurm's walltime warning, sbatch --signal=B:USR1@120)
checkpoint the running job (whatever checkpoint_every says), upload the checkpoint, give
the job back and exit 0.
Results: the upload and the completion are retried on transient errors for about four
minutes; a result that still cannot be delivered stays in the work folder, named in the log,
with its delivery record (result-JOB-SHA.h5.delivery-PID). At start, what workers that are no
longer running left in the work folder (--work-dir, or their default temporary folders) is
handled: a kept result is uploaded and its job completed when the server still holds its
lease, else deleted; their scratch files are deleted; each on one line of stderr.
Slurm: SLURM_JOB_ID (SLURM_ARRAY_JOB_ID in an array) and SLURM_ARRAY_TASK_ID are recorded
with every attempt.
Exit codes: 0 ok (stopped by signal, --once or --idle-exit), 2 usage error, 5 the server
refused the token. An unreachable server is retried every second (until a signal or --idle-exit);
the connection is retried every 0.25 to 1 s and a running job's heartbeat every 0.5 s, so that
a lease the restarted server extended (one lease time from its start) is kept.
)";

namespace {

namespace pb = ::wetbed::v1;
using Clock = std::chrono::steady_clock;

// While the server cannot be reached: the channel tries to connect again
// after kReconnectMs, growing to kMaxReconnectMs, and a heartbeat that did not
// get through is tried again after kHeartbeatRetryMs (not a whole heartbeat
// interval later). Both stay well below the shortest useful lease (the
// server's --lease-seconds 1 gives heartbeats every second), so a worker
// reaches a restarted server within about a second of its start.
constexpr int kReconnectMs = 250;
constexpr int kMaxReconnectMs = 1000;
constexpr int kHeartbeatRetryMs = 500;

// The worker's stderr, teed for the attempt that runs (cmd_serve): its end
// goes with FailJob and ReleaseJob.
AttemptLog* g_log = nullptr;
std::string log_tail() { return g_log ? g_log->tail() : std::string(); }

std::atomic<bool> g_stop{false};
std::atomic<int> g_stop_signal{0};
extern "C" void on_serve_signal(int sig) {
  g_stop_signal = sig;
  g_stop = true;
}

std::string stop_reason() {
  switch (g_stop_signal.load()) {
    case SIGUSR1: return "walltime warning (SIGUSR1)";
    case SIGTERM: return "SIGTERM";
    case SIGINT: return "SIGINT";
    default: return "worker stopped";
  }
}

struct Options {
  std::string server, token, work_dir, worker_id, tls_ca;
  int threads = 0;
  int64_t max_memory = 0;  // bytes; 0: no limit known
  bool once = false;
  double idle_exit = -1.0;
};

std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::string(v) : fallback;
}

std::string read_token_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read token file " + path);
  std::string t;
  in >> t;
  return t;
}

void authorize(grpc::ClientContext& ctx, const Options& o, int deadline_s) {
  ctx.AddMetadata("authorization", "Bearer " + o.token);
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
}

pb::WorkerInfo worker_info(const Options& o) {
  pb::WorkerInfo w;
  w.set_worker_id(o.worker_id);
  char host[256] = {0};
  gethostname(host, sizeof host - 1);
  w.set_host(host);
  // In an array, the array's id with the task id names the worker as scancel does (ID_TASK).
  if (const char* j = std::getenv("SLURM_ARRAY_JOB_ID")) w.set_slurm_job_id(j);
  else if (const char* j2 = std::getenv("SLURM_JOB_ID")) w.set_slurm_job_id(j2);
  if (const char* t = std::getenv("SLURM_ARRAY_TASK_ID")) w.set_slurm_array_task_id(t);
  w.set_threads(o.threads > 0 ? o.threads : omp_get_max_threads());
  w.set_version(solver_version());
  if (o.max_memory > 0) w.set_max_memory_bytes(o.max_memory);
  return w;
}

// Progress of the running job, shared between the solver and the heartbeat thread.
struct SharedProgress {
  std::mutex m;
  pb::Progress latest;
  void set(const Progress& p) {
    std::lock_guard<std::mutex> lock(m);
    latest.set_simulated_time_s(p.time);
    latest.set_t_end_s(p.t_end);
    latest.set_fraction(p.t_end > 0 ? std::min(1.0, p.time / p.t_end) : 0.0);
    latest.set_wall_seconds(p.wall_seconds);
    if (p.has_slip) latest.set_slip_over_vt(p.slip_over_vt);
    latest.set_steady(p.steady);
    if (p.steady) latest.set_slip_over_vt_sem(p.slip_over_vt_sem);
  }
  pb::Progress get() {
    std::lock_guard<std::mutex> lock(m);
    return latest;
  }
};

class Heartbeats {
 public:
  Heartbeats(pb::WorkerService::Stub& stub, const Options& o, const pb::Lease& lease, SharedProgress& progress)
      : stub_(stub), o_(o), lease_(lease), progress_(progress) {
    interval_s_ = lease.heartbeat_interval_seconds() > 0 ? lease.heartbeat_interval_seconds() : 5;
    thread_ = std::thread([this] { loop(); });
  }
  ~Heartbeats() {
    {
      std::lock_guard<std::mutex> lock(m_);
      done_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  bool cancelled() const { return cancelled_; }
  bool lost() const { return lost_; }
  // One heartbeat now (e.g. the last one before giving the job back).
  // Returns false when it did not reach the server (to be tried again soon).
  bool beat() {
    pb::HeartbeatRequest req;
    req.set_lease_id(lease_.lease_id());
    req.set_job(lease_.job());
    *req.mutable_progress() = progress_.get();
    pb::HeartbeatResponse resp;
    grpc::ClientContext ctx;
    authorize(ctx, o_, 10);
    const grpc::Status st = stub_.Heartbeat(&ctx, req, &resp);
    if (st.ok()) {
      if (resp.cancelled()) cancelled_ = true;
      if (resp.heartbeat_interval_seconds() > 0) interval_s_ = resp.heartbeat_interval_seconds();
      if (unreachable_) std::cerr << "wetbed-worker: heartbeat of " << lease_.job() << " reached the server again\n";
      unreachable_ = false;
      return true;
    }
    if (st.error_code() == grpc::StatusCode::FAILED_PRECONDITION || st.error_code() == grpc::StatusCode::NOT_FOUND) {
      lost_ = true;  // the lease is gone: someone else owns the job now
      std::cerr << "wetbed-worker: lease of " << lease_.job() << " lost: " << st.error_message() << "\n";
      return true;
    }
    if (!unreachable_)
      std::cerr << "wetbed-worker: heartbeat of " << lease_.job() << " failed (" << st.error_message()
                << "); trying every " << kHeartbeatRetryMs << " ms\n";
    unreachable_ = true;
    return false;
  }

 private:
  void loop() {
    std::unique_lock<std::mutex> lock(m_);
    bool reached = true;
    while (!done_) {
      // A heartbeat that did not get through (the server restarting) is
      // tried again soon: the restarted server extended the lease to one
      // lease time from its start, not from our last heartbeat.
      const auto wait = reached ? std::chrono::milliseconds(1000 * interval_s_.load())
                                : std::chrono::milliseconds(kHeartbeatRetryMs);
      cv_.wait_for(lock, wait, [this] { return done_; });
      if (done_) break;
      lock.unlock();
      reached = beat();
      lock.lock();
    }
  }
  pb::WorkerService::Stub& stub_;
  const Options& o_;
  pb::Lease lease_;
  SharedProgress& progress_;
  std::atomic<int> interval_s_{5};
  std::atomic<bool> cancelled_{false}, lost_{false}, unreachable_{false};
  std::mutex m_;
  std::condition_variable cv_;
  bool done_ = false;
  std::thread thread_;
};

pb::ResultSummary summary_message(const Summary& s) {
  pb::ResultSummary out;
  for (const auto& it : s.items) {
    if (const auto* d = std::get_if<double>(&it.value)) (*out.mutable_numbers())[it.name] = *d;
    else if (const auto* i = std::get_if<int64_t>(&it.value)) (*out.mutable_numbers())[it.name] = static_cast<double>(*i);
    else (*out.mutable_texts())[it.name] = std::get<std::string>(it.value);
    if (!it.units.empty()) (*out.mutable_units())[it.name] = it.units;
  }
  return out;
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

// Streams a file in 1 MiB chunks; the first message carries the header with
// size and SHA-256, which the server checks, plus whatever `first_extra` adds.
template <class Req, class Resp, class Open, class Extra>
grpc::Status stream_upload(const Options& o, const pb::Lease& lease, const std::string& bytes, const std::string& sha,
                           Open open, Extra first_extra) {
  grpc::ClientContext ctx;
  authorize(ctx, o, 600);
  Resp resp;
  auto writer = open(&ctx, &resp);
  constexpr size_t kChunk = 1 << 20;
  size_t offset = 0;
  bool first = true;
  do {
    Req req;
    if (first) {
      auto* h = req.mutable_header();
      h->set_lease_id(lease.lease_id());
      h->set_job(lease.job());
      h->set_size_bytes(static_cast<int64_t>(bytes.size()));
      h->set_sha256(sha);
      first_extra(req);
      first = false;
    }
    const size_t n = std::min(kChunk, bytes.size() - offset);
    req.set_offset(static_cast<int64_t>(offset));
    req.set_data(bytes.substr(offset, n));
    offset += n;
    if (!writer->Write(req)) break;
  } while (offset < bytes.size());
  writer->WritesDone();
  return writer->Finish();
}

grpc::Status upload(pb::WorkerService::Stub& stub, const Options& o, const pb::Lease& lease, const std::string& bytes,
                    const std::string& sha) {
  return stream_upload<pb::UploadResultRequest, pb::UploadResultResponse>(
      o, lease, bytes, sha, [&](grpc::ClientContext* c, pb::UploadResultResponse* r) { return stub.UploadResult(c, r); },
      [](pb::UploadResultRequest&) {});
}

// Uploads the checkpoint just written; a failure is reported and the run
// goes on (the next checkpoint may get through).
void upload_checkpoint(pb::WorkerService::Stub& stub, const Options& o, const pb::Lease& lease,
                       const std::string& path, double sim_time) {
  const std::string bytes = read_file(path);
  const auto t0 = Clock::now();
  const grpc::Status st = stream_upload<pb::UploadCheckpointRequest, pb::UploadCheckpointResponse>(
      o, lease, bytes, sha256_hex(bytes),
      [&](grpc::ClientContext* c, pb::UploadCheckpointResponse* r) { return stub.UploadCheckpoint(c, r); },
      [&](pb::UploadCheckpointRequest& r) { r.set_simulated_time_s(sim_time); });
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  if (st.ok())
    std::cerr << "wetbed-worker: checkpoint of " << lease.job() << " at t = " << sim_time << " s uploaded ("
              << bytes.size() << " bytes, " << secs << " s)\n";
  else
    std::cerr << "wetbed-worker: checkpoint upload of " << lease.job() << " refused: " << st.error_message() << "\n";
}

// Downloads the lease's checkpoint to `path` and checks its size and SHA-256.
// Returns "" on success, else why it cannot be used. Whether it fits this
// worker (its solver version, the job's scene, readable) is checked once the
// scene is parsed (run_job, read_restart_checkpoint).
std::string download_checkpoint(pb::WorkerService::Stub& stub, const Options& o, const pb::Lease& lease,
                                const std::string& path) {
  pb::DownloadCheckpointRequest req;
  req.set_lease_id(lease.lease_id());
  req.set_job(lease.job());
  grpc::ClientContext ctx;
  authorize(ctx, o, 600);
  auto reader = stub.DownloadCheckpoint(&ctx, req);
  std::string bytes, sha;
  int64_t total = -1;
  pb::DownloadCheckpointResponse msg;
  while (reader->Read(&msg)) {
    if (total < 0) {
      total = msg.total_size_bytes();
      sha = msg.sha256();
    }
    if (msg.offset() != static_cast<int64_t>(bytes.size())) return "the download's chunks are not contiguous";
    bytes += msg.data();
  }
  const grpc::Status st = reader->Finish();
  if (!st.ok()) return "the download failed: " + st.error_message();
  if (static_cast<int64_t>(bytes.size()) != total || total != lease.checkpoint().size_bytes())
    return "the download has " + std::to_string(bytes.size()) + " bytes; the lease says " +
           std::to_string(lease.checkpoint().size_bytes());
  const std::string got = sha256_hex(bytes);
  if (got != lease.checkpoint().sha256() || got != sha) return "its SHA-256 is " + got + ", not " + sha;
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    if (!out.flush()) return "cannot write " + path;
  }
  return "";
}

void release(pb::WorkerService::Stub& stub, const Options& o, const pb::Lease& lease, const std::string& reason) {
  pb::ReleaseJobRequest req;
  req.set_lease_id(lease.lease_id());
  req.set_job(lease.job());
  req.set_reason(reason);
  req.set_log_tail(log_tail());
  pb::Job resp;
  grpc::ClientContext ctx;
  authorize(ctx, o, 10);
  const grpc::Status st = stub.ReleaseJob(&ctx, req, &resp);
  if (!st.ok()) std::cerr << "wetbed-worker: giving back " << lease.job() << " failed: " << st.error_message() << "\n";
}

void fail(pb::WorkerService::Stub& stub, const Options& o, const pb::Lease& lease, const std::string& reason,
          bool retryable) {
  pb::FailJobRequest req;
  req.set_lease_id(lease.lease_id());
  req.set_job(lease.job());
  req.set_reason(reason);
  req.set_retryable(retryable);
  req.set_log_tail(log_tail());
  pb::Job resp;
  grpc::ClientContext ctx;
  authorize(ctx, o, 10);
  const grpc::Status st = stub.FailJob(&ctx, req, &resp);
  if (!st.ok()) std::cerr << "wetbed-worker: failing " << lease.job() << " failed: " << st.error_message() << "\n";
}

// Whether a refused call may succeed when tried again: the server or the
// network was briefly unavailable, or the transfer was damaged. A lease that
// is no longer ours, a bad request or a refused token will not change.
bool transient(const grpc::Status& st) {
  switch (st.error_code()) {
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::NOT_FOUND:
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::PERMISSION_DENIED:
    case grpc::StatusCode::UNAUTHENTICATED:
    case grpc::StatusCode::UNIMPLEMENTED:
      return false;
    default:
      return true;
  }
}

// Delivers a finished result's part (the upload, the completion): tries
// again on a transient refusal, waiting 1, 2, 4, ... 30 s (about four
// minutes in all), while the heartbeats keep the lease. A result is worth
// waiting for a server that restarts; giving up would cost a rerun.
grpc::Status deliver(const char* what, const pb::Lease& lease, const Heartbeats& hb,
                     const std::function<grpc::Status()>& call) {
  constexpr int kAttempts = 12;
  grpc::Status st;
  int wait_s = 1;
  for (int attempt = 1; attempt <= kAttempts; ++attempt) {
    st = call();
    if (st.ok() || !transient(st) || hb.lost() || attempt == kAttempts) break;
    std::cerr << "wetbed-worker: " << what << " of " << lease.job() << " failed (" << st.error_message()
              << "); trying again in " << wait_s << " s\n";
    std::this_thread::sleep_for(std::chrono::seconds(wait_s));
    wait_s = std::min(30, 2 * wait_s);
  }
  return st;
}

// Where a finished result waits for its delivery: "sweeps/7/jobs/3" ->
// WORK/result-sweeps-7-jobs-3-SHA12.h5.
std::string kept_result_path(const Options& o, const std::string& job, const std::string& sha) {
  std::string job_file = job;
  for (char& c : job_file)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_') c = '-';
  return o.work_dir + "/result-" + job_file + "-" + sha.substr(0, 12) + ".h5";
}

// Beside a kept result: its CompleteJobRequest (lease, job, summary with the
// file's size and SHA-256), named with the pid of the worker delivering it.
constexpr const char* kDeliverySuffix = ".delivery-";
std::string delivery_path(const std::string& kept) { return kept + kDeliverySuffix + std::to_string(::getpid()); }

void write_delivery(const std::string& path, const pb::CompleteJobRequest& req) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!req.SerializeToOstream(&out) || !out.flush()) {
      std::cerr << "wetbed-worker: cannot write " << tmp << "; a later start could not deliver this result\n";
      return;
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
}

// Runs one leased job to its end; returns false when the worker should stop.
bool run_job(pb::WorkerService::Stub& stub, const Options& o, const pb::LeaseJobResponse& leased) {
  const pb::Lease& lease = leased.lease();
  if (g_log) g_log->begin();
  std::cerr << "wetbed-worker: running " << lease.job() << " (attempt " << lease.attempt_number() << ")\n";
  SharedProgress progress;
  Heartbeats hb(stub, o, lease, progress);
  RunOptions opt;
  opt.threads = o.threads;
  opt.progress_interval_s = 1.0;
  opt.progress = [&](const Progress& p) { progress.set(p); };
  opt.stop_requested = [&] { return g_stop.load() || hb.cancelled() || hb.lost(); };
  const std::string pid = std::to_string(::getpid());
  std::string resume_path;
  // A job of a sweep with start_from branches from that job's checkpoint
  // (issue 24): it must not start from t = 0 instead, which would give an
  // unbranched result under the branch's scene_hash; it fails (retryably:
  // another worker may fetch or read the file) when it cannot branch.
  const std::string& start_from = lease.start_from();
  opt.restart_label = start_from;
  const auto cannot_branch = [&](const std::string& why) {
    fail(stub, o, lease, "cannot start from the checkpoint of " + start_from + " (start_from): " + why, true);
    return !g_stop;
  };
  if (!start_from.empty() && !lease.has_checkpoint()) return cannot_branch("the lease carries no checkpoint");
  if (lease.has_checkpoint()) {
    resume_path = o.work_dir + "/resume-" + pid + ".h5";
    const std::string why = download_checkpoint(stub, o, lease, resume_path);
    if (why.empty()) {
      opt.restart_path = resume_path;
      std::cerr << "wetbed-worker: resuming " << lease.job() << " from its checkpoint at t = "
                << lease.checkpoint().simulated_time_s() << " s\n";
    } else if (!start_from.empty()) {
      std::error_code ec;
      std::filesystem::remove(resume_path, ec);
      return cannot_branch(why);
    } else {
      std::cerr << "wetbed-worker: the checkpoint of " << lease.job() << " cannot be used (" << why
                << "); starting from t = 0\n";
    }
  }
  // A checkpoint is written on a stop (SIGTERM, SIGINT, SIGUSR1) even when
  // the sweep asks for none at intervals (checkpoint_every = 0), so that a
  // preempted job resumes where it stopped.
  opt.checkpoint_path = o.work_dir + "/checkpoint-" + pid + ".h5";
  opt.checkpoint_interval_s = std::max(0.0, lease.checkpoint_every_seconds());
  // The end state too: the store keeps a succeeded job's latest checkpoint,
  // and a branch of the finished job (start_from) starts from it.
  opt.checkpoint_at_end = true;
  opt.checkpoint_written = [&](const std::string& path, double sim_time) {
    if (hb.cancelled() || hb.lost()) return;  // nobody will resume it
    upload_checkpoint(stub, o, lease, path, sim_time);
  };
  struct Cleanup {
    std::vector<std::string> paths;
    ~Cleanup() {
      std::error_code ec;
      for (const auto& p : paths)
        if (!p.empty()) std::filesystem::remove(p, ec);
    }
  } cleanup{{resume_path, opt.checkpoint_path}};
  RunResult result;
  try {
    const Scene scene = parse_scene(leased.job().scene_toml(), lease.job());
    // The server leases only jobs that fit our --max-memory; a job without a
    // stored estimate (or from a server that does not filter) is checked
    // here and given back, which costs no attempt.
    ResourceEstimate need = estimate_resources(scene);
    if (leased.job().has_resource_estimate()) {
      need.particles = leased.job().resource_estimate().particles();
      need.cells = leased.job().resource_estimate().cells();
      need.bytes = leased.job().resource_estimate().memory_bytes();
    }
    if (o.max_memory > 0 && need.bytes > o.max_memory) {
      const std::string why = "needs " + describe(need) + " of memory, more than this worker's --max-memory " +
                              format_bytes(o.max_memory) + " (" + std::to_string(o.max_memory) + " bytes)";
      std::cerr << "wetbed-worker: giving back " << lease.job() << ": it " << why << "\n";
      release(stub, o, lease, "worker " + o.worker_id + " refused the job: it " + why);
      std::this_thread::sleep_for(std::chrono::seconds(2));  // before asking again (an older server may offer it again)
      return !g_stop;
    }
    if (!opt.restart_path.empty()) {
      // The whole checkpoint, against this job's scene: one that cannot be
      // used (another scene, another solver version, unreadable) restarts
      // the job from t = 0 rather than failing it. One of another build of
      // this version is used: hours of a job are worth more than bitwise
      // equality, and the result records the other build
      // (/summary/resumed_from_build).
      opt.restart_any_build = true;
      try {
        BranchPlan plan;
        const Checkpoint cp =
            read_restart_checkpoint(opt.restart_path, scene.to_toml(), /*any_build=*/true, &plan);
        if (cp.solver_build != solver_build())
          std::cerr << "wetbed-worker: resuming " << lease.job() << " from a checkpoint of build '"
                    << (cp.solver_build.empty() ? "unrecorded" : cp.solver_build) << "' with build '" << solver_build()
                    << "': the result will not be bitwise equal to an uninterrupted run\n";
        if (plan.branches())
          std::cerr << "wetbed-worker: " << lease.job() << " branches from "
                    << (start_from.empty() ? "its checkpoint" : start_from + "'s checkpoint") << ": " << plan.text()
                    << "\n";
      } catch (const std::exception& e) {
        if (!start_from.empty()) return cannot_branch(e.what());
        std::cerr << "wetbed-worker: the checkpoint of " << lease.job() << " cannot be used (" << e.what()
                  << "); starting from t = 0\n";
        opt.restart_path.clear();
      }
    }
    try {
      result = run_scene(scene, opt);
    } catch (const UnusableCheckpoint& e) {
      if (!start_from.empty()) return cannot_branch(e.what());
      // Another build's checkpoint whose state this build cannot load:
      // nothing has run, so the job starts again from t = 0 (it must not fail).
      std::cerr << "wetbed-worker: " << e.what() << "; starting " << lease.job() << " from t = 0\n";
      opt.restart_path.clear();
      result = run_scene(scene, opt);
    }
  } catch (const SceneError& e) {
    fail(stub, o, lease, std::string("scene error: ") + e.what(), false);
    return !g_stop;
  } catch (const SolverError& e) {
    fail(stub, o, lease, std::string("solver error: ") + e.what(), false);
    return !g_stop;
  } catch (const IoError& e) {
    fail(stub, o, lease, std::string("i/o error: ") + e.what(), true);  // another worker's disk may do
    return !g_stop;
  } catch (const std::bad_alloc&) {
    // Outside run_scene (which names the estimate itself): the same for good.
    fail(stub, o, lease, "out of memory (an allocation failed) while preparing the job on worker " + o.worker_id, false);
    return !g_stop;
  } catch (const std::exception& e) {
    fail(stub, o, lease, std::string("worker error: ") + e.what(), true);
    return !g_stop;
  }
  if (hb.lost()) return !g_stop;  // another worker owns it now; drop our result
  if (result.interrupted) {
    hb.beat();
    release(stub, o, lease, hb.cancelled() ? "cancelled" : stop_reason());
    return !g_stop;
  }
  const std::string path = o.work_dir + "/result-" + std::to_string(::getpid()) + ".h5";
  try {
    write_result_file(path, result);
  } catch (const std::exception& e) {
    fail(stub, o, lease, std::string("cannot write the result file: ") + e.what(), true);
    return !g_stop;
  }
  const std::string bytes = read_file(path);
  const std::string sha = sha256_hex(bytes);
  pb::CompleteJobRequest req;
  req.set_lease_id(lease.lease_id());
  req.set_job(lease.job());
  *req.mutable_summary() = summary_message(result.summary);
  req.mutable_summary()->set_file_size_bytes(static_cast<int64_t>(bytes.size()));
  req.mutable_summary()->set_file_sha256(sha);
  *req.mutable_progress() = progress.get();
  // The file stays on disk until the server has the result, under a name
  // that says whose it is, with the completion beside it (its delivery
  // file), so that the next start of a worker on this folder can deliver
  // it should this one be killed before it did (offer_kept_results).
  const std::string kept = kept_result_path(o, lease.job(), sha);
  const std::string delivery = delivery_path(kept);
  {
    std::error_code ec;
    write_delivery(delivery, req);
    std::filesystem::rename(path, kept, ec);
    std::filesystem::remove(std::filesystem::path(path).replace_extension(".xmf"), ec);
  }
  const auto drop_result = [&] {
    std::error_code ec;
    std::filesystem::remove(kept, ec);
    std::filesystem::remove(delivery, ec);
  };
  const auto keep_result = [&](const std::string& why) {
    std::cerr << "wetbed-worker: the result of " << lease.job() << " could not be delivered (" << why
              << "); it is kept at " << kept << "\n";
  };
  grpc::Status st = deliver("the upload", lease, hb, [&] { return upload(stub, o, lease, bytes, sha); });
  if (!st.ok()) {
    std::cerr << "wetbed-worker: upload of " << lease.job() << " refused: " << st.error_message() << "\n";
    if (transient(st)) {
      keep_result(st.error_message());
      fail(stub, o, lease, "upload failed: " + st.error_message(), true);
    } else {
      drop_result();  // the lease is gone: the job's next owner runs it
    }
    return !g_stop;
  }
  st = deliver("the completion", lease, hb, [&] {
    pb::Job resp;
    grpc::ClientContext ctx;
    authorize(ctx, o, 30);
    return stub.CompleteJob(&ctx, req, &resp);
  });
  if (!st.ok()) {
    std::cerr << "wetbed-worker: completing " << lease.job() << " refused: " << st.error_message() << "\n";
    if (transient(st)) {
      keep_result(st.error_message());
      return !g_stop;
    }
  } else {
    std::cerr << "wetbed-worker: " << lease.job() << " done\n";
  }
  drop_result();
  return !g_stop;
}

// Whether process `pid` is running (a worker sharing the work folder).
bool process_alive(long pid) { return pid > 0 && (::kill(static_cast<pid_t>(pid), 0) == 0 || errno == EPERM); }

// The pid in a worker's own file name: "checkpoint-123.h5" -> 123, else -1.
long pid_in_name(const std::string& name, const std::string& prefix) {
  if (name.rfind(prefix, 0) != 0) return -1;
  size_t i = prefix.size(), j = i;
  while (j < name.size() && std::isdigit(static_cast<unsigned char>(name[j]))) ++j;
  if (j == i || j - i > 9) return -1;
  const std::string rest = name.substr(j);  // ".h5", ".xmf", ".h5.tmp.PID" (result_file.cpp)
  if (rest != ".h5" && rest != ".xmf" && rest.rfind(".h5.tmp.", 0) != 0) return -1;
  return std::stol(name.substr(i, j - i));
}

// At start: what killed workers left in this work folder. A finished result
// with its delivery file is offered to the server under the lease it was
// computed with: when the server still holds that lease (the worker was
// killed and this one started within a lease time), it is uploaded and the
// job completed; when the lease is gone (expired, the job elsewhere) or the
// file does not match its delivery record, it is deleted. A result that
// cannot be offered now (the server unreachable) stays for the next start.
// The scratch files of workers that are no longer running (their partial
// result, checkpoint and downloaded restart file) are deleted. Files of a
// worker still running on the same folder are left alone. Each decision is
// one line on stderr.
void offer_kept_results(pb::WorkerService::Stub& stub, const Options& o, const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  std::vector<fs::path> entries;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file(ec)) entries.push_back(e.path());
  std::sort(entries.begin(), entries.end());
  const long self = static_cast<long>(::getpid());
  for (const fs::path& p : entries) {
    const std::string name = p.filename().string();
    for (const char* prefix : {"result-", "checkpoint-", "resume-"}) {
      const long pid = pid_in_name(name, prefix);
      if (pid < 0 || pid == self || process_alive(pid)) continue;
      fs::remove(p, ec);
      std::cerr << "wetbed-worker: removed " << p.string() << ", left by worker process " << pid
                << ", which is no longer running\n";
    }
    const size_t mark = name.rfind(kDeliverySuffix);
    if (mark == std::string::npos) continue;
    std::string pid_text = name.substr(mark + std::strlen(kDeliverySuffix));
    const bool tmp = pid_text.size() > 4 && pid_text.ends_with(".tmp");
    if (tmp) pid_text.resize(pid_text.size() - 4);
    if (pid_text.empty() || pid_text.size() > 9 ||
        !std::all_of(pid_text.begin(), pid_text.end(), [](unsigned char c) { return std::isdigit(c); }))
      continue;
    const long pid = std::stol(pid_text);
    if (pid == self || process_alive(pid)) continue;  // a running worker's delivery
    if (tmp) {  // killed while writing it: its result was never renamed into place
      fs::remove(p, ec);
      continue;
    }
    const fs::path result = p.parent_path() / name.substr(0, mark);
    const auto drop = [&](const std::string& why) {
      fs::remove(result, ec);
      fs::remove(p, ec);
      std::cerr << "wetbed-worker: deleted the kept result " << result.string() << " (" << why << ")\n";
    };
    pb::CompleteJobRequest req;
    {
      std::ifstream in(p, std::ios::binary);
      if (!in || !req.ParseFromIstream(&in) || req.lease_id().empty() || req.job().empty()) {
        drop("its delivery file " + p.string() + " cannot be read");
        continue;
      }
    }
    const std::string bytes = read_file(result.string());
    const std::string sha = sha256_hex(bytes);
    if (!fs::exists(result, ec) || static_cast<int64_t>(bytes.size()) != req.summary().file_size_bytes() ||
        sha != req.summary().file_sha256()) {
      drop("the file is missing or does not match its delivery record (" + std::to_string(bytes.size()) +
           " bytes, SHA-256 " + sha.substr(0, 12) + ")");
      continue;
    }
    pb::Lease lease;
    lease.set_lease_id(req.lease_id());
    lease.set_job(req.job());
    // A heartbeat says whether the server still holds the lease, and renews it for the upload.
    pb::HeartbeatRequest hreq;
    hreq.set_lease_id(req.lease_id());
    hreq.set_job(req.job());
    *hreq.mutable_progress() = req.progress();
    pb::HeartbeatResponse hresp;
    grpc::Status st;
    {
      grpc::ClientContext ctx;
      authorize(ctx, o, 10);
      ctx.set_wait_for_ready(true);  // the channel may still be connecting
      st = stub.Heartbeat(&ctx, hreq, &hresp);
    }
    if (st.ok()) {
      st = upload(stub, o, lease, bytes, sha);
      if (st.ok()) {
        pb::Job resp;
        grpc::ClientContext ctx;
        authorize(ctx, o, 30);
        st = stub.CompleteJob(&ctx, req, &resp);
      }
      if (st.ok()) {
        fs::remove(result, ec);
        fs::remove(p, ec);
        std::cerr << "wetbed-worker: delivered the kept result of " << req.job() << " (" << result.string()
                  << ", left by worker process " << pid << "): the server still held its lease\n";
        continue;
      }
    }
    if (transient(st)) {
      std::cerr << "wetbed-worker: the kept result of " << req.job() << " (" << result.string()
                << ") could not be offered now (" << st.error_message() << "); it stays for the next start\n";
      continue;
    }
    drop("the server no longer holds its lease for " + req.job() + ": " + st.error_message());
  }
}

}  // namespace

int cmd_serve(const std::vector<std::string>& args) {
  Options o;
  o.server = env_or("WETBED_SERVER", "127.0.0.1:50051");
  o.token = env_or("WETBED_WORKER_TOKEN", env_or("WETBED_TOKEN", ""));
  o.tls_ca = env_or("WETBED_TLS_CA", "");
  CLI::App app("wetbed-worker serve", "wetbed-worker serve");
  wetbed::cli::setup(app);
  std::string token, token_file, threads, idle_exit, max_memory;
  app.add_option("--server", o.server);
  app.add_option("--token", token);
  app.add_option("--token-file", token_file);
  app.add_option("--threads", threads);
  app.add_option("--work-dir", o.work_dir);
  app.add_option("--worker-id", o.worker_id);
  app.add_option("--tls-ca", o.tls_ca);
  app.add_flag("--once");
  app.add_option("--idle-exit", idle_exit);
  app.add_option("--max-memory", max_memory);
  try {
    wetbed::cli::parse(app, args);
    if (app.count("--token")) o.token = token;
    if (app.count("--token-file")) o.token = read_token_file(token_file);
    if (app.count("--threads")) o.threads = std::stoi(threads);
    o.once = app.count("--once") > 0;
    if (app.count("--idle-exit")) o.idle_exit = std::stod(idle_exit);
    if (app.count("--max-memory")) {
      const auto v = parse_byte_size(max_memory);
      if (!v || *v < 1)
        throw std::invalid_argument("--max-memory = '" + max_memory +
                                    "' is not a size: give bytes >= 1, optionally with K, M, G or T (e.g. 16G)");
      o.max_memory = *v;
    }
  } catch (const CLI::CallForHelp&) {
    std::cout << kServeUsage;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "wetbed-worker serve: " << e.what() << "\n\n" << kServeUsage;
    return 2;
  }
  if (o.token.empty()) {
    std::cerr << "wetbed-worker serve: no worker token (--token, --token-file or $WETBED_WORKER_TOKEN)\n";
    return 2;
  }
  if (o.threads < 0) return 2;
  if (o.max_memory == 0) o.max_memory = physical_memory_bytes();
  char host[256] = {0};
  gethostname(host, sizeof host - 1);
  if (o.worker_id.empty()) o.worker_id = std::string(host) + ":" + std::to_string(::getpid());
  const bool own_work_dir = o.work_dir.empty();
  if (own_work_dir) {
    o.work_dir = (std::filesystem::temp_directory_path() / ("wetbed-worker-" + std::to_string(::getpid()))).string();
  }
  std::filesystem::create_directories(o.work_dir);
  std::signal(SIGINT, on_serve_signal);
  std::signal(SIGTERM, on_serve_signal);
  std::signal(SIGUSR1, on_serve_signal);
  AttemptLog attempt_log(std::cerr);
  g_log = &attempt_log;
  struct Unset {
    ~Unset() { g_log = nullptr; }
  } unset;

  std::cerr << "wetbed-worker serve: worker " << o.worker_id << " (pid " << ::getpid() << ") for " << o.server
            << ", " << (o.threads > 0 ? o.threads : omp_get_max_threads()) << " threads, jobs up to "
            << (o.max_memory > 0 ? format_bytes(o.max_memory) : std::string("any size")) << " of memory\n";
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials();
  if (!o.tls_ca.empty()) {
    grpc::SslCredentialsOptions ssl;
    std::ifstream in(o.tls_ca);
    ssl.pem_root_certs.assign(std::istreambuf_iterator<char>(in), {});
    if (!in && ssl.pem_root_certs.empty()) {
      std::cerr << "wetbed-worker serve: cannot read the TLS CA certificate " << o.tls_ca << "\n";
      return 2;
    }
    creds = grpc::SslCredentials(ssl);
  }
  // gRPC's default reconnect backoff grows from 1 s by 1.6x to 120 s, so
  // after an outage of a few seconds the channel may not try again for
  // several more: longer than a short lease that the restarted server
  // extended to one lease time from its start. Reconnect every 250 ms to 1 s
  // instead (a connection attempt to a port that refuses costs nothing).
  grpc::ChannelArguments channel_args;
  channel_args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, kReconnectMs);
  channel_args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, kReconnectMs);
  channel_args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, kMaxReconnectMs);
  auto channel = grpc::CreateCustomChannel(o.server, creds, channel_args);
  auto stub = pb::WorkerService::NewStub(channel);
  if (!own_work_dir) {
    offer_kept_results(*stub, o, o.work_dir);
  } else {
    // The default folders (TMP/wetbed-worker-PID) of our workers that were
    // killed: the same, and each is removed once empty.
    std::error_code ec;
    const uid_t uid = ::getuid();
    for (const auto& e : std::filesystem::directory_iterator(std::filesystem::temp_directory_path(), ec)) {
      const std::string name = e.path().filename().string();
      const std::string prefix = "wetbed-worker-";
      if (name.rfind(prefix, 0) != 0 || name.size() == prefix.size() || name.size() > prefix.size() + 9 ||
          !std::all_of(name.begin() + prefix.size(), name.end(), [](unsigned char c) { return std::isdigit(c); }))
        continue;
      const long pid = std::stol(name.substr(prefix.size()));
      struct stat st {};
      if (pid == ::getpid() || process_alive(pid) || ::lstat(e.path().c_str(), &st) != 0 || !S_ISDIR(st.st_mode) ||
          st.st_uid != uid)
        continue;
      offer_kept_results(*stub, o, e.path().string());
      if (std::filesystem::remove(e.path(), ec))
        std::cerr << "wetbed-worker: removed the empty work folder " << e.path().string() << " of worker process "
                  << pid << ", which is no longer running\n";
    }
  }
  auto idle_since = Clock::now();
  while (!g_stop) {
    pb::LeaseJobRequest req;
    *req.mutable_worker() = worker_info(o);
    req.set_wait_seconds(5);
    pb::LeaseJobResponse resp;
    grpc::ClientContext ctx;
    authorize(ctx, o, 30);
    const grpc::Status st = stub->LeaseJob(&ctx, req, &resp);
    if (!st.ok()) {
      if (st.error_code() == grpc::StatusCode::UNAUTHENTICATED ||
          st.error_code() == grpc::StatusCode::PERMISSION_DENIED) {
        std::cerr << "wetbed-worker serve: the server refused the token: " << st.error_message() << "\n";
        return 5;
      }
      std::cerr << "wetbed-worker serve: cannot lease from " << o.server << ": " << st.error_message()
                << " (retrying)\n";
      std::this_thread::sleep_for(std::chrono::seconds(1));
    } else if (resp.has_lease() && !resp.lease().lease_id().empty()) {
      if (!run_job(*stub, o, resp) || o.once) break;
      idle_since = Clock::now();
      continue;
    }
    if (o.idle_exit >= 0 && std::chrono::duration<double>(Clock::now() - idle_since).count() >= o.idle_exit) break;
  }
  // A folder given with --work-dir is the user's: only our files in it were
  // removed (each job's, as it ended). Our own temporary folder goes, unless
  // it holds a result that could not be delivered (remove fails on a folder
  // that is not empty).
  std::error_code ec;
  if (own_work_dir) std::filesystem::remove(o.work_dir, ec);
  return 0;
}

}  // namespace wetbed::worker
