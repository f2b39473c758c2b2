// wetbed: the command-line client. Talks to wetbed-server only through the
// gRPC API in proto/ (docs/service.md "Flow", step 6).
#include <grpcpp/grpcpp.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "client.hpp"
#include "commands/commands.hpp"
#include "help.hpp"
#include "wetbed/cli.hpp"
#include "workers_slurm.hpp"

namespace {

using namespace wetbed::client;

const char* kUsage = R"(wetbed: submit and follow wetbed sweeps

Usage:
  wetbed [--server ADDR] [--token TOKEN | --token-file FILE] [--tls-ca FILE] [--json] COMMAND ...

Commands (wetbed COMMAND --help: one command in full):
  submit SWEEP.toml [--request-id ID] [--no-reuse]
                                        submit a sweep file; prints the sweep name. Jobs whose
                                        scene_hash matches a succeeded job's take its result
                                        without running unless --no-reuse is given
  status [SWEEP | JOB]                  sweeps (or one sweep's jobs, or one job with its attempts)
  watch SWEEP [--interval S]            until the sweep ends: on a terminal progress bars redrawn
                                        in place, else one line per change of a job's state;
                                        reasons of failed and cancelled jobs
                                        (S seconds between updates, 0.1..3600, default 2)
  results SWEEP [--format table|csv|json] [--group]
                                        one row per job: swept values and summary numbers;
                                        --group: replicates of each point combined (mean,
                                        standard error across replicates, count)
  download SWEEP|JOB [-o DIR] [--overwrite]
                                        result files, checked against their SHA-256, written
                                        atomically; an existing file with other content is kept
                                        unless --overwrite is given
  cancel SWEEP|JOB                      cancel queued and running jobs
  retry JOB                             queue a failed or cancelled job again
  retry SWEEP --failed                  queue every failed job of the sweep again
  bundle JOB -o DIR [--overwrite] [--no-result] [--no-checkpoint]
                                        one job to reproduce or report: scene as run, attempts
                                        with the workers' logs they sent, result, latest
                                        checkpoint, README and replay.sh (its wetbed-worker run)
  workers slurm --server ADDR --count N [--cpus-per-worker C] [--time HH:MM:SS] [--partition P]
                [--dry-run]           start N workers as one Slurm job array (--help for more)
  plot SWEEP --x AXIS --y QUANTITY -o FILE.png [--script FILE.gp]
                                        QUANTITY from the summary (e.g. slip_over_vt_mean); error
                                        bars from QUANTITY's _std partner when present (gnuplot).
                                        AXIS: a swept key, or a product of powers of swept keys:
                                        'Bo*Lambda^0.25', 'Bo Lambda^0.25', 'Bo/phi^-0.5'

--json (before the command or among its words): machine-readable JSON on stdout instead of
tables and text; errors stay text on stderr, exit codes are the same. One JSON document per
command (submit: sweep, jobs, duplicate_request; status: {"sweeps": [...]}, a sweep with its
"jobs", or a job with its "attempts"; cancel, retry: the sweep or job (retry --failed: {"sweep",
"jobs": [...]} with the jobs queued again); results: as --format json;
download: {"files": [...]} with job, path, status written|unchanged|skipped|error, bytes, sha256;
plot: file and points; bundle: dir, job, state, files, checkpoint), except watch: one JSON object per line
per update (newline-delimited). Times are RFC 3339 strings (UTC), absent ones null; NaN and
infinity are null. Not for workers.

Options take their value as the next word or after '=' (--format=csv).
Names: a sweep is "sweeps/N" or just N; a job is "sweeps/N/jobs/K".
Server and token: --server / $WETBED_SERVER (default 127.0.0.1:50051), --token / $WETBED_TOKEN
or --token-file (the server writes DATA_DIR/client.token). A server started with --tls-cert:
--tls-ca FILE / $WETBED_TLS_CA, the PEM CA (or server) certificate to verify it with.

Exit codes: 0 ok, 1 the sweep ended with failed jobs (watch), 2 usage error, 3 refused by the
server (invalid input: the message names the line and key), 4 not found (or nothing to
download: a job or a whole sweep without a result), 5 cannot reach the server, no token given or
the token was refused, 6 a downloaded file did not match its checksum, 7 a local file could not
be written or already exists with other content, 8 the sweep ended with cancelled jobs and no
failed one (watch).
)";

// ---- main --------------------------------------------------------------------

// Global options, before the command. Returns an exit code when main must
// stop (--help, a usage error), nothing to go on.
struct Globals {
  std::string server_flag, tls_ca_flag;  // as given on the command line, for `workers`
};

std::optional<int> parse_globals(std::vector<std::string>& args, Cli& c, Globals& g) {
  CLI::App app("wetbed", "wetbed");
  wetbed::cli::setup(app);
  std::string server, tls_ca, token, token_file;
  app.add_option("--server", server);
  app.add_option("--tls-ca", tls_ca);
  app.add_option("--token", token);
  app.add_option("--token-file", token_file);
  app.add_flag("--json");
  try {
    args = wetbed::cli::parse_before_command(app, args);
  } catch (const CLI::CallForHelp&) {
    std::cout << kUsage;
    return 0;
  } catch (const wetbed::cli::UsageError& e) {
    std::cerr << "wetbed: " << e.what() << "\n\n" << kUsage;
    return 2;
  }
  c.json = app.count("--json") > 0;
  if (app.count("--server")) c.server = g.server_flag = server;
  if (app.count("--tls-ca")) c.tls_ca = g.tls_ca_flag = tls_ca;
  if (app.count("--token")) c.token = token;
  if (app.count("--token-file")) {
    std::ifstream in(token_file);
    if (!(in >> c.token)) {
      std::cerr << "wetbed: cannot read token file " << token_file << "\n";
      return 2;
    }
  }
  return std::nullopt;
}

// `workers slurm` talks to Slurm, not to the server. Global --server and
// --tls-ca go first, so that the command's own options (later words win)
// override them.
int run_workers(std::vector<std::string> args, const Globals& g, const char* argv0) {
  if (!args.empty() && args[0] == "slurm") {
    std::vector<std::string> global;
    if (!g.server_flag.empty()) global.insert(global.end(), {"--server", g.server_flag});
    if (!g.tls_ca_flag.empty()) global.insert(global.end(), {"--tls-ca", g.tls_ca_flag});
    args.insert(args.begin() + 1, global.begin(), global.end());
  }
  return wetbed::client::cmd_workers(args, argv0);
}

std::shared_ptr<grpc::ChannelCredentials> credentials(const Cli& c) {
  if (c.tls_ca.empty()) return grpc::InsecureChannelCredentials();
  std::ifstream in(c.tls_ca);
  grpc::SslCredentialsOptions ssl;
  ssl.pem_root_certs.assign(std::istreambuf_iterator<char>(in), {});
  if (ssl.pem_root_certs.empty()) return nullptr;
  return grpc::SslCredentials(ssl);
}

int dispatch(const std::string& cmd, const std::vector<std::string>& args, Cli& c) {
  using Command = int (*)(const Cli&, const std::vector<std::string>&);
  static const std::map<std::string, Command> commands = {
      {"submit", cmd_submit},     {"status", cmd_status}, {"watch", cmd_watch}, {"results", cmd_results},
      {"download", cmd_download}, {"cancel", cmd_cancel}, {"retry", cmd_retry}, {"plot", cmd_plot},
      {"bundle", cmd_bundle}};
  const auto it = commands.find(cmd);
  if (it == commands.end()) {
    std::cerr << "wetbed: unknown command '" << cmd << "'\n\n" << kUsage;
    return 2;
  }
  // Every call needs the client token: without one, say so instead of
  // asking the server to refuse it.
  if (c.token.empty()) {
    std::cerr << "wetbed: no token given: pass --token TOKEN or --token-file FILE, or set WETBED_TOKEN "
                 "(the server writes the client token to DATA_DIR/client.token)\n";
    return 5;
  }
  const auto creds = credentials(c);
  if (!creds) {
    std::cerr << "wetbed: cannot read the TLS CA certificate " << c.tls_ca << "\n";
    return 2;
  }
  // gRPC waits up to 2 minutes between reconnection attempts by default;
  // `watch` waits out a server restart for a minute, so it must notice the
  // server back within a few seconds.
  grpc::ChannelArguments channel_args;
  channel_args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 5000);
  c.stub = pb::SweepService::NewStub(grpc::CreateCustomChannel(c.server, creds, channel_args));
  return it->second(c, args);
}

