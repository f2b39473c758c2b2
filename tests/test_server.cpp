// wetbed-server end to end over loopback: the real binary started in a temp
// data folder, spoken to with the generated stubs and the tokens it wrote.
// Submission (sweep files and typed specs) and idempotency, refused sweeps
// that store nothing, tokens and
// roles, a worker's flow by hand (lease, heartbeat, upload, complete,
// download), a stale lease refused, the long poll, a SIGKILL and restart, the
// health service and a clean SIGTERM.
#include <fcntl.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "convert.hpp"
#include "grpc/health/v1/health.grpc.pb.h"
#include "services.hpp"
#include "wetbed/hash.hpp"
#include "store.hpp"
#include "submission.hpp"
#include "spec_toml.hpp"
#include "tokens.hpp"
#include "wetbed/run/branch.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/sha256.hpp"
#include "wetbed/v1/wetbed.grpc.pb.h"

namespace fs = std::filesystem;
namespace pb = wetbed::v1;
using Clock = std::chrono::steady_clock;

extern char** environ;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A data folder of its own for each test, removed at the end.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = fs::path(::testing::TempDir()) /
            ("wetbed-server-" + std::string(info->name()) + "-" + std::to_string(::getpid()));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// The server binary as a child process; stopped (SIGTERM, then SIGKILL) when
// it goes out of scope, whatever happened.
class ServerProcess {
 public:
  ServerProcess(const fs::path& data_dir, const std::vector<std::string>& extra = {})
      : data_dir_(data_dir), log_(data_dir.parent_path() / (data_dir.filename().string() + ".log")) {
    std::vector<std::string> args = {WETBED_SERVER, "--data-dir", data_dir.string(), "--listen", "127.0.0.1:0"};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::ofstream(log_, std::ios::trunc).flush();
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, log_.c_str(), O_WRONLY | O_APPEND, 0644);
    posix_spawn_file_actions_addopen(&fa, 2, log_.c_str(), O_WRONLY | O_APPEND, 0644);
    const int rc = posix_spawn(&pid_, WETBED_SERVER, &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) {
      pid_ = -1;
      return;
    }
    // Ready: "wetbed-server listening on 127.0.0.1:PORT (data DIR)".
    const std::string marker = "wetbed-server listening on ";
    const auto deadline = Clock::now() + std::chrono::seconds(15);
    while (Clock::now() < deadline) {
      const std::string log = slurp(log_);
      const size_t at = log.find(marker);
      if (at != std::string::npos && log.find(" (data ", at) != std::string::npos) {
        const size_t b = at + marker.size();
        address_ = log.substr(b, log.find(' ', b) - b);
        return;
      }
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;
  ~ServerProcess() {
    if (pid_ > 0) terminate();
  }

  bool ready() const { return pid_ > 0 && !address_.empty(); }
  const std::string& address() const { return address_; }
  std::string log() const { return slurp(log_); }

  // SIGTERM; the exit status (-1 if it had to be killed after 10 s).
  int terminate() {
    if (pid_ <= 0) return -1;
    ::kill(pid_, SIGTERM);
    const auto deadline = Clock::now() + std::chrono::seconds(10);
    int status = 0;
    while (Clock::now() < deadline) {
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    kill9();
    return -1;
  }
  void kill9() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }

 private:
  fs::path data_dir_, log_;
  pid_t pid_ = -1;
  std::string address_;
};

// Stubs for one running server, with its tokens.
struct Client {
  explicit Client(const ServerProcess& server, const fs::path& data_dir)
      : channel(grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials())),
        sweeps(pb::SweepService::NewStub(channel)),
        workers(pb::WorkerService::NewStub(channel)),
        client_token(slurp(data_dir / "client.token")),
        worker_token(slurp(data_dir / "worker.token")) {}

  // A context with "authorization: Bearer TOKEN" (none if token is nullopt).
  static std::unique_ptr<grpc::ClientContext> ctx(const std::optional<std::string>& token, int deadline_s = 20) {
    auto c = std::make_unique<grpc::ClientContext>();
    if (token) c->AddMetadata("authorization", "Bearer " + *token);
    c->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
    return c;
  }
  std::unique_ptr<grpc::ClientContext> as_client() const { return ctx(client_token); }
  std::unique_ptr<grpc::ClientContext> as_worker() const { return ctx(worker_token); }

  grpc::Status submit(const std::string& toml, pb::SubmitSweepResponse* out, const std::string& request_id = "") {
    pb::SubmitSweepRequest req;
    req.set_sweep_toml(toml);
    req.set_source_name("tiny.toml");
    req.set_request_id(request_id);
    return sweeps->SubmitSweep(as_client().get(), req, out);
  }
  grpc::Status submit_spec(const pb::SweepSpec& spec, pb::SubmitSweepResponse* out, const std::string& request_id = "",
                           bool validate_only = false) {
    pb::SubmitSweepRequest req;
    *req.mutable_spec() = spec;
    req.set_request_id(request_id);
    req.set_validate_only(validate_only);
    return sweeps->SubmitSweep(as_client().get(), req, out);
  }
  pb::Sweep submit_spec_ok(const pb::SweepSpec& spec, const std::string& request_id = "") {
    pb::SubmitSweepResponse resp;
    const grpc::Status st = submit_spec(spec, &resp, request_id);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return resp.sweep();
  }
  // Every job of a sweep, FULL view, in index order.
  std::vector<pb::Job> jobs_of(const std::string& sweep) {
    pb::ListJobsRequest req;
    req.set_parent(sweep);
    req.set_view(pb::JOB_VIEW_FULL);
    pb::ListJobsResponse resp;
    const grpc::Status st = sweeps->ListJobs(as_client().get(), req, &resp);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return {resp.jobs().begin(), resp.jobs().end()};
  }
  pb::Sweep submit_ok(const std::string& toml, const std::string& request_id = "") {
    pb::SubmitSweepResponse resp;
    const grpc::Status st = submit(toml, &resp, request_id);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return resp.sweep();
  }
  int64_t sweep_count() {
    pb::ListSweepsRequest req;
    pb::ListSweepsResponse resp;
    const grpc::Status st = sweeps->ListSweeps(as_client().get(), req, &resp);
    EXPECT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(resp.total_size(), resp.sweeps_size());
    return resp.sweeps_size();
  }
  pb::Job get_job(const std::string& name) {
    pb::GetJobRequest req;
    req.set_name(name);
    pb::Job job;
    const grpc::Status st = sweeps->GetJob(as_client().get(), req, &job);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return job;
  }
  grpc::Status lease(pb::LeaseJobResponse* out, int wait_seconds = 0, const std::string& worker = "worker-a") {
    pb::LeaseJobRequest req;
    req.mutable_worker()->set_worker_id(worker);
    req.mutable_worker()->set_host("test-host");
    req.set_wait_seconds(wait_seconds);
    return workers->LeaseJob(as_worker().get(), req, out);
  }
  // Streams `bytes` in chunks of `chunk`, `first` (the header) on the first.
  template <class Msg, class Writer>
  static grpc::Status write_chunks(Writer& writer, const Msg& first, const std::string& bytes, size_t chunk) {
    size_t at = 0;
    bool ok = true;
    do {
      Msg msg = at == 0 ? first : Msg();
      const size_t n = std::min(chunk, bytes.size() - at);
      msg.set_offset(static_cast<int64_t>(at));
      msg.set_data(bytes.substr(at, n));
      ok = writer.Write(msg);
      at += n;
    } while (ok && at < bytes.size());
    writer.WritesDone();
    return writer.Finish();
  }
  // Streams `bytes` in chunks of `chunk`; the header's size / sha256 can be overridden.
  grpc::Status upload(const std::string& lease_id, const std::string& job, const std::string& bytes,
                      pb::UploadResultResponse* out, size_t chunk = 1500, std::optional<std::string> sha = {},
                      std::optional<int64_t> size = {}) {
    auto c = as_worker();
    auto writer = workers->UploadResult(c.get(), out);
    pb::UploadResultRequest first;
    first.mutable_header()->set_lease_id(lease_id);
    first.mutable_header()->set_job(job);
    first.mutable_header()->set_size_bytes(size.value_or(static_cast<int64_t>(bytes.size())));
    first.mutable_header()->set_sha256(sha.value_or(wetbed::sha256_hex(bytes)));
    return write_chunks(*writer, first, bytes, chunk);
  }
  // The summary declares `scene_hash` (a worker's result file declares its job's).
  grpc::Status complete(const std::string& lease_id, const std::string& job, const std::string& bytes, pb::Job* out,
                        const std::string& scene_hash = "abc") {
    pb::CompleteJobRequest req;
    req.set_lease_id(lease_id);
    req.set_job(job);
    (*req.mutable_summary()->mutable_numbers())["restitution"] = 0.875;
    (*req.mutable_summary()->mutable_texts())["scene_hash"] = scene_hash;
    (*req.mutable_summary()->mutable_units())["restitution"] = "1";
    req.mutable_summary()->set_file_size_bytes(static_cast<int64_t>(bytes.size()));
    req.mutable_summary()->set_file_sha256(wetbed::sha256_hex(bytes));
    return workers->CompleteJob(as_worker().get(), req, out);
  }
  // Reads a download stream into `bytes` (chunks contiguous from `offset`);
  // `first` sees the first message.
  template <class Msg, class Reader, class First>
  static void read_chunks(Reader& reader, int64_t offset, std::string* bytes, First first) {
    bytes->clear();
    Msg msg;
    bool is_first = true;
    while (reader.Read(&msg)) {
      if (is_first) {
        first(msg);
        is_first = false;
      }
      EXPECT_EQ(msg.offset(), offset + static_cast<int64_t>(bytes->size()));
      *bytes += msg.data();
    }
  }
  // The whole result file, from `offset`; the first message's size and sha256.
  grpc::Status download(const std::string& job, std::string* bytes, int64_t* total, std::string* sha,
                        int64_t offset = 0) {
    pb::DownloadResultRequest req;
    req.set_name(job);
    req.set_offset(offset);
    auto c = as_client();
    auto reader = sweeps->DownloadResult(c.get(), req);
    read_chunks<pb::DownloadResultResponse>(*reader, offset, bytes, [&](const pb::DownloadResultResponse& m) {
      *total = m.total_size_bytes();
      *sha = m.sha256();
    });
    return reader->Finish();
  }

  // A job's latest checkpoint as a client gets it (DownloadJobCheckpoint),
  // from `offset`, with the token given (the client's by default).
  grpc::Status download_job_checkpoint(const std::string& job, std::string* bytes, int64_t* total, std::string* sha,
                                       double* t, int64_t offset = 0, std::optional<std::string> token = {}) {
    pb::DownloadJobCheckpointRequest req;
    req.set_name(job);
    req.set_offset(offset);
    auto c = ctx(token.value_or(client_token));
    auto reader = sweeps->DownloadJobCheckpoint(c.get(), req);
    read_chunks<pb::DownloadCheckpointResponse>(*reader, offset, bytes, [&](const pb::DownloadCheckpointResponse& m) {
      *total = m.total_size_bytes();
      *sha = m.sha256();
      *t = m.simulated_time_s();
    });
    return reader->Finish();
  }

  // Streams a checkpoint (one chunk per `chunk` bytes) at simulated time `t`.
  grpc::Status upload_checkpoint(const std::string& lease_id, const std::string& job, const std::string& bytes,
                                 double t, std::optional<std::string> sha = {}, size_t chunk = 1500) {
    auto c = as_worker();
    pb::UploadCheckpointResponse out;
    auto writer = workers->UploadCheckpoint(c.get(), &out);
    pb::UploadCheckpointRequest first;
    first.mutable_header()->set_lease_id(lease_id);
    first.mutable_header()->set_job(job);
    first.mutable_header()->set_size_bytes(static_cast<int64_t>(bytes.size()));
    first.mutable_header()->set_sha256(sha.value_or(wetbed::sha256_hex(bytes)));
    first.set_simulated_time_s(t);
    return write_chunks(*writer, first, bytes, chunk);
  }
  // The leased job's checkpoint: bytes, and the first message's size, sha256 and time.
  grpc::Status download_checkpoint(const std::string& lease_id, const std::string& job, std::string* bytes,
                                   int64_t* total, std::string* sha, double* t) {
    pb::DownloadCheckpointRequest req;
    req.set_lease_id(lease_id);
    req.set_job(job);
    auto c = as_worker();
    auto reader = workers->DownloadCheckpoint(c.get(), req);
    read_chunks<pb::DownloadCheckpointResponse>(*reader, 0, bytes, [&](const pb::DownloadCheckpointResponse& m) {
      *total = m.total_size_bytes();
      *sha = m.sha256();
      *t = m.simulated_time_s();
    });
    return reader->Finish();
  }

  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<pb::SweepService::Stub> sweeps;
  std::unique_ptr<pb::WorkerService::Stub> workers;
  std::string client_token, worker_token;
};

const char* kTiny = R"(name = "tiny"
[scene]
preset = "binary-collision"
[sweep]
normal_speed = [0.1, 0.2]
)";

// A few KB that do not repeat with a period of 64 bytes.
std::string fake_result(char seed, size_t n = 5000) {
  std::string s(n, '\0');
  uint32_t x = static_cast<unsigned char>(seed) * 2654435761u + 1;
  for (auto& c : s) {
    x = x * 1664525u + 1013904223u;
    c = static_cast<char>(x >> 24);
  }
  return s;
}

void expect_status(const grpc::Status& st, grpc::StatusCode code, std::initializer_list<const char*> parts = {}) {
  EXPECT_EQ(st.error_code(), code) << "message: " << st.error_message();
  for (const char* p : parts)
    EXPECT_NE(st.error_message().find(p), std::string::npos) << "'" << p << "' not in: " << st.error_message();
}

#define START_SERVER(server, dir, ...)                              \
  ServerProcess server(dir, ##__VA_ARGS__);                         \
  ASSERT_TRUE(server.ready()) << "server did not start:\n" << server.log()

}  // namespace

TEST(Server, SubmitListsJobsAndARepeatedRequestIdReturnsTheSameSweep) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  pb::SubmitSweepResponse first;
  ASSERT_TRUE(c.submit(kTiny, &first, "req-1").ok());
  const pb::Sweep& s = first.sweep();
  EXPECT_EQ(s.name(), "sweeps/1");
  EXPECT_EQ(s.display_name(), "tiny");
  EXPECT_EQ(s.state(), pb::Sweep::QUEUED);
  EXPECT_EQ(s.job_counts().total(), 2);
  EXPECT_EQ(s.job_counts().queued(), 2);
  EXPECT_EQ(s.request_id(), "req-1");
  ASSERT_EQ(s.axis_keys_size(), 1);
  EXPECT_EQ(s.axis_keys(0), "normal_speed");
  EXPECT_EQ(s.spec().base().preset(), pb::PRESET_BINARY_COLLISION);
  ASSERT_EQ(s.spec().axes_size(), 1);
  EXPECT_EQ(s.spec().axes(0).values(1).double_value(), 0.2);
  EXPECT_FALSE(first.duplicate_request());

  pb::ListJobsRequest lreq;
  lreq.set_parent(s.name());
  pb::ListJobsResponse jobs;
  ASSERT_TRUE(c.sweeps->ListJobs(c.as_client().get(), lreq, &jobs).ok());
  ASSERT_EQ(jobs.jobs_size(), 2);
  EXPECT_EQ(jobs.total_size(), 2);
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(jobs.jobs(i).name(), "sweeps/1/jobs/" + std::to_string(i));
    EXPECT_EQ(jobs.jobs(i).state(), pb::Job::QUEUED);
    EXPECT_EQ(jobs.jobs(i).point().at("normal_speed").double_value(), i == 0 ? 0.1 : 0.2);
    EXPECT_EQ(jobs.jobs(i).scene_hash().size(), 64u);
    EXPECT_TRUE(jobs.jobs(i).scene_toml().empty());  // BASIC view
  }
  EXPECT_NE(c.get_job("sweeps/1/jobs/1").scene_toml().find("normal_speed = 0.2"), std::string::npos);

  pb::SubmitSweepResponse again;
  ASSERT_TRUE(c.submit(kTiny, &again, "req-1").ok());
  EXPECT_EQ(again.sweep().name(), s.name());
  EXPECT_TRUE(again.duplicate_request());
  EXPECT_EQ(c.sweep_count(), 1);
  // Without a request id every submission is new.
  EXPECT_EQ(c.submit_ok(kTiny).name(), "sweeps/2");
  EXPECT_EQ(c.sweep_count(), 2);
  // Newest first.
  pb::ListSweepsRequest sreq;
  pb::ListSweepsResponse list;
  ASSERT_TRUE(c.sweeps->ListSweeps(c.as_client().get(), sreq, &list).ok());
  ASSERT_EQ(list.sweeps_size(), 2);
  EXPECT_EQ(list.sweeps(0).name(), "sweeps/2");
}

