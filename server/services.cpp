#include "services.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cstring>
#include <iostream>
#include <set>
#include <thread>
#include <vector>

#include "convert.hpp"
#include "spec_toml.hpp"
#include "submission.hpp"
#include "sweep.hpp"
#include "tokens.hpp"
#include "wetbed/run/branch.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/hash.hpp"

namespace fs = std::filesystem;

namespace wetbed::server {

int64_t now_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

namespace {

constexpr size_t kChunkBytes = size_t(1) << 20;   // download chunks
constexpr size_t kMaxRequestIdBytes = 200;
constexpr size_t kMaxSourceNameBytes = 200;
constexpr size_t kMaxReasonBytes = 4000;
constexpr int32_t kDefaultPageSize = 100;  // the API's default (the store's is smaller)

[[noreturn]] void fail(grpc::StatusCode code, const std::string& message) { throw RpcError(code, message); }
[[noreturn]] void failed_precondition(const std::string& message) {
  fail(grpc::StatusCode::FAILED_PRECONDITION, message);
}

std::string sys_error(const std::string& what, const fs::path& p) {
  return "cannot " + what + " " + p.string() + ": " + std::strerror(errno);
}

// ---- files ------------------------------------------------------------------

void fsync_dir(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(sys_error("open folder", dir));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) {
    errno = err;
    throw std::runtime_error(sys_error("fsync folder", dir));
  }
}

// Creates `dir` (below `root`, which exists) with every missing parent, each
// new folder made durable by fsyncing its parent.
void ensure_dir(const fs::path& root, const fs::path& relative) {
  fs::path at = root;
  for (const fs::path& part : relative) {
    const fs::path next = at / part;
    if (::mkdir(next.c_str(), 0700) == 0) {  // results of the owner's sweeps: owner only
      fsync_dir(at);
    } else if (errno != EEXIST) {
      throw std::runtime_error(sys_error("create folder", next));
    }
    at = next;
  }
}

// Removes a file when it goes out of scope unless released.
class RemoveOnExit {
 public:
  explicit RemoveOnExit(fs::path p) : p_(std::move(p)) {}
  RemoveOnExit(const RemoveOnExit&) = delete;
  RemoveOnExit& operator=(const RemoveOnExit&) = delete;
  ~RemoveOnExit() {
    if (!p_.empty()) ::unlink(p_.c_str());
  }
  void release() { p_.clear(); }

 private:
  fs::path p_;
};

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  int get() const { return fd_; }
  int release() {
    const int f = fd_;
    fd_ = -1;
    return f;
  }

 private:
  int fd_;
};

fs::path results_rel(int64_t sweep_id) { return fs::path("results") / std::to_string(sweep_id); }
fs::path final_rel(const JobName& j) { return results_rel(j.sweep_id) / (std::to_string(j.index) + ".h5"); }
std::string staged_prefix(const JobName& j) { return std::to_string(j.index) + ".lease-"; }
fs::path staged_rel(const JobName& j, const std::string& lease_id) {
  return results_rel(j.sweep_id) / (staged_prefix(j) + lease_id + ".h5");
}

// A lease id as the store makes them (hex); anything else cannot be current
// and must not reach a file name.
bool is_lease_id(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  for (char c : s)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

// Removes the staged uploads of a job (all, or all but `keep`'s).
void remove_staged(const fs::path& data_dir, const JobName& j, const std::string& only_lease = "") {
  if (!only_lease.empty()) {
    if (is_lease_id(only_lease)) ::unlink((data_dir / staged_rel(j, only_lease)).c_str());
    return;
  }
  std::error_code ec;
  const std::string prefix = staged_prefix(j);
  for (const auto& e : fs::directory_iterator(data_dir / results_rel(j.sweep_id), ec)) {
    const std::string name = e.path().filename().string();
    if (name.compare(0, prefix.size(), prefix) == 0) fs::remove(e.path(), ec);
  }
}

// ---- auth and errors -----------------------------------------------------------

const char* role_name(Role r) { return r == Role::Client ? "client" : "worker"; }
const char* service_of(Role r) { return r == Role::Client ? "wetbed.v1.SweepService" : "wetbed.v1.WorkerService"; }

grpc::Status authorize(grpc::ServerContext* ctx, const Config& cfg, Role need, const char* method) {
  const auto& md = ctx->client_metadata();
  const auto it = md.find("authorization");
  if (it == md.end())
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        std::string("missing metadata 'authorization: Bearer <token>' (") + role_name(need) +
                            " token, DATA_DIR/" + role_name(need) + ".token)");
  const std::string_view value(it->second.data(), it->second.size());
  const std::optional<Role> role = role_of(value, cfg.client_token, cfg.worker_token);
  if (!role)
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "invalid bearer token: the 'authorization' metadata must be 'Bearer <token>' with this "
                        "server's client or worker token");
  if (*role != need)
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        std::string("the ") + role_name(*role) + " token cannot call " + service_of(need) + "/" +
                            method + ": " + service_of(need) + " needs the " + role_name(need) + " token");
  return grpc::Status::OK;
}

// The message of a status, cut where its percent-encoded form (the
// grpc-message trailer: bytes outside printable ASCII, and '%', take three)
// would pass kMaxStatusMessageBytes. Messages quote their input cut short
// already (cut_for_message); this bounds whatever else a message may carry,
// since a client refuses trailers above its metadata limit (8 KiB by
// default) and then sees RESOURCE_EXHAUSTED instead of the status.
constexpr size_t kMaxStatusMessageBytes = 6000;
std::string fit_status_message(const std::string& m) {
  size_t encoded = 0, i = 0;
  for (; i < m.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(m[i]);
    encoded += (c < 0x20 || c > 0x7e || c == '%') ? 3 : 1;
    if (encoded > kMaxStatusMessageBytes - 100) break;  // room for the note
  }
  if (i == m.size()) return m;
  while (i > 0 && (static_cast<unsigned char>(m[i]) & 0xC0) == 0x80) --i;
  return m.substr(0, i) + "... (message cut: " + std::to_string(m.size()) + " bytes)";
}

grpc::Status status(grpc::StatusCode code, const std::string& message) {
  return grpc::Status(code, fit_status_message(message));
}

grpc::Status status_of_current_exception(const char* method) {
  try {
    throw;
  } catch (const RpcError& e) {
    return status(e.code(), e.what());
  } catch (const SweepTooLarge& e) {
    return status(grpc::StatusCode::RESOURCE_EXHAUSTED, e.what());
  } catch (const SweepError& e) {
    return status(grpc::StatusCode::INVALID_ARGUMENT, e.what());
  } catch (const NotFound& e) {
    return status(grpc::StatusCode::NOT_FOUND, e.what());
  } catch (const StaleLease& e) {
    return status(grpc::StatusCode::FAILED_PRECONDITION, e.what());
  } catch (const WrongState& e) {
    return status(grpc::StatusCode::FAILED_PRECONDITION, e.what());
  } catch (const InvalidArgument& e) {
    return status(grpc::StatusCode::INVALID_ARGUMENT, e.what());
  } catch (const StoreError& e) {
    std::cerr << "wetbed-server: " << method << ": " << e.what() << std::endl;
    return status(e.busy() ? grpc::StatusCode::UNAVAILABLE : grpc::StatusCode::INTERNAL, e.what());
  } catch (const std::exception& e) {
    std::cerr << "wetbed-server: " << method << ": " << e.what() << std::endl;
    return status(grpc::StatusCode::INTERNAL, e.what());
  } catch (...) {
    std::cerr << "wetbed-server: " << method << ": unknown error" << std::endl;
    return status(grpc::StatusCode::INTERNAL, "unknown error");
  }
}

// The token check, then the body; any exception becomes the status.
template <class F>
grpc::Status handle(Core& core, grpc::ServerContext* ctx, Role need, const char* method, F&& body) {
  const Core::CallCounter counted(core);  // counted first, then the flag: see Core::stop
  if (core.stopping()) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "wetbed-server is shutting down");
  const grpc::Status auth = authorize(ctx, core.config(), need, method);
  if (!auth.ok()) return auth;
  try {
    body();
    return grpc::Status::OK;
  } catch (...) {
    return status_of_current_exception(method);
  }
}

