// wetbed-server: the sweep service's gRPC server (docs/service.md, issue 5).
//
//   wetbed-server --data-dir DIR [--listen ADDR] [--client-token-file F] [--worker-token-file F]
//                 [--tls-cert F --tls-key F] [--lease-seconds S] [--max-jobs-per-sweep N]
//                 [--max-upload-bytes N]
//
// Opens the job store in DIR, serves wetbed.v1.SweepService (client token)
// and wetbed.v1.WorkerService (worker token), the standard health service and
// server reflection, expires leases every second, and shuts down cleanly on
// SIGINT / SIGTERM. Prints "wetbed-server listening on ADDR (data DIR)" to
// stderr once it accepts calls.
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#ifdef WETBED_HAVE_GRPC_REFLECTION
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#endif
#include <pthread.h>
#include <signal.h>
#include <sys/stat.h>

#include <charconv>
#include <cstdlib>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <fstream>
#include <iostream>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>

#include "services.hpp"
#include "wetbed/scene/scene.hpp"
#include "store.hpp"
#include "tokens.hpp"
#include "wetbed/cli.hpp"

namespace fs = std::filesystem;
using namespace wetbed;
using namespace wetbed::server;

namespace {

constexpr int kExitOk = 0, kExitError = 1, kExitUsage = 2;

const char* const kUsage = R"USAGE(usage: wetbed-server --data-dir DIR [options]

Serves the wetbed sweep service (gRPC wetbed.v1: SweepService for clients,
WorkerService for workers, grpc.health.v1.Health, server reflection).

  --data-dir DIR             job store (DIR/wetbed.sqlite), result files (DIR/results/)
                             and, unless given, the tokens DIR/client.token and
                             DIR/worker.token (created on first start, mode 0600)
  --listen ADDR              host:port to listen on (default 127.0.0.1:50051; port 0
                             picks a free one, printed in the ready line)
  --client-token-file F      read the client token from F instead of DIR/client.token
  --worker-token-file F      read the worker token from F instead of DIR/worker.token
  --tls-cert F --tls-key F   serve TLS with this PEM certificate chain and key
  --lease-seconds S          lease duration without a heartbeat (default 60)
  --max-jobs-per-sweep N     larger sweeps are refused, RESOURCE_EXHAUSTED (default 10000)
  --max-upload-bytes N       larger result files are refused, RESOURCE_EXHAUSTED
                             (default 68719476736, 64 GiB)
  --max-job-memory N         a sweep with a job whose estimated memory is above N bytes
                             (suffix K, M, G, T: binary units) is refused, RESOURCE_EXHAUSTED,
                             naming the job, its estimate and the limit (default: half of
                             this machine's physical memory)
  --help                     this text

Every RPC needs the metadata 'authorization: Bearer <token>'. Ready when it prints
"wetbed-server listening on ADDR (data DIR)" to stderr. SIGINT / SIGTERM: stop
accepting calls, finish the running ones (at most 5 s), exit 0.
Exit codes: 0 ok, 1 start-up error (store, tokens, address), 2 usage.
)USAGE";

struct Options {
  std::string data_dir;
  std::string listen = "127.0.0.1:50051";
  std::string client_token_file, worker_token_file, tls_cert, tls_key;
  int64_t lease_seconds = 60;
  int64_t max_jobs = 10000;
  int64_t max_upload_bytes = int64_t(64) << 30;
  int64_t max_job_memory = 0;  // 0: half the physical memory
};

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

int64_t parse_int(const std::string& flag, const std::string& text, int64_t lo, int64_t hi) {
  int64_t v = 0;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), v);
  if (text.empty() || r.ec != std::errc() || r.ptr != text.data() + text.size())
    throw UsageError(flag + " needs an integer, got '" + text + "'");
  if (v < lo || v > hi)
    throw UsageError(flag + " = " + text + " is out of range: " + std::to_string(lo) + " <= " + flag.substr(2) +
                     " <= " + std::to_string(hi));
  return v;
}