TEST(Server, BadSweepsAndNamesAreRefusedWithTheirLineAndKeyAndStoreNothing) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  c.submit_ok(kTiny);
  const int64_t before = c.sweep_count();
  const std::string head = "name = \"bad\"\n[scene]\npreset = \"binary-collision\"\n";
  struct Case {
    std::string toml;
    std::vector<const char*> parts;
  };
  const std::vector<Case> cases = {
      {head + "[sweep]\nnormal_speedd = [0.1, 0.2]\n", {"tiny.toml:5", "normal_speedd"}},
      {head + "[sweep]\nnormal_speed = [0.1, -1]\n", {"tiny.toml:5", "normal_speed", "out of range", "0 <= normal_speed"}},
      {head + "[sweep]\nnormal_speed = []\n", {"tiny.toml:5", "sweep axis 'normal_speed' is empty"}},
      {head + "[sweep\nnormal_speed = [0.1]\n", {"tiny.toml:4", "TOML syntax error"}},
      {head + "phi = 0.1\n", {"tiny.toml:4", "'phi'", "does not apply"}},
  };
  for (const Case& k : cases) {
    pb::SubmitSweepResponse resp;
    const grpc::Status st = c.submit(k.toml, &resp, "bad-request");
    SCOPED_TRACE(k.toml);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
    for (const char* p : k.parts)
      EXPECT_NE(st.error_message().find(p), std::string::npos) << "'" << p << "' not in: " << st.error_message();
  }
  // Oversize: 200 x 200 jobs, above the default limit of 10000.
  pb::SubmitSweepResponse resp;
  expect_status(c.submit(head + "[sweep]\nnormal_speed = { linspace = [0.1, 1, 200] }\n"
                                "tangential_speed = { linspace = [0, 1, 200] }\n",
                         &resp, "big"),
                grpc::StatusCode::RESOURCE_EXHAUSTED, {"40000"});
  EXPECT_EQ(c.sweep_count(), before);

  // A typed spec without a preset is refused like a file without one; an
  // empty request names both fields.
  pb::SubmitSweepRequest typed;
  typed.mutable_spec()->set_name("typed");
  expect_status(c.sweeps->SubmitSweep(c.as_client().get(), typed, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"spec:", "'preset' is missing"});
  expect_status(c.sweeps->SubmitSweep(c.as_client().get(), pb::SubmitSweepRequest(), &resp),
                grpc::StatusCode::INVALID_ARGUMENT, {"spec or sweep_toml"});
  // A request id reused for another file.
  c.submit_ok(kTiny, "same-id");
  expect_status(c.submit(head + "[sweep]\nnormal_speed = [0.3]\n", &resp, "same-id"),
                grpc::StatusCode::INVALID_ARGUMENT, {"request_id 'same-id'"});
  EXPECT_EQ(c.sweep_count(), before + 1);

  // Resource names.
  pb::Sweep sweep;
  pb::GetSweepRequest gs;
  for (const char* bad : {"", "sweeps/", "sweeps/abc", "sweeps/01", "sweeps/-1", "sweep/1", "sweeps/1/jobs/0"}) {
    gs.set_name(bad);
    expect_status(c.sweeps->GetSweep(c.as_client().get(), gs, &sweep), grpc::StatusCode::INVALID_ARGUMENT, {"name"});
  }
  gs.set_name("sweeps/99");
  expect_status(c.sweeps->GetSweep(c.as_client().get(), gs, &sweep), grpc::StatusCode::NOT_FOUND, {"sweeps/99"});
  pb::Job job;
  pb::GetJobRequest gj;
  for (const char* bad : {"sweeps/1", "sweeps/1/jobs/", "sweeps/1/jobs/x", "sweeps/1/job/0", "sweeps/1/jobs/0/x"}) {
    gj.set_name(bad);
    expect_status(c.sweeps->GetJob(c.as_client().get(), gj, &job), grpc::StatusCode::INVALID_ARGUMENT, {"name"});
  }
  gj.set_name("sweeps/1/jobs/2");
  expect_status(c.sweeps->GetJob(c.as_client().get(), gj, &job), grpc::StatusCode::NOT_FOUND,
                {"sweeps/1/jobs/2", "2 jobs"});
  pb::ListJobsRequest lj;
  pb::ListJobsResponse jobs;
  lj.set_parent("sweeps/1");
  lj.set_page_token("nonsense");
  expect_status(c.sweeps->ListJobs(c.as_client().get(), lj, &jobs), grpc::StatusCode::INVALID_ARGUMENT,
                {"page_token"});
  // Retrying a queued job, downloading a result that does not exist.
  pb::RetryJobRequest rj;
  rj.set_name("sweeps/1/jobs/0");
  expect_status(c.sweeps->RetryJob(c.as_client().get(), rj, &job), grpc::StatusCode::FAILED_PRECONDITION,
                {"QUEUED", "only FAILED or CANCELLED"});
  std::string bytes, sha;
  int64_t total = 0;
  expect_status(c.download("sweeps/1/jobs/0", &bytes, &total, &sha), grpc::StatusCode::FAILED_PRECONDITION,
                {"no result"});
}

namespace {

pb::SweepValue real_value(double v) {
  pb::SweepValue out;
  out.set_double_value(v);
  return out;
}

// The brief's sweep, typed: binary-collision, base normal_speed 0.2,
// tangential_speed over [0, 0.05], two replicates (4 jobs).
pb::SweepSpec typed_spec() {
  pb::SweepSpec spec;
  spec.set_name("typed");
  spec.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  spec.mutable_base()->set_normal_speed(0.2);
  pb::SweepAxis* axis = spec.add_axes();
  axis->set_key("tangential_speed");
  *axis->add_values() = real_value(0.0);
  *axis->add_values() = real_value(0.05);
  spec.set_replicates(2);
  return spec;
}

// The 1-based line of `text` that starts with `start` (0: none).
int64_t line_starting(const std::string& text, const std::string& start) {
  int64_t line = 1;
  for (size_t b = 0; b < text.size(); ++line) {
    if (text.compare(b, start.size(), start) == 0) return line;
    const size_t e = text.find('\n', b);
    if (e == std::string::npos) break;
    b = e + 1;
  }
  return 0;
}

}  // namespace

TEST(Server, ATypedSpecCreatesTheJobsOfTheSweepFileItDescribes) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  const pb::Sweep s = c.submit_spec_ok(typed_spec());
  EXPECT_EQ(s.name(), "sweeps/1");
  EXPECT_EQ(s.display_name(), "typed");
  EXPECT_EQ(s.job_counts().total(), 4);
  EXPECT_EQ(s.max_attempts(), 3);
  ASSERT_EQ(s.axis_keys_size(), 1);
  EXPECT_EQ(s.axis_keys(0), "tangential_speed");
  EXPECT_TRUE(s.sweep_toml().empty()) << s.sweep_toml();  // submitted typed
  EXPECT_EQ(s.spec().base().preset(), pb::PRESET_BINARY_COLLISION);
  EXPECT_EQ(s.spec().base().normal_speed(), 0.2);
  EXPECT_EQ(s.spec().replicates(), 2);

  const std::vector<pb::Job> jobs = c.jobs_of(s.name());
  ASSERT_EQ(jobs.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    SCOPED_TRACE(i);
    const pb::Job& j = jobs[static_cast<size_t>(i)];
    const double tangential = i < 2 ? 0.0 : 0.05;
    EXPECT_EQ(j.index(), i);
    EXPECT_EQ(j.replicate(), i % 2);
    EXPECT_EQ(j.point().at("tangential_speed").double_value(), tangential);
    const wetbed::Scene scene = wetbed::parse_scene(j.scene_toml());
    EXPECT_EQ(scene.preset, wetbed::Preset::BinaryCollision);
    EXPECT_EQ(scene.real("normal_speed"), 0.2);
    EXPECT_EQ(scene.real("tangential_speed"), tangential);
    EXPECT_EQ(scene.integer("seed"), wetbed::replicate_seed(1, i % 2));
    EXPECT_EQ(j.seed(), scene.integer("seed"));
    EXPECT_EQ(j.scene_hash(), wetbed::scene_hash(j.scene_toml()));
  }
  EXPECT_NE(jobs[2].scene_toml().find("tangential_speed = 0.050000000000000003\n"), std::string::npos)
      << jobs[2].scene_toml();
  // The same sweep as a file gives the same scenes.
  const pb::Sweep file = c.submit_ok("name = \"typed\"\n[scene]\npreset = \"binary-collision\"\nnormal_speed = 0.2\n"
                                     "[sweep]\ntangential_speed = [0.0, 0.05]\nreplicates = 2\n");
  const std::vector<pb::Job> file_jobs = c.jobs_of(file.name());
  ASSERT_EQ(file_jobs.size(), 4u);
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(file_jobs[i].scene_hash(), jobs[i].scene_hash()) << i;
  // GetSweep answers the same; validate_only counts and stores nothing.
  pb::GetSweepRequest gs;
  gs.set_name(s.name());
  pb::Sweep got;
  ASSERT_TRUE(c.sweeps->GetSweep(c.as_client().get(), gs, &got).ok());
  EXPECT_EQ(got.job_counts().total(), 4);
  EXPECT_TRUE(got.sweep_toml().empty());
  pb::SubmitSweepResponse checked;
  ASSERT_TRUE(c.submit_spec(typed_spec(), &checked, "", true).ok());
  EXPECT_TRUE(checked.sweep().name().empty());
  EXPECT_EQ(checked.sweep().job_counts().total(), 4);
  EXPECT_EQ(c.sweep_count(), 2);
}

TEST(Server, ATypedSpecWithLinspaceAndLogspaceGetsTheExactValues) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  pb::SweepSpec spec;
  spec.set_name("spaced");
  spec.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  pb::SweepAxis* lin = spec.add_axes();
  lin->set_key("normal_speed");
  lin->mutable_spacing()->set_start(0.25);  // KIND_UNSPECIFIED: linear
  lin->mutable_spacing()->set_stop(1.0);
  lin->mutable_spacing()->set_count(4);
  pb::SweepAxis* log = spec.add_axes();
  log->set_key("tangential_speed");
  log->mutable_spacing()->set_kind(pb::Spacing::LOG10);
  log->mutable_spacing()->set_start(-3);
  log->mutable_spacing()->set_stop(-1);
  log->mutable_spacing()->set_count(3);
  const pb::Sweep s = c.submit_spec_ok(spec);
  ASSERT_EQ(s.job_counts().total(), 12);
  const std::vector<pb::Job> jobs = c.jobs_of(s.name());
  ASSERT_EQ(jobs.size(), 12u);
  const double normal[] = {0.25, 0.5, 0.75, 1.0};
  const double tangential[] = {1e-3, 1e-2, 1e-1};
  for (size_t i = 0; i < 12; ++i) {
    SCOPED_TRACE(i);
    const wetbed::Scene scene = wetbed::parse_scene(jobs[i].scene_toml());
    EXPECT_EQ(jobs[i].point().at("normal_speed").double_value(), normal[i / 3]);  // the first axis outermost
    EXPECT_EQ(jobs[i].point().at("tangential_speed").double_value(), tangential[i % 3]);
    EXPECT_EQ(scene.real("normal_speed"), normal[i / 3]);
    EXPECT_EQ(scene.real("tangential_speed"), tangential[i % 3]);
  }
  EXPECT_NE(jobs[0].scene_toml().find("tangential_speed = 0.001\n"), std::string::npos) << jobs[0].scene_toml();
}

TEST(Server, ATypedListSpecRunsItsPoints) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  pb::SweepSpec spec;
  spec.set_name("listed");
  spec.set_priority(5);
  spec.set_max_attempts(2);
  spec.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  spec.mutable_base()->set_liquid_model(pb::LIQUID_MODEL_LT);
  spec.set_mode(pb::SweepSpec::LIST);
  auto& p0 = *spec.add_points()->mutable_values();
  p0["normal_speed"] = real_value(0.3);
  p0["friction"].set_bool_value(false);
  auto& p1 = *spec.add_points()->mutable_values();
  p1["normal_speed"].set_int64_value(1);  // an integer for a real key, as in TOML
  p1["friction"].set_bool_value(true);
  const pb::Sweep s = c.submit_spec_ok(spec);
  EXPECT_EQ(s.job_counts().total(), 2);
  EXPECT_EQ(s.priority(), 5);
  EXPECT_EQ(s.max_attempts(), 2);
  EXPECT_EQ(s.spec().mode(), pb::SweepSpec::LIST);
  ASSERT_EQ(s.axis_keys_size(), 2);  // keys sorted: a map has no order
  EXPECT_EQ(s.axis_keys(0), "friction");
  EXPECT_EQ(s.axis_keys(1), "normal_speed");
  const std::vector<pb::Job> jobs = c.jobs_of(s.name());
  ASSERT_EQ(jobs.size(), 2u);
  const wetbed::Scene a = wetbed::parse_scene(jobs[0].scene_toml());
  const wetbed::Scene b = wetbed::parse_scene(jobs[1].scene_toml());
  EXPECT_EQ(a.real("normal_speed"), 0.3);
  EXPECT_FALSE(a.flag("friction"));
  EXPECT_EQ(b.real("normal_speed"), 1.0);
  EXPECT_TRUE(b.flag("friction"));
  EXPECT_EQ(a.text("liquid_model"), "lt");
  EXPECT_EQ(b.text("liquid_model"), "lt");
  EXPECT_EQ(jobs[1].max_attempts(), 2);
  // Points in list mode must not come with axes.
  spec.add_axes()->set_key("Bo");
  *spec.mutable_axes(0)->add_values() = real_value(1);
  pb::SubmitSweepResponse resp;
  expect_status(c.submit_spec(spec, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"spec:", "'Bo'", "mode = \"list\""});
}

TEST(Server, TheSameTypedSpecTwiceWithOneRequestIdReturnsTheSameSweep) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  pb::SubmitSweepResponse first, again;
  ASSERT_TRUE(c.submit_spec(typed_spec(), &first, "typed-1").ok());
  EXPECT_FALSE(first.duplicate_request());
  ASSERT_TRUE(c.submit_spec(typed_spec(), &again, "typed-1").ok());
  EXPECT_TRUE(again.duplicate_request());
  EXPECT_EQ(again.sweep().name(), first.sweep().name());
  EXPECT_EQ(again.sweep().request_id(), "typed-1");
  EXPECT_EQ(c.sweep_count(), 1);
  // Another spec under that id is refused; without an id it is new.
  pb::SweepSpec other = typed_spec();
  other.set_replicates(3);
  expect_status(c.submit_spec(other, &again, "typed-1"), grpc::StatusCode::INVALID_ARGUMENT,
                {"request_id 'typed-1'"});
  EXPECT_EQ(c.submit_spec_ok(typed_spec()).name(), "sweeps/2");
  EXPECT_EQ(c.sweep_count(), 2);
}

