#pragma once
// What the commands of `wetbed` (client/commands/*.cpp) share: the
// connection and global options, one command's words, names and values of
// the API, the server calls several commands make, and durable file writes.
#include <grpcpp/grpcpp.h>

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "wetbed/v1/wetbed.grpc.pb.h"

namespace wetbed::client {

namespace pb = ::wetbed::v1;
namespace fs = std::filesystem;

// The connection and the global options (before the command).
struct Cli {
  std::string server, token, tls_ca;
  bool json = false;  // global --json
  std::unique_ptr<pb::SweepService::Stub> stub;
  void context(grpc::ClientContext& ctx, int seconds = 30) const {
    ctx.AddMetadata("authorization", "Bearer " + token);
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  }
};

// The exit code of a failed call (README: 3 refused, 4 not found, 5
// unreachable or the token refused), after printing its message.
int exit_for(const grpc::Status& st);
// Errors worth waiting out: the server restarting or briefly overloaded.
bool transient(const grpc::Status& st);

// ---- command-line words ----------------------------------------------------

// What one command accepts. Every command goes through parse_command, so an
// unknown or misspelt option, a missing value or a stray word is refused with
// a message instead of being silently ignored.
struct CommandSpec {
  const char* name;   // "results"
  const char* usage;  // "SWEEP [--format table|csv|json]"
  std::set<std::string> value_flags;  // options that take a value: --flag VALUE or --flag=VALUE
  std::set<std::string> switches;     // options without a value
  size_t min_positionals = 0, max_positionals = 0;
  const char* missing = "";  // what the message says when a positional is missing
};

struct ParsedArgs {
  std::vector<std::string> positionals;
  std::map<std::string, std::string> values;
  std::set<std::string> switches;
  std::string value(const std::string& flag, const std::string& fallback = {}) const {
    const auto it = values.find(flag);
    return it == values.end() ? fallback : it->second;
  }
  bool has(const std::string& flag) const { return values.count(flag) || switches.count(flag); }
};

// Prints "wetbed NAME: message" and the command's usage line; returns 2.
int usage_error(const CommandSpec& spec, const std::string& message);
// Parses a command's words (CLI11, by the rules of common/include/wetbed/cli.hpp)
// into positionals and options; prints the refusal and returns nothing on a
// usage error. "--" ends the options. Every command also takes --json.
std::optional<ParsedArgs> parse_command(const CommandSpec& spec, const std::vector<std::string>& words);
// Whether the command prints JSON: --json before or after the command.
bool json_output(const Cli& c, const ParsedArgs& p);

// ---- names and values ------------------------------------------------------

// "sweeps/N" of "N" or "sweeps/N".
std::string sweep_name(const std::string& s);
bool is_job(const std::string& s);
// The API's names ("SUCCEEDED"), for JSON and CSV.
std::string state_name(pb::Job::State s);
// Words for people ("succeeded"), in tables and text.
std::string state_word(pb::Job::State s);
std::string sweep_state_word(pb::Sweep::State s);
// A swept value for people: numbers as a stream prints them.
std::string value_text(const pb::SweepValue& v);
// A swept value in its exact form, for CSV: numbers shortest (0.1, 3e-07),
// vectors "[x y z]".
std::string value_exact(const pb::SweepValue& v);
// Text on one line: newlines and tabs of a message become spaces.
std::string one_line(std::string s);
// "2 jobs: 0 queued, 1 running, 1 succeeded, 0 failed, 0 cancelled"
std::string counts_text(const pb::JobCounts& n);
// "SUCCEEDED", "LEASE_EXPIRED", ...; "RUNNING" for an attempt not ended.
std::string outcome_name(const pb::Attempt& at);
// "64,150 particles, 23,328 cells, about 162 MiB of memory" (the server's
// estimate of what the job needs; cells left out for DEM-only scenes).
std::string estimate_text(const pb::ResourceEstimate& e);

// ---- server calls ----------------------------------------------------------

// One job with its scene and attempts (JOB_VIEW_FULL).
grpc::Status get_job(const Cli& c, const std::string& name, pb::Job* out);
// Every job of a sweep, page by page.
grpc::Status all_jobs(const Cli& c, const std::string& sweep, std::vector<pb::Job>& out, pb::JobView view);
// Streams one job's result into memory and checks its size and SHA-256;
// returns an exit code (6: no match; nothing is written).
int fetch_result(const Cli& c, const pb::Job& j, std::string& data, std::string& sha);

// ---- files -----------------------------------------------------------------

std::string errno_text();
// Reads a whole file; false if it cannot be read.
bool read_file(const fs::path& path, std::string& out);
bool write_all(int fd, const std::string& data);
// Writes `data` to `out` so that `out` is either the old file or the whole
// new one, also after a crash (temporary file, fsync, rename, fsync of the
// folder). Returns an error message, empty on success.
std::string write_durably(const fs::path& out, const std::string& data);

}  // namespace wetbed::client