// ---- request enums ---------------------------------------------------------------

// proto3 enums are open: a request may carry any number. One the proto does
// not define is refused, naming the field, the number and the defined values
// (taking it for the default would answer a question nobody asked).
void check_enum(const google::protobuf::EnumDescriptor* e, int number, const std::string& field) {
  if (e->FindValueByNumber(number)) return;
  std::string known;
  for (int i = 0; i < e->value_count(); ++i)
    known += (i ? ", " : "") + e->value(i)->name() + " = " + std::to_string(e->value(i)->number());
  invalid_argument(field + " = " + std::to_string(number) + " is not a value of " + e->full_name() + " (" + known +
                   ")");
}

// ---- lookups ---------------------------------------------------------------------

SweepRecord find_sweep(Store& store, int64_t sweep_id) {
  try {
    return store.get_sweep(sweep_id);
  } catch (const NotFound&) {
    fail(grpc::StatusCode::NOT_FOUND, sweep_name(sweep_id) + " not found");
  }
}

JobRecord find_job(Store& store, const JobName& j) {
  try {
    return store.get_job_at(j.sweep_id, j.index);
  } catch (const NotFound& e) {
    fail(grpc::StatusCode::NOT_FOUND, job_name(j.sweep_id, j.index) + " not found: " + e.what());
  }
}

// How many of the sweep's LEASED jobs have reported progress (Job.State RUNNING).
int64_t count_running(Store& store, int64_t sweep_id) {
  int64_t n = 0;
  std::string token;
  do {
    const Page<JobRecord> page = store.list_jobs(sweep_id, JobState::Leased, kMaxPageSize, token);
    for (const JobRecord& j : page.items) n += j.progress ? 1 : 0;
    token = page.next_page_token;
  } while (!token.empty());
  return n;
}

pb::Sweep sweep_message(Store& store, int64_t sweep_id) {
  const SweepRecord s = find_sweep(store, sweep_id);
  return to_sweep(s, s.counts.leased > 0 ? count_running(store, sweep_id) : 0);
}

// With `with_logs` (GetJob only) the FULL view carries the attempts' log tails.
pb::Job job_message(Store& store, const JobRecord& j, pb::JobView view, bool with_logs = false) {
  return to_job(j, view,
                view == pb::JOB_VIEW_FULL ? store.list_attempts(j.id, with_logs) : std::vector<AttemptRecord>{});
}

void require_lease_id(const std::string& lease_id, const std::string& field) {
  if (lease_id.empty()) invalid_argument(field + " is required: the lease id LeaseJob gave");
}

// FAILED_PRECONDITION unless `lease_id` is the job's current, unexpired lease.
void check_lease(const JobRecord& job, const std::string& lease_id, int64_t now) {
  const std::string name = job_name(job.sweep_id, job.index);
  if (job.state != JobState::Leased)
    failed_precondition("lease '" + lease_id + "' is not current: " + name + " is " +
                        pb::Job::State_Name(job_state(job)) + " (the lease ended, expired or was superseded)");
  if (job.lease_id != lease_id)
    failed_precondition("lease '" + lease_id + "' is not the current lease of " + name +
                        " (it expired or ended and the job was leased again, or it belongs to another job)");
  if (job.lease_expires_at_ms && *job.lease_expires_at_ms <= now)
    failed_precondition("lease '" + lease_id + "' of " + name + " expired " +
                        std::to_string(now - *job.lease_expires_at_ms) + " ms ago");
}

void fill_lease_times(const Config& cfg, int64_t expires_ms, google::protobuf::Timestamp* expire,
                      int32_t* interval) {
  set_time(expire, expires_ms);
  *interval = static_cast<int32_t>(std::max<int64_t>(1, cfg.lease_ms / 3000));
}

// At most `max` bytes of s, cut before a UTF-8 continuation byte (the
// answers carry it in proto3 string fields, which must stay valid UTF-8).
std::string limited(const std::string& s, size_t max) {
  if (s.size() <= max) return s;
  size_t cut = max;
  while (cut > 0 && (static_cast<unsigned char>(s[cut]) & 0xC0) == 0x80) --cut;
  return s.substr(0, cut) + "...";
}

// The generated sweep file for an error message about it: all of it when
// short, else the lines around the one `message` names ("SOURCE:LINE:"), so
// that the status stays well inside gRPC's metadata limit (8 KiB).
std::string sweep_excerpt(const std::string& toml, const std::string& source, const std::string& message) {
  constexpr size_t kWhole = 3000;
  constexpr int64_t kAround = 8;
  if (toml.size() <= kWhole) return toml;
  std::vector<std::string> lines;
  for (size_t b = 0; b < toml.size();) {
    const size_t e = std::min(toml.find('\n', b), toml.size());
    lines.push_back(toml.substr(b, e - b));
    b = e + 1;
  }
  int64_t line = 1;
  const std::string at = source + ":";
  if (message.compare(0, at.size(), at) == 0) {
    int64_t v = 0;
    const char* p = message.data() + at.size();
    const auto r = std::from_chars(p, message.data() + message.size(), v);
    if (r.ec == std::errc() && v >= 1 && v <= static_cast<int64_t>(lines.size())) line = v;
  }
  const int64_t n = static_cast<int64_t>(lines.size());
  const int64_t first = std::max<int64_t>(1, line - kAround), last = std::min<int64_t>(n, line + kAround);
  std::string out = "(lines " + std::to_string(first) + "-" + std::to_string(last) + " of " + std::to_string(n) + ")\n";
  for (int64_t i = first; i <= last; ++i) out += limited(lines[static_cast<size_t>(i - 1)], 160) + "\n";
  return out;
}

// Streams `size` bytes of the open file `fd` (at `path`) from `offset` in
// chunks, in order; the first message carries the file's size and SHA-256,
// and whatever `fill_first` adds. A file shorter than recorded is
// DATA_LOSS, naming `what`.
template <class Msg, class FillFirst>
void stream_open_file(grpc::ServerContext* ctx, grpc::ServerWriter<Msg>* writer, Fd& fd, const fs::path& path,
                      int64_t size, const std::string& sha256, int64_t offset, const std::string& what,
                      FillFirst fill_first) {
  if (offset < 0 || offset > size)
    invalid_argument("offset = " + std::to_string(offset) + " is out of range: 0 <= offset <= " +
                     std::to_string(size) + " (the size of " + what + ")");
  struct stat st {};
  if (::fstat(fd.get(), &st) != 0 || st.st_size != size)
    fail(grpc::StatusCode::DATA_LOSS, what + " (" + path.string() + ") is " + std::to_string(st.st_size) +
                                          " bytes; " + std::to_string(size) + " were recorded");
  std::string buf(kChunkBytes, '\0');
  bool first = true;
  while (first || offset < size) {
    if (ctx->IsCancelled()) fail(grpc::StatusCode::CANCELLED, "the download was cancelled");
    const size_t want = static_cast<size_t>(std::min<int64_t>(kChunkBytes, size - offset));
    size_t got = 0;
    while (got < want) {
      const ssize_t r = ::pread(fd.get(), buf.data() + got, want - got, offset + static_cast<int64_t>(got));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) fail(grpc::StatusCode::DATA_LOSS, what + " cannot be read: " +
                                                        (r < 0 ? std::strerror(errno) : "it is shorter than recorded"));
      got += static_cast<size_t>(r);
    }
    Msg msg;
    msg.set_offset(offset);
    msg.set_data(buf.data(), got);
    if (first) {
      msg.set_total_size_bytes(size);
      msg.set_sha256(sha256);
      fill_first(msg);
      first = false;
    }
    if (!writer->Write(msg)) return;  // the client went away
    offset += static_cast<int64_t>(got);
  }
}