// A text sweep file that starts with the typed spec's marker line (copied
// from an error message) keeps its text, and its lines keep their numbers.
TEST(Server, ATextSweepThatStartsWithTheSpecMarkerKeepsItsText) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  const std::string marker = wetbed::server::kSpecTomlMarker;
  const pb::Sweep s = c.submit_ok(marker + "name = \"m\"\n[scene]\npreset = \"binary-collision\"\n");
  EXPECT_FALSE(s.sweep_toml().empty());
  EXPECT_NE(s.sweep_toml().find("name = \"m\""), std::string::npos) << s.sweep_toml();
  EXPECT_FALSE(wetbed::server::is_spec_toml(s.sweep_toml()));
  pb::SubmitSweepResponse resp;
  const grpc::Status bad = c.submit(marker + "name = \"m\"\n[scene]\npreset = \"binary-collision\"\nmu_pp = 20.0\n", &resp);
  expect_status(bad, grpc::StatusCode::INVALID_ARGUMENT, {":5:", "'mu_pp'"});
}

TEST(Server, AnInvalidTypedSpecNamesTheKeyAndTheLineOfItsSweepFile) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  pb::SubmitSweepResponse resp;
  const std::string tail = "\n--- the spec as a sweep file:\n";

  pb::SweepSpec friction = typed_spec();
  friction.mutable_base()->set_mu_pp(20);
  const std::string friction_toml = wetbed::server::sweep_spec_to_toml(friction);
  const int64_t mu_line = line_starting(friction_toml, "mu_pp = ");
  ASSERT_GT(mu_line, 0) << friction_toml;
  grpc::Status st = c.submit_spec(friction, &resp, "bad-1");
  expect_status(st, grpc::StatusCode::INVALID_ARGUMENT,
                {"'mu_pp'", "out of range", "0 <= mu_pp <= 10", "mu_pp = 20.0\n"});
  EXPECT_EQ(st.error_message().rfind("spec:" + std::to_string(mu_line) + ": ", 0), 0u) << st.error_message();
  EXPECT_NE(st.error_message().find(tail + friction_toml), std::string::npos) << st.error_message();

  pb::SweepSpec unknown = typed_spec();
  unknown.mutable_axes(0)->set_key("tangential_speedd");
  const int64_t axis_line = line_starting(wetbed::server::sweep_spec_to_toml(unknown), "tangential_speedd = ");
  ASSERT_GT(axis_line, 0);
  st = c.submit_spec(unknown, &resp);
  expect_status(st, grpc::StatusCode::INVALID_ARGUMENT, {"unknown scene key 'tangential_speedd'", tail.c_str()});
  EXPECT_EQ(st.error_message().rfind("spec:" + std::to_string(axis_line) + ": ", 0), 0u) << st.error_message();
  // The request's source_name replaces "spec".
  pb::SubmitSweepRequest named;
  *named.mutable_spec() = unknown;
  named.set_source_name("scan");
  expect_status(c.sweeps->SubmitSweep(c.as_client().get(), named, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {("scan:" + std::to_string(axis_line) + ": ").c_str()});

  // What the file cannot carry is named by its field.
  pb::SweepSpec unset = typed_spec();
  unset.mutable_axes(0)->add_values();
  expect_status(c.submit_spec(unset, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"spec.axes[0].values[2] has no value"});
  pb::SweepSpec both = typed_spec();
  both.mutable_axes(0)->mutable_spacing()->set_count(2);
  expect_status(c.submit_spec(both, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"spec.axes[0] (axis 'tangential_speed')", "not both"});
  pb::SweepSpec bad_enum = typed_spec();
  bad_enum.mutable_base()->set_drag_law(static_cast<pb::DragLaw>(9));
  expect_status(c.submit_spec(bad_enum, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"spec.base.drag_law = 9", "wetbed.v1.DragLaw"});
  // A long spec's message shows the lines around the one it names, and stays
  // small enough for gRPC's metadata limit.
  pb::SweepSpec big;
  big.set_name("big");
  big.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  big.set_mode(pb::SweepSpec::LIST);
  for (int i = 0; i < 400; ++i)
    (*big.add_points()->mutable_values())["normal_speed"] = real_value(i == 300 ? -1.0 : 0.001 * (i + 1));
  st = c.submit_spec(big, &resp);
  expect_status(st, grpc::StatusCode::INVALID_ARGUMENT,
                {"sweep point 300", "'normal_speed'", tail.c_str(), "(lines ", "normal_speed = -1.0\n"});
  EXPECT_LT(st.error_message().size(), 4000u);
  EXPECT_EQ(c.sweep_count(), 0);
}

TEST(Server, TokensAreRequiredPerRoleAndWrittenWithMode0600) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  for (const char* name : {"client.token", "worker.token"}) {
    struct stat st {};
    ASSERT_EQ(::stat((data / name).c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600u) << name;
  }
  EXPECT_EQ(c.client_token.size(), 64u);
  EXPECT_EQ(c.worker_token.size(), 64u);
  EXPECT_NE(c.client_token, c.worker_token);

  pb::SubmitSweepRequest submit;
  submit.set_sweep_toml(kTiny);
  pb::SubmitSweepResponse resp;
  expect_status(c.sweeps->SubmitSweep(Client::ctx(std::nullopt).get(), submit, &resp),
                grpc::StatusCode::UNAUTHENTICATED, {"authorization"});
  expect_status(c.sweeps->SubmitSweep(Client::ctx("0123").get(), submit, &resp), grpc::StatusCode::UNAUTHENTICATED);
  std::string wrong = c.client_token;
  wrong.back() = wrong.back() == '0' ? '1' : '0';
  expect_status(c.sweeps->SubmitSweep(Client::ctx(wrong).get(), submit, &resp), grpc::StatusCode::UNAUTHENTICATED);
  expect_status(c.sweeps->SubmitSweep(c.as_worker().get(), submit, &resp), grpc::StatusCode::PERMISSION_DENIED,
                {"worker token", "SubmitSweep"});
  EXPECT_EQ(c.sweep_count(), 0);

  pb::LeaseJobRequest lease;
  pb::LeaseJobResponse lresp;
  expect_status(c.workers->LeaseJob(c.as_client().get(), lease, &lresp), grpc::StatusCode::PERMISSION_DENIED,
                {"client token", "LeaseJob"});
  expect_status(c.workers->LeaseJob(Client::ctx(std::nullopt).get(), lease, &lresp),
                grpc::StatusCode::UNAUTHENTICATED);
  pb::GetSweepRequest get;
  get.set_name("sweeps/1");
  pb::Sweep sweep;
  expect_status(c.sweeps->GetSweep(c.as_worker().get(), get, &sweep), grpc::StatusCode::PERMISSION_DENIED);
  // The right tokens work.
  EXPECT_TRUE(c.sweeps->SubmitSweep(c.as_client().get(), submit, &resp).ok());
  EXPECT_TRUE(c.lease(&lresp).ok());
  EXPECT_TRUE(lresp.has_lease());

  // Tokens given as files are used instead of DATA_DIR's.
  const fs::path ct = dir.path() / "c.token", wt = dir.path() / "w.token";
  std::ofstream(ct) << "client-secret-of-a-test\n";
  std::ofstream(wt) << "worker-secret-of-a-test\n";
  START_SERVER(other, dir.path() / "other",
               std::vector<std::string>{"--client-token-file", ct.string(), "--worker-token-file", wt.string()});
  auto stub = pb::SweepService::NewStub(grpc::CreateChannel(other.address(), grpc::InsecureChannelCredentials()));
  EXPECT_TRUE(stub->SubmitSweep(Client::ctx("client-secret-of-a-test").get(), submit, &resp).ok());
  expect_status(stub->SubmitSweep(Client::ctx("worker-secret-of-a-test").get(), submit, &resp),
                grpc::StatusCode::PERMISSION_DENIED);
  expect_status(stub->SubmitSweep(Client::ctx(c.client_token).get(), submit, &resp),
                grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_FALSE(fs::exists(dir.path() / "other" / "client.token"));
}

// A token of a few bytes can be guessed by anyone who reaches the port.
TEST(Server, ATokenFileShorterThanTheMinimumIsRefusedAtStart) {
  TempDir dir;
  const fs::path ct = dir.path() / "c.token", wt = dir.path() / "w.token";
  std::ofstream(ct) << "abcde\n";
  std::ofstream(wt) << "worker-secret-of-a-test\n";
  ServerProcess server(dir.path() / "data",
                       {"--client-token-file", ct.string(), "--worker-token-file", wt.string()});
  EXPECT_FALSE(server.ready());
  const std::string log = server.log();
  EXPECT_NE(log.find("token file " + ct.string() + " holds a token of 5 bytes, the minimum is 16"), std::string::npos)
      << log;
}

// Created owner-only whatever the umask: the folder holds the tokens, every
// scene and every result.
TEST(Server, TheDataFolderTheDatabaseAndResultFilesAreCreatedOwnerOnly) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  const mode_t umask_before = ::umask(0);
  ServerProcess server(data);
  ::umask(umask_before);
  ASSERT_TRUE(server.ready()) << server.log();
  Client c(server, data);
  c.submit_ok(kTiny);
  pb::LeaseJobResponse lease;
  ASSERT_TRUE(c.lease(&lease).ok());
  const std::string bytes = fake_result('p');
  pb::UploadResultResponse up;
  ASSERT_TRUE(c.upload(lease.lease().lease_id(), lease.lease().job(), bytes, &up).ok());
  pb::Job done;
  ASSERT_TRUE(c.complete(lease.lease().lease_id(), lease.lease().job(), bytes, &done).ok());
  pb::LeaseJobResponse second;
  ASSERT_TRUE(c.lease(&second).ok());
  ASSERT_EQ(second.lease().job(), "sweeps/1/jobs/1");
  ASSERT_TRUE(c.upload_checkpoint(second.lease().lease_id(), second.lease().job(), fake_result('q'), 0.001).ok());
  const auto mode_of = [](const fs::path& p) {
    struct stat st {};
    EXPECT_EQ(::stat(p.c_str(), &st), 0) << p;
    return st.st_mode & 0777;
  };
  EXPECT_EQ(mode_of(data), 0700u);
  for (const fs::path& d : {data / "results", data / "results" / "1", data / "checkpoints", data / "checkpoints" / "1"})
    EXPECT_EQ(mode_of(d), 0700u) << d;
  for (const fs::path& f : {data / "wetbed.sqlite", data / "wetbed.sqlite-wal", data / "results" / "1" / "0.h5"})
    EXPECT_EQ(mode_of(f), 0600u) << f;
  for (const auto& e : fs::directory_iterator(data / "checkpoints" / "1")) EXPECT_EQ(mode_of(e.path()), 0600u) << e.path();
}

TEST(Server, AWorkerLeasesHeartbeatsUploadsAndCompletesAndTheClientDownloadsTheSameBytes) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data, std::vector<std::string>{"--max-upload-bytes", "100000"});
  Client c(server, data);
  const pb::Sweep sweep = c.submit_ok(kTiny);

  pb::LeaseJobResponse lease;
  ASSERT_TRUE(c.lease(&lease).ok());
  ASSERT_TRUE(lease.has_lease());
  const std::string id = lease.lease().lease_id();
  const std::string job = lease.lease().job();
  EXPECT_EQ(job, "sweeps/1/jobs/0");
  EXPECT_EQ(lease.lease().attempt_number(), 1);
  EXPECT_GE(lease.lease().heartbeat_interval_seconds(), 1);
  EXPECT_EQ(lease.job().name(), job);
  EXPECT_NE(lease.job().scene_toml().find("preset = \"binary-collision\""), std::string::npos);
  EXPECT_EQ(c.get_job(job).state(), pb::Job::LEASED);

  pb::HeartbeatRequest hb;
  hb.set_lease_id(id);
  hb.set_job(job);
  hb.mutable_progress()->set_simulated_time_s(0.002);
  hb.mutable_progress()->set_t_end_s(0.004);
  hb.mutable_progress()->set_fraction(0.5);
  pb::HeartbeatResponse hresp;
  ASSERT_TRUE(c.workers->Heartbeat(c.as_worker().get(), hb, &hresp).ok());
  EXPECT_FALSE(hresp.cancelled());
  EXPECT_GT(hresp.lease_expire_time().seconds(), 0);
  pb::Job running = c.get_job(job);
  EXPECT_EQ(running.state(), pb::Job::RUNNING);
  EXPECT_DOUBLE_EQ(running.progress().fraction(), 0.5);
  pb::GetSweepRequest gs;
  gs.set_name(sweep.name());
  pb::Sweep now;
  ASSERT_TRUE(c.sweeps->GetSweep(c.as_client().get(), gs, &now).ok());
  EXPECT_EQ(now.state(), pb::Sweep::RUNNING);
  EXPECT_EQ(now.job_counts().running(), 1);
  EXPECT_EQ(now.job_counts().queued(), 1);
  // Bad progress and a lease of another job are refused.
  hb.mutable_progress()->set_fraction(1.5);
  expect_status(c.workers->Heartbeat(c.as_worker().get(), hb, &hresp), grpc::StatusCode::INVALID_ARGUMENT,
                {"progress.fraction", "0 <= fraction <= 1"});
  hb.mutable_progress()->set_fraction(0.5);
  hb.set_job("sweeps/1/jobs/1");
  expect_status(c.workers->Heartbeat(c.as_worker().get(), hb, &hresp), grpc::StatusCode::FAILED_PRECONDITION);

  // Upload mistakes: nothing is kept.
  const std::string bytes = fake_result('a');
  pb::UploadResultResponse up;
  // A damaged or short transfer is DATA_LOSS, which a worker tries again.
  expect_status(c.upload(id, job, bytes, &up, 1500, std::string(64, '0')), grpc::StatusCode::DATA_LOSS,
                {"SHA-256"});
  expect_status(c.upload(id, job, bytes, &up, 1500, {}, static_cast<int64_t>(bytes.size()) + 1),
                grpc::StatusCode::DATA_LOSS, {"ended after 5000 bytes"});
  expect_status(c.upload(id, job, bytes, &up, 1500, {}, 200000), grpc::StatusCode::RESOURCE_EXHAUSTED,
                {"100000", "--max-upload-bytes"});
  expect_status(c.upload(id, job, bytes, &up, 1500, std::string("xyz")), grpc::StatusCode::INVALID_ARGUMENT,
                {"header.sha256"});
  expect_status(c.upload("0123abcd", job, bytes, &up), grpc::StatusCode::FAILED_PRECONDITION, {"lease"});
  // CompleteJob before an upload.
  pb::Job done;
  expect_status(c.complete(id, job, bytes, &done), grpc::StatusCode::FAILED_PRECONDITION, {"UploadResult"});

  ASSERT_TRUE(c.upload(id, job, bytes, &up).ok());
  EXPECT_EQ(up.size_bytes(), 5000);
  EXPECT_EQ(up.sha256(), wetbed::sha256_hex(bytes));
  // A summary that names another file is refused.
  expect_status(c.complete(id, job, fake_result('b'), &done), grpc::StatusCode::FAILED_PRECONDITION,
                {"summary.file_sha256"});
  // A CompleteJob that moved the upload to its final name and could not
  // commit leaves it there (as the server killed in between would): the
  // worker's retry completes the job with that very file.
  const fs::path results = data / "results" / "1";
  fs::path staged;
  for (const auto& e : fs::directory_iterator(results))
    if (e.path().filename().string().rfind("0.lease-", 0) == 0) staged = e.path();
  ASSERT_FALSE(staged.empty());
  fs::rename(staged, results / "0.h5");
  expect_status(c.complete(id, job, fake_result('b'), &done), grpc::StatusCode::FAILED_PRECONDITION,
                {"UploadResult"});  // not a file the summary names
  ASSERT_TRUE(c.complete(id, job, bytes, &done).ok());
  EXPECT_EQ(done.state(), pb::Job::SUCCEEDED);

  const pb::Job got = c.get_job(job);
  EXPECT_EQ(got.state(), pb::Job::SUCCEEDED);
  EXPECT_DOUBLE_EQ(got.result().numbers().at("restitution"), 0.875);
  EXPECT_EQ(got.result().texts().at("scene_hash"), "abc");
  EXPECT_EQ(got.result().units().at("restitution"), "1");
  EXPECT_EQ(got.result().file_size_bytes(), 5000);
  EXPECT_EQ(got.result().file_sha256(), wetbed::sha256_hex(bytes));
  ASSERT_EQ(got.attempts_size(), 1);
  EXPECT_EQ(got.attempts(0).outcome(), pb::ATTEMPT_OUTCOME_SUCCEEDED);
  EXPECT_EQ(got.attempts(0).worker_id(), "worker-a");
  EXPECT_DOUBLE_EQ(got.attempts(0).end_simulated_time_s(), 0.002);

  std::string back, sha;
  int64_t total = 0;
  ASSERT_TRUE(c.download(job, &back, &total, &sha).ok());
  EXPECT_EQ(back, bytes);
  EXPECT_EQ(total, 5000);
  EXPECT_EQ(sha, wetbed::sha256_hex(bytes));
  ASSERT_TRUE(c.download(job, &back, &total, &sha, 4000).ok());  // resumed
  EXPECT_EQ(back, bytes.substr(4000));
  expect_status(c.download(job, &back, &total, &sha, 5001), grpc::StatusCode::INVALID_ARGUMENT, {"offset"});
  // One file: the result, under its final name.
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(data / "results" / "1")) files.push_back(e.path().filename().string());
  EXPECT_EQ(files, std::vector<std::string>{"0.h5"});
  // The lease is spent.
  expect_status(c.complete(id, job, bytes, &done), grpc::StatusCode::FAILED_PRECONDITION);

  // The second job: a retryable failure requeues it, a cancel ends it.
  ASSERT_TRUE(c.lease(&lease).ok());
  ASSERT_EQ(lease.lease().job(), "sweeps/1/jobs/1");
  pb::FailJobRequest fj;
  fj.set_lease_id(lease.lease().lease_id());
  fj.set_job(lease.lease().job());
  // A reason longer than the 4000 bytes kept, with a two-byte character
  // across the cut: the stored text ends before it, still valid UTF-8 (the
  // answers carry it in proto3 strings, which must be).
  fj.set_reason(std::string(3999, 'a') + "\u00e9 disk full");
  fj.set_retryable(true);
  ASSERT_TRUE(c.workers->FailJob(c.as_worker().get(), fj, &done).ok());
  EXPECT_EQ(done.state(), pb::Job::QUEUED);
  {
    const pb::Job failed = c.get_job("sweeps/1/jobs/1");
    ASSERT_GE(failed.attempts_size(), 1);
    const std::string& message = failed.attempts(failed.attempts_size() - 1).message();
    EXPECT_EQ(message, std::string(3999, 'a') + "...");
  }
  pb::CancelJobRequest cj;
  cj.set_name("sweeps/1/jobs/1");
  ASSERT_TRUE(c.sweeps->CancelJob(c.as_client().get(), cj, &done).ok());
  EXPECT_EQ(done.state(), pb::Job::CANCELLED);
  expect_status(c.sweeps->CancelJob(c.as_client().get(), cj, &done), grpc::StatusCode::FAILED_PRECONDITION,
                {"already CANCELLED"});
  ASSERT_TRUE(c.sweeps->GetSweep(c.as_client().get(), gs, &now).ok());
  EXPECT_EQ(now.state(), pb::Sweep::CANCELLED);
  EXPECT_EQ(now.job_counts().succeeded(), 1);
  EXPECT_EQ(now.job_counts().cancelled(), 1);
  pb::RetryJobRequest rj;
  rj.set_name("sweeps/1/jobs/1");
  ASSERT_TRUE(c.sweeps->RetryJob(c.as_client().get(), rj, &done).ok());
  EXPECT_EQ(done.state(), pb::Job::QUEUED);
}