int run(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  Cli c;
  c.server = std::getenv("WETBED_SERVER") ? std::getenv("WETBED_SERVER") : "127.0.0.1:50051";
  c.token = std::getenv("WETBED_TOKEN") ? std::getenv("WETBED_TOKEN") : "";
  if (const char* ca = std::getenv("WETBED_TLS_CA")) c.tls_ca = ca;
  Globals g;
  if (const std::optional<int> rc = parse_globals(args, c, g)) return *rc;
  if (args.empty()) {
    std::cerr << kUsage;
    return 2;
  }
  const std::string cmd = args[0];
  args.erase(args.begin());
  if (cmd == "workers") {
    // workers slurm reports what sbatch said, as text; a script reads its
    // exit code.
    if (c.json) {
      std::cerr << "wetbed workers: --json is not supported (workers slurm prints sbatch's answer as text; "
                   "its exit code says whether the array was submitted)\n";
      return 2;
    }
    return run_workers(args, g, argv[0]);
  }
  for (const auto& a : args) {
    if (a == "--") break;
    if (a == "--help" || a == "-h") {
      const std::string help = wetbed::client::command_help(cmd);
      std::cout << (help.empty() ? std::string(kUsage) : help);
      return 0;
    }
  }
  return dispatch(cmd, args, c);
}

}  // namespace

int main(int argc, char** argv) {
  // Whatever escapes a command is reported, not an abort with a core dump.
  try {
    return run(argc, argv);
  } catch (const fs::filesystem_error& e) {
    std::cerr << "wetbed: " << e.what() << "\n";
    return 7;
  } catch (const std::ios_base::failure& e) {
    std::cerr << "wetbed: " << e.what() << "\n";
    return 7;
  } catch (const std::invalid_argument& e) {
    std::cerr << "wetbed: " << e.what() << "\n";
    return 2;
  } catch (const std::out_of_range& e) {
    std::cerr << "wetbed: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "wetbed: " << e.what() << "\n";
    return 1;
  }
}