// The same for the file at `path`; one that is missing is DATA_LOSS.
template <class Msg, class FillFirst>
void stream_file(grpc::ServerContext* ctx, grpc::ServerWriter<Msg>* writer, const fs::path& path, int64_t size,
                 const std::string& sha256, int64_t offset, const std::string& what, FillFirst fill_first) {
  Fd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
  if (fd.get() < 0) fail(grpc::StatusCode::DATA_LOSS, what + " is missing: " + sys_error("open", path));
  stream_open_file(ctx, writer, fd, path, size, sha256, offset, what, fill_first);
}

struct Received {
  int64_t size = 0;
  std::string sha256;
};

// Checks an upload's header fields (not the lease) against the server's limits.
void check_upload_header(const pb::UploadHeader& h, const Config& cfg);

// Reads an upload's first message into `msg` and returns its checked header.
template <class Msg>
pb::UploadHeader read_upload_header(grpc::ServerReader<Msg>* reader, Msg& msg, const Config& cfg) {
  if (!reader->Read(&msg)) invalid_argument("the upload stream is empty: its first message must carry the header");
  if (!msg.has_header()) invalid_argument("header is required in the upload's first message");
  check_upload_header(msg.header(), cfg);
  return msg.header();
}

void check_upload_header(const pb::UploadHeader& h, const Config& cfg) {
  require_lease_id(h.lease_id(), "header.lease_id");
  if (h.size_bytes() < 0)
    invalid_argument("header.size_bytes = " + std::to_string(h.size_bytes()) + " is out of range: size_bytes >= 0");
  if (!is_sha256_hex(h.sha256()))
    invalid_argument("header.sha256 = '" + limited(h.sha256(), 80) + "' is not 64 lowercase hex digits");
  if (h.size_bytes() > cfg.max_upload_bytes)
    fail(grpc::StatusCode::RESOURCE_EXHAUSTED,
         "header.size_bytes = " + std::to_string(h.size_bytes()) + " is above the server's upload limit of " +
             std::to_string(cfg.max_upload_bytes) + " bytes (--max-upload-bytes)");
}

// Writes an upload stream (whose first message, already read, is `msg`) to
// the new file `tmp`: offsets contiguous, size and SHA-256 as the header
// says, fsynced and closed. The caller renames it into place; on any error
// the file is removed.
template <class Msg>
Received receive_file(grpc::ServerContext* ctx, grpc::ServerReader<Msg>* reader, Msg& msg, const pb::UploadHeader& h,
                      const fs::path& tmp) {
  Fd fd(::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600));  // as the database: owner only
  if (fd.get() < 0) throw std::runtime_error(sys_error("create", tmp));
  RemoveOnExit remove_tmp(tmp);
  Sha256Stream hash;
  int64_t received = 0;
  int64_t count = 0;
  do {
    if (count > 0 && msg.has_header())
      invalid_argument("header is allowed in the first message only (message " + std::to_string(count) + " has one)");
    if (msg.offset() != received)
      invalid_argument("offset = " + std::to_string(msg.offset()) + " of message " + std::to_string(count) +
                       " is not contiguous: " + std::to_string(received) + " bytes were received before it");
    const std::string& data = msg.data();
    if (received + static_cast<int64_t>(data.size()) > h.size_bytes())
      invalid_argument("the upload has more bytes than header.size_bytes = " + std::to_string(h.size_bytes()));
    size_t done = 0;
    while (done < data.size()) {
      const ssize_t w = ::write(fd.get(), data.data() + done, data.size() - done);
      if (w < 0 && errno == EINTR) continue;
      if (w < 0 && (errno == ENOSPC || errno == EDQUOT))
        fail(grpc::StatusCode::RESOURCE_EXHAUSTED, sys_error("write", tmp));
      if (w < 0) throw std::runtime_error(sys_error("write", tmp));
      done += static_cast<size_t>(w);
    }
    hash.update(data.data(), data.size());
    received += static_cast<int64_t>(data.size());
    ++count;
  } while (reader->Read(&msg));
  if (ctx->IsCancelled()) fail(grpc::StatusCode::CANCELLED, "the upload was cancelled");
  // A transfer that arrived short or damaged: DATA_LOSS, which a worker
  // retries (the file on its disk is fine).
  if (received != h.size_bytes())
    fail(grpc::StatusCode::DATA_LOSS, "the upload ended after " + std::to_string(received) +
                                          " bytes; header.size_bytes is " + std::to_string(h.size_bytes()));
  const std::string digest = hash.hex_digest();
  if (digest != h.sha256())
    fail(grpc::StatusCode::DATA_LOSS,
         "the SHA-256 of the uploaded bytes is " + digest + "; header.sha256 is " + h.sha256());
  if (::fsync(fd.get()) != 0) throw std::runtime_error(sys_error("fsync", tmp));
  if (::close(fd.release()) != 0) throw std::runtime_error(sys_error("close", tmp));
  remove_tmp.release();
  return {received, digest};
}

fs::path checkpoints_rel(int64_t sweep_id) { return fs::path("checkpoints") / std::to_string(sweep_id); }

void remove_relative(const fs::path& data_dir, const std::string& rel) {
  if (!rel.empty()) ::unlink((data_dir / rel).c_str());
}

void remove_all_relative(const fs::path& data_dir, const std::vector<std::string>& rels) {
  for (const std::string& rel : rels) remove_relative(data_dir, rel);
}

// A checkpoint of the job's own with the content of another job's `from`
// (issue 25): a hard link beside the job's other checkpoints, so that either
// job may delete its name (replaced, or its job succeeded) without touching
// the other's. The new file is appended to `made`; nullopt (the job then
// starts from t = 0) when the link cannot be made.
std::optional<std::string> link_checkpoint(const fs::path& data_dir, const JobRecord& job, const CheckpointRecord& from,
                                           std::vector<fs::path>& made) {
  const fs::path rel = checkpoints_rel(job.sweep_id) / (std::to_string(job.index) + "-" + new_lease_id() + ".h5");
  const fs::path target = data_dir / rel;
  try {
    ensure_dir(data_dir, checkpoints_rel(job.sweep_id));
    const fs::path source = data_dir / from.path;
    if (::link(source.c_str(), target.c_str()) != 0)
      throw std::runtime_error(sys_error("link " + source.string() + " as", target));
    RemoveOnExit remove_link(target);  // unless it is durable
    fsync_dir(target.parent_path());
    remove_link.release();
    made.push_back(target);
  } catch (const std::exception& e) {
    std::cerr << "wetbed-server: " << job_name(job.sweep_id, job.index)
              << " starts without the checkpoint of a job with its scene_hash: " << e.what() << std::endl;
    return std::nullopt;
  }
  return rel.string();
}