// toml++ recursed through the parts and the server died of SIGSEGV, with
// validate_only too.
TEST(Server, ADeepSweepFileIsRefusedNamingTheLineAndTheServerStaysUp) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  std::string key = "z", header = "t";
  for (int i = 1; i < 50000; ++i) key += ".z", header += ".t";
  const std::vector<std::pair<std::string, const char*>> cases = {
      {"name = \"deep\"\n[scene]\n" + key + " = 1\n", "deep.toml:3: key has 50000 dotted parts, the limit is 16"},
      {"name = \"deep\"\n[" + header + "]\n", "deep.toml:2: table header has 50000 dotted parts, the limit is 16"},
  };
  for (const bool validate_only : {true, false}) {
    for (const auto& [toml, message] : cases) {
      pb::SubmitSweepRequest req;
      req.set_sweep_toml(toml);
      req.set_source_name("deep.toml");
      req.set_validate_only(validate_only);
      pb::SubmitSweepResponse resp;
      expect_status(c.sweeps->SubmitSweep(c.as_client().get(), req, &resp), grpc::StatusCode::INVALID_ARGUMENT,
                    {message});
    }
  }
  EXPECT_EQ(c.sweep_count(), 0);
  EXPECT_EQ(c.submit_ok(kTiny).name(), "sweeps/1");
}

// An echo of 100 KB made the answer's trailers exceed the client's metadata
// limit: RESOURCE_EXHAUSTED instead of the status.
TEST(Server, ErrorMessagesQuoteAtMostAFewHundredBytesOfTheInput) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  c.submit_ok(kTiny);
  const std::string huge(100000, 'a');
  const auto expect_short = [](const grpc::Status& st, std::initializer_list<const char*> parts) {
    expect_status(st, grpc::StatusCode::INVALID_ARGUMENT, parts);
    EXPECT_LT(st.error_message().size(), 1000u) << st.error_message().substr(0, 2000);
  };
  pb::ListSweepsRequest ls;
  ls.set_page_token(huge);
  pb::ListSweepsResponse sweeps;
  expect_short(c.sweeps->ListSweeps(c.as_client().get(), ls, &sweeps), {"page_token", "(100000 bytes)"});
  pb::ListJobsRequest lj;
  lj.set_parent("sweeps/1");
  lj.set_page_token(huge);
  pb::ListJobsResponse jobs;
  expect_short(c.sweeps->ListJobs(c.as_client().get(), lj, &jobs), {"page_token", "(100000 bytes)"});
  pb::GetSweepRequest gs;
  gs.set_name("sweeps/" + huge);
  pb::Sweep sweep;
  expect_short(c.sweeps->GetSweep(c.as_client().get(), gs, &sweep), {"name"});
  pb::SubmitSweepResponse resp;
  expect_short(c.submit("name = \"x\"\n[scene]\npreset = \"" + huge + "\"\n", &resp), {"tiny.toml:3", "preset"});
  expect_short(c.submit("name = \"x\"\n[scene]\npreset = \"binary-collision\"\n[sweep]\nnormal_speed = \"" + huge + "\"\n", &resp),
               {"tiny.toml:5", "normal_speed"});
  EXPECT_EQ(c.sweep_count(), 1);
}

// proto3 enums are open: an undefined number arrives as itself.
TEST(Server, UndefinedEnumValuesInRequestsAreRefusedNamingTheFieldAndTheValue) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  c.submit_ok(kTiny);
  pb::ListJobsRequest lj;
  lj.set_parent("sweeps/1");
  lj.set_view(static_cast<pb::JobView>(77));
  pb::ListJobsResponse jobs;
  expect_status(c.sweeps->ListJobs(c.as_client().get(), lj, &jobs), grpc::StatusCode::INVALID_ARGUMENT,
                {"view = 77", "wetbed.v1.JobView", "JOB_VIEW_FULL = 2"});
  lj.set_view(pb::JOB_VIEW_BASIC);
  lj.add_states(static_cast<pb::Job::State>(99));
  expect_status(c.sweeps->ListJobs(c.as_client().get(), lj, &jobs), grpc::StatusCode::INVALID_ARGUMENT,
                {"states[0] = 99", "wetbed.v1.Job.State"});
  pb::GetJobRequest gj;
  gj.set_name("sweeps/1/jobs/0");
  gj.set_view(static_cast<pb::JobView>(77));
  pb::Job job;
  expect_status(c.sweeps->GetJob(c.as_client().get(), gj, &job), grpc::StatusCode::INVALID_ARGUMENT,
                {"view = 77", "wetbed.v1.JobView"});
  pb::ListSweepsRequest ls;
  ls.add_states(pb::Sweep::QUEUED);
  ls.add_states(static_cast<pb::Sweep::State>(99));
  pb::ListSweepsResponse sweeps;
  expect_status(c.sweeps->ListSweeps(c.as_client().get(), ls, &sweeps), grpc::StatusCode::INVALID_ARGUMENT,
                {"states[1] = 99", "wetbed.v1.Sweep.State"});
}

TEST(Server, ACompletionWithAStaleLeaseIsRefusedAndExactlyOneResultIsKept) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data, std::vector<std::string>{"--lease-seconds", "2"});
  Client c(server, data);
  c.submit_ok("name = \"one\"\n[scene]\npreset = \"binary-collision\"\n");
  pb::LeaseJobResponse a;
  ASSERT_TRUE(c.lease(&a, 0, "worker-a").ok());
  ASSERT_TRUE(a.has_lease());
  const std::string job = a.lease().job();
  const std::string bytes_a = fake_result('a', 3000), bytes_b = fake_result('b', 4000);
  pb::UploadResultResponse up;
  ASSERT_TRUE(c.upload(a.lease().lease_id(), job, bytes_a, &up).ok());

  // A's lease runs out; B gets the job.
  std::this_thread::sleep_for(std::chrono::milliseconds(2200));
  pb::LeaseJobResponse b;
  ASSERT_TRUE(c.lease(&b, 5, "worker-b").ok());
  ASSERT_TRUE(b.has_lease());
  EXPECT_EQ(b.lease().job(), job);
  EXPECT_EQ(b.lease().attempt_number(), 2);

  // A's upload went with its lease: nothing is left of it on disk.
  std::vector<std::string> left;
  for (const auto& e : fs::directory_iterator(data / "results" / "1")) left.push_back(e.path().filename().string());
  EXPECT_EQ(left, std::vector<std::string>{});

  pb::Job done;
  expect_status(c.complete(a.lease().lease_id(), job, bytes_a, &done), grpc::StatusCode::FAILED_PRECONDITION,
                {"lease"});
  expect_status(c.upload(a.lease().lease_id(), job, bytes_a, &up), grpc::StatusCode::FAILED_PRECONDITION);
  pb::HeartbeatRequest hb;
  hb.set_lease_id(a.lease().lease_id());
  hb.set_job(job);
  pb::HeartbeatResponse hresp;
  expect_status(c.workers->Heartbeat(c.as_worker().get(), hb, &hresp), grpc::StatusCode::FAILED_PRECONDITION);

  ASSERT_TRUE(c.upload(b.lease().lease_id(), job, bytes_b, &up).ok());
  ASSERT_TRUE(c.complete(b.lease().lease_id(), job, bytes_b, &done).ok()) << server.log();
  EXPECT_EQ(done.state(), pb::Job::SUCCEEDED);
  // A, late again, still cannot overwrite it.
  expect_status(c.complete(a.lease().lease_id(), job, bytes_a, &done), grpc::StatusCode::FAILED_PRECONDITION);

  const pb::Job got = c.get_job(job);
  EXPECT_EQ(got.result().file_sha256(), wetbed::sha256_hex(bytes_b));
  ASSERT_EQ(got.attempts_size(), 2);
  EXPECT_EQ(got.attempts(0).outcome(), pb::ATTEMPT_OUTCOME_LEASE_EXPIRED);
  EXPECT_EQ(got.attempts(0).worker_id(), "worker-a");
  EXPECT_EQ(got.attempts(1).outcome(), pb::ATTEMPT_OUTCOME_SUCCEEDED);
  std::string back, sha;
  int64_t total = 0;
  ASSERT_TRUE(c.download(job, &back, &total, &sha).ok());
  EXPECT_EQ(back, bytes_b);
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(data / "results" / "1")) files.push_back(e.path().filename().string());
  EXPECT_EQ(files, std::vector<std::string>{"0.h5"});
}

// Issue 7: the server keeps the latest checkpoint per job, hands it to the
// next lease, refuses it from a lease that is not current, and drops it when
// the job succeeds.
TEST(Server, ACheckpointGoesWithTheNextLeaseOnlyFromTheCurrentOneAndIsKeptOnSuccess) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  const pb::Sweep sweep = c.submit_ok("name = \"ck\"\ncheckpoint_every = 0.5\n[scene]\npreset = \"binary-collision\"\n");
  EXPECT_DOUBLE_EQ(sweep.checkpoint_every(), 0.5);
  EXPECT_DOUBLE_EQ(sweep.spec().checkpoint_every(), 0.5);
  pb::LeaseJobResponse a;
  ASSERT_TRUE(c.lease(&a, 0, "worker-a").ok());
  ASSERT_TRUE(a.has_lease());
  EXPECT_DOUBLE_EQ(a.lease().checkpoint_every_seconds(), 30.0);
  EXPECT_FALSE(a.lease().has_checkpoint());
  const std::string job = a.lease().job(), lease_a = a.lease().lease_id();
  std::string bytes, sha;
  int64_t total = 0;
  double t = 0;
  expect_status(c.download_checkpoint(lease_a, job, &bytes, &total, &sha, &t), grpc::StatusCode::NOT_FOUND,
                {"has no checkpoint"});

  const std::string ck1 = fake_result('1', 4000), ck2 = fake_result('2', 7000);
  expect_status(c.upload_checkpoint(lease_a, job, ck1, 0.1, std::string(64, '0')), grpc::StatusCode::DATA_LOSS,
                {"SHA-256"});
  expect_status(c.upload_checkpoint(lease_a, job, ck1, -1.0), grpc::StatusCode::INVALID_ARGUMENT,
                {"simulated_time_s"});
  ASSERT_TRUE(c.upload_checkpoint(lease_a, job, ck1, 0.1).ok());
  ASSERT_TRUE(c.upload_checkpoint(lease_a, job, ck2, 0.2).ok());
  const auto files = [&] {
    std::vector<std::string> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(data / "checkpoints" / "1", ec)) out.push_back(e.path().filename().string());
    return out;
  };
  ASSERT_EQ(files().size(), 1u) << "the replaced checkpoint (and refused uploads) must not stay";
  EXPECT_EQ(slurp(data / "checkpoints" / "1" / files()[0]), ck2);
  EXPECT_DOUBLE_EQ(c.get_job(job).checkpoint_simulated_time_s(), 0.2);

  pb::ReleaseJobRequest rel;
  rel.set_lease_id(lease_a);
  rel.set_job(job);
  rel.set_reason("walltime warning (SIGUSR1)");
  pb::Job released;
  ASSERT_TRUE(c.workers->ReleaseJob(c.as_worker().get(), rel, &released).ok());
  EXPECT_EQ(released.state(), pb::Job::QUEUED);

  pb::LeaseJobResponse b;
  ASSERT_TRUE(c.lease(&b, 0, "worker-b").ok());
  ASSERT_TRUE(b.lease().has_checkpoint());
  EXPECT_DOUBLE_EQ(b.lease().checkpoint().simulated_time_s(), 0.2);
  EXPECT_EQ(b.lease().checkpoint().size_bytes(), static_cast<int64_t>(ck2.size()));
  EXPECT_EQ(b.lease().checkpoint().sha256(), wetbed::sha256_hex(ck2));
  const std::string lease_b = b.lease().lease_id();
  ASSERT_TRUE(c.download_checkpoint(lease_b, job, &bytes, &total, &sha, &t).ok());
  EXPECT_EQ(bytes, ck2);
  EXPECT_EQ(total, static_cast<int64_t>(ck2.size()));
  EXPECT_EQ(sha, wetbed::sha256_hex(ck2));
  EXPECT_DOUBLE_EQ(t, 0.2);
  // The old lease can neither read nor replace it.
  expect_status(c.download_checkpoint(lease_a, job, &bytes, &total, &sha, &t), grpc::StatusCode::FAILED_PRECONDITION);
  expect_status(c.upload_checkpoint(lease_a, job, ck1, 0.3), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(files().size(), 1u);

  const std::string result = fake_result('r', 3000);
  pb::UploadResultResponse up;
  ASSERT_TRUE(c.upload(lease_b, job, result, &up).ok());
  pb::Job done;
  ASSERT_TRUE(c.complete(lease_b, job, result, &done).ok()) << server.log();
  ASSERT_EQ(files().size(), 1u) << "a succeeded job keeps its latest checkpoint";
  EXPECT_EQ(slurp(data / "checkpoints" / "1" / files()[0]), ck2);
  const pb::Job got = c.get_job(job);
  EXPECT_DOUBLE_EQ(got.checkpoint_simulated_time_s(), 0.2);
  ASSERT_TRUE(c.download_job_checkpoint(job, &bytes, &total, &sha, &t).ok());
  EXPECT_EQ(bytes, ck2);
  EXPECT_EQ(got.resumed_attempts(), 1);
  ASSERT_EQ(got.attempts_size(), 2);
  EXPECT_EQ(got.attempts(0).outcome(), pb::ATTEMPT_OUTCOME_RELEASED);
  EXPECT_EQ(got.attempts(0).message(), "walltime warning (SIGUSR1)");
  EXPECT_FALSE(got.attempts(0).resumed_from_checkpoint());
  EXPECT_DOUBLE_EQ(got.attempts(0).end_simulated_time_s(), 0.2);
  EXPECT_TRUE(got.attempts(1).resumed_from_checkpoint());
  EXPECT_DOUBLE_EQ(got.attempts(1).start_simulated_time_s(), 0.2);
  EXPECT_EQ(got.attempts(1).outcome(), pb::ATTEMPT_OUTCOME_SUCCEEDED);
}