// nullopt: --help.
std::optional<Options> parse_args(int argc, char** argv) {
  Options o;
  CLI::App app("wetbed-server", "wetbed-server");
  wetbed::cli::setup(app);
  std::string lease_seconds, max_jobs, max_upload_bytes, max_job_memory;
  app.add_option("--data-dir", o.data_dir);
  app.add_option("--listen", o.listen);
  app.add_option("--client-token-file", o.client_token_file);
  app.add_option("--worker-token-file", o.worker_token_file);
  app.add_option("--tls-cert", o.tls_cert);
  app.add_option("--tls-key", o.tls_key);
  app.add_option("--lease-seconds", lease_seconds);
  app.add_option("--max-jobs-per-sweep", max_jobs);
  app.add_option("--max-upload-bytes", max_upload_bytes);
  app.add_option("--max-job-memory", max_job_memory);
  try {
    wetbed::cli::parse(app, argc, argv);
  } catch (const CLI::CallForHelp&) {
    return std::nullopt;
  } catch (const wetbed::cli::UsageError& e) {
    throw UsageError(e.what());
  }
  if (app.count("--lease-seconds")) o.lease_seconds = parse_int("--lease-seconds", lease_seconds, 1, 86400);
  if (app.count("--max-jobs-per-sweep")) o.max_jobs = parse_int("--max-jobs-per-sweep", max_jobs, 1, 100'000'000);
  if (app.count("--max-upload-bytes")) o.max_upload_bytes = parse_int("--max-upload-bytes", max_upload_bytes, 0, INT64_MAX);
  if (app.count("--max-job-memory")) {
    const auto v = parse_byte_size(max_job_memory);
    if (!v || *v < 1)
      throw UsageError("--max-job-memory = '" + max_job_memory +
                       "' is not a size: give bytes >= 1, optionally with K, M, G or T (e.g. 64G)");
    o.max_job_memory = *v;
  }
  if (o.data_dir.empty()) throw UsageError("--data-dir is required");
  if (o.tls_cert.empty() != o.tls_key.empty()) throw UsageError("--tls-cert and --tls-key go together");
  if (o.listen.find(':') == std::string::npos) throw UsageError("--listen needs host:port, got '" + o.listen + "'");
  return o;
}