// A sweep's start_from (issue 24): the job it names and that job's latest
// checkpoint, held under a staging name of its own ("....h5.tmp", removed by
// the caller, or at the next start after a crash) so that a checkpoint the
// job replaces meanwhile stays readable until the new jobs have their links.
// The file is read whole and checked against every job of the sweep: this
// solver version, and no physical key that differs (docs/model.md,
// "Branching a run"). The staging file is appended to `made`.
BranchStart resolve_start_from(Store& store, const fs::path& data_dir, const SweepSpec& spec,
                               const std::vector<SweepJob>& jobs, std::vector<fs::path>& made) {
  const auto line = spec.lines.find("start_from");
  const std::string what = spec.source + ":" + (line != spec.lines.end() ? std::to_string(line->second) + ":" : "") +
                           " start_from = \"" + spec.start_from + "\": ";
  int64_t sweep = 0, index = 0;
  if (!parse_start_from(spec.start_from, &sweep, &index)) invalid_argument(what + "not a stored job");
  JobRecord from;
  try {
    from = store.get_job_at(sweep, index);
  } catch (const NotFound& e) {
    invalid_argument(what + e.what());
  }
  // A job that took another's result (reuse) ran nothing itself: the run
  // that made its result is the one to branch from.
  std::optional<CheckpointRecord> checkpoint = from.checkpoint;
  if (!checkpoint && from.reused_from) checkpoint = store.get_job(from.reused_from->job_id).checkpoint;
  if (!checkpoint)
    failed_precondition(what + "that job has no checkpoint to branch from (it is " + job_state_name(from.state) +
                        (from.reused_from ? ", with the result of " +
                                                job_name(from.reused_from->sweep_id, from.reused_from->index) +
                                                ", which has none either"
                                          : "") +
                        "; a job keeps its latest checkpoint, also once it succeeds, but a job uploads one only every "
                        "checkpoint_every minutes of its sweep and when it is stopped: a run shorter than that has "
                        "none)");
  const fs::path rel = fs::path("checkpoints") / ("start-from-" + new_lease_id() + ".h5.tmp");
  ensure_dir(data_dir, "checkpoints");
  const fs::path staged = data_dir / rel;
  if (::link((data_dir / checkpoint->path).c_str(), staged.c_str()) != 0)
    fail(grpc::StatusCode::UNAVAILABLE,
         what + sys_error("link its checkpoint as", staged) + " (the job may have replaced it just now: submit again)");
  made.push_back(staged);
  if (sha256_file_hex(staged.string()) != checkpoint->sha256)
    fail(grpc::StatusCode::UNAVAILABLE, what + "its checkpoint changed while it was read (submit again)");
  Checkpoint cp;
  try {
    cp = read_checkpoint(staged.string());
  } catch (const std::exception& e) {
    failed_precondition(what + "its checkpoint cannot be read: " + e.what());
  }
  if (cp.solver_version != solver_version())
    failed_precondition(what + "its checkpoint was written by solver " + cp.solver_version + "; this server's is " +
                        solver_version());
  Scene base;
  try {
    base = parse_scene(cp.scene_toml, spec.start_from + " (its scene)");
  } catch (const SceneError& e) {
    failed_precondition(what + "its checkpoint's scene is not one this solver reads: " + e.what());
  }
  for (const SweepJob& j : jobs) {
    try {
      plan_branch(base, j.scene, "");
    } catch (const SceneError& e) {
      throw SweepError(what + "job " + std::to_string(j.index) + ": " + e.what());
    }
  }
  const BranchPoint at = branch_point(cp);
  BranchStart start;
  start.from_job_id = from.id;
  start.checkpoint = *checkpoint;
  start.checkpoint.path = rel.string();
  start.checkpoint.sim_time = at.time_s;
  start.run_hash = at.run_hash;
  start.time_s = at.time_s;
  return start;
}

}  // namespace

// ---- Core -----------------------------------------------------------------------

Core::Core(Config config, Store store) : config_(std::move(config)), store_(std::move(store)) {
  // Temporary files of uploads cut off by a crash: results' "NAME.tmp.ID",
  // checkpoints' "NAME.h5.tmp".
  for (const char* folder : {"results", "checkpoints"}) {
    std::error_code ec;
    const fs::path root = config_.data_dir / folder;
    if (!fs::is_directory(root, ec)) continue;
    for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::recursive_directory_iterator();
         it.increment(ec)) {
      const std::string file = it->path().filename().string();
      const bool temporary = file.find(".tmp.") != std::string::npos ||
                             (file.size() > 4 && file.compare(file.size() - 4, 4, ".tmp") == 0);
      if (it->is_regular_file(ec) && temporary) {
        std::error_code rm;
        fs::remove(it->path(), rm);
      }
    }
  }
  remove_stale_staged_uploads();
}

int64_t Core::expire_leases() {
  std::lock_guard lock(lease_mu_);
  return expire_leases_locked(now_ms());
}

int64_t Core::expire_leases_locked(int64_t now) {
  std::vector<ExpiredLease> ended;
  const int64_t count = store_.expire_leases(now, &ended);
  for (const ExpiredLease& e : ended) {
    remove_staged(config_.data_dir, {e.sweep_id, e.index}, e.lease_id);
    forget_upload(e.lease_id);
  }
  return count;
}

// Staged uploads ("INDEX.lease-ID.h5") whose lease is not its job's current
// one: left by a server stopped before the lease ended (its expiry, a
// failure or a completion deletes them otherwise). None can be used again.
void Core::remove_stale_staged_uploads() {
  std::error_code ec;
  const fs::path root = config_.data_dir / "results";
  if (!fs::is_directory(root, ec)) return;
  for (const auto& folder : fs::directory_iterator(root, ec)) {
    int64_t sweep_id = 0;
    const std::string sweep = folder.path().filename().string();
    if (!parse_decimal(sweep, sweep_id)) continue;
    std::error_code inner;
    for (const auto& e : fs::directory_iterator(folder.path(), inner)) {
      const std::string file = e.path().filename().string();
      const size_t mark = file.find(".lease-");
      int64_t index = 0;
      if (mark == std::string::npos || file.size() < mark + 7 + 3 || file.compare(file.size() - 3, 3, ".h5") != 0 ||
          !parse_decimal(file.substr(0, mark), index))
        continue;
      const std::string lease_id = file.substr(mark + 7, file.size() - 3 - (mark + 7));
      bool current = false;
      try {
        const JobRecord j = store_.get_job_at(sweep_id, index);
        current = j.state == JobState::Leased && j.lease_id == lease_id;
      } catch (const NotFound&) {
      }
      if (!current) {
        std::error_code rm;
        fs::remove(e.path(), rm);
      }
    }
  }
}

void Core::record_upload(const std::string& lease_id, const Upload& u) {
  std::lock_guard lock(uploads_mu_);
  uploads_[lease_id] = u;
}

bool Core::find_upload(const std::string& lease_id, Upload& out) {
  std::lock_guard lock(uploads_mu_);
  const auto it = uploads_.find(lease_id);
  if (it == uploads_.end()) return false;
  out = it->second;
  return true;
}

void Core::release_unsent_lease(const std::string& lease_id, const std::string& why) {
  try {
    std::lock_guard lock(lease_mu_);
    store_.release_job(lease_id, now_ms(), limited("the server could not send the lease: " + why, kMaxReasonBytes));
  } catch (const std::exception& e) {
    // The lease then expires as any unanswered one does.
    std::cerr << "wetbed-server: giving back lease " << lease_id << ": " << e.what() << std::endl;
  }
}

void Core::forget_upload(const std::string& lease_id) {
  std::lock_guard lock(uploads_mu_);
  uploads_.erase(lease_id);
}

void Core::forget_uploads(int64_t sweep_id, int64_t index) {
  std::lock_guard lock(uploads_mu_);
  for (auto it = uploads_.begin(); it != uploads_.end();)
    it = it->second.sweep_id == sweep_id && it->second.index == index ? uploads_.erase(it) : std::next(it);
}

// ---- SweepService ------------------------------------------------------------------