// `wetbed bundle`'s two parts: a client gets a job's latest checkpoint
// (client token only, checked by size and SHA-256, resumable at an offset),
// and the end of the worker's log of a failed or given-back attempt comes
// back with GetJob (cut to 64 KiB), not with ListJobs.
TEST(Server, AClientGetsAJobsLatestCheckpointAndTheLogsOfItsFailedAttempts) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  c.submit_ok("name = \"ck\"\nmax_attempts = 3\n[scene]\npreset = \"binary-collision\"\n");
  const std::string job = "sweeps/1/jobs/0";
  std::string bytes, sha;
  int64_t total = 0;
  double t = 0;
  expect_status(c.download_job_checkpoint(job, &bytes, &total, &sha, &t), grpc::StatusCode::NOT_FOUND,
                {"sweeps/1/jobs/0 has no checkpoint", "QUEUED"});
  expect_status(c.download_job_checkpoint("sweeps/1/jobs/5", &bytes, &total, &sha, &t), grpc::StatusCode::NOT_FOUND);
  pb::LeaseJobResponse a;
  ASSERT_TRUE(c.lease(&a, 0, "worker-a").ok());
  ASSERT_EQ(a.lease().job(), job);
  const std::string ck1 = fake_result('1', 3000000), ck2 = fake_result('2', 2500000);  // more than one chunk
  ASSERT_TRUE(c.upload_checkpoint(a.lease().lease_id(), job, ck1, 0.1, {}, 1 << 20).ok());
  ASSERT_TRUE(c.download_job_checkpoint(job, &bytes, &total, &sha, &t).ok());
  EXPECT_EQ(bytes, ck1);
  EXPECT_EQ(total, static_cast<int64_t>(ck1.size()));
  EXPECT_EQ(sha, wetbed::sha256_hex(ck1));
  EXPECT_DOUBLE_EQ(t, 0.1);
  // The latest replaces it, for clients as for workers; a broken download resumes.
  ASSERT_TRUE(c.upload_checkpoint(a.lease().lease_id(), job, ck2, 0.2, {}, 1 << 20).ok());
  ASSERT_TRUE(c.download_job_checkpoint(job, &bytes, &total, &sha, &t, 1500000).ok());
  EXPECT_EQ(bytes, ck2.substr(1500000));
  EXPECT_EQ(total, static_cast<int64_t>(ck2.size()));
  EXPECT_EQ(sha, wetbed::sha256_hex(ck2));
  EXPECT_DOUBLE_EQ(t, 0.2);
  expect_status(c.download_job_checkpoint(job, &bytes, &total, &sha, &t, static_cast<int64_t>(ck2.size()) + 1),
                grpc::StatusCode::INVALID_ARGUMENT, {"offset"});
  expect_status(c.download_job_checkpoint(job, &bytes, &total, &sha, &t, 0, c.worker_token),
                grpc::StatusCode::PERMISSION_DENIED);
  pb::Job leased = c.get_job(job);
  EXPECT_DOUBLE_EQ(leased.checkpoint_simulated_time_s(), 0.2);
  EXPECT_EQ(leased.checkpoint_size_bytes(), static_cast<int64_t>(ck2.size()));

  // Attempt 1 fails with 150 KB of log: its end is kept, 64 KiB at most.
  std::string log;
  for (int i = 0; log.size() < 150000; ++i) log += "wetbed-worker: step " + std::to_string(i) + "\n";
  pb::FailJobRequest f;
  f.set_lease_id(a.lease().lease_id());
  f.set_job(job);
  f.set_reason("i/o error: disk full");
  f.set_retryable(true);
  f.set_log_tail(log);
  pb::Job failed;
  ASSERT_TRUE(c.workers->FailJob(c.as_worker().get(), f, &failed).ok());
  EXPECT_EQ(failed.state(), pb::Job::QUEUED);
  EXPECT_TRUE(failed.attempts(0).log_tail().empty()) << "a worker's answer carries no logs";
  // Attempt 2 is given back with a short log.
  pb::LeaseJobResponse b;
  ASSERT_TRUE(c.lease(&b, 0, "worker-b").ok());
  pb::ReleaseJobRequest r;
  r.set_lease_id(b.lease().lease_id());
  r.set_job(job);
  r.set_reason("SIGTERM");
  r.set_log_tail("wetbed-worker: giving back\n");
  pb::Job released;
  ASSERT_TRUE(c.workers->ReleaseJob(c.as_worker().get(), r, &released).ok());

  const pb::Job got = c.get_job(job);
  ASSERT_EQ(got.attempts_size(), 2);
  const std::string& kept = got.attempts(0).log_tail();
  EXPECT_LE(kept.size(), 65536u);
  EXPECT_GT(kept.size(), 60000u);
  EXPECT_EQ(kept.rfind("[the first ", 0), 0u) << kept.substr(0, 200);
  EXPECT_NE(kept.find("an attempt keeps at most 65536]\n"), std::string::npos);
  EXPECT_EQ(log.substr(log.size() - (kept.size() - kept.find('\n') - 1)), kept.substr(kept.find('\n') + 1));
  EXPECT_EQ(got.attempts(0).log_tail_bytes(), static_cast<int64_t>(kept.size()));
  EXPECT_EQ(got.attempts(0).message(), "i/o error: disk full");
  EXPECT_EQ(got.attempts(1).log_tail(), "wetbed-worker: giving back\n");
  EXPECT_EQ(got.attempts(1).outcome(), pb::ATTEMPT_OUTCOME_RELEASED);
  const std::vector<pb::Job> listed = c.jobs_of("sweeps/1");
  ASSERT_EQ(listed.size(), 1u);
  ASSERT_EQ(listed[0].attempts_size(), 2);
  EXPECT_TRUE(listed[0].attempts(0).log_tail().empty()) << "ListJobs carries no logs";
  EXPECT_EQ(listed[0].attempts(0).log_tail_bytes(), static_cast<int64_t>(kept.size()));
}

// Issue 25: a job whose scene_hash matches a succeeded job's (whose result
// declares that hash) takes that job's result without running.
TEST(Server, ASecondIdenticalSubmissionIsSatisfiedFromTheStoredResultsWithoutALease) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  const pb::Sweep first = c.submit_ok(kTiny);
  EXPECT_TRUE(first.reuse());
  EXPECT_TRUE(first.spec().reuse());
  std::vector<std::string> bytes;
  for (int k = 0; k < 2; ++k) {
    pb::LeaseJobResponse l;
    ASSERT_TRUE(c.lease(&l).ok());
    ASSERT_TRUE(l.has_lease());
    bytes.push_back(fake_result(static_cast<char>('m' + k)));
    pb::UploadResultResponse up;
    ASSERT_TRUE(c.upload(l.lease().lease_id(), l.lease().job(), bytes.back(), &up).ok());
    pb::Job done;
    // As a worker of this solver: the summary declares the job's own hash.
    ASSERT_TRUE(c.complete(l.lease().lease_id(), l.lease().job(), bytes.back(), &done, l.job().scene_hash()).ok());
  }

  pb::SubmitSweepResponse again;
  ASSERT_TRUE(c.submit(kTiny, &again).ok());
  EXPECT_EQ(again.sweep().name(), "sweeps/2");
  EXPECT_EQ(again.sweep().state(), pb::Sweep::SUCCEEDED);
  EXPECT_EQ(again.sweep().job_counts().succeeded(), 2);
  const auto jobs = c.jobs_of("sweeps/2");
  ASSERT_EQ(jobs.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    const pb::Job& j = jobs[static_cast<size_t>(k)];
    EXPECT_EQ(j.state(), pb::Job::SUCCEEDED);
    EXPECT_EQ(j.reused_from(), "sweeps/1/jobs/" + std::to_string(k));
    EXPECT_EQ(j.attempt_count(), 0);
    EXPECT_EQ(j.attempts_size(), 0);
    EXPECT_EQ(j.result().file_sha256(), wetbed::sha256_hex(bytes[static_cast<size_t>(k)]));
    EXPECT_DOUBLE_EQ(j.result().numbers().at("restitution"), 0.875);
    std::string back, sha;
    int64_t total = 0;
    ASSERT_TRUE(c.download(j.name(), &back, &total, &sha).ok());
    EXPECT_EQ(back, bytes[static_cast<size_t>(k)]);
    EXPECT_EQ(sha, wetbed::sha256_hex(back));
  }
  EXPECT_EQ(c.get_job("sweeps/1/jobs/0").reused_from(), "");
  pb::LeaseJobResponse none;
  ASSERT_TRUE(c.lease(&none).ok());
  EXPECT_FALSE(none.has_lease()) << "a reused job was offered to a worker: " << none.lease().job();

  // no_reuse, or reuse = false in the file: the jobs run.
  pb::SubmitSweepRequest req;
  req.set_sweep_toml(kTiny);
  req.set_no_reuse(true);
  req.set_validate_only(true);
  pb::SubmitSweepResponse checked;
  ASSERT_TRUE(c.sweeps->SubmitSweep(c.as_client().get(), req, &checked).ok());
  EXPECT_FALSE(checked.sweep().reuse());
  req.set_validate_only(false);
  pb::SubmitSweepResponse flagged;
  ASSERT_TRUE(c.sweeps->SubmitSweep(c.as_client().get(), req, &flagged).ok());
  EXPECT_EQ(flagged.sweep().name(), "sweeps/3");
  EXPECT_FALSE(flagged.sweep().reuse());
  EXPECT_EQ(flagged.sweep().job_counts().queued(), 2);
  const pb::Sweep off = c.submit_ok(std::string("reuse = false\n") + kTiny);
  EXPECT_FALSE(off.reuse());
  EXPECT_FALSE(off.spec().reuse());
  EXPECT_EQ(off.job_counts().queued(), 2);
  // One scene key changed: another hash, nothing reused.
  std::string sliding = kTiny;
  sliding.insert(sliding.find("[sweep]"), "tangential_speed = 0.05\n");
  const pb::Sweep other = c.submit_ok(sliding);
  EXPECT_EQ(other.job_counts().queued(), 2);
  pb::LeaseJobResponse l;
  ASSERT_TRUE(c.lease(&l).ok());
  EXPECT_EQ(l.lease().job(), "sweeps/3/jobs/0");
  // A request id first used with reuse is refused with no_reuse.
  ASSERT_TRUE(c.submit(kTiny, &again, "req-x").ok());
  pb::SubmitSweepRequest same_id;
  same_id.set_sweep_toml(kTiny);
  same_id.set_request_id("req-x");
  same_id.set_no_reuse(true);
  expect_status(c.sweeps->SubmitSweep(c.as_client().get(), same_id, &again), grpc::StatusCode::INVALID_ARGUMENT,
                {"request_id 'req-x'", "no_reuse"});
}

// Two identical sweeps submitted at once and workers asking at once: each
// scene runs once. The twins of running jobs are not leased, and take the
// results when those jobs complete.
TEST(Server, IdenticalSweepsSubmittedAndLeasedAtOnceRunEachSceneOnce) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  {
    std::vector<std::thread> submitters;
    for (int k = 0; k < 2; ++k) submitters.emplace_back([&] { c.submit_ok(kTiny); });
    for (auto& t : submitters) t.join();
  }
  ASSERT_EQ(c.sweep_count(), 2);
  constexpr int kWorkers = 4;
  std::vector<pb::LeaseJobResponse> got(kWorkers);
  std::vector<grpc::Status> st(kWorkers);
  {
    std::vector<std::thread> workers;
    for (int k = 0; k < kWorkers; ++k)
      workers.emplace_back([&, k] { st[k] = c.lease(&got[k], 0, "worker-" + std::to_string(k)); });
    for (auto& t : workers) t.join();
  }
  std::vector<pb::LeaseJobResponse> leased;
  for (int k = 0; k < kWorkers; ++k) {
    ASSERT_TRUE(st[k].ok()) << st[k].error_message();
    if (got[k].has_lease()) leased.push_back(got[k]);
  }
  ASSERT_EQ(leased.size(), 2u) << "a scene was leased twice";
  EXPECT_NE(leased[0].job().scene_hash(), leased[1].job().scene_hash());
  for (const auto& l : leased) EXPECT_EQ(l.lease().job().rfind("sweeps/1/jobs/", 0), 0u) << l.lease().job();
  for (const auto& j : c.jobs_of("sweeps/2")) EXPECT_EQ(j.state(), pb::Job::QUEUED) << j.name();

  for (const auto& l : leased) {
    const std::string bytes = fake_result('t');
    pb::UploadResultResponse up;
    ASSERT_TRUE(c.upload(l.lease().lease_id(), l.lease().job(), bytes, &up).ok());
    pb::Job done;
    ASSERT_TRUE(c.complete(l.lease().lease_id(), l.lease().job(), bytes, &done, l.job().scene_hash()).ok());
  }
  const auto twins = c.jobs_of("sweeps/2");
  ASSERT_EQ(twins.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    const pb::Job& j = twins[static_cast<size_t>(k)];
    EXPECT_EQ(j.state(), pb::Job::SUCCEEDED) << j.name();
    EXPECT_EQ(j.reused_from(), "sweeps/1/jobs/" + std::to_string(k));
    EXPECT_EQ(j.attempt_count(), 0);
    EXPECT_EQ(j.attempts_size(), 0);
  }
  pb::LeaseJobResponse none;
  ASSERT_TRUE(c.lease(&none).ok());
  EXPECT_FALSE(none.has_lease()) << none.lease().job();
}