std::string read_file(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(std::string("cannot read ") + what + " " + path + ": " + std::strerror(errno));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void warn_if_readable_by_others(const fs::path& p) {
  struct stat st {};
  if (::stat(p.c_str(), &st) == 0 && (st.st_mode & 077))
    std::cerr << "wetbed-server: warning: token file " << p.string() << " is readable by others (mode "
              << std::oct << (st.st_mode & 0777) << std::dec << "); chmod 600 it" << std::endl;
}

bool is_loopback(const std::string& listen) {
  return listen.rfind("127.", 0) == 0 || listen.rfind("localhost:", 0) == 0 || listen.rfind("[::1]:", 0) == 0;
}

// The address with the port the server really got (for --listen HOST:0).
std::string with_port(const std::string& listen, int port) {
  const size_t colon = listen.rfind(':');
  return listen.substr(0, colon + 1) + std::to_string(port);
}

// Expires leases every second until stopped.
class Reaper {
 public:
  explicit Reaper(Core& core) : core_(core), thread_([this] { run(); }) {}
  ~Reaper() { stop(); }
  void stop() {
    {
      std::lock_guard lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void run() {
    std::unique_lock lock(mu_);
    while (!cv_.wait_for(lock, std::chrono::seconds(1), [this] { return stop_; })) {
      lock.unlock();
      try {
        core_.expire_leases();
      } catch (const std::exception& e) {
        std::cerr << "wetbed-server: expiring leases: " << e.what() << std::endl;
      }
      lock.lock();
    }
  }

  Core& core_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::thread thread_;
};

int serve(const Options& o, const sigset_t& signals) {
  Config cfg;
  cfg.data_dir = o.data_dir;
  cfg.lease_ms = o.lease_seconds * 1000;
  cfg.max_jobs_per_sweep = o.max_jobs;
  cfg.max_upload_bytes = o.max_upload_bytes;
  // Jobs run on workers, not here, but the server's machine is the best
  // guess of a worker's when nothing else is known.
  const int64_t physical = physical_memory_bytes();
  cfg.max_job_memory_bytes = o.max_job_memory > 0 ? o.max_job_memory : physical > 0 ? physical / 2 : INT64_MAX;

  Store store = Store::open(cfg.data_dir);  // creates the folder
  if (o.client_token_file.empty()) {
    cfg.client_token = load_or_create_token(cfg.data_dir / "client.token");
    warn_if_readable_by_others(cfg.data_dir / "client.token");
  } else {
    cfg.client_token = read_token(o.client_token_file);
  }
  if (o.worker_token_file.empty()) {
    cfg.worker_token = load_or_create_token(cfg.data_dir / "worker.token");
    warn_if_readable_by_others(cfg.data_dir / "worker.token");
  } else {
    cfg.worker_token = read_token(o.worker_token_file);
  }
  if (constant_time_equal(cfg.client_token, cfg.worker_token))
    throw std::runtime_error("the client and worker tokens are the same: each role needs its own token");

  std::shared_ptr<grpc::ServerCredentials> creds;
  if (!o.tls_cert.empty()) {
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({read_file(o.tls_key, "TLS key"), read_file(o.tls_cert, "TLS certificate")});
    creds = grpc::SslServerCredentials(ssl);
  } else {
    creds = grpc::InsecureServerCredentials();
    if (!is_loopback(o.listen))
      std::cerr << "wetbed-server: warning: listening on " << o.listen
                << " without TLS: tokens travel in clear text (use --tls-cert / --tls-key)" << std::endl;
  }

  // Workers kept running while the server was down; their next heartbeat
  // is up to a third of a lease away. Judged from now, not from before the
  // outage, their leases do not expire before it arrives.
  store.extend_leases(now_ms() + cfg.lease_ms);
  Core core(cfg, std::move(store));
  SweepServiceImpl sweeps(core);
  WorkerServiceImpl workers(core);

  grpc::EnableDefaultHealthCheckService(true);
#ifdef WETBED_HAVE_GRPC_REFLECTION
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
#endif
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(o.listen, creds, &port);
  builder.RegisterService(&sweeps);
  builder.RegisterService(&workers);
  builder.SetMaxReceiveMessageSize(8 << 20);  // 1 MiB chunks, 1 MiB sweep files, with room
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) throw std::runtime_error("cannot listen on " + o.listen);
  grpc::HealthCheckServiceInterface* health = server->GetHealthCheckService();
  if (health) {
    health->SetServingStatus(true);
    health->SetServingStatus("wetbed.v1.SweepService", true);
    health->SetServingStatus("wetbed.v1.WorkerService", true);
  }
  Reaper reaper(core);
  const std::string address = with_port(o.listen, port);
  std::cerr << "wetbed-server: jobs above " << format_bytes(cfg.max_job_memory_bytes)
            << " of estimated memory are refused (--max-job-memory)" << std::endl;
  std::cerr << "wetbed-server listening on " << address << " (data " << o.data_dir << ")" << std::endl;

  int sig = 0;
  while (sigwait(&signals, &sig) != 0) {
  }
  std::cerr << "wetbed-server: " << strsignal(sig) << ": shutting down" << std::endl;
  // New calls are refused (UNAVAILABLE) and long polls return at once; the
  // calls still running get up to 5 s. Then Shutdown: grpc's own graceful
  // wait would also wait for idle client connections to go away (every
  // connected worker keeps one), so it gets the time that is left, if any.
  // The reaper stops first: heartbeats are refused from here on, and a lease
  // must not expire because its worker could not reach a server that is
  // going down (the next start extends every lease anyway).
  core.stop();
  reaper.stop();
  if (health) health->Shutdown();
  const auto deadline = std::chrono::system_clock::now() + std::chrono::seconds(5);
  while (core.in_flight() > 0 && std::chrono::system_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  server->Shutdown(core.in_flight() > 0 ? deadline : std::chrono::system_clock::now());
  server->Wait();
  std::cerr << "wetbed-server: stopped" << std::endl;
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  std::optional<Options> opts;
  try {
    opts = parse_args(argc, argv);
  } catch (const UsageError& e) {
    std::cerr << "wetbed-server: " << e.what() << "\n\n" << kUsage;
    return kExitUsage;
  }
  if (!opts) {
    std::cout << kUsage;
    return kExitOk;
  }
  // SIGINT / SIGTERM are taken by sigwait in the main thread; blocked here,
  // before any thread starts, so that every thread inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  signal(SIGPIPE, SIG_IGN);
  try {
    const int rc = serve(*opts, signals);
    // Everything is closed and on disk by now. Skip the gRPC library's
    // teardown at exit, which waits about a second for its threads.
    std::cerr.flush();
    std::cout.flush();
    std::_Exit(rc);
  } catch (const std::exception& e) {
    std::cerr << "wetbed-server: " << e.what() << std::endl;
    return kExitError;
  }
}