grpc::Status SweepServiceImpl::SubmitSweep(grpc::ServerContext* ctx, const pb::SubmitSweepRequest* req,
                                           pb::SubmitSweepResponse* resp) {
  return handle(core_, ctx, Role::Client, "SubmitSweep", [&] {
    const Config& cfg = core_.config();
    if (req->request_id().size() > kMaxRequestIdBytes)
      invalid_argument("request_id is " + std::to_string(req->request_id().size()) + " bytes; at most " +
                       std::to_string(kMaxRequestIdBytes) + " are allowed");
    if (req->source_name().size() > kMaxSourceNameBytes)
      invalid_argument("source_name is " + std::to_string(req->source_name().size()) + " bytes; at most " +
                       std::to_string(kMaxSourceNameBytes) + " are allowed");
    // A typed spec becomes the sweep file it describes and then takes the
    // file's path: the same parser, checks, expansion and store call.
    std::string generated;
    switch (req->source_case()) {
      case pb::SubmitSweepRequest::kSweepToml: break;
      case pb::SubmitSweepRequest::kSpec: generated = sweep_spec_to_toml(req->spec()); break;
      case pb::SubmitSweepRequest::SOURCE_NOT_SET:
        invalid_argument("one of spec or sweep_toml is required");
    }
    const bool typed = req->source_case() == pb::SubmitSweepRequest::kSpec;
    // A text that starts with the typed spec's marker line (copied from an
    // error message, say) is still a text: the marker becomes another
    // comment of one line, so that the sweep keeps its text (GetSweep shows
    // none for a typed spec) and every line keeps its number.
    if (!typed && is_spec_toml(req->sweep_toml()))
      generated = "# a sweep file (sent as text; it began with the typed spec's marker)\n" +
                  req->sweep_toml().substr(std::string(kSpecTomlMarker).size());
    const std::string& toml = typed || !generated.empty() ? generated : req->sweep_toml();
    if (static_cast<int64_t>(toml.size()) > cfg.max_sweep_toml_bytes)
      fail(grpc::StatusCode::RESOURCE_EXHAUSTED, std::string(typed ? "the spec as a sweep file" : "sweep_toml") +
                                                     " is " + std::to_string(toml.size()) +
                                                     " bytes; the server accepts at most " +
                                                     std::to_string(cfg.max_sweep_toml_bytes));
    const std::string source = !req->source_name().empty() ? req->source_name() : typed ? "spec" : "sweep";
    try {
      // Files made for a start_from: the staged checkpoint (removed in any
      // case) and the jobs' links (kept only when the sweep is stored).
      std::vector<fs::path> staged, linked;
      struct Remove {
        std::vector<fs::path>& files;
        ~Remove() {
          for (const fs::path& p : files) ::unlink(p.c_str());
        }
      } remove_staged{staged};
      if (req->validate_only()) {
        const SweepSpec spec = parse_sweep(toml, source);
        const std::vector<SweepJob> jobs = expand_sweep(spec, cfg.max_jobs_per_sweep, cfg.max_job_memory_bytes);
        if (!spec.start_from.empty()) resolve_start_from(core_.store(), cfg.data_dir, spec, jobs, staged);
        pb::Sweep* s = resp->mutable_sweep();
        s->set_display_name(spec.name);
        s->set_state(pb::Sweep::QUEUED);
        s->mutable_job_counts()->set_queued(static_cast<int64_t>(jobs.size()));
        s->mutable_job_counts()->set_total(static_cast<int64_t>(jobs.size()));
        fill_spec(spec, s->mutable_spec());
        for (const SweepAxis& a : spec.axes) s->add_axis_keys(a.key);
        if (!typed) s->set_sweep_toml(toml);
        s->set_max_attempts(spec.max_attempts);
        s->set_priority(spec.priority);
        s->set_checkpoint_every(spec.checkpoint_every_min);
        s->set_reuse(spec.reuse && !req->no_reuse());
        s->set_request_id(req->request_id());
        return;
      }
      // The file is parsed, expanded and its start_from resolved (the plan)
      // only when the request id is new (server/submission.hpp).
      const StartResolver resolve = [&](const SweepSpec& spec, const std::vector<SweepJob>& jobs) {
        return resolve_start_from(core_.store(), cfg.data_dir, spec, jobs, staged);
      };
      const CheckpointLinker link = [&](const JobRecord& job, const CheckpointRecord& from) {
        return link_checkpoint(cfg.data_dir, job, from, linked);
      };
      SubmitResult r;
      try {
        r = submit_sweep_file(core_.store(), req->request_id(), toml, source, cfg.max_jobs_per_sweep, now_ms(),
                              cfg.max_job_memory_bytes, req->no_reuse(), resolve, link);
      } catch (...) {
        for (const fs::path& p : linked) ::unlink(p.c_str());
        throw;
      }
      *resp->mutable_sweep() = sweep_message(core_.store(), r.sweep_id);
      resp->set_duplicate_request(r.existing);
    } catch (const SweepTooLarge&) {
      throw;
    } catch (const SweepError& e) {
      if (!typed) throw;
      // The lines the message names are lines of the generated file: show it.
      throw SweepError(std::string(e.what()) + "\n--- the spec as a sweep file:\n" +
                       sweep_excerpt(toml, source, e.what()));
    }
  });
}

grpc::Status SweepServiceImpl::GetSweep(grpc::ServerContext* ctx, const pb::GetSweepRequest* req, pb::Sweep* resp) {
  return handle(core_, ctx, Role::Client, "GetSweep",
                [&] { *resp = sweep_message(core_.store(), parse_sweep_name(req->name(), "name")); });
}

grpc::Status SweepServiceImpl::ListSweeps(grpc::ServerContext* ctx, const pb::ListSweepsRequest* req,
                                          pb::ListSweepsResponse* resp) {
  return handle(core_, ctx, Role::Client, "ListSweeps", [&] {
    if (req->page_size() < 0)
      invalid_argument("page_size = " + std::to_string(req->page_size()) + " is out of range: page_size >= 0 (0: " +
                       std::to_string(kDefaultPageSize) + ")");
    std::set<int> states;
    for (int i = 0; i < req->states_size(); ++i) {
      check_enum(pb::Sweep::State_descriptor(), req->states(i), "states[" + std::to_string(i) + "]");
      if (req->states(i) == pb::Sweep::STATE_UNSPECIFIED)
        invalid_argument("states[" + std::to_string(i) + "] is STATE_UNSPECIFIED, which is not a sweep state");
      states.insert(req->states(i));
    }
    const auto wanted = [&](const SweepRecord& s) { return states.empty() || states.count(sweep_state(s)) > 0; };
    Store& store = core_.store();
    const int64_t size = req->page_size() == 0 ? kDefaultPageSize : req->page_size();
    // Newest first. With a state filter a page holds the matching sweeps of
    // one page of the list, so it may be shorter than page_size.
    const Page<SweepRecord> page = store.list_sweeps(size, req->page_token(), true);
    for (const SweepRecord& s : page.items)
      if (wanted(s)) *resp->add_sweeps() = to_sweep(s, s.counts.leased > 0 ? count_running(store, s.id) : 0);
    resp->set_next_page_token(page.next_page_token);
    int64_t total = 0;
    std::string token;
    do {
      const Page<SweepRecord> all = store.list_sweeps(kMaxPageSize, token, true);
      for (const SweepRecord& s : all.items) total += wanted(s) ? 1 : 0;
      token = all.next_page_token;
    } while (!token.empty());
    resp->set_total_size(total);
  });
}

grpc::Status SweepServiceImpl::ListJobs(grpc::ServerContext* ctx, const pb::ListJobsRequest* req,
                                        pb::ListJobsResponse* resp) {
  return handle(core_, ctx, Role::Client, "ListJobs", [&] {
    const int64_t sweep_id = parse_sweep_name(req->parent(), "parent");
    if (req->page_size() < 0)
      invalid_argument("page_size = " + std::to_string(req->page_size()) + " is out of range: page_size >= 0 (0: " +
                       std::to_string(kDefaultPageSize) + ")");
    std::set<int> states;
    std::set<JobState> store_states;
    for (int i = 0; i < req->states_size(); ++i) {
      const auto s = req->states(i);
      switch (s) {
        case pb::Job::QUEUED: store_states.insert(JobState::Queued); break;
        case pb::Job::LEASED:
        case pb::Job::RUNNING: store_states.insert(JobState::Leased); break;
        case pb::Job::SUCCEEDED: store_states.insert(JobState::Succeeded); break;
        case pb::Job::FAILED: store_states.insert(JobState::Failed); break;
        case pb::Job::CANCELLED: store_states.insert(JobState::Cancelled); break;
        default:
          check_enum(pb::Job::State_descriptor(), s, "states[" + std::to_string(i) + "]");
          invalid_argument("states[" + std::to_string(i) + "] = " + std::to_string(s) + " is not a job state");
      }
      states.insert(s);
    }
    check_enum(pb::JobView_descriptor(), req->view(), "view");
    const pb::JobView view = req->view() == pb::JOB_VIEW_UNSPECIFIED ? pb::JOB_VIEW_BASIC : req->view();
    Store& store = core_.store();
    const SweepRecord sweep = find_sweep(store, sweep_id);
    // One store state filters in the store; several filter here (a page may
    // then be shorter than page_size).
    const std::optional<JobState> filter =
        store_states.size() == 1 ? std::optional<JobState>(*store_states.begin()) : std::nullopt;
    const int64_t size = req->page_size() == 0 ? kDefaultPageSize : req->page_size();
    const Page<JobRecord> page = store.list_jobs(sweep_id, filter, size, req->page_token());
    for (const JobRecord& j : page.items)
      if (states.empty() || states.count(job_state(j))) *resp->add_jobs() = job_message(store, j, view);
    resp->set_next_page_token(page.next_page_token);
    const StateCounts& c = sweep.counts;
    if (states.empty()) {
      resp->set_total_size(c.total());
    } else {
      const int64_t running = (states.count(pb::Job::LEASED) || states.count(pb::Job::RUNNING))
                                  ? count_running(store, sweep_id)
                                  : 0;
      int64_t total = 0;
      for (int s : states) {
        switch (s) {
          case pb::Job::QUEUED: total += c.queued; break;
          case pb::Job::LEASED: total += c.leased - running; break;
          case pb::Job::RUNNING: total += running; break;
          case pb::Job::SUCCEEDED: total += c.succeeded; break;
          case pb::Job::FAILED: total += c.failed; break;
          case pb::Job::CANCELLED: total += c.cancelled; break;
          default: break;
        }
      }
      resp->set_total_size(total);
    }
  });
}