// A job whose hash matches an unfinished job's checkpoint starts from it:
// the first lease carries it, the server keeps a file of the job's own (a
// hard link), and either job's checkpoint can go without the other's.
TEST(Server, AJobWithTheHashOfAFailedJobResumesFromItsCheckpoint) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  const std::string toml = "name = \"ck\"\n[scene]\npreset = \"binary-collision\"\n";
  c.submit_ok(toml);
  pb::LeaseJobResponse a;
  ASSERT_TRUE(c.lease(&a, 0, "worker-a").ok());
  const std::string ck = fake_result('k', 6000);
  ASSERT_TRUE(c.upload_checkpoint(a.lease().lease_id(), a.lease().job(), ck, 0.002).ok());
  pb::FailJobRequest fj;
  fj.set_lease_id(a.lease().lease_id());
  fj.set_job(a.lease().job());
  fj.set_reason("lease expired 3 times (max_attempts 3)");
  fj.set_retryable(false);
  pb::Job failed;
  ASSERT_TRUE(c.workers->FailJob(c.as_worker().get(), fj, &failed).ok());
  EXPECT_EQ(failed.state(), pb::Job::FAILED);
  EXPECT_DOUBLE_EQ(failed.checkpoint_simulated_time_s(), 0.002);

  // Without reuse: from t = 0.
  pb::SubmitSweepRequest req;
  req.set_sweep_toml(toml);
  req.set_no_reuse(true);
  pb::SubmitSweepResponse plain;
  ASSERT_TRUE(c.sweeps->SubmitSweep(c.as_client().get(), req, &plain).ok());
  pb::LeaseJobResponse p;
  ASSERT_TRUE(c.lease(&p, 0, "worker-p").ok());
  EXPECT_EQ(p.lease().job(), "sweeps/2/jobs/0");
  EXPECT_FALSE(p.lease().has_checkpoint());
  fj.set_lease_id(p.lease().lease_id());
  fj.set_job(p.lease().job());
  ASSERT_TRUE(c.workers->FailJob(c.as_worker().get(), fj, &failed).ok());

  const pb::Sweep fresh = c.submit_ok(toml);
  EXPECT_EQ(fresh.job_counts().queued(), 1);
  pb::LeaseJobResponse b;
  ASSERT_TRUE(c.lease(&b, 0, "worker-b").ok());
  ASSERT_EQ(b.lease().job(), "sweeps/3/jobs/0");
  ASSERT_TRUE(b.lease().has_checkpoint());
  EXPECT_DOUBLE_EQ(b.lease().checkpoint().simulated_time_s(), 0.002);
  EXPECT_EQ(b.lease().checkpoint().size_bytes(), static_cast<int64_t>(ck.size()));
  EXPECT_EQ(b.lease().checkpoint().sha256(), wetbed::sha256_hex(ck));
  EXPECT_EQ(b.job().checkpoint_from(), "sweeps/1/jobs/0");
  ASSERT_EQ(b.job().attempts_size(), 1);
  EXPECT_TRUE(b.job().attempts(0).resumed_from_checkpoint());
  EXPECT_DOUBLE_EQ(b.job().attempts(0).start_simulated_time_s(), 0.002);
  std::string got, sha;
  int64_t total = 0;
  double t = 0;
  ASSERT_TRUE(c.download_checkpoint(b.lease().lease_id(), b.lease().job(), &got, &total, &sha, &t).ok());
  EXPECT_EQ(got, ck);
  const auto files_in = [&](const std::string& sweep) {
    std::vector<fs::path> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(data / "checkpoints" / sweep, ec)) out.push_back(e.path());
    return out;
  };
  ASSERT_EQ(files_in("3").size(), 1u);
  ASSERT_EQ(files_in("1").size(), 1u);
  EXPECT_EQ(fs::hard_link_count(files_in("1")[0]), 2u);

  // The new job's own checkpoint replaces its file; the failed job's stays.
  const std::string ck2 = fake_result('l', 6500);
  ASSERT_TRUE(c.upload_checkpoint(b.lease().lease_id(), b.lease().job(), ck2, 0.003).ok());
  ASSERT_EQ(files_in("3").size(), 1u);
  EXPECT_EQ(slurp(files_in("3")[0]), ck2);
  ASSERT_EQ(files_in("1").size(), 1u);
  EXPECT_EQ(slurp(files_in("1")[0]), ck);
  const std::string result = fake_result('r', 3000);
  pb::UploadResultResponse up;
  ASSERT_TRUE(c.upload(b.lease().lease_id(), b.lease().job(), result, &up).ok());
  pb::Job done;
  ASSERT_TRUE(c.complete(b.lease().lease_id(), b.lease().job(), result, &done, b.job().scene_hash()).ok());
  ASSERT_EQ(files_in("3").size(), 1u) << "a succeeded job keeps its latest checkpoint";
  EXPECT_EQ(slurp(files_in("3")[0]), ck2);
  EXPECT_EQ(c.get_job("sweeps/3/jobs/0").checkpoint_from(), "sweeps/1/jobs/0");
  // The failed job, retried, now takes the result instead of running.
  pb::RetryJobRequest rj;
  rj.set_name("sweeps/1/jobs/0");
  ASSERT_TRUE(c.sweeps->RetryJob(c.as_client().get(), rj, &done).ok());
  pb::LeaseJobResponse none;
  ASSERT_TRUE(c.lease(&none).ok());
  EXPECT_FALSE(none.has_lease()) << none.lease().job();
  const pb::Job retried = c.get_job("sweeps/1/jobs/0");
  EXPECT_EQ(retried.state(), pb::Job::SUCCEEDED);
  EXPECT_EQ(retried.reused_from(), "sweeps/3/jobs/0");
  EXPECT_TRUE(files_in("1").empty()) << "the checkpoint of a job that took a result stayed";
  std::string back;
  ASSERT_TRUE(c.download("sweeps/1/jobs/0", &back, &total, &sha).ok());
  EXPECT_EQ(back, result);
}

// start_from (issue 24): every job of the sweep branches from the named
// job's latest checkpoint. The server refuses a job that does not exist,
// one without a checkpoint and a physical key that differs (named with both
// values); an accepted job has its own link of the checkpoint, the branched
// scene_hash, and its lease says where it starts from.
TEST(Server, AStartFromSweepBranchesFromTheNamedJobsCheckpoint) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  const std::string scene =
      "preset = \"fluidized\"\ncell_size = 4.4515e-4\nNx = 6\nNy = 24\nNz = 6\nphi = 0.05\nt_end = 0.002\n"
      "output_every = 100\n";
  c.submit_ok("name = \"base\"\n[scene]\n" + scene);
  pb::LeaseJobResponse a;
  ASSERT_TRUE(c.lease(&a, 0, "worker-a").ok());
  ASSERT_EQ(a.lease().job(), "sweeps/1/jobs/0");
  const auto branch = [&](const std::string& from, const std::string& extra) {
    return "name = \"branch\"\nstart_from = \"" + from + "\"\n[scene]\n" + scene + extra;
  };
  pb::SubmitSweepResponse resp;
  expect_status(c.submit(branch("sweeps/1/jobs/0", "dt_p = 5e-7\n"), &resp), grpc::StatusCode::FAILED_PRECONDITION,
                {"tiny.toml:2: start_from = \"sweeps/1/jobs/0\"", "has no checkpoint", "LEASED"});
  // A real checkpoint of the job's scene, uploaded by its worker.
  std::ofstream(dir.path() / "job.toml") << a.job().scene_toml();
  const fs::path ck_path = dir.path() / "ck.h5";
  ASSERT_EQ(std::system((std::string(WETBED_WORKER) + " run " + (dir.path() / "job.toml").string() + " --out " +
                         (dir.path() / "x.h5").string() + " --checkpoint " + ck_path.string() +
                         " --stop-after-gas-steps 20 --quiet > /dev/null 2>&1")
                            .c_str()) >> 8,
            6);
  const std::string ck = slurp(ck_path);
  ASSERT_TRUE(c.upload_checkpoint(a.lease().lease_id(), a.lease().job(), ck, 0.0002).ok());

  expect_status(c.submit(branch("sweeps/9/jobs/0", ""), &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"start_from = \"sweeps/9/jobs/0\"", "9"});
  expect_status(c.submit(branch("sweeps/1/jobs/0", "mu_pp = 0.3\n"), &resp), grpc::StatusCode::INVALID_ARGUMENT,
                {"start_from = \"sweeps/1/jobs/0\"", "job 0", "'mu_pp' = 0.3 here, 0.5 in the checkpoint"});
  EXPECT_EQ(c.sweep_count(), 1);

  const pb::Sweep s = c.submit_ok(branch("sweeps/1/jobs/0", "dt_p = 5e-7\n"));
  EXPECT_EQ(s.spec().start_from(), "sweeps/1/jobs/0");
  const pb::Job job = c.get_job("sweeps/2/jobs/0");
  EXPECT_EQ(job.start_from(), "sweeps/1/jobs/0");
  EXPECT_EQ(job.checkpoint_from(), "sweeps/1/jobs/0");
  const wetbed::BranchPoint at = wetbed::branch_point(wetbed::read_checkpoint(ck_path.string()));
  EXPECT_NEAR(at.time_s, 0.0002, 1e-15);
  EXPECT_EQ(at.run_hash, a.job().scene_hash());
  EXPECT_EQ(job.scene_hash(), wetbed::branched_scene_hash(job.scene_toml(), at));
  EXPECT_NE(job.scene_hash(), a.job().scene_hash());
  EXPECT_DOUBLE_EQ(job.checkpoint_simulated_time_s(), at.time_s);
  // No staging file is left; the job has a link of its own.
  for (const auto& e : fs::recursive_directory_iterator(data / "checkpoints"))
    EXPECT_EQ(e.path().filename().string().find("start-from-"), std::string::npos) << e.path();
  pb::LeaseJobResponse b;
  ASSERT_TRUE(c.lease(&b, 0, "worker-b").ok());
  ASSERT_EQ(b.lease().job(), "sweeps/2/jobs/0");
  EXPECT_EQ(b.lease().start_from(), "sweeps/1/jobs/0");
  ASSERT_TRUE(b.lease().has_checkpoint());
  std::string got, sha;
  int64_t total = 0;
  double t = 0;
  ASSERT_TRUE(c.download_checkpoint(b.lease().lease_id(), b.lease().job(), &got, &total, &sha, &t).ok());
  EXPECT_EQ(got, ck);
  // The source job's checkpoint is untouched by the branch's.
  std::string own;
  ASSERT_TRUE(c.download_checkpoint(a.lease().lease_id(), a.lease().job(), &own, &total, &sha, &t).ok());
  EXPECT_EQ(own, ck);
}

// Issue 24: a succeeded job keeps its latest checkpoint, so a sweep can
// branch from a finished reference run, or from a job that took its result
// (the branch point is the same); one that never checkpointed is refused,
// saying why.
TEST(Server, ASweepBranchesFromASucceededJobOrFromAJobThatTookItsResult) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  START_SERVER(server, data);
  Client c(server, data);
  const std::string scene =
      "preset = \"fluidized\"\ncell_size = 4.4515e-4\nNx = 6\nNy = 24\nNz = 6\nphi = 0.05\nt_end = 0.002\n"
      "output_every = 100\n";
  c.submit_ok("name = \"base\"\n[scene]\n" + scene);
  pb::LeaseJobResponse a;
  ASSERT_TRUE(c.lease(&a, 0, "worker-a").ok());
  ASSERT_EQ(a.lease().job(), "sweeps/1/jobs/0");
  std::ofstream(dir.path() / "job.toml") << a.job().scene_toml();
  const fs::path ck_path = dir.path() / "ck.h5";
  ASSERT_EQ(std::system((std::string(WETBED_WORKER) + " run " + (dir.path() / "job.toml").string() + " --out " +
                         (dir.path() / "x.h5").string() + " --checkpoint " + ck_path.string() +
                         " --stop-after-gas-steps 20 --quiet > /dev/null 2>&1")
                            .c_str()) >> 8,
            6);
  const std::string ck = slurp(ck_path);
  ASSERT_TRUE(c.upload_checkpoint(a.lease().lease_id(), a.lease().job(), ck, 0.0002).ok());
  const std::string result = fake_result('r', 3000);
  pb::UploadResultResponse up;
  ASSERT_TRUE(c.upload(a.lease().lease_id(), a.lease().job(), result, &up).ok());
  pb::Job done;
  ASSERT_TRUE(c.complete(a.lease().lease_id(), a.lease().job(), result, &done, a.job().scene_hash()).ok());
  ASSERT_EQ(done.state(), pb::Job::SUCCEEDED);
  // The same sweep again takes the result: sweeps/2/jobs/0 ran nothing.
  c.submit_ok("name = \"again\"\n[scene]\n" + scene);
  ASSERT_EQ(c.get_job("sweeps/2/jobs/0").reused_from(), "sweeps/1/jobs/0");
  EXPECT_FALSE(c.get_job("sweeps/2/jobs/0").has_checkpoint_simulated_time_s());

  const auto branch = [&](const std::string& from, const std::string& name) {
    return "name = \"" + name + "\"\nreuse = false\nstart_from = \"" + from + "\"\n[scene]\n" + scene +
           "dt_p = 5e-7\n";
  };
  c.submit_ok(branch("sweeps/1/jobs/0", "from-done"));
  c.submit_ok(branch("sweeps/2/jobs/0", "from-reused"));
  const wetbed::BranchPoint at = wetbed::branch_point(wetbed::read_checkpoint(ck_path.string()));
  for (const std::string sweep : {"3", "4"}) {
    const pb::Job job = c.get_job("sweeps/" + sweep + "/jobs/0");
    EXPECT_EQ(job.state(), pb::Job::QUEUED) << sweep;
    EXPECT_EQ(job.start_from(), sweep == "3" ? "sweeps/1/jobs/0" : "sweeps/2/jobs/0");
    EXPECT_EQ(job.scene_hash(), wetbed::branched_scene_hash(job.scene_toml(), at)) << sweep;
    EXPECT_DOUBLE_EQ(job.checkpoint_simulated_time_s(), at.time_s);
  }
  pb::LeaseJobResponse b;
  ASSERT_TRUE(c.lease(&b, 0, "worker-b").ok());
  ASSERT_EQ(b.lease().job(), "sweeps/3/jobs/0");
  EXPECT_EQ(b.lease().start_from(), "sweeps/1/jobs/0");
  std::string got, sha;
  int64_t total = 0;
  double t = 0;
  ASSERT_TRUE(c.download_checkpoint(b.lease().lease_id(), b.lease().job(), &got, &total, &sha, &t).ok());
  EXPECT_EQ(got, ck);

  // A succeeded job that uploaded no checkpoint: refused, saying why.
  c.submit_ok("name = \"short\"\npriority = 10\n[scene]\n" + scene + "seed = 2\n");
  pb::LeaseJobResponse s;
  ASSERT_TRUE(c.lease(&s, 0, "worker-c").ok());
  ASSERT_EQ(s.lease().job(), "sweeps/5/jobs/0");
  ASSERT_TRUE(c.upload(s.lease().lease_id(), s.lease().job(), result, &up).ok());
  ASSERT_TRUE(c.complete(s.lease().lease_id(), s.lease().job(), result, &done, s.job().scene_hash()).ok());
  pb::SubmitSweepResponse resp;
  expect_status(c.submit(branch("sweeps/5/jobs/0", "from-short"), &resp), grpc::StatusCode::FAILED_PRECONDITION,
                {"start_from = \"sweeps/5/jobs/0\"", "has no checkpoint", "SUCCEEDED", "checkpoint_every"});
}

TEST(Server, LeaseJobWaitsForAJobAndReturnsEmptyWhenNoneComes) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  pb::LeaseJobResponse resp;
  auto t0 = Clock::now();
  ASSERT_TRUE(c.lease(&resp, 0).ok());
  EXPECT_FALSE(resp.has_lease());
  ASSERT_TRUE(c.lease(&resp, 1).ok());
  double waited = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_FALSE(resp.has_lease());
  EXPECT_FALSE(resp.has_job());
  EXPECT_GE(waited, 0.95);
  EXPECT_LT(waited, 3.0);
  expect_status(c.lease(&resp, 61), grpc::StatusCode::INVALID_ARGUMENT, {"wait_seconds"});

  // A job submitted during the wait is handed out at once.
  std::thread submitter([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    Client(server, dir.path() / "data").submit_ok(kTiny);
  });
  t0 = Clock::now();
  const grpc::Status st = c.lease(&resp, 10);
  waited = std::chrono::duration<double>(Clock::now() - t0).count();
  submitter.join();
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_TRUE(resp.has_lease());
  EXPECT_LT(waited, 3.0);
}

