// `wetbed workers slurm`: start wetbed workers through Slurm itself, as one
// job array of `wetbed-worker serve` processes (issue 7). wetbed does not
// schedule anything: Slurm places the workers, and the server's leases decide
// which worker owns which job.
//
// The worker token travels in the job's environment (sbatch --export=ALL
// copies the submitting process's environment into the job, where only the
// job's user and root can read it). The batch script goes to sbatch on its
// standard input, so it is never a file, and it holds no token; --dry-run
// prints it.
#include "workers_slurm.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <regex>
#include <stdexcept>
#include <string>
#include <vector>

#include "wetbed/cli.hpp"

namespace wetbed::client {

namespace fs = std::filesystem;

const char* kWorkersUsage = R"(wetbed workers slurm: start workers as one Slurm job array

Usage:
  wetbed workers slurm --server ADDR --count N [--cpus-per-worker C] [--time HH:MM:SS]
                       [--partition P] [--dry-run] [options]

  --server ADDR          the address workers use to reach wetbed-server, e.g. login1:50051
                         (default $WETBED_SERVER). The server must listen on an address the
                         compute nodes reach (wetbed-server --listen 0.0.0.0:50051).
  --count N              workers (array tasks), 1..10000
  --cpus-per-worker C    CPUs per worker, used as OpenMP threads (default 1)
  --time HH:MM:SS        Slurm time limit of each worker (also D-HH:MM:SS or MM); default: the
                         partition's. Before it runs out the worker gets SIGUSR1, checkpoints its
                         job, gives it back and exits, so another worker continues it.
  --partition P          Slurm partition (default: the cluster's default)
  --mem-per-worker SIZE  memory of each worker's allocation (Slurm --mem), e.g. 16G (K, M, G or
                         T); the worker gets the same --max-memory, so it leases only jobs whose
                         estimated memory fits and no job is killed by Slurm for its size
  --dry-run              print the batch script and the sbatch command; submit nothing

Options:
  --worker-token-file F  the worker token (default $WETBED_WORKER_TOKEN, else the file
                         $WETBED_WORKER_TOKEN_FILE). It reaches the workers in their environment,
                         never on a command line or in a file.
  --signal-seconds S     send the walltime warning S seconds before the limit (default 120;
                         Slurm may send it up to 60 s earlier than asked)
  --idle-exit S          a worker exits after S seconds without a job (default 300), so idle
                         allocations end when the queue is empty
  --job-name NAME        Slurm job name (default wetbed-worker)
  --output PATTERN       Slurm output file (default wetbed-worker-%A_%a.log in this folder)
  --worker-bin PATH      wetbed-worker on the compute nodes (default: the one beside this
                         wetbed, else wetbed-worker on PATH)
  --tls-ca FILE          the server uses TLS: the CA certificate the workers verify it with
                         (default $WETBED_TLS_CA; the path must exist on the compute nodes)
  --sbatch-arg ARG       one more sbatch option, e.g. --sbatch-arg=--account=proj (repeatable)

Workers record SLURM_ARRAY_JOB_ID and SLURM_ARRAY_TASK_ID with every attempt (`wetbed status
JOB`). Slurm's own requeue is switched off (--no-requeue): a lost worker's job goes back to the
queue when its lease expires and resumes from its latest checkpoint on another worker.

Exit codes: 0 submitted (prints the Slurm job id), 2 usage error, 5 sbatch failed.
)";