grpc::Status SweepServiceImpl::GetJob(grpc::ServerContext* ctx, const pb::GetJobRequest* req, pb::Job* resp) {
  return handle(core_, ctx, Role::Client, "GetJob", [&] {
    const JobName n = parse_job_name(req->name(), "name");
    check_enum(pb::JobView_descriptor(), req->view(), "view");
    const pb::JobView view = req->view() == pb::JOB_VIEW_UNSPECIFIED ? pb::JOB_VIEW_FULL : req->view();
    *resp = job_message(core_.store(), find_job(core_.store(), n), view, /*with_logs=*/true);
  });
}

// CancelSweep / CancelJob: the request's reason is not stored yet (the store
// has no field for it); a cancelled job's failure_reason reads "cancelled by
// the user".
grpc::Status SweepServiceImpl::CancelSweep(grpc::ServerContext* ctx, const pb::CancelSweepRequest* req,
                                           pb::Sweep* resp) {
  return handle(core_, ctx, Role::Client, "CancelSweep", [&] {
    const int64_t id = parse_sweep_name(req->name(), "name");
    find_sweep(core_.store(), id);  // NOT_FOUND with the name
    core_.store().cancel_sweep(id, now_ms());
    *resp = sweep_message(core_.store(), id);
  });
}

grpc::Status SweepServiceImpl::CancelJob(grpc::ServerContext* ctx, const pb::CancelJobRequest* req, pb::Job* resp) {
  return handle(core_, ctx, Role::Client, "CancelJob", [&] {
    const JobName n = parse_job_name(req->name(), "name");
    Store& store = core_.store();
    const JobRecord j = find_job(store, n);
    if (is_terminal(j.state))
      failed_precondition(job_name(n.sweep_id, n.index) + " is already " + job_state_name(j.state) +
                          ": only QUEUED, LEASED or RUNNING jobs can be cancelled");
    store.cancel_job(j.id, now_ms());
    *resp = job_message(store, store.get_job(j.id), pb::JOB_VIEW_FULL);
  });
}

grpc::Status SweepServiceImpl::RetryJob(grpc::ServerContext* ctx, const pb::RetryJobRequest* req, pb::Job* resp) {
  return handle(core_, ctx, Role::Client, "RetryJob", [&] {
    const JobName n = parse_job_name(req->name(), "name");
    Store& store = core_.store();
    const JobRecord j = find_job(store, n);
    if (j.state != JobState::Failed && j.state != JobState::Cancelled)
      failed_precondition(job_name(n.sweep_id, n.index) + " is " + pb::Job::State_Name(job_state(j)) +
                          ": only FAILED or CANCELLED jobs can be retried");
    *resp = job_message(store, store.retry_job(j.id, now_ms()), pb::JOB_VIEW_FULL);
  });
}

grpc::Status SweepServiceImpl::DownloadResult(grpc::ServerContext* ctx, const pb::DownloadResultRequest* req,
                                              grpc::ServerWriter<pb::DownloadResultResponse>* writer) {
  return handle(core_, ctx, Role::Client, "DownloadResult", [&] {
    const JobName n = parse_job_name(req->name(), "name");
    const std::string name = job_name(n.sweep_id, n.index);
    const JobRecord j = find_job(core_.store(), n);
    if (j.state != JobState::Succeeded)
      failed_precondition(name + " is " + pb::Job::State_Name(job_state(j)) +
                          ": it has no result file (only SUCCEEDED jobs have one)");
    stream_file(ctx, writer, core_.config().data_dir / j.result_path, j.result_size, j.result_sha256, req->offset(),
                "the result file of " + name, [](pb::DownloadResultResponse&) {});
  });
}

// A running job replaces its checkpoint (and deletes the old file) at any
// time: a file that is gone when opened is looked up again. A checkpoint's
// name is never reused and its file never rewritten, so the file that
// opens is the one its record describes, and stays readable once open
// whatever happens to its name.
grpc::Status SweepServiceImpl::DownloadJobCheckpoint(grpc::ServerContext* ctx,
                                                     const pb::DownloadJobCheckpointRequest* req,
                                                     grpc::ServerWriter<pb::DownloadCheckpointResponse>* writer) {
  return handle(core_, ctx, Role::Client, "DownloadJobCheckpoint", [&] {
    const JobName n = parse_job_name(req->name(), "name");
    const std::string name = job_name(n.sweep_id, n.index);
    const fs::path& data = core_.config().data_dir;
    for (int attempt = 1;; ++attempt) {
      const JobRecord j = find_job(core_.store(), n);
      if (!j.checkpoint)
        fail(grpc::StatusCode::NOT_FOUND, name + " has no checkpoint (it is " + job_state_name(j.state) + ")");
      const CheckpointRecord c = *j.checkpoint;
      const fs::path path = data / c.path;
      Fd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
      if (fd.get() < 0) {
        const int err = errno;
        const JobRecord again = find_job(core_.store(), n);
        if (attempt < 5 && again.checkpoint && again.checkpoint->path != c.path) continue;  // replaced meanwhile
        errno = err;
        fail(grpc::StatusCode::DATA_LOSS, "the checkpoint of " + name + " is missing: " + sys_error("open", path));
      }
      stream_open_file(ctx, writer, fd, path, c.size, c.sha256, req->offset(), "the checkpoint of " + name,
                       [&](pb::DownloadCheckpointResponse& first) { first.set_simulated_time_s(c.sim_time); });
      return;
    }
  });
}

// ---- WorkerService -------------------------------------------------------------------