// Issue 25: scenes that cannot fit. A job above --max-job-memory refuses its
// sweep at submission (validate_only too), naming the job, its estimate and
// the limit; a stored job carries its estimate; a worker that gives its
// memory is leased only jobs that fit.
TEST(Server, AJobAboveMaxJobMemoryIsRefusedAndAWorkerGetsOnlyJobsThatFit) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data", {"--max-job-memory", "100M"});
  Client c(server, dir.path() / "data");
  const std::string big = "name = \"big\"\n[scene]\npreset = \"fluidized\"\n[sweep]\nphi = [0.05, 0.3]\n";
  pb::SubmitSweepResponse resp;
  expect_status(c.submit(big, &resp), grpc::StatusCode::RESOURCE_EXHAUSTED,
                {"tiny.toml:", "job 0 (sweep point 0 (phi = 0.05)) needs 64,150 particles, 23,328 cells, about",
                 "more than the server's limit of 100 MiB (104857600 bytes, wetbed-server --max-job-memory)"});
  pb::SubmitSweepRequest vreq;
  vreq.set_sweep_toml(big);
  vreq.set_validate_only(true);
  expect_status(c.sweeps->SubmitSweep(c.as_client().get(), vreq, &resp), grpc::StatusCode::RESOURCE_EXHAUSTED,
                {"--max-job-memory"});
  EXPECT_EQ(c.sweep_count(), 0);

  // Small boxes fit; each job reports its estimate.
  const pb::Sweep sweep = c.submit_ok(
      "name = \"small\"\npriority = 1\n[scene]\npreset = \"fluidized\"\nNx = 6\nNy = 6\nNz = 6\n"
      "Lx = 0.006\nLy = 0.006\nLz = 0.006\n[sweep]\nphi = [0.3, 0.05]\n");
  const std::vector<pb::Job> jobs = c.jobs_of(sweep.name());
  ASSERT_EQ(jobs.size(), 2u);
  for (const pb::Job& j : jobs) {
    ASSERT_TRUE(j.has_resource_estimate()) << j.name();
    const wetbed::ResourceEstimate e = wetbed::estimate_resources(wetbed::parse_scene(j.scene_toml()));
    EXPECT_EQ(j.resource_estimate().particles(), e.particles);
    EXPECT_EQ(j.resource_estimate().cells(), 216);
    EXPECT_EQ(j.resource_estimate().memory_bytes(), e.bytes);
  }
  const int64_t need0 = jobs[0].resource_estimate().memory_bytes(), need1 = jobs[1].resource_estimate().memory_bytes();
  ASSERT_GT(need0, need1);
  // A worker with room for the second job only is passed the first: no attempt is spent on it.
  const auto lease_as = [&](int64_t max_memory, pb::LeaseJobResponse* out) {
    pb::LeaseJobRequest req;
    req.mutable_worker()->set_worker_id("small-worker");
    req.mutable_worker()->set_max_memory_bytes(max_memory);
    return c.workers->LeaseJob(c.as_worker().get(), req, out);
  };
  pb::LeaseJobResponse l;
  ASSERT_TRUE(lease_as(need1 - 1, &l).ok());
  EXPECT_FALSE(l.has_lease());
  ASSERT_TRUE(lease_as(need1, &l).ok());
  ASSERT_TRUE(l.has_lease());
  EXPECT_EQ(l.lease().job(), jobs[1].name());
  EXPECT_EQ(c.get_job(jobs[0].name()).attempt_count(), 0);
  pb::LeaseJobResponse l2;
  expect_status(lease_as(-1, &l2), grpc::StatusCode::INVALID_ARGUMENT, {"worker.max_memory_bytes = -1"});
  ASSERT_TRUE(c.lease(&l2).ok());  // no limit given: any job
  ASSERT_TRUE(l2.has_lease());
  EXPECT_EQ(l2.lease().job(), jobs[0].name());
}

TEST(Server, MaxJobMemoryNeedsASize) {
  TempDir dir;
  ServerProcess server(dir.path() / "data", {"--max-job-memory", "lots"});
  // (Its usage text, printed after the message, quotes the ready line.)
  EXPECT_NE(server.log().find("--max-job-memory = 'lots' is not a size"), std::string::npos) << server.log();
}

TEST(Server, AKilledServerRestartsWithEverySweepAndResultItAcknowledged) {
  TempDir dir;
  const fs::path data = dir.path() / "data";
  const std::string bytes = fake_result('k', 7000);
  std::string client_token;
  {
    START_SERVER(server, data);
    Client c(server, data);
    client_token = c.client_token;
    c.submit_ok(kTiny, "req-k");
    pb::LeaseJobResponse lease;
    ASSERT_TRUE(c.lease(&lease).ok());
    pb::UploadResultResponse up;
    ASSERT_TRUE(c.upload(lease.lease().lease_id(), lease.lease().job(), bytes, &up).ok());
    pb::Job done;
    ASSERT_TRUE(c.complete(lease.lease().lease_id(), lease.lease().job(), bytes, &done).ok());
    // The second job leased and uploaded, not completed, when the server dies.
    ASSERT_TRUE(c.lease(&lease).ok());
    ASSERT_TRUE(c.upload(lease.lease().lease_id(), lease.lease().job(), fake_result('z'), &up).ok());
    server.kill9();
    START_SERVER(again, data);
    Client d(again, data);
    EXPECT_EQ(d.client_token, client_token);  // the tokens are kept
    EXPECT_EQ(d.sweep_count(), 1);
    pb::SubmitSweepResponse resp;
    ASSERT_TRUE(d.submit(kTiny, &resp, "req-k").ok());  // the request id is remembered
    EXPECT_TRUE(resp.duplicate_request());
    EXPECT_EQ(resp.sweep().job_counts().succeeded(), 1);
    EXPECT_EQ(resp.sweep().job_counts().leased() + resp.sweep().job_counts().running(), 1);
    const pb::Job got = d.get_job("sweeps/1/jobs/0");
    EXPECT_EQ(got.state(), pb::Job::SUCCEEDED);
    EXPECT_DOUBLE_EQ(got.result().numbers().at("restitution"), 0.875);
    std::string back, sha;
    int64_t total = 0;
    ASSERT_TRUE(d.download("sweeps/1/jobs/0", &back, &total, &sha).ok());
    EXPECT_EQ(back, bytes);
    EXPECT_EQ(sha, wetbed::sha256_hex(bytes));
    // The worker that uploaded before the crash can still complete (the
    // server hashes the staged file again).
    ASSERT_TRUE(d.complete(lease.lease().lease_id(), lease.lease().job(), fake_result('z'), &done).ok());
    EXPECT_EQ(done.state(), pb::Job::SUCCEEDED);
    EXPECT_EQ(again.terminate(), 0) << again.log();  // SIGTERM: a clean exit
    EXPECT_NE(again.log().find("shutting down"), std::string::npos);
  }
}

TEST(Server, TheHealthServiceAnswersServingWithoutAToken) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  auto health = grpc::health::v1::Health::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  for (const char* service : {"", "wetbed.v1.SweepService", "wetbed.v1.WorkerService"}) {
    grpc::health::v1::HealthCheckRequest req;
    req.set_service(service);
    grpc::health::v1::HealthCheckResponse resp;
    auto ctx = Client::ctx(std::nullopt);
    const grpc::Status st = health->Check(ctx.get(), req, &resp);
    ASSERT_TRUE(st.ok()) << service << ": " << st.error_message();
    EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING) << service;
  }
  grpc::health::v1::HealthCheckRequest req;
  req.set_service("no.such.Service");
  grpc::health::v1::HealthCheckResponse resp;
  auto ctx = Client::ctx(std::nullopt);
  EXPECT_EQ(health->Check(ctx.get(), req, &resp).error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST(Server, ReflectionListsTheWetbedServices) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  // grpc.reflection.v1alpha by hand: ServerReflectionRequest{list_services: ""}
  // is field 7 (length-delimited, empty): bytes 0x3a 0x00. The answer names
  // the services as plain strings.
  auto channel = grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials());
  grpc::GenericStub stub(channel);
  grpc::CompletionQueue cq;
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  auto call = stub.PrepareCall(&ctx, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
  void* tag = nullptr;
  bool ok = false;
  const auto step = [&](intptr_t want) {
    EXPECT_TRUE(cq.Next(&tag, &ok));
    EXPECT_EQ(reinterpret_cast<intptr_t>(tag), want);
    return ok;
  };
  call->StartCall(reinterpret_cast<void*>(1));
  ASSERT_TRUE(step(1));
  const char request[] = {0x3a, 0x00};
  grpc::Slice slice(request, sizeof request);
  grpc::ByteBuffer out(&slice, 1);
  call->Write(out, reinterpret_cast<void*>(2));
  ASSERT_TRUE(step(2));
  call->WritesDone(reinterpret_cast<void*>(3));
  ASSERT_TRUE(step(3));
  std::string answer;
  for (;;) {
    grpc::ByteBuffer in;
    call->Read(&in, reinterpret_cast<void*>(4));
    if (!step(4)) break;
    std::vector<grpc::Slice> slices;
    ASSERT_TRUE(in.Dump(&slices).ok());
    for (const auto& s : slices) answer.append(reinterpret_cast<const char*>(s.begin()), s.size());
  }
  grpc::Status st;
  call->Finish(&st, reinterpret_cast<void*>(5));
  step(5);
  EXPECT_TRUE(st.ok()) << st.error_message();
  EXPECT_NE(answer.find("wetbed.v1.SweepService"), std::string::npos);
  EXPECT_NE(answer.find("wetbed.v1.WorkerService"), std::string::npos);
  EXPECT_NE(answer.find("grpc.health.v1.Health"), std::string::npos);
}

TEST(Server, SigtermEndsALongPollAndExitsCleanly) {
  TempDir dir;
  START_SERVER(server, dir.path() / "data");
  Client c(server, dir.path() / "data");
  grpc::Status st;
  pb::LeaseJobResponse resp;
  std::thread poller([&] { st = c.lease(&resp, 30); });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto t0 = Clock::now();
  EXPECT_EQ(server.terminate(), 0) << server.log();
  poller.join();
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 3.0);
  EXPECT_TRUE(st.ok() || st.error_code() == grpc::StatusCode::UNAVAILABLE) << st.error_message();
  EXPECT_FALSE(resp.has_lease());
}

// ---- the server's pieces, without a process -----------------------------------------