namespace {

// The script's options plus what only the submission needs.
struct SlurmOptions : SlurmOptionsView {
  std::string token;
  bool dry_run = false;
  std::vector<std::string> sbatch_args;
};

class Usage : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

long integer_option(const std::string& flag, const std::string& v, long lo, long hi) {
  char* end = nullptr;
  errno = 0;
  const long n = std::strtol(v.c_str(), &end, 10);
  const std::string range = "allowed " + std::to_string(lo) + " <= " + flag.substr(2) + " <= " + std::to_string(hi);
  if (v.empty() || *end != '\0' || errno == ERANGE)
    throw Usage(flag + " = '" + v + "' is not an integer (" + range + ")");
  if (n < lo || n > hi) throw Usage(flag + " = " + v + " is out of range: " + range);
  return n;
}

// Slurm's time formats: MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS.
void check_time(const std::string& t) {
  static const std::regex re(R"(^(\d+-\d{1,2}(:\d{1,2}(:\d{1,2})?)?|\d+(:\d{1,2}(:\d{1,2})?)?)$)");
  if (!std::regex_match(t, re))
    throw Usage("--time = '" + t + "' is not a Slurm time limit (HH:MM:SS, MM, MM:SS, D-HH, D-HH:MM or D-HH:MM:SS)");
}

// A memory size both Slurm (--mem) and the worker (--max-memory) read the
// same way: whole units of K, M, G or T (binary multiples in both).
void check_memory(const std::string& m) {
  static const std::regex re(R"(^[1-9]\d{0,8}[KMGT]$)");
  if (!std::regex_match(m, re))
    throw Usage("--mem-per-worker = '" + m + "' is not a memory size: a whole number of K, M, G or T, e.g. 16G");
}

// Text that goes into the script inside single quotes.
std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') out += "'\\''";
    else out += c;
  }
  return out + "'";
}

// The value as C-style escapes, so that the message itself shows where the
// control character is instead of acting on the terminal.
std::string escaped(const std::string& v) {
  std::string out;
  for (unsigned char c : v) {
    if (c == '\n') out += "\\n";
    else if (c == '\t') out += "\\t";
    else if (c == '\r') out += "\\r";
    else if (c < 0x20 || c == 0x7f) {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02x", c);
      out += hex;
    } else {
      out += static_cast<char>(c);
    }
  }
  return out;
}

// A value that goes into the batch script (an #SBATCH line ends at a newline).
void check_plain(const std::string& flag, const std::string& v) {
  for (unsigned char c : v)
    if (c < 0x20 || c == 0x7f)
      throw Usage(flag + " = '" + escaped(v) + "' contains a control character (not allowed in a batch script)");
}

std::string read_token(const std::string& path) {
  std::ifstream in(path);
  std::string t;
  if (!(in >> t)) throw Usage("cannot read the worker token from " + path);
  return t;
}

std::string default_worker_bin(const char* argv0) {
  std::error_code ec;
  fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) self = fs::absolute(argv0, ec);
  const fs::path beside = self.parent_path() / "../worker/wetbed-worker";  // the build tree
  const fs::path sibling = self.parent_path() / "wetbed-worker";           // an install
  if (fs::exists(sibling)) return fs::weakly_canonical(sibling, ec).string();
  if (fs::exists(beside)) return fs::weakly_canonical(beside, ec).string();
  return "wetbed-worker";
}