grpc::Status WorkerServiceImpl::LeaseJob(grpc::ServerContext* ctx, const pb::LeaseJobRequest* req,
                                         pb::LeaseJobResponse* resp) {
  return handle(core_, ctx, Role::Worker, "LeaseJob", [&] {
    const Config& cfg = core_.config();
    if (req->wait_seconds() < 0 || req->wait_seconds() > 60)
      invalid_argument("wait_seconds = " + std::to_string(req->wait_seconds()) +
                       " is out of range: 0 <= wait_seconds <= 60");
    WorkerInfo w;
    w.worker = req->worker().worker_id().empty() ? "peer " + ctx->peer() : limited(req->worker().worker_id(), 200);
    w.host = limited(req->worker().host(), 255);
    if (req->worker().has_slurm_job_id()) w.slurm_job_id = limited(req->worker().slurm_job_id(), 64);
    if (req->worker().has_slurm_array_task_id()) {
      const std::string& t = req->worker().slurm_array_task_id();
      int64_t v = 0;
      const auto r = std::from_chars(t.data(), t.data() + t.size(), v);
      if (t.empty() || r.ec != std::errc() || r.ptr != t.data() + t.size())
        invalid_argument("worker.slurm_array_task_id = '" + limited(t, 40) + "' is not an integer");
      w.slurm_array_task_id = v;
    }
    if (req->worker().has_max_memory_bytes()) {
      if (req->worker().max_memory_bytes() < 0)
        invalid_argument("worker.max_memory_bytes = " + std::to_string(req->worker().max_memory_bytes()) +
                         " is out of range: 0 <= worker.max_memory_bytes");
      w.max_memory_bytes = req->worker().max_memory_bytes();
    }
    const auto deadline = std::chrono::steady_clock::now() +
                          std::chrono::seconds(std::min(req->wait_seconds(), cfg.max_wait_seconds));
    Store& store = core_.store();
    for (;;) {
      std::optional<Lease> lease;
      std::vector<std::string> freed;  // checkpoints of jobs that took a result instead
      {
        std::lock_guard lock(core_.lease_mutex());
        const int64_t now = now_ms();
        core_.expire_leases_locked(now);
        std::vector<fs::path> linked;
        const CheckpointLinker link = [&](const JobRecord& job, const CheckpointRecord& from) {
          return link_checkpoint(cfg.data_dir, job, from, linked);
        };
        try {
          lease = store.lease_job(w, now, cfg.lease_ms, link, &freed);
        } catch (...) {
          for (const fs::path& p : linked) ::unlink(p.c_str());
          throw;
        }
      }
      remove_all_relative(cfg.data_dir, freed);
      if (lease) {
        core_.answer_lease_or_release(lease->lease_id, [&] {
          pb::Lease* l = resp->mutable_lease();
          l->set_lease_id(lease->lease_id);
          l->set_job(job_name(lease->job.sweep_id, lease->job.index));
          int32_t interval = 0;
          fill_lease_times(cfg, lease->expires_at_ms, l->mutable_expire_time(), &interval);
          l->set_heartbeat_interval_seconds(interval);
          l->set_attempt_number(lease->attempt_number);
          l->set_checkpoint_every_seconds(lease->job.checkpoint_every_s);
          if (const auto& from = lease->job.start_from) l->set_start_from(job_name(from->sweep_id, from->index));
          if (const auto& c = lease->job.checkpoint) {
            pb::CheckpointInfo* info = l->mutable_checkpoint();
            info->set_simulated_time_s(c->sim_time);
            info->set_size_bytes(c->size);
            info->set_sha256(c->sha256);
          }
          *resp->mutable_job() = job_message(store, lease->job, pb::JOB_VIEW_FULL);
          // A caller gone while the job was leased (its deadline passed) never sees the answer.
          if (ctx->IsCancelled()) fail(grpc::StatusCode::CANCELLED, "the caller went away before the lease was sent");
        });
        return;
      }
      const auto left = deadline - std::chrono::steady_clock::now();
      if (left <= std::chrono::milliseconds(0) || core_.stopping() || ctx->IsCancelled()) return;  // no job
      std::this_thread::sleep_for(
          std::min<std::chrono::steady_clock::duration>(left, std::chrono::milliseconds(cfg.poll_ms)));
    }
  });
}

grpc::Status WorkerServiceImpl::Heartbeat(grpc::ServerContext* ctx, const pb::HeartbeatRequest* req,
                                          pb::HeartbeatResponse* resp) {
  return handle(core_, ctx, Role::Worker, "Heartbeat", [&] {
    const JobName n = parse_job_name(req->job(), "job");
    require_lease_id(req->lease_id(), "lease_id");
    const Progress progress = from_progress(req->progress(), "progress");
    const Config& cfg = core_.config();
    const int64_t now = now_ms();
    check_lease(find_job(core_.store(), n), req->lease_id(), now);
    const HeartbeatReply r = core_.store().heartbeat(req->lease_id(), progress, now, cfg.lease_ms);
    resp->set_cancelled(r.cancelled);
    int32_t interval = 0;
    fill_lease_times(cfg, r.expires_at_ms, resp->mutable_lease_expire_time(), &interval);
    resp->set_heartbeat_interval_seconds(interval);
  });
}

grpc::Status WorkerServiceImpl::UploadResult(grpc::ServerContext* ctx, grpc::ServerReader<pb::UploadResultRequest>* reader,
                                             pb::UploadResultResponse* resp) {
  return handle(core_, ctx, Role::Worker, "UploadResult", [&] {
    const Config& cfg = core_.config();
    pb::UploadResultRequest msg;
    const pb::UploadHeader h = read_upload_header(reader, msg, cfg);
    const JobName n = parse_job_name(h.job(), "header.job");
    Store& store = core_.store();
    check_lease(find_job(store, n), h.lease_id(), now_ms());  // before writing anything
    if (!is_lease_id(h.lease_id()))  // cannot happen for a current lease; keeps odd text out of file names
      failed_precondition("lease '" + limited(h.lease_id(), 80) + "' is not a lease of this server");

    ensure_dir(cfg.data_dir, results_rel(n.sweep_id));
    const fs::path staged = cfg.data_dir / staged_rel(n, h.lease_id());
    const fs::path tmp = staged.string() + ".tmp." + new_lease_id();
    const Received got = receive_file(ctx, reader, msg, h, tmp);
    RemoveOnExit remove_tmp(tmp);
    {
      // Under the lease lock: an expiry cannot come between the check and the
      // rename (it deletes the lease's upload, which would then arrive after).
      std::lock_guard lock(core_.lease_mutex());
      check_lease(find_job(store, n), h.lease_id(), now_ms());  // it may have expired while streaming
      if (::rename(tmp.c_str(), staged.c_str()) != 0) throw std::runtime_error(sys_error("rename", tmp));
      remove_tmp.release();
      core_.record_upload(h.lease_id(), {n.sweep_id, n.index, got.size, got.sha256});
    }
    fsync_dir(staged.parent_path());
    const int64_t received = got.size;
    const std::string& digest = got.sha256;
    resp->set_size_bytes(received);
    resp->set_sha256(digest);
  });
}

// The checkpoint is written beside the job's other checkpoints under a fresh
// name, made durable, and only then recorded (with the current lease, so a
// worker that lost its lease cannot replace its successor's checkpoint); the
// one it replaces is deleted after the commit. A crash in between leaves at
// most an unreferenced file, never a record without its file.
grpc::Status WorkerServiceImpl::UploadCheckpoint(grpc::ServerContext* ctx,
                                                 grpc::ServerReader<pb::UploadCheckpointRequest>* reader,
                                                 pb::UploadCheckpointResponse* resp) {
  return handle(core_, ctx, Role::Worker, "UploadCheckpoint", [&] {
    const Config& cfg = core_.config();
    pb::UploadCheckpointRequest msg;
    const pb::UploadHeader h = read_upload_header(reader, msg, cfg);
    const JobName n = parse_job_name(h.job(), "header.job");
    const double sim_time = msg.simulated_time_s();
    if (!std::isfinite(sim_time) || sim_time < 0.0)
      invalid_argument("simulated_time_s = " + std::to_string(sim_time) + " is out of range: finite and >= 0");
    Store& store = core_.store();
    check_lease(find_job(store, n), h.lease_id(), now_ms());
    ensure_dir(cfg.data_dir, checkpoints_rel(n.sweep_id));
    const fs::path rel = checkpoints_rel(n.sweep_id) / (std::to_string(n.index) + "-" + new_lease_id() + ".h5");
    const fs::path path = cfg.data_dir / rel;
    const fs::path tmp = path.string() + ".tmp";
    const Received got = receive_file(ctx, reader, msg, h, tmp);
    RemoveOnExit remove_tmp(tmp);
    if (::rename(tmp.c_str(), path.c_str()) != 0) throw std::runtime_error(sys_error("rename", tmp));
    remove_tmp.release();
    fsync_dir(path.parent_path());
    RemoveOnExit remove_new(path);  // unless recorded
    std::string replaced;
    {
      std::lock_guard lock(core_.lease_mutex());
      const int64_t now = now_ms();
      check_lease(find_job(store, n), h.lease_id(), now);
      replaced = store.record_checkpoint(h.lease_id(), {rel.string(), got.size, got.sha256, sim_time, now}, now);
    }
    remove_new.release();
    remove_relative(cfg.data_dir, replaced);
    resp->set_size_bytes(got.size);
    resp->set_sha256(got.sha256);
  });
}