TEST(ServerParts, StreamedSha256MatchesTheOneShotDigestAtEveryBlockBoundary) {
  for (size_t n : {0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 128, 1000, 4097}) {
    const std::string bytes = fake_result('s', n);
    for (size_t chunk : {1, 7, 64, 100, 5000}) {
      wetbed::Sha256Stream h;
      for (size_t at = 0; at < n; at += chunk) h.update(bytes.data() + at, std::min(chunk, n - at));
      EXPECT_EQ(h.hex_digest(), wetbed::sha256_hex(bytes)) << n << " bytes in chunks of " << chunk;
    }
  }
  EXPECT_EQ(wetbed::Sha256Stream().hex_digest(), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_TRUE(wetbed::is_sha256_hex(wetbed::sha256_hex("x")));
  EXPECT_FALSE(wetbed::is_sha256_hex(std::string(64, 'A')));
}

namespace server_core {
using wetbed::server::Config;
using wetbed::server::Core;
using wetbed::JobState;
using wetbed::Store;
using wetbed::WorkerInfo;
constexpr int64_t kNow = 1'700'000'000'000;

Config config_at(const fs::path& data) {
  Config c;
  c.data_dir = data;
  return c;
}

Store store_with_jobs(const fs::path& data, int jobs) {
  Store s = Store::open(data);
  std::string toml = "name = \"parts\"\n[scene]\npreset = \"binary-collision\"\n[sweep]\nnormal_speed = [";
  for (int i = 0; i < jobs; ++i) toml += (i ? ", " : "") + std::to_string(i + 1) + ".0";
  toml += "]\n";
  EXPECT_EQ(submit_sweep_file(s, "", toml, "parts", 100, kNow).job_count, jobs);
  return s;
}

// The next queued job, leased by worker "w".
std::optional<wetbed::Lease> lease_one(Store& s, int64_t now, int64_t lease_ms) {
  WorkerInfo w;
  w.worker = "w";
  return s.lease_job(w, now, lease_ms);
}
}  // namespace server_core

// A LeaseJob whose answer cannot be built gives the lease back at once: the
// job is queued again and the attempt does not count (it would otherwise
// expire with the lease, as an attempt).
TEST(ServerParts, ALeaseWhoseAnswerFailsGoesBackWithoutCountingAnAttempt) {
  using namespace server_core;
  TempDir dir;
  Core core(config_at(dir.path()), store_with_jobs(dir.path(), 1));
  const int64_t now = wetbed::server::now_ms();  // the server releases at its clock's time
  const auto lease = lease_one(core.store(), now, 60'000);
  ASSERT_TRUE(lease);
  EXPECT_THROW(core.answer_lease_or_release(lease->lease_id, [] { throw std::runtime_error("no memory"); }),
               std::runtime_error);
  const auto job = core.store().get_job_at(lease->job.sweep_id, lease->job.index);
  EXPECT_EQ(job.state, JobState::Queued);
  EXPECT_EQ(job.attempts, 0);
  const auto attempts = core.store().list_attempts(job.id);
  ASSERT_EQ(attempts.size(), 1u);
  EXPECT_EQ(attempts[0].outcome, "released");
  EXPECT_NE(attempts[0].message.find("no memory"), std::string::npos) << attempts[0].message;
  // An answer that is built keeps its lease.
  const auto again = lease_one(core.store(), wetbed::server::now_ms(), 60'000);
  ASSERT_TRUE(again);
  core.answer_lease_or_release(again->lease_id, [] {});
  EXPECT_EQ(core.store().get_job_at(again->job.sweep_id, again->job.index).state, JobState::Leased);
}

// A job retried many times still fits one message: it carries the log
// tails of its newest attempts up to kMaxJobLogBytes, and the sizes of all.
TEST(ServerParts, AJobMessageCarriesTheNewestLogsUpToItsBudget) {
  wetbed::JobRecord j;
  j.sweep_id = 1;
  std::vector<wetbed::AttemptRecord> attempts(20);
  for (size_t k = 0; k < attempts.size(); ++k) {
    attempts[k].number = static_cast<int64_t>(k + 1);
    attempts[k].log_tail = std::string(k == 5 ? 0 : 65536, static_cast<char>('a' + k));
    attempts[k].log_tail_bytes = static_cast<int64_t>(attempts[k].log_tail.size());
  }
  const pb::Job full = wetbed::server::to_job(j, pb::JOB_VIEW_FULL, attempts);
  ASSERT_EQ(full.attempts_size(), 20);
  size_t carried = 0;
  for (int k = 0; k < 20; ++k) {
    const pb::Attempt& at = full.attempts(k);
    EXPECT_EQ(at.log_tail_bytes(), k == 5 ? 0 : 65536) << k;
    // 16 x 64 KiB = 1 MiB: the newest 16 logs, attempts 4 to 20 (the 6th has
    // none), not those of attempts 1 to 3.
    EXPECT_EQ(at.log_tail().empty(), k < 3 || k == 5) << k;
    if (!at.log_tail().empty()) EXPECT_EQ(at.log_tail(), attempts[static_cast<size_t>(k)].log_tail) << k;
    carried += at.log_tail().size();
  }
  EXPECT_EQ(carried, wetbed::server::kMaxJobLogBytes);
  EXPECT_EQ(wetbed::server::to_job(j, pb::JOB_VIEW_BASIC, attempts).attempts_size(), 0);
}

// At start the server deletes staged uploads whose lease is not the job's
// current one (a server stopped before their lease ended left them), and
// keeps the current lease's upload and every finished result.
TEST(ServerParts, StartingDeletesStagedUploadsOfLeasesThatAreNotCurrent) {
  using namespace server_core;
  TempDir dir;
  std::string current;
  {
    Store s = store_with_jobs(dir.path(), 2);
    const auto lease = lease_one(s, kNow, 60'000);
    ASSERT_TRUE(lease);
    ASSERT_EQ(lease->job.index, 0);
    current = lease->lease_id;
  }
  const fs::path results = dir.path() / "results" / "1";
  fs::create_directories(results);
  const std::vector<std::string> kept = {"0.lease-" + current + ".h5", "1.h5", "notes.txt"};
  const std::vector<std::string> gone = {"0.lease-0123456789abcdef0123456789abcdef.h5",
                                         "1.lease-" + current + ".h5", "7.lease-" + current + ".h5"};
  for (const auto& f : kept) std::ofstream(results / f) << "x";
  for (const auto& f : gone) std::ofstream(results / f) << "x";
  Core core(config_at(dir.path()), Store::open(dir.path()));
  for (const auto& f : kept) EXPECT_TRUE(fs::exists(results / f)) << f;
  for (const auto& f : gone) EXPECT_FALSE(fs::exists(results / f)) << f;
}

// An expired lease's upload is deleted with the expiry (and forgotten).
TEST(ServerParts, ExpiringALeaseDeletesItsUpload) {
  using namespace server_core;
  TempDir dir;
  Core core(config_at(dir.path()), store_with_jobs(dir.path(), 1));
  const auto lease = lease_one(core.store(), kNow, 1000);
  ASSERT_TRUE(lease);
  const fs::path staged = dir.path() / "results" / "1" / ("0.lease-" + lease->lease_id + ".h5");
  fs::create_directories(staged.parent_path());
  std::ofstream(staged) << "result";
  core.record_upload(lease->lease_id, {1, 0, 6, wetbed::sha256_hex("result")});
  {
    std::lock_guard lock(core.lease_mutex());
    EXPECT_EQ(core.expire_leases_locked(kNow + 999), 0);
    EXPECT_TRUE(fs::exists(staged));
    EXPECT_EQ(core.expire_leases_locked(kNow + 1000), 1);
  }
  EXPECT_FALSE(fs::exists(staged));
  Core::Upload up;
  EXPECT_FALSE(core.find_upload(lease->lease_id, up));
  EXPECT_EQ(core.store().get_job_at(1, 0).state, JobState::Queued);
}

// The solver takes an integer key written as a whole float (Nx = 36.0); the
// sweep's typed spec must carry it too (it was left out, and a resubmitted
// spec ran the default).
TEST(ServerParts, AWholeFloatForAnIntegerKeyIsInTheTypedSpec) {
  const auto spec = wetbed::parse_sweep(
      "name = \"t\"\n[scene]\npreset = \"fluidized\"\nNx = 9.0\nNy = 36\nNz = 9.0\n", "s.toml");
  pb::SweepSpec out;
  wetbed::server::fill_spec(spec, &out);
  ASSERT_TRUE(out.base().has_nx());
  EXPECT_EQ(out.base().nx(), 9);
  EXPECT_EQ(out.base().ny(), 36);
  EXPECT_EQ(out.base().nz(), 9);
}

TEST(ServerParts, ResourceNamesAreCanonical) {
  using wetbed::server::parse_job_name;
  using wetbed::server::parse_sweep_name;
  EXPECT_EQ(parse_sweep_name("sweeps/12", "name"), 12);
  const auto j = parse_job_name("sweeps/3/jobs/0", "name");
  EXPECT_EQ(j.sweep_id, 3);
  EXPECT_EQ(j.index, 0);
  for (const char* bad : {"sweeps/0", "sweeps/+1", "sweeps/1 ", "sweeps/99999999999999999999", "Sweeps/1"})
    EXPECT_THROW(parse_sweep_name(bad, "name"), wetbed::server::RpcError) << bad;
  for (const char* bad : {"sweeps/1/jobs/00", "sweeps/1/jobs/-1", "sweeps//jobs/1", "sweeps/1/jobs/1/"})
    EXPECT_THROW(parse_job_name(bad, "name"), wetbed::server::RpcError) << bad;
  try {
    parse_job_name("x", "header.job");
  } catch (const wetbed::server::RpcError& e) {
    EXPECT_EQ(e.code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(std::string(e.what()).find("header.job 'x'"), std::string::npos) << e.what();
  }
}

TEST(ServerParts, BearerTokensSelectTheRole) {
  using wetbed::Role;
  using wetbed::role_of;
  EXPECT_EQ(role_of("Bearer cc", "cc", "ww"), Role::Client);
  EXPECT_EQ(role_of("bearer ww", "cc", "ww"), Role::Worker);
  EXPECT_EQ(role_of("Bearer  cc ", "cc", "ww"), Role::Client);
  EXPECT_FALSE(role_of("Bearer c", "cc", "ww"));
  EXPECT_FALSE(role_of("Bearer ccc", "cc", "ww"));
  EXPECT_FALSE(role_of("Basic cc", "cc", "ww"));
  EXPECT_FALSE(role_of("cc", "cc", "ww"));
  EXPECT_FALSE(role_of("Bearer ", "cc", "ww"));
  EXPECT_TRUE(wetbed::constant_time_equal("abc", "abc"));
  EXPECT_FALSE(wetbed::constant_time_equal("abc", "abd"));
  EXPECT_FALSE(wetbed::constant_time_equal("abc", "ab"));
  EXPECT_FALSE(wetbed::constant_time_equal("", "a"));
  EXPECT_EQ(wetbed::new_token().size(), 64u);
  EXPECT_NE(wetbed::new_token(), wetbed::new_token());
}

TEST(ServerParts, ASweepSpecBecomesTheSweepFileText) {
  pb::SweepSpec spec;
  spec.set_name("a \"quoted\" name\\");
  spec.set_max_attempts(4);
  pb::Scene* base = spec.mutable_base();
  base->set_preset(pb::PRESET_FLUIDIZED);
  base->set_drag_correction(pb::DRAG_CORRECTION_DRY_FILTERED);  // enum
  base->set_bridges(false);                                    // bool
  base->set_nx(24);                                            // int
  base->mutable_spin_a()->set_y(0.5);                          // Vec3
  base->mutable_spin_a()->set_z(-2);
  base->set_phi(0.1);
  base->set_filter_cells("3 5");
  base->set_drag_law(pb::DRAG_LAW_UNSPECIFIED);  // not given
  pb::SweepAxis* axis = spec.add_axes();
  axis->set_key("Bo");
  axis->mutable_spacing()->set_start(0.25);
  axis->mutable_spacing()->set_stop(1);
  axis->mutable_spacing()->set_count(4);
  pb::SweepAxis* log = spec.add_axes();
  log->set_key("Lambda");
  log->mutable_spacing()->set_kind(pb::Spacing::LOG10);
  log->mutable_spacing()->set_start(-3);
  log->mutable_spacing()->set_stop(-2);
  log->mutable_spacing()->set_count(2);
  spec.set_replicates(2);
  const std::string toml = wetbed::server::sweep_spec_to_toml(spec);
  const std::string want = std::string(wetbed::server::kSpecTomlMarker) +
                           "name = \"a \\\"quoted\\\" name\\\\\"\n"
                           "max_attempts = 4\n"
                           "[scene]\n"
                           "preset = \"fluidized\"\n"
                           "Nx = 24\n"
                           "drag_correction = \"dry-filtered\"\n"
                           "bridges = false\n"
                           "filter_cells = \"3 5\"\n"
                           "spin_a = [0.0, 0.5, -2.0]\n"
                           "phi = 0.10000000000000001\n"
                           "[sweep]\n"
                           "replicates = 2\n"
                           "Bo = { linspace = [0.25, 1.0, 4] }\n"
                           "Lambda = { logspace = [-3.0, -2.0, 2] }\n";
  EXPECT_EQ(toml, want);
  EXPECT_TRUE(wetbed::server::is_spec_toml(toml));
  EXPECT_FALSE(wetbed::server::is_spec_toml(kTiny));

  // Without the key that does not apply to the preset, the sweep parser reads
  // back what the spec says.
  spec.mutable_base()->clear_spin_a();
  const wetbed::SweepSpec read = wetbed::parse_sweep(wetbed::server::sweep_spec_to_toml(spec), "spec");
  EXPECT_EQ(read.name, spec.name());
  EXPECT_EQ(read.max_attempts, 4);
  EXPECT_EQ(read.preset, wetbed::Preset::Fluidized);
  EXPECT_EQ(std::get<std::string>(read.base.at("drag_correction")), "dry-filtered");
  EXPECT_EQ(std::get<bool>(read.base.at("bridges")), false);
  EXPECT_EQ(std::get<int64_t>(read.base.at("Nx")), 24);
  EXPECT_EQ(std::get<double>(read.base.at("phi")), 0.1);
  EXPECT_EQ(read.base.count("drag_law"), 0u);
  ASSERT_EQ(read.axes.size(), 2u);
  EXPECT_EQ(read.axes[0].key, "Bo");
  EXPECT_EQ(std::get<double>(read.axes[0].values[1]), 0.5);
  EXPECT_EQ(std::get<double>(read.axes[1].values[1]), 1e-2);
  EXPECT_EQ(read.replicates, 2);
}

// A typed spec's reuse is the sweep file's top-level reuse (issue 25).
TEST(ServerParts, ATypedSpecsReuseBecomesTheSweepFilesReuseLine) {
  pb::SweepSpec spec;
  spec.set_name("r");
  spec.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  std::string toml = wetbed::server::sweep_spec_to_toml(spec);
  EXPECT_EQ(toml.find("reuse"), std::string::npos) << toml;
  EXPECT_TRUE(wetbed::parse_sweep(toml, "spec").reuse);
  spec.set_reuse(false);
  toml = wetbed::server::sweep_spec_to_toml(spec);
  EXPECT_NE(toml.find("\nreuse = false\n[scene]\n"), std::string::npos) << toml;
  EXPECT_FALSE(wetbed::parse_sweep(toml, "spec").reuse);
  spec.set_reuse(true);
  EXPECT_TRUE(wetbed::parse_sweep(wetbed::server::sweep_spec_to_toml(spec), "spec").reuse);
}

TEST(ServerParts, EverySceneFieldIsASceneKeyOfTheSweepFile) {
  // Reflection covers every field of Scene: each one set alone gives its line.
  using FD = google::protobuf::FieldDescriptor;
  const google::protobuf::Descriptor* d = pb::Scene::descriptor();
  ASSERT_GT(d->field_count(), 50);
  for (int i = 0; i < d->field_count(); ++i) {
    const FD* f = d->field(i);
    SCOPED_TRACE(f->name());
    EXPECT_NE(wetbed::find_scene_key(f->name()), nullptr);
    pb::SweepSpec spec;
    pb::Scene* scene = spec.mutable_base();
    const google::protobuf::Reflection* r = scene->GetReflection();
    std::string value;
    switch (f->cpp_type()) {
      case FD::CPPTYPE_DOUBLE: r->SetDouble(scene, f, 1.5); value = "1.5"; break;
      case FD::CPPTYPE_INT64: r->SetInt64(scene, f, 7); value = "7"; break;
      case FD::CPPTYPE_BOOL: r->SetBool(scene, f, true); value = "true"; break;
      case FD::CPPTYPE_STRING: r->SetString(scene, f, "x"); value = "\"x\""; break;
      case FD::CPPTYPE_ENUM: {
        r->SetEnumValue(scene, f, 1);
        const std::string prefix = f->enum_type()->FindValueByNumber(0)->name();
        std::string name = f->enum_type()->FindValueByNumber(1)->name().substr(prefix.size() - 11);
        for (char& ch : name) ch = ch == '_' ? '-' : static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
        value = "\"" + name + "\"";
        break;
      }
      case FD::CPPTYPE_MESSAGE: r->MutableMessage(scene, f); value = "[0.0, 0.0, 0.0]"; break;
      default: ADD_FAILURE() << "unexpected field type"; continue;
    }
    const std::string line = f->name() + " = " + value + "\n";
    EXPECT_NE(wetbed::server::sweep_spec_to_toml(spec).find("[scene]\n" + line), std::string::npos)
        << wetbed::server::sweep_spec_to_toml(spec);
  }
  // The enum rule on the proto's own examples.
  pb::SweepSpec spec;
  spec.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  spec.mutable_base()->set_drag_law(pb::DRAG_LAW_WEN_YU);
  const std::string toml = wetbed::server::sweep_spec_to_toml(spec);
  EXPECT_NE(toml.find("preset = \"binary-collision\"\n"), std::string::npos) << toml;
  EXPECT_NE(toml.find("drag_law = \"wen-yu\"\n"), std::string::npos) << toml;
}

TEST(ServerParts, ASweepSpecInListModeWritesOnePointTablePerPoint) {
  pb::SweepSpec spec;
  spec.set_name("list");
  spec.mutable_base()->set_preset(pb::PRESET_BINARY_COLLISION);
  spec.set_mode(pb::SweepSpec::LIST);
  auto& p = *spec.add_points()->mutable_values();
  p["spin_b"].mutable_vector_value()->set_x(3);
  p["normal_speed"].set_double_value(0.5);
  p["seed"].set_int64_value(9);
  p["odd key"].set_string_value("line\nbreak\x01");
  spec.add_points();
  EXPECT_EQ(wetbed::server::sweep_spec_to_toml(spec),
            std::string(wetbed::server::kSpecTomlMarker) +
                "name = \"list\"\n[scene]\npreset = \"binary-collision\"\n[sweep]\nmode = \"list\"\n"
                "[[sweep.points]]\nnormal_speed = 0.5\n\"odd key\" = \"line\\nbreak\\u0001\"\nseed = 9\n"
                "spin_b = [3.0, 0.0, 0.0]\n[[sweep.points]]\n");
  pb::SweepSpec reserved;
  reserved.add_axes()->set_key("replicates");
  EXPECT_THROW(wetbed::server::sweep_spec_to_toml(reserved), wetbed::SweepError);
}

TEST(Server, TlsWithACertificateAndKey) {
  TempDir dir;
  const fs::path cert = dir.path() / "cert.pem", key = dir.path() / "key.pem";
  const std::string cmd = "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost "
                          "-addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " +
                          key.string() + " -out " + cert.string() + " > /dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0) {
    // Skipped on a developer's machine; in CI (CI set) a missing openssl is a
    // broken setup (scripts/setup.sh installs it), not a reason to skip.
    if (std::getenv("CI") != nullptr)
      FAIL() << "openssl could not make a test certificate (CI is set; scripts/setup.sh installs openssl)";
    GTEST_SKIP() << "no openssl command to make a test certificate";
  }
  START_SERVER(server, dir.path() / "data",
               std::vector<std::string>{"--tls-cert", cert.string(), "--tls-key", key.string()});
  grpc::SslCredentialsOptions ssl;
  ssl.pem_root_certs = slurp(cert);
  auto stub = pb::SweepService::NewStub(grpc::CreateChannel(server.address(), grpc::SslCredentials(ssl)));
  pb::SubmitSweepRequest req;
  req.set_sweep_toml(kTiny);
  pb::SubmitSweepResponse resp;
  const grpc::Status st =
      stub->SubmitSweep(Client::ctx(slurp(dir.path() / "data" / "client.token")).get(), req, &resp);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(resp.sweep().job_counts().total(), 2);
  // A plain-text client cannot talk to it.
  auto plain = pb::SweepService::NewStub(grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  auto ctx = Client::ctx(slurp(dir.path() / "data" / "client.token"), 3);
  EXPECT_EQ(plain->SubmitSweep(ctx.get(), req, &resp).error_code(), grpc::StatusCode::UNAVAILABLE);
}