SlurmOptions parse(const std::vector<std::string>& args, const char* argv0) {
  SlurmOptions o;
  if (const char* s = std::getenv("WETBED_SERVER")) o.server = s;
  CLI::App app("wetbed workers slurm", "wetbed workers slurm");
  wetbed::cli::setup(app);
  std::string token_file, count, cpus, signal_seconds, idle_exit;
  app.add_option("--server", o.server);
  app.add_option("--count", count);
  app.add_option("--cpus-per-worker", cpus);
  app.add_option("--time", o.time);
  app.add_option("--partition", o.partition);
  app.add_option("--mem-per-worker", o.mem_per_worker);
  app.add_flag("--dry-run");
  app.add_option("--worker-token-file", token_file);
  app.add_option("--signal-seconds", signal_seconds);
  app.add_option("--idle-exit", idle_exit);
  app.add_option("--job-name", o.job_name);
  app.add_option("--output", o.output);
  app.add_option("--worker-bin", o.worker_bin);
  app.add_option("--tls-ca", o.tls_ca);
  app.add_option("--sbatch-arg", o.sbatch_args)->multi_option_policy(CLI::MultiOptionPolicy::TakeAll)->allow_extra_args(false);
  try {
    wetbed::cli::parse(app, args);
  } catch (const wetbed::cli::UsageError& e) {
    throw Usage(e.what());
  }
  o.dry_run = app.count("--dry-run") > 0;
  if (app.count("--count")) o.count = integer_option("--count", count, 1, 10000);
  if (app.count("--cpus-per-worker")) o.cpus = integer_option("--cpus-per-worker", cpus, 1, 4096);
  if (app.count("--signal-seconds")) o.signal_seconds = integer_option("--signal-seconds", signal_seconds, 1, 65535);
  if (app.count("--idle-exit")) o.idle_exit = integer_option("--idle-exit", idle_exit, 0, LONG_MAX / 2);
  if (o.server.empty()) throw Usage("--server is required (or $WETBED_SERVER): the address workers reach the server at");
  if (o.count == 0) throw Usage("--count is required: how many workers to start");
  if (!o.time.empty()) check_time(o.time);
  if (!o.mem_per_worker.empty()) check_memory(o.mem_per_worker);
  if (o.tls_ca.empty())
    if (const char* ca = std::getenv("WETBED_TLS_CA")) o.tls_ca = ca;
  if (!o.tls_ca.empty()) o.tls_ca = fs::absolute(o.tls_ca).string();
  const std::pair<const char*, const std::string*> plain[] = {
      {"--server", &o.server}, {"--partition", &o.partition},   {"--job-name", &o.job_name}, {"--mem-per-worker", &o.mem_per_worker},
      {"--output", &o.output}, {"--worker-bin", &o.worker_bin}, {"--tls-ca", &o.tls_ca}};
  for (const auto& [flag, value] : plain) check_plain(flag, *value);
  if (!token_file.empty()) o.token = read_token(token_file);
  else if (const char* t = std::getenv("WETBED_WORKER_TOKEN"); t && *t) o.token = t;
  else if (const char* f = std::getenv("WETBED_WORKER_TOKEN_FILE"); f && *f) o.token = read_token(f);
  if (o.token.empty() && !o.dry_run)
    throw Usage("no worker token: --worker-token-file FILE (the server writes DATA_DIR/worker.token) or $WETBED_WORKER_TOKEN");
  if (o.worker_bin.empty()) o.worker_bin = default_worker_bin(argv0);
  return o;
}

}  // namespace

std::string slurm_batch_script(const SlurmOptionsView& v) {
  std::string s = "#!/bin/bash\n";
  s += "# wetbed workers: one `wetbed-worker serve` per array task (written by `wetbed workers slurm`).\n";
  s += "#SBATCH --job-name=" + v.job_name + "\n";
  s += "#SBATCH --array=0-" + std::to_string(v.count - 1) + "\n";
  s += "#SBATCH --ntasks=1\n";
  s += "#SBATCH --cpus-per-task=" + std::to_string(v.cpus) + "\n";
  if (!v.time.empty()) s += "#SBATCH --time=" + v.time + "\n";
  if (!v.partition.empty()) s += "#SBATCH --partition=" + v.partition + "\n";
  if (!v.mem_per_worker.empty()) s += "#SBATCH --mem=" + v.mem_per_worker + "\n";
  s += "#SBATCH --output=" + v.output + "\n";
  s += "# The walltime warning: the worker checkpoints, gives its job back and exits.\n";
  s += "#SBATCH --signal=B:USR1@" + std::to_string(v.signal_seconds) + "\n";
  s += "# wetbed's leases decide who runs a job; Slurm must not run one twice.\n";
  s += "#SBATCH --no-requeue\n";
  s += "#SBATCH --export=ALL\n";
  s += "set -eu\n";
  s += "if [ -z \"${WETBED_WORKER_TOKEN:-}\" ]; then\n";
  s += "  echo 'wetbed: WETBED_WORKER_TOKEN is not in the job environment (submit with wetbed workers slurm)' >&2\n";
  s += "  exit 2\n";
  s += "fi\n";
  s += "export OMP_NUM_THREADS=" + std::to_string(v.cpus) + " OMP_PROC_BIND=close OMP_PLACES=cores\n";
  // No --work-dir: the worker then makes its own folder under $TMPDIR and
  // removes it at exit (a folder given with --work-dir is never removed, so
  // every array task would leave one behind).
  s += "# exec: the worker itself receives Slurm's signals (SIGUSR1 warning, SIGTERM on scancel).\n";
  s += "exec " + shell_quote(v.worker_bin) + " serve --server " + shell_quote(v.server) + " --threads " +
       std::to_string(v.cpus) + " --idle-exit " + std::to_string(v.idle_exit) +
       (v.mem_per_worker.empty() ? std::string() : " --max-memory " + v.mem_per_worker) +
       (v.tls_ca.empty() ? std::string() : " --tls-ca " + shell_quote(v.tls_ca)) + "\n";
  return s;
}