grpc::Status WorkerServiceImpl::DownloadCheckpoint(grpc::ServerContext* ctx, const pb::DownloadCheckpointRequest* req,
                                                   grpc::ServerWriter<pb::DownloadCheckpointResponse>* writer) {
  return handle(core_, ctx, Role::Worker, "DownloadCheckpoint", [&] {
    const JobName n = parse_job_name(req->job(), "job");
    const std::string name = job_name(n.sweep_id, n.index);
    require_lease_id(req->lease_id(), "lease_id");
    const JobRecord j = find_job(core_.store(), n);
    check_lease(j, req->lease_id(), now_ms());
    if (!j.checkpoint) fail(grpc::StatusCode::NOT_FOUND, name + " has no checkpoint");
    const CheckpointRecord& c = *j.checkpoint;
    stream_file(ctx, writer, core_.config().data_dir / c.path, c.size, c.sha256, req->offset(),
                "the checkpoint of " + name,
                [&](pb::DownloadCheckpointResponse& first) { first.set_simulated_time_s(c.sim_time); });
  });
}

grpc::Status WorkerServiceImpl::CompleteJob(grpc::ServerContext* ctx, const pb::CompleteJobRequest* req,
                                            pb::Job* resp) {
  return handle(core_, ctx, Role::Worker, "CompleteJob", [&] {
    const Config& cfg = core_.config();
    const JobName n = parse_job_name(req->job(), "job");
    const std::string name = job_name(n.sweep_id, n.index);
    const std::string& lease_id = req->lease_id();
    require_lease_id(lease_id, "lease_id");
    std::optional<Progress> progress;
    if (req->has_progress()) progress = from_progress(req->progress(), "progress");
    Store& store = core_.store();
    try {
      check_lease(find_job(store, n), lease_id, now_ms());
    } catch (const RpcError&) {
      remove_staged(cfg.data_dir, n, lease_id);  // a stale lease's upload is never used
      core_.forget_upload(lease_id);
      throw;
    }
    const fs::path staged = cfg.data_dir / staged_rel(n, lease_id);
    const fs::path final_path = cfg.data_dir / final_rel(n);
    struct stat st {};
    Core::Upload up;
    // A CompleteJob that moved the upload into place and then could not
    // commit (the database busy, the disk full, the server killed) leaves it
    // under its final name, and the worker tries again: the file is used when
    // it is the very one the summary names (size and SHA-256).
    bool in_place = false;
    if (::stat(staged.c_str(), &st) != 0) {
      const std::string& want = req->summary().file_sha256();
      if (::stat(final_path.c_str(), &st) != 0 || want.empty() ||
          st.st_size != req->summary().file_size_bytes() || sha256_file_hex(final_path.string()) != want) {
        // An expiry since the check above deletes the lease's upload: say
        // that, not "upload first" (which would prompt a useless upload).
        check_lease(find_job(store, n), lease_id, now_ms());
        failed_precondition("no result file was uploaded for " + name + " with lease '" + lease_id +
                            "': call UploadResult before CompleteJob");
      }
      in_place = true;
      up = {n.sweep_id, n.index, static_cast<int64_t>(st.st_size), want};
    } else if (!core_.find_upload(lease_id, up) || up.size != st.st_size) {  // e.g. uploaded before a restart
      up = {n.sweep_id, n.index, static_cast<int64_t>(st.st_size), sha256_file_hex(staged.string())};
    }
    pb::ResultSummary summary = req->summary();
    if (summary.file_size_bytes() != 0 && summary.file_size_bytes() != up.size)
      failed_precondition("summary.file_size_bytes = " + std::to_string(summary.file_size_bytes()) +
                          " does not match the uploaded file of " + name + " (" + std::to_string(up.size) + " bytes)");
    if (!summary.file_sha256().empty() && summary.file_sha256() != up.sha256)
      failed_precondition("summary.file_sha256 = " + limited(summary.file_sha256(), 80) +
                          " does not match the uploaded file of " + name + " (" + up.sha256 + ")");
    summary.set_file_size_bytes(up.size);
    summary.set_file_sha256(up.sha256);
    const std::string summary_json = summary_to_json(summary);

    JobRecord done;
    std::vector<std::string> freed;  // those of queued same-hash jobs that took the result
    {
      std::lock_guard lock(core_.lease_mutex());
      const int64_t now = now_ms();
      try {
        check_lease(find_job(store, n), lease_id, now);
      } catch (const RpcError&) {
        remove_staged(cfg.data_dir, n, lease_id);
        core_.forget_upload(lease_id);
        throw;
      }
      if (progress) store.heartbeat(lease_id, *progress, now, cfg.lease_ms);
      if (!in_place) {
        if (::rename(staged.c_str(), final_path.c_str()) != 0) throw std::runtime_error(sys_error("rename", staged));
        fsync_dir(final_path.parent_path());
      }
      try {
        done = store.complete_job(lease_id, final_rel(n).string(), up.size, up.sha256, summary_json, now, &freed);
      } catch (...) {
        // Back under the lease's name for the worker's next try (which
        // would also find it in place, above, if this fails too).
        if (!in_place) ::rename(final_path.c_str(), staged.c_str());
        throw;
      }
    }
    remove_staged(cfg.data_dir, n);  // uploads of earlier, stale leases
    remove_all_relative(cfg.data_dir, freed);
    core_.forget_uploads(n.sweep_id, n.index);
    *resp = job_message(store, done, pb::JOB_VIEW_FULL);
  });
}

grpc::Status WorkerServiceImpl::FailJob(grpc::ServerContext* ctx, const pb::FailJobRequest* req, pb::Job* resp) {
  return handle(core_, ctx, Role::Worker, "FailJob", [&] {
    const Config& cfg = core_.config();
    const JobName n = parse_job_name(req->job(), "job");
    require_lease_id(req->lease_id(), "lease_id");
    std::optional<Progress> progress;
    if (req->has_progress()) progress = from_progress(req->progress(), "progress");
    const std::string reason = req->reason().empty() ? "the worker gave no reason" : limited(req->reason(), kMaxReasonBytes);
    Store& store = core_.store();
    JobRecord j;
    {
      std::lock_guard lock(core_.lease_mutex());
      const int64_t now = now_ms();
      check_lease(find_job(store, n), req->lease_id(), now);
      if (progress) store.heartbeat(req->lease_id(), *progress, now, cfg.lease_ms);
      j = store.fail_job(req->lease_id(), reason, req->retryable(), now, req->log_tail());
    }
    remove_staged(cfg.data_dir, n, req->lease_id());
    core_.forget_upload(req->lease_id());
    *resp = job_message(store, j, pb::JOB_VIEW_FULL);
  });
}

// The reason is recorded as the attempt's message.
grpc::Status WorkerServiceImpl::ReleaseJob(grpc::ServerContext* ctx, const pb::ReleaseJobRequest* req, pb::Job* resp) {
  return handle(core_, ctx, Role::Worker, "ReleaseJob", [&] {
    const Config& cfg = core_.config();
    const JobName n = parse_job_name(req->job(), "job");
    require_lease_id(req->lease_id(), "lease_id");
    std::optional<Progress> progress;
    if (req->has_progress()) progress = from_progress(req->progress(), "progress");
    Store& store = core_.store();
    JobRecord j;
    {
      std::lock_guard lock(core_.lease_mutex());
      const int64_t now = now_ms();
      check_lease(find_job(store, n), req->lease_id(), now);
      if (progress) store.heartbeat(req->lease_id(), *progress, now, cfg.lease_ms);
      j = store.release_job(req->lease_id(), now, limited(req->reason(), kMaxReasonBytes), req->log_tail());
    }
    remove_staged(cfg.data_dir, n, req->lease_id());
    core_.forget_upload(req->lease_id());
    *resp = job_message(store, j, pb::JOB_VIEW_FULL);
  });
}

}  // namespace wetbed::server