namespace {

// Runs sbatch with the script on its standard input and the token in its
// environment; returns sbatch's exit status, its output in `out`.
int run_sbatch(const std::vector<std::string>& argv, const std::string& script, const std::string& token,
               std::string& out) {
  int in_pipe[2], out_pipe[2];
  if (::pipe(in_pipe) != 0 || ::pipe(out_pipe) != 0) throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  if (pid == 0) {
    ::dup2(in_pipe[0], 0);
    ::dup2(out_pipe[1], 1);
    ::dup2(out_pipe[1], 2);
    ::close(in_pipe[1]);
    ::close(out_pipe[0]);
    ::setenv("WETBED_WORKER_TOKEN", token.c_str(), 1);
    std::vector<char*> cargv;
    for (const auto& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
    cargv.push_back(nullptr);
    ::execvp(cargv[0], cargv.data());
    std::fprintf(stderr, "cannot run %s: %s\n", cargv[0], std::strerror(errno));
    ::_exit(127);
  }
  ::close(in_pipe[0]);
  ::close(out_pipe[1]);
  size_t done = 0;
  while (done < script.size()) {
    const ssize_t w = ::write(in_pipe[1], script.data() + done, script.size() - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) break;
    done += static_cast<size_t>(w);
  }
  ::close(in_pipe[1]);
  char buf[4096];
  for (;;) {
    const ssize_t r = ::read(out_pipe[0], buf, sizeof buf);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    out.append(buf, static_cast<size_t>(r));
  }
  ::close(out_pipe[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

}  // namespace

int cmd_workers(const std::vector<std::string>& args, const char* argv0) {
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    std::cout << kWorkersUsage;
    return args.empty() ? 2 : 0;
  }
  if (args[0] != "slurm") {
    std::cerr << "wetbed workers: unknown launcher '" << args[0] << "' (slurm)\n\n" << kWorkersUsage;
    return 2;
  }
  const std::vector<std::string> rest(args.begin() + 1, args.end());
  for (const auto& a : rest)
    if (a == "--help" || a == "-h") {
      std::cout << kWorkersUsage;
      return 0;
    }
  SlurmOptions o;
  try {
    o = parse(rest, argv0);
  } catch (const Usage& e) {
    std::cerr << "wetbed workers slurm: " << e.what() << "\n\n" << kWorkersUsage;
    return 2;
  }
  const std::string script = slurm_batch_script(o);
  std::vector<std::string> argv = {"sbatch", "--parsable"};
  for (const auto& a : o.sbatch_args) argv.push_back(a);
  if (o.dry_run) {
    std::cout << script << "\n# submitted with (script on standard input, WETBED_WORKER_TOKEN in the environment):\n#";
    for (const auto& a : argv) std::cout << " " << a;
    std::cout << "\n";
    return 0;
  }
  std::string out;
  int rc = 0;
  try {
    rc = run_sbatch(argv, script, o.token, out);
  } catch (const std::exception& e) {
    std::cerr << "wetbed workers slurm: " << e.what() << "\n";
    return 5;
  }
  if (rc != 0) {
    std::cerr << "wetbed workers slurm: sbatch failed (exit " << rc << "): " << out;
    return 5;
  }
  // --parsable prints "jobid" or "jobid;cluster".
  std::string id = out.substr(0, out.find_first_of(";\n"));
  std::cout << id << "\n";
  std::cerr << "wetbed workers slurm: job array " << id << " with " << o.count << (o.count == 1 ? " worker" : " workers")
            << " of " << o.cpus << (o.cpus == 1 ? " CPU" : " CPUs") << " submitted (squeue -j " << id
            << "; scancel " << id << " stops them, their jobs resume elsewhere)\n";
  return 0;
}

}  // namespace wetbed::client
