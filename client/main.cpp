// wetbed: the command-line client. Talks to wetbed-server only through the
// gRPC API in proto/ (docs/service.md "Flow", step 6).
#include <fcntl.h>
#include <google/protobuf/util/time_util.h>
#include <grpcpp/grpcpp.h>
#include <spawn.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "format.hpp"
#include "help.hpp"
#include "wetbed/sha256.hpp"
#include "workers_slurm.hpp"
#include "wetbed/v1/wetbed.grpc.pb.h"

extern char** environ;

namespace {

namespace pb = ::wetbed::v1;
namespace fs = std::filesystem;
using wetbed::client::count_noun;
using wetbed::client::csv_field;
using wetbed::client::display_width;
using wetbed::client::enum_word;
using wetbed::client::pad_right;
using wetbed::client::shortest;
using wetbed::client::table_number;
using wetbed::client::TextTable;
using wetbed::client::utf8_sequence;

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
  bundle JOB -o DIR [--overwrite] [--no-result]
                                        one job to reproduce or report: scene as run, attempts,
                                        result, README and replay.sh (its wetbed-worker run)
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
plot: file and points; bundle: dir, job, state, files), except watch: one JSON object per line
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

struct Cli {
  std::string server, token, tls_ca;
  bool json = false;  // global --json
  std::unique_ptr<pb::SweepService::Stub> stub;
  void context(grpc::ClientContext& ctx, int seconds = 30) const {
    ctx.AddMetadata("authorization", "Bearer " + token);
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  }
};

int exit_for(const grpc::Status& st) {
  std::cerr << "wetbed: " << st.error_message() << "\n";
  switch (st.error_code()) {
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return 3;
    case grpc::StatusCode::NOT_FOUND: return 4;
    default: return 5;
  }
}

// Errors worth waiting out: the server restarting or briefly overloaded.
bool transient(const grpc::Status& st) {
  return st.error_code() == grpc::StatusCode::UNAVAILABLE || st.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED;
}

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

int usage_error(const CommandSpec& spec, const std::string& message) {
  std::cerr << "wetbed " << spec.name << ": " << message << "\nusage: wetbed " << spec.name << " " << spec.usage
            << "\n";
  return 2;
}

// Splits a command's words into positionals and options; prints the
// refusal and returns nothing on a usage error. "--" ends the options.
// Every command also takes --json (the global option, given after the
// command), as a switch.
std::optional<ParsedArgs> parse_command(const CommandSpec& spec, const std::vector<std::string>& words) {
  const auto fail = [&](const std::string& message) {
    usage_error(spec, message);
    return std::optional<ParsedArgs>();
  };
  ParsedArgs p;
  bool options_done = false;
  for (size_t i = 0; i < words.size(); ++i) {
    const std::string& w = words[i];
    if (options_done || w.size() < 2 || w[0] != '-') {
      p.positionals.push_back(w);
      continue;
    }
    if (w == "--") {
      options_done = true;
      continue;
    }
    std::string flag = w, value;
    bool inline_value = false;
    if (const size_t eq = w.find('='); w.rfind("--", 0) == 0 && eq != std::string::npos) {
      flag = w.substr(0, eq);
      value = w.substr(eq + 1);
      inline_value = true;
    }
    if (spec.switches.count(flag) || flag == "--json") {
      if (inline_value) return fail(flag + " takes no value ('" + w + "')");
      p.switches.insert(flag);
      continue;
    }
    if (!spec.value_flags.count(flag)) return fail("unknown option '" + w + "'");
    // A following option is not taken as the value: "-o --overwrite" lacks
    // its folder. A value that starts with "--" can be given as --flag=VALUE.
    if (!inline_value) {
      if (i + 1 >= words.size() || words[i + 1].rfind("--", 0) == 0)
        return fail(flag + " needs a value");
      value = words[++i];
    }
    if (value.empty()) return fail(flag + " needs a value (got an empty one)");
    p.values[flag] = value;
  }
  if (p.positionals.size() > spec.max_positionals)
    return fail("unexpected argument '" + p.positionals[spec.max_positionals] + "'");
  if (p.positionals.size() < spec.min_positionals) return fail(spec.missing);
  return p;
}

// Whether the command prints JSON: --json before or after the command.
bool json_output(const Cli& c, const ParsedArgs& p) { return c.json || p.has("--json"); }

// ---- names and values ------------------------------------------------------

std::string sweep_name(const std::string& s) { return s.rfind("sweeps/", 0) == 0 ? s : "sweeps/" + s; }
bool is_job(const std::string& s) { return s.find("/jobs/") != std::string::npos; }

// The API's names ("SUCCEEDED"), for JSON and CSV.
std::string state_name(pb::Job::State s) { return pb::Job::State_Name(s); }
// Words for people ("succeeded"), in tables and text.
std::string state_word(pb::Job::State s) { return enum_word(pb::Job::State_Name(s)); }
std::string sweep_state_word(pb::Sweep::State s) { return enum_word(pb::Sweep::State_Name(s)); }

std::string value_text(const pb::SweepValue& v) {
  std::ostringstream o;
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: o << v.double_value(); break;
    case pb::SweepValue::kInt64Value: o << v.int64_value(); break;
    case pb::SweepValue::kStringValue: o << v.string_value(); break;
    case pb::SweepValue::kBoolValue: o << (v.bool_value() ? "true" : "false"); break;
    case pb::SweepValue::kVectorValue:
      o << "[" << v.vector_value().x() << " " << v.vector_value().y() << " " << v.vector_value().z() << "]";
      break;
    default: break;
  }
  return o.str();
}

// JSON has no NaN or infinity: they become null.
std::string json_number(double x) { return std::isfinite(x) ? shortest(x) : "null"; }

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (size_t i = 0; i < s.size(); ++i) {
    const char ch = s[i];
    const auto u = static_cast<unsigned char>(ch);
    if (u >= 0x80) {
      // JSON text is UTF-8 (RFC 8259): a byte that starts no valid sequence
      // (a local file name in another encoding) becomes U+FFFD.
      const size_t n = utf8_sequence(s, i);
      if (n == 0) {
        out += "\xEF\xBF\xBD";
      } else {
        out.append(s, i, n);
        i += n - 1;
      }
      continue;
    }
    switch (ch) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      default:
        if (u < 0x20 || u == 0x7f) {
          char hex[8];
          std::snprintf(hex, sizeof hex, "\\u%04x", u);
          out += hex;
        } else {
          out += ch;
        }
    }
  }
  return out + "\"";
}

std::string json_value(const pb::SweepValue& v) {
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: return json_number(v.double_value());
    case pb::SweepValue::kInt64Value: return std::to_string(v.int64_value());
    case pb::SweepValue::kStringValue: return json_string(v.string_value());
    case pb::SweepValue::kBoolValue: return v.bool_value() ? "true" : "false";
    case pb::SweepValue::kVectorValue: {
      const auto& p = v.vector_value();
      return "[" + json_number(p.x()) + ", " + json_number(p.y()) + ", " + json_number(p.z()) + "]";
    }
    default: return "null";
  }
}

// A JSON object built key by key, on one line; values are JSON text. Keys
// keep the order they were added in.
class JsonObject {
 public:
  JsonObject& raw(const std::string& key, const std::string& json) {
    body_ += (body_.empty() ? "" : ", ") + json_string(key) + ": " + json;
    return *this;
  }
  JsonObject& str(const std::string& key, const std::string& s) { return raw(key, json_string(s)); }
  JsonObject& num(const std::string& key, double x) { return raw(key, json_number(x)); }
  JsonObject& integer(const std::string& key, int64_t n) { return raw(key, std::to_string(n)); }
  JsonObject& boolean(const std::string& key, bool b) { return raw(key, b ? "true" : "false"); }
  std::string text() const { return "{" + body_ + "}"; }

 private:
  std::string body_;
};

std::string json_array(const std::vector<std::string>& items) {
  std::string out = "[";
  for (size_t i = 0; i < items.size(); ++i) out += (i ? ", " : "") + items[i];
  return out + "]";
}

// A protobuf map as a JSON object with its keys sorted (a protobuf map's
// own order is unspecified).
template <class Map, class Value>
std::string json_map(const Map& m, Value value) {
  std::vector<std::string> keys;
  for (const auto& kv : m) keys.push_back(kv.first);
  std::sort(keys.begin(), keys.end());
  JsonObject o;
  for (const auto& k : keys) o.raw(k, value(m.at(k)));
  return o.text();
}

// RFC 3339 in UTC ("2024-05-01T12:00:00.250Z"); null when not set.
std::string json_time(bool has, const google::protobuf::Timestamp& t) {
  return has ? json_string(google::protobuf::util::TimeUtil::ToString(t)) : "null";
}

// Checked number parsing for options: the whole word must be the number.
std::optional<double> parse_double(const std::string& s) {
  if (s.empty()) return std::nullopt;
  char* end = nullptr;
  errno = 0;
  const double x = std::strtod(s.c_str(), &end);
  if (*end != '\0' || errno == ERANGE) return std::nullopt;
  return x;
}

// ---- server calls ----------------------------------------------------------

// One job with its scene and attempts (JOB_VIEW_FULL).
grpc::Status get_job(const Cli& c, const std::string& name, pb::Job* out) {
  pb::GetJobRequest req;
  req.set_name(name);
  req.set_view(pb::JOB_VIEW_FULL);
  grpc::ClientContext ctx;
  c.context(ctx);
  return c.stub->GetJob(&ctx, req, out);
}

grpc::Status all_jobs(const Cli& c, const std::string& sweep, std::vector<pb::Job>& out, pb::JobView view) {
  std::string token;
  do {
    pb::ListJobsRequest req;
    req.set_parent(sweep);
    req.set_page_size(500);
    req.set_page_token(token);
    req.set_view(view);
    pb::ListJobsResponse resp;
    grpc::ClientContext ctx;
    c.context(ctx);
    const grpc::Status st = c.stub->ListJobs(&ctx, req, &resp);
    if (!st.ok()) return st;
    for (const auto& j : resp.jobs()) out.push_back(j);
    token = resp.next_page_token();
  } while (!token.empty());
  return grpc::Status::OK;
}

// ---- JSON forms of the API's resources (--json) ------------------------------

std::string counts_json(const pb::JobCounts& n) {
  return JsonObject()
      .integer("total", n.total())
      .integer("queued", n.queued())
      .integer("leased", n.leased())
      .integer("running", n.running())
      .integer("succeeded", n.succeeded())
      .integer("failed", n.failed())
      .integer("cancelled", n.cancelled())
      .text();
}

JsonObject sweep_json(const pb::Sweep& s) {
  std::vector<std::string> keys;
  for (const auto& k : s.axis_keys()) keys.push_back(json_string(k));
  JsonObject o;
  o.str("name", s.name())
      .str("display_name", s.display_name())
      .str("state", pb::Sweep::State_Name(s.state()))
      .raw("job_counts", counts_json(s.job_counts()))
      .raw("axis_keys", json_array(keys))
      .integer("max_attempts", s.max_attempts())
      .integer("priority", s.priority())
      .num("checkpoint_every", s.checkpoint_every())
      .boolean("reuse", s.reuse())
      .str("request_id", s.request_id())
      .raw("create_time", json_time(s.has_create_time(), s.create_time()))
      .raw("update_time", json_time(s.has_update_time(), s.update_time()));
  return o;
}

std::string optional_json(bool has, double x) { return has ? json_number(x) : "null"; }

std::string progress_json(const pb::Job& j) {
  if (!j.has_progress()) return "null";
  const pb::Progress& g = j.progress();
  return JsonObject()
      .num("fraction", g.fraction())
      .num("simulated_time_s", g.simulated_time_s())
      .num("t_end_s", g.t_end_s())
      .raw("slip_over_vt", optional_json(g.has_slip_over_vt(), g.slip_over_vt()))
      .raw("slip_over_vt_sem", optional_json(g.has_slip_over_vt_sem(), g.slip_over_vt_sem()))
      .boolean("steady", g.steady())
      .num("wall_seconds", g.wall_seconds())
      .raw("update_time", json_time(g.has_update_time(), g.update_time()))
      .text();
}

// The result's numbers, units, file size and checksum (texts such as
// scene_toml are left out); null without a result.
std::string result_json(const pb::Job& j) {
  if (!j.has_result()) return "null";
  const pb::ResultSummary& r = j.result();
  return JsonObject()
      .raw("numbers", json_map(r.numbers(), [](double x) { return json_number(x); }))
      .raw("units", json_map(r.units(), [](const std::string& u) { return json_string(u); }))
      .integer("file_size_bytes", r.file_size_bytes())
      .str("file_sha256", r.file_sha256())
      .text();
}

// "SUCCEEDED", "LEASE_EXPIRED", ...; "RUNNING" for an attempt not ended.
std::string outcome_name(const pb::Attempt& at) {
  if (at.outcome() == pb::ATTEMPT_OUTCOME_UNSPECIFIED && !at.has_end_time()) return "RUNNING";
  std::string n = pb::AttemptOutcome_Name(at.outcome());
  const std::string prefix = "ATTEMPT_OUTCOME_";
  return n.rfind(prefix, 0) == 0 ? n.substr(prefix.size()) : n;
}

std::string attempt_json(const pb::Attempt& at) {
  return JsonObject()
      .integer("number", at.number())
      .str("outcome", outcome_name(at))
      .str("message", at.message())
      .str("worker_id", at.worker_id())
      .str("host", at.host())
      .raw("slurm_job_id", at.has_slurm_job_id() ? json_string(at.slurm_job_id()) : "null")
      .raw("slurm_array_task_id", at.has_slurm_array_task_id() ? json_string(at.slurm_array_task_id()) : "null")
      .raw("start_time", json_time(at.has_start_time(), at.start_time()))
      .raw("end_time", json_time(at.has_end_time(), at.end_time()))
      .num("start_simulated_time_s", at.start_simulated_time_s())
      .num("end_simulated_time_s", at.end_simulated_time_s())
      .boolean("resumed_from_checkpoint", at.resumed_from_checkpoint())
      .text();
}

// "64,150 particles, 23,328 cells, about 162 MiB of memory" (the server's
// estimate of what the job needs; cells left out for DEM-only scenes).
std::string estimate_text(const pb::ResourceEstimate& e) {
  const auto commas = [](int64_t v) {
    const std::string d = std::to_string(v);
    std::string out;
    for (size_t i = 0; i < d.size(); ++i) {
      if (i > 0 && (d.size() - i) % 3 == 0) out += ',';
      out += d[i];
    }
    return out;
  };
  std::string out = commas(e.particles()) + (e.particles() == 1 ? " particle" : " particles");
  if (e.cells() > 0) out += ", " + commas(e.cells()) + " cells";
  double v = static_cast<double>(e.memory_bytes());
  const char* units[] = {"bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
  int u = 0;
  while (v >= 1024.0 && u < 6) {
    v /= 1024.0;
    ++u;
  }
  char buf[48];
  if (u == 0) std::snprintf(buf, sizeof buf, "%.0f %s", v, units[u]);
  else std::snprintf(buf, sizeof buf, v >= 100 ? "%.0f %s" : v >= 10 ? "%.1f %s" : "%.2f %s", v, units[u]);
  return out + ", about " + buf + " of memory";
}

// One job; with `full`, also its scene and attempts (JOB_VIEW_FULL).
std::string job_json(const pb::Job& j, bool full) {
  JsonObject o;
  o.str("name", j.name())
      .integer("index", j.index())
      .str("state", state_name(j.state()))
      .raw("point", json_map(j.point(), [](const pb::SweepValue& v) { return json_value(v); }))
      .integer("replicate", j.replicate())
      .integer("seed", j.seed())
      .integer("attempt_count", j.attempt_count())
      .integer("max_attempts", j.max_attempts())
      .integer("resumed_attempts", j.resumed_attempts())
      .raw("estimate", j.has_resource_estimate()
                           ? JsonObject()
                                 .integer("particles", j.resource_estimate().particles())
                                 .integer("cells", j.resource_estimate().cells())
                                 .integer("memory_bytes", j.resource_estimate().memory_bytes())
                                 .text()
                           : std::string("null"))
      .raw("checkpoint_simulated_time_s",
           optional_json(j.has_checkpoint_simulated_time_s(), j.checkpoint_simulated_time_s()))
      .str("failure_reason", j.failure_reason())
      .raw("progress", progress_json(j))
      .raw("result", result_json(j))
      .str("scene_hash", j.scene_hash())
      .str("reused_from", j.reused_from())
      .str("checkpoint_from", j.checkpoint_from())
      .raw("create_time", json_time(j.has_create_time(), j.create_time()))
      .raw("update_time", json_time(j.has_update_time(), j.update_time()));
  if (full) {
    std::vector<std::string> attempts;
    for (const auto& at : j.attempts()) attempts.push_back(attempt_json(at));
    o.raw("attempts", json_array(attempts)).str("scene_toml", j.scene_toml());
  }
  return o.text();
}

// ---- submit ------------------------------------------------------------------

const CommandSpec kSubmit{"submit", "SWEEP.toml [--request-id ID] [--no-reuse]", {"--request-id"}, {"--no-reuse"}, 1, 1,
                          "needs a sweep file"};

int cmd_submit(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kSubmit, a);
  if (!p) return 2;
  const std::string file = p->positionals[0];
  const std::string request_id = p->value("--request-id");
  std::ifstream in(file);
  if (!in) {
    std::cerr << "wetbed submit: cannot read " << file << "\n";
    return 2;
  }
  const std::string text((std::istreambuf_iterator<char>(in)), {});
  pb::SubmitSweepRequest req;
  req.set_sweep_toml(text);
  req.set_source_name(fs::path(file).filename().string());
  // A retried submission of the same file must not create a second sweep:
  // by default the request id is the file content's hash (marked for
  // --no-reuse, which asks for another sweep than the plain submission).
  const bool no_reuse = p->has("--no-reuse");
  req.set_no_reuse(no_reuse);
  req.set_request_id(request_id.empty() ? wetbed::sha256_hex(text) + (no_reuse ? "-no-reuse" : "") : request_id);
  pb::SubmitSweepResponse resp;
  grpc::ClientContext ctx;
  c.context(ctx, 120);
  const grpc::Status st = c.stub->SubmitSweep(&ctx, req, &resp);
  if (!st.ok()) return exit_for(st);
  if (json_output(c, *p)) {
    std::cout << JsonObject()
                     .str("sweep", resp.sweep().name())
                     .str("display_name", resp.sweep().display_name())
                     .integer("jobs", resp.sweep().job_counts().total())
                     .boolean("duplicate_request", resp.duplicate_request())
                     .str("request_id", req.request_id())
                     .text()
              << "\n";
  } else {
    // The first line is parsed by scripts (the sweep name is its first word).
    std::cout << resp.sweep().name() << (resp.duplicate_request() ? " (already submitted)" : "") << "  "
              << count_noun(resp.sweep().job_counts().total(), "job");
    // A new sweep's succeeded jobs took earlier results (nothing has run yet).
    if (!resp.duplicate_request() && resp.sweep().job_counts().succeeded() > 0)
      std::cout << ", " << resp.sweep().job_counts().succeeded() << " reused from earlier results";
    std::cout << "\n";
  }
  // The hash as request id also means an unchanged file never becomes a new
  // sweep; say how to get one when that is what was meant.
  if (resp.duplicate_request()) {
    if (request_id.empty())
      std::cerr << "the same file was submitted before; to submit it again as a new sweep, pass --request-id NEW_ID\n";
    else
      std::cerr << "request id '" << request_id << "' was used before; to submit a new sweep, pass another --request-id\n";
  }
  return 0;
}

// ---- status ------------------------------------------------------------------

const CommandSpec kStatus{"status", "[SWEEP | JOB]", {}, {}, 0, 1, ""};

// "2 jobs: 0 queued, 1 running, 1 succeeded, 0 failed, 0 cancelled"
std::string counts_text(const pb::JobCounts& n) {
  return count_noun(n.total(), "job") + ": " + std::to_string(n.queued()) + " queued, " +
         std::to_string(n.leased() + n.running()) + " running, " + std::to_string(n.succeeded()) + " succeeded, " +
         std::to_string(n.failed()) + " failed, " + std::to_string(n.cancelled()) + " cancelled";
}

void print_counts(const pb::JobCounts& n) { std::cout << counts_text(n); }

int status_all(const Cli& c, bool json) {
  std::vector<std::string> rows;  // --json
  TextTable table;  // the text: columns as wide as their widest value
  for (const char* column : {"sweep", "name", "state", "jobs"}) table.add_column(column);
  std::string token;
  do {
    pb::ListSweepsRequest req;
    req.set_page_size(100);
    req.set_page_token(token);
    pb::ListSweepsResponse resp;
    grpc::ClientContext ctx;
    c.context(ctx);
    const grpc::Status st = c.stub->ListSweeps(&ctx, req, &resp);
    if (!st.ok()) return exit_for(st);
    for (const auto& s : resp.sweeps()) {
      if (json) {
        rows.push_back(sweep_json(s).text());
        continue;
      }
      table.add_row({s.name(), s.display_name(), sweep_state_word(s.state()), counts_text(s.job_counts())});
    }
    token = resp.next_page_token();
  } while (!token.empty());
  if (json) std::cout << JsonObject().raw("sweeps", json_array(rows)).text() << "\n";
  else std::cout << table.render(false);
  return 0;
}

int status_job(const Cli& c, const std::string& name, bool json) {
  pb::Job j;
  const grpc::Status st = get_job(c, name, &j);
  if (!st.ok()) return exit_for(st);
  if (json) {
    std::cout << job_json(j, true) << "\n";
    return 0;
  }
  std::cout << j.name() << "  " << state_word(j.state()) << "  attempts " << j.attempt_count() << " of "
            << j.max_attempts() << "\n";
  for (const auto& [k, v] : j.point()) std::cout << "  " << k << " = " << value_text(v) << "\n";
  if (!j.failure_reason().empty()) std::cout << "  failure: " << j.failure_reason() << "\n";
  if (!j.reused_from().empty()) std::cout << "  reused from " << j.reused_from() << " (same scene_hash; not run)\n";
  if (!j.start_from().empty()) std::cout << "  branches from " << j.start_from() << "'s checkpoint (start_from)\n";
  else if (!j.checkpoint_from().empty()) std::cout << "  checkpoint from " << j.checkpoint_from() << " (same scene_hash)\n";
  if (j.has_checkpoint_simulated_time_s())
    std::cout << "  checkpoint at t = " << j.checkpoint_simulated_time_s() << " s\n";
  if (j.resumed_attempts() > 0) std::cout << "  resumed " << j.resumed_attempts() << (j.resumed_attempts() == 1 ? " time" : " times") << " from a checkpoint\n";
  if (j.has_resource_estimate()) std::cout << "  needs " << estimate_text(j.resource_estimate()) << " (estimate)\n";
  for (const auto& at : j.attempts()) {
    std::cout << "  attempt " << at.number() << ": worker " << at.worker_id() << " on " << at.host();
    if (at.has_slurm_job_id()) {
      std::cout << " (slurm " << at.slurm_job_id();
      if (at.has_slurm_array_task_id()) std::cout << "_" << at.slurm_array_task_id();
      std::cout << ")";
    }
    std::cout << "  " << enum_word(outcome_name(at)) << "  t " << at.start_simulated_time_s() << " -> "
              << at.end_simulated_time_s() << " s";
    if (at.resumed_from_checkpoint()) std::cout << "  resumed";
    if (!at.message().empty()) std::cout << "  (" << at.message() << ")";
    std::cout << "\n";
  }
  return 0;
}

int status_sweep(const Cli& c, const std::string& name, bool json) {
  pb::GetSweepRequest req;
  req.set_name(sweep_name(name));
  pb::Sweep s;
  grpc::ClientContext ctx;
  c.context(ctx);
  const grpc::Status st = c.stub->GetSweep(&ctx, req, &s);
  if (!st.ok()) return exit_for(st);
  if (json) {
    std::vector<pb::Job> jobs;
    const grpc::Status js = all_jobs(c, s.name(), jobs, pb::JOB_VIEW_BASIC);
    if (!js.ok()) return exit_for(js);
    std::vector<std::string> rows;
    for (const auto& j : jobs) rows.push_back(job_json(j, false));
    std::cout << sweep_json(s).raw("jobs", json_array(rows)).text() << "\n";
    return 0;
  }
  std::cout << s.name() << "  " << s.display_name() << "  " << sweep_state_word(s.state()) << "\n  ";
  print_counts(s.job_counts());
  std::cout << "\n";
  std::vector<pb::Job> jobs;
  const grpc::Status js = all_jobs(c, s.name(), jobs, pb::JOB_VIEW_BASIC);
  if (!js.ok()) return exit_for(js);
  size_t name_width = 0;
  for (const auto& j : jobs) name_width = std::max(name_width, display_width(j.name()));
  for (const auto& j : jobs) {
    std::cout << "  " << pad_right(j.name(), name_width + 2) << pad_right(state_word(j.state()), 10);
    for (const auto& [k, v] : j.point()) std::cout << " " << k << "=" << value_text(v);
    if (j.resumed_attempts() > 0) std::cout << "  (resumed)";
    if (!j.reused_from().empty()) std::cout << "  (reused from " << j.reused_from() << ")";
    std::cout << "\n";
  }
  return 0;
}

int cmd_status(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kStatus, a);
  if (!p) return 2;
  const bool json = json_output(c, *p);
  if (p->positionals.empty()) return status_all(c, json);
  const std::string& name = p->positionals[0];
  return is_job(name) ? status_job(c, name, json) : status_sweep(c, name, json);
}

// ---- watch -------------------------------------------------------------------

const CommandSpec kWatch{"watch", "SWEEP [--interval S]", {"--interval"}, {}, 1, 1, "needs a sweep name"};
constexpr double kMinInterval = 0.1, kMaxInterval = 3600.0;
// How long watch waits out an unreachable server (a restart) before giving up.
constexpr std::chrono::seconds kWatchRetryFor{60};

std::string bar(double f, int width = 24) {
  const int n = static_cast<int>(std::lround(std::clamp(f, 0.0, 1.0) * width));
  return "[" + std::string(static_cast<size_t>(n), '#') + std::string(static_cast<size_t>(width - n), '.') + "]";
}

// The --interval value, or nothing after printing why it is refused.
std::optional<double> watch_interval(const ParsedArgs& p) {
  if (!p.has("--interval")) return 2.0;
  const std::string text = p.value("--interval");
  const std::optional<double> s = parse_double(text);
  const std::string range = "allowed " + shortest(kMinInterval) + " <= S <= " + shortest(kMaxInterval) + " seconds";
  if (!s || !std::isfinite(*s)) {
    usage_error(kWatch, "--interval = '" + text + "' is not a finite number (" + range + ")");
    return std::nullopt;
  }
  if (*s < kMinInterval || *s > kMaxInterval) {
    usage_error(kWatch, "--interval = " + text + " is out of range: " + range);
    return std::nullopt;
  }
  return s;
}

// One update as a line of JSON (watch --json).
void watch_json_line(const std::string& sweep, const std::vector<pb::Job>& jobs, int64_t done, int64_t failed,
                     double overall) {
  std::vector<std::string> rows;
  for (const auto& j : jobs) {
    const bool finished = j.state() == pb::Job::SUCCEEDED || j.state() == pb::Job::FAILED ||
                          j.state() == pb::Job::CANCELLED;
    const pb::Progress& g = j.progress();
    rows.push_back(JsonObject()
                       .str("job", j.name())
                       .str("state", state_name(j.state()))
                       .num("fraction", finished ? 1.0 : g.fraction())
                       .raw("slip_over_vt", optional_json(g.has_slip_over_vt(), g.slip_over_vt()))
                       .raw("slip_over_vt_sem", optional_json(g.has_slip_over_vt_sem(), g.slip_over_vt_sem()))
                       .str("failure_reason", j.failure_reason())
                       .text());
  }
  std::cout << JsonObject()
                   .str("sweep", sweep)
                   .integer("total", static_cast<int64_t>(jobs.size()))
                   .integer("finished", done)
                   .integer("failed", failed)
                   .num("fraction", overall)
                   .boolean("done", done == static_cast<int64_t>(jobs.size()))
                   .raw("jobs", json_array(rows))
                   .text()
            << "\n"
            << std::flush;
}

bool finished_state(pb::Job::State s) {
  return s == pb::Job::SUCCEEDED || s == pb::Job::FAILED || s == pb::Job::CANCELLED;
}

// The sweep's jobs counted by state (as the server's JobCounts), with the
// mean fraction done (a finished job counts as whole).
struct WatchTally {
  pb::JobCounts counts;
  int64_t finished = 0;
  double fraction = 1.0;
  bool done() const { return finished == counts.total(); }
};

WatchTally tally(const std::vector<pb::Job>& jobs) {
  WatchTally t;
  double sum = 0.0;
  for (const auto& j : jobs) {
    pb::JobCounts& n = t.counts;
    n.set_total(n.total() + 1);
    switch (j.state()) {
      case pb::Job::QUEUED: n.set_queued(n.queued() + 1); break;
      case pb::Job::LEASED: n.set_leased(n.leased() + 1); break;
      case pb::Job::RUNNING: n.set_running(n.running() + 1); break;
      case pb::Job::SUCCEEDED: n.set_succeeded(n.succeeded() + 1); break;
      case pb::Job::FAILED: n.set_failed(n.failed() + 1); break;
      case pb::Job::CANCELLED: n.set_cancelled(n.cancelled() + 1); break;
      default: break;
    }
    const bool finished = finished_state(j.state());
    t.finished += finished;
    sum += finished ? 1.0 : j.progress().fraction();
  }
  if (!jobs.empty()) t.fraction = sum / static_cast<double>(jobs.size());
  return t;
}

// Text on one line: newlines and tabs of a message become spaces.
std::string one_line(std::string s) {
  for (char& ch : s)
    if (ch == '\n' || ch == '\r' || ch == '\t') ch = ' ';
  return s;
}

// What follows a job's state in watch: why a failed or cancelled job ended,
// and the live slip estimate where there is one.
std::string job_detail(const pb::Job& j) {
  std::string out;
  if ((j.state() == pb::Job::FAILED || j.state() == pb::Job::CANCELLED) && !j.failure_reason().empty())
    out += ": " + one_line(j.failure_reason());
  const pb::Progress& g = j.progress();
  if (g.has_slip_over_vt()) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "  slip/v_t %.4g", g.slip_over_vt());
    out += buf;
    if (g.has_slip_over_vt_sem()) {
      std::snprintf(buf, sizeof buf, " +- %.4g", g.slip_over_vt_sem());
      out += buf;
    }
  }
  return out;
}

// The size of the terminal on stdout; 0 x 0 when unknown.
struct TerminalSize {
  size_t rows = 0, columns = 0;
};

TerminalSize terminal_size() {
  winsize w{};
  if (::ioctl(STDOUT_FILENO, TIOCGWINSZ, &w) != 0) return {};
  return {w.ws_row, w.ws_col};
}

// watch on a terminal: the board of progress bars, redrawn in place (the
// cursor goes back up over the last frame, which is then erased). Lines are
// cut to the terminal's width and the board to its height, as a wrapped or
// scrolled-off line could not be drawn over.
class WatchBoard {
 public:
  void draw(const std::vector<pb::Job>& jobs, const WatchTally& t) {
    const TerminalSize term = terminal_size();
    size_t name_width = 0;
    for (const auto& j : jobs) name_width = std::max(name_width, display_width(j.name()));
    std::vector<std::string> lines;
    for (const auto& j : jobs) {
      const double f = finished_state(j.state()) ? 1.0 : j.progress().fraction();
      lines.push_back(pad_right(j.name(), name_width) + " " + bar(f) + " " + pad_right(state_word(j.state()), 9) +
                      job_detail(j));
    }
    if (term.rows > 3 && lines.size() > term.rows - 2) {
      const size_t shown = term.rows - 3;
      const size_t hidden = lines.size() - shown;
      lines.resize(shown);
      lines.push_back("(" + count_noun(static_cast<int64_t>(hidden), "more job") + ")");
    }
    lines.push_back("overall " + bar(t.fraction, 40) + " " + std::to_string(t.finished) + "/" +
                    std::to_string(t.counts.total()) + " finished");
    std::string out;
    if (drawn_lines_ > 0) out += "\r\x1b[" + std::to_string(drawn_lines_) + "A\x1b[J";
    for (std::string line : lines) {
      if (term.columns > 1) line = wetbed::client::truncate_to_width(line, term.columns - 1);
      while (!line.empty() && line.back() == ' ') line.pop_back();
      out += line + "\n";
    }
    std::cout << out << std::flush;
    drawn_lines_ = lines.size();
  }

 private:
  size_t drawn_lines_ = 0;  // of the frame on screen
};

// watch into a file or pipe: one line per change of a job's state (a job
// first seen queued is no change), the counts when it starts and when the
// sweep has ended.
class WatchLog {
 public:
  void report(const std::string& sweep, const std::vector<pb::Job>& jobs, const WatchTally& t) {
    std::string out;
    if (!started_) out += sweep + ": " + counts_text(t.counts) + "\n";
    for (const auto& j : jobs) {
      const auto it = last_.find(j.name());
      const bool changed = it == last_.end() ? j.state() != pb::Job::QUEUED : it->second != j.state();
      last_[j.name()] = j.state();
      if (changed) out += j.name() + "  " + state_word(j.state()) + job_detail(j) + "\n";
    }
    if (t.done()) out += sweep + " ended: " + counts_text(t.counts) + "\n";
    started_ = true;
    std::cout << out << std::flush;
  }

 private:
  bool started_ = false;
  std::map<std::string, pb::Job::State> last_;
};

// How watch ends: 1 when a job failed, else 8 when a job was cancelled, else 0.
int watch_exit_code(const WatchTally& t) {
  if (t.counts.failed() > 0) return 1;
  if (t.counts.cancelled() > 0) return 8;
  return 0;
}

int cmd_watch(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kWatch, a);
  if (!p) return 2;
  const std::optional<double> interval = watch_interval(*p);
  if (!interval) return 2;
  const std::string name = sweep_name(p->positionals[0]);
  const bool json = json_output(c, *p);
  const bool tty = !json && isatty(STDOUT_FILENO);
  WatchBoard board;
  WatchLog log;
  using Clock = std::chrono::steady_clock;
  std::optional<Clock::time_point> failing_since;
  bool reached = false;
  for (;;) {
    std::vector<pb::Job> jobs;
    const grpc::Status st = all_jobs(c, name, jobs, pb::JOB_VIEW_BASIC);
    if (!st.ok()) {
      // Before the first answer an error is the user's (a wrong address or
      // name): fail at once. Afterwards wait out a server restart.
      if (!reached || !transient(st)) return exit_for(st);
      if (!failing_since) {
        failing_since = Clock::now();
        std::cerr << "(server unreachable, retrying)\n";
      } else if (Clock::now() - *failing_since > kWatchRetryFor) {
        return exit_for(st);
      }
      std::this_thread::sleep_for(std::chrono::duration<double>(std::max(*interval, 2.0)));
      continue;
    }
    reached = true;
    failing_since.reset();
    const WatchTally t = tally(jobs);
    if (json) watch_json_line(name, jobs, t.finished, t.counts.failed(), t.fraction);
    else if (tty) board.draw(jobs, t);
    else log.report(name, jobs, t);
    if (t.done()) return watch_exit_code(t);
    std::this_thread::sleep_for(std::chrono::duration<double>(*interval));
  }
}

// ---- results -----------------------------------------------------------------

const CommandSpec kResults{"results", "SWEEP [--format table|csv|json] [--group]", {"--format"}, {"--group"}, 1, 1,
                           "needs a sweep name"};

// The summary numbers worth a column, in this order, when any job has them.
const char* kPreferred[] = {"slip_over_vt_mean", "slip_over_vt_std", "slip_over_vt_sem", "steady", "Z_mean", "Z_std",
                            "agglomerate_mean_size", "agglomerate_weighted_size", "domain_limited", "v_t",
                            "restitution", "contact_time_s", "Z_final", "t_end_s", "wall_seconds"};

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

// A swept value in its exact form, for CSV: numbers shortest (0.1, 3e-07),
// vectors "[x y z]".
std::string value_exact(const pb::SweepValue& v) {
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: return shortest(v.double_value());
    case pb::SweepValue::kVectorValue: {
      const auto& p = v.vector_value();
      return "[" + shortest(p.x()) + " " + shortest(p.y()) + " " + shortest(p.z()) + "]";
    }
    default: return value_text(v);
  }
}

bool is_number(const pb::SweepValue& v) {
  return v.kind_case() == pb::SweepValue::kDoubleValue || v.kind_case() == pb::SweepValue::kInt64Value;
}

// A job's summary value `key`, or nothing: when the job has none, and for an
// error of the mean (`_sem`) of a run that found no steady state, whose
// summary holds 0 in its place, not a measured error.
std::optional<double> result_number(const pb::Job& j, const std::string& key) {
  const auto& numbers = j.result().numbers();
  const auto it = numbers.find(key);
  if (it == numbers.end()) return std::nullopt;
  if (ends_with(key, "_sem")) {
    const auto steady = numbers.find("steady");
    if (steady != numbers.end() && steady->second == 0.0) return std::nullopt;
  }
  return it->second;
}

// The columns of a results table: the swept keys in the sweep's axis
// order, then the jobs' other point keys ("seed") sorted (numeric: every
// job's value is a number); the preferred summary numbers that any job has.
struct ResultColumns {
  std::vector<std::string> axes, numbers;
  std::set<std::string> numeric_axes;
};

ResultColumns result_columns(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  ResultColumns c;
  std::set<std::string> seen, not_numeric, present;
  for (const auto& j : jobs) {
    for (const auto& [k, v] : j.point()) {
      seen.insert(k);
      if (!is_number(v)) not_numeric.insert(k);
    }
    for (const auto& kv : j.result().numbers()) present.insert(kv.first);
  }
  for (const auto& k : axis_keys)
    if (seen.erase(k)) c.axes.push_back(k);
  c.axes.insert(c.axes.end(), seen.begin(), seen.end());  // a std::set: sorted
  for (const auto& k : c.axes)
    if (!not_numeric.count(k)) c.numeric_axes.insert(k);
  for (const char* k : kPreferred)
    if (present.count(k)) c.numbers.push_back(k);
  return c;
}

// Replicates of one point: the jobs whose points are equal but for "seed".
struct ReplicateGroup {
  std::map<std::string, pb::SweepValue> point;  // without "seed"
  std::vector<const pb::Job*> jobs;
};

std::vector<ReplicateGroup> group_replicates(const std::vector<pb::Job>& jobs) {
  std::vector<ReplicateGroup> groups;
  std::map<std::string, size_t> index;  // the point as text -> its group
  for (const auto& j : jobs) {
    std::map<std::string, pb::SweepValue> point;
    std::string key;
    for (const auto& [k, v] : j.point()) {
      if (k == "seed") continue;
      point[k] = v;
    }
    for (const auto& [k, v] : point) key += k + "=" + value_exact(v) + "\n";
    const auto [it, added] = index.emplace(key, groups.size());
    if (added) groups.push_back({point, {}});
    groups[it->second].jobs.push_back(&j);
  }
  return groups;
}

// The summary numbers a group combines: the preferred ones but the per-run
// errors (_std, _sem), which do not average.
std::vector<std::string> grouped_numbers(const ResultColumns& c) {
  std::vector<std::string> out;
  for (const auto& k : c.numbers)
    if (!ends_with(k, "_std") && !ends_with(k, "_sem")) out.push_back(k);
  return out;
}

// One grouped row's statistics: per quantity, over the group's succeeded jobs.
struct GroupRow {
  const ReplicateGroup* group = nullptr;
  int64_t succeeded = 0;
  std::vector<wetbed::client::ReplicateStats> stats;  // one per grouped number
};

std::vector<GroupRow> group_rows(const std::vector<ReplicateGroup>& groups, const std::vector<std::string>& numbers) {
  std::vector<GroupRow> rows;
  for (const auto& g : groups) {
    GroupRow r;
    r.group = &g;
    for (const pb::Job* j : g.jobs) r.succeeded += j->state() == pb::Job::SUCCEEDED;
    for (const auto& k : numbers) {
      std::vector<double> values;
      for (const pb::Job* j : g.jobs)
        if (j->state() == pb::Job::SUCCEEDED)
          if (const auto v = result_number(*j, k)) values.push_back(*v);
      r.stats.push_back(wetbed::client::combine_replicates(values));
    }
    rows.push_back(std::move(r));
  }
  return rows;
}

bool has_replicates(const std::vector<ReplicateGroup>& groups) {
  return std::any_of(groups.begin(), groups.end(), [](const ReplicateGroup& g) { return g.jobs.size() > 1; });
}

std::string axis_cell(const std::map<std::string, pb::SweepValue>& point, const std::string& k, bool exact) {
  const auto it = point.find(k);
  if (it == point.end()) return "";
  return exact ? value_exact(it->second) : value_text(it->second);
}

std::string axis_cell(const pb::Job& j, const std::string& k, bool exact) {
  const auto it = j.point().find(k);
  if (it == j.point().end()) return "";
  return exact ? value_exact(it->second) : value_text(it->second);
}

std::vector<std::string> axes_without_seed(const ResultColumns& c) {
  std::vector<std::string> out;
  for (const auto& k : c.axes)
    if (k != "seed") out.push_back(k);
  return out;
}

// The grouped view's columns: the point, "replicates" (succeeded jobs
// combined), "jobs" (all of the point), then per quantity its mean and
// standard error across replicates (QUANTITY_se).
std::vector<std::string> group_headers(const ResultColumns& c, const std::vector<std::string>& numbers) {
  std::vector<std::string> h = axes_without_seed(c);
  h.push_back("replicates");
  h.push_back("jobs");
  for (const auto& k : numbers) {
    h.push_back(k);
    h.push_back(k + "_se");
  }
  return h;
}

// One grouped row's cells after the point; `number` formats a finite value
// (NaN, a missing error, is an empty cell).
template <class Format>
std::vector<std::string> group_cells(const GroupRow& r, const ResultColumns& c, bool exact, Format number) {
  std::vector<std::string> cells;
  for (const auto& k : axes_without_seed(c)) cells.push_back(axis_cell(r.group->point, k, exact));
  cells.push_back(std::to_string(r.succeeded));
  cells.push_back(std::to_string(r.group->jobs.size()));
  for (const auto& s : r.stats) {
    cells.push_back(std::isnan(s.mean) ? "" : number(s.mean));
    cells.push_back(std::isnan(s.standard_error) ? "" : number(s.standard_error));
  }
  return cells;
}

std::string grouped_table(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const std::vector<std::string> numbers = grouped_numbers(c);
  const std::vector<std::string> headers = group_headers(c, numbers);
  const std::vector<std::string> axes = axes_without_seed(c);
  TextTable t;
  for (size_t i = 0; i < headers.size(); ++i) {
    const bool text_axis = i < axes.size() && !c.numeric_axes.count(axes[i]);
    t.add_column(headers[i], text_axis ? TextTable::Align::left : TextTable::Align::right);
  }
  const std::vector<ReplicateGroup> groups = group_replicates(jobs);  // rows point into it
  for (const auto& r : group_rows(groups, numbers))
    t.add_row(group_cells(r, c, false, [](double x) { return table_number(x); }));
  return t.render();
}

void print_grouped_csv(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const std::vector<std::string> numbers = grouped_numbers(c);
  const auto line = [](const std::vector<std::string>& cells) {
    std::string out;
    for (size_t i = 0; i < cells.size(); ++i) out += (i ? "," : "") + csv_field(cells[i]);
    std::cout << out << "\n";
  };
  line(group_headers(c, numbers));
  const std::vector<ReplicateGroup> groups = group_replicates(jobs);  // rows point into it
  for (const auto& r : group_rows(groups, numbers))
    line(group_cells(r, c, true, [](double x) { return shortest(x); }));
}

void print_grouped_json(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const std::vector<std::string> numbers = grouped_numbers(c);
  const std::vector<ReplicateGroup> groups = group_replicates(jobs);  // rows point into it
  const std::vector<GroupRow> rows = group_rows(groups, numbers);
  std::cout << "[";
  for (size_t i = 0; i < rows.size(); ++i) {
    const GroupRow& r = rows[i];
    JsonObject o;
    for (const auto& [k, v] : r.group->point) o.raw(k, json_value(v));  // a std::map: sorted
    std::vector<std::string> names;
    for (const pb::Job* j : r.group->jobs) names.push_back(json_string(j->name()));
    o.integer("replicates", r.succeeded).raw("jobs", json_array(names));
    for (size_t q = 0; q < numbers.size(); ++q)
      o.raw(numbers[q], optional_json(!std::isnan(r.stats[q].mean), r.stats[q].mean))
          .raw(numbers[q] + "_se", optional_json(!std::isnan(r.stats[q].standard_error), r.stats[q].standard_error));
    std::cout << (i ? ",\n " : "\n ") << o.text();
  }
  std::cout << "\n]\n";
}

void print_results_json(const std::vector<pb::Job>& jobs) {
  std::cout << "[";
  for (size_t r = 0; r < jobs.size(); ++r) {
    const auto& j = jobs[r];
    std::cout << (r ? ",\n " : "\n ") << "{\"job\": " << json_string(j.name())
              << ", \"state\": " << json_string(state_name(j.state()));
    // Keys sorted within the point and within the numbers: a protobuf map's
    // order is unspecified and may change from run to run.
    const std::string point = json_map(j.point(), [](const pb::SweepValue& v) { return json_value(v); });
    std::vector<std::string> keys;
    for (const auto& kv : j.result().numbers()) keys.push_back(kv.first);
    std::sort(keys.begin(), keys.end());
    JsonObject numbers;
    for (const auto& k : keys) {
      const std::optional<double> v = result_number(j, k);
      numbers.raw(k, v ? json_number(*v) : "null");
    }
    const std::string numbers_text = numbers.text();
    for (const std::string* o : {&point, &numbers_text})
      if (o->size() > 2) std::cout << ", " << o->substr(1, o->size() - 2);
    if (!j.failure_reason().empty()) std::cout << ", \"failure_reason\": " << json_string(j.failure_reason());
    std::cout << "}";
  }
  std::cout << "\n]\n";
}

bool any_failure_reason(const std::vector<pb::Job>& jobs) {
  return std::any_of(jobs.begin(), jobs.end(), [](const pb::Job& j) { return !j.failure_reason().empty(); });
}

void print_results_csv(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const bool reasons = any_failure_reason(jobs);
  std::vector<std::string> header = {"job", "state"};
  header.insert(header.end(), c.axes.begin(), c.axes.end());
  header.insert(header.end(), c.numbers.begin(), c.numbers.end());
  if (reasons) header.push_back("failure_reason");
  const auto line = [](const std::vector<std::string>& cells) {
    std::string out;
    for (size_t i = 0; i < cells.size(); ++i) out += (i ? "," : "") + csv_field(cells[i]);
    std::cout << out << "\n";
  };
  line(header);
  for (const auto& j : jobs) {
    std::vector<std::string> cells = {j.name(), state_name(j.state())};
    for (const auto& k : c.axes) cells.push_back(axis_cell(j, k, true));
    for (const auto& k : c.numbers) {
      const std::optional<double> v = result_number(j, k);
      cells.push_back(v ? shortest(*v) : "");
    }
    if (reasons) cells.push_back(j.failure_reason());
    line(cells);
  }
}

// The table: one row per job; then why failed and cancelled jobs ended;
// then, when a point has replicates, the replicates combined.
void print_results_table(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  TextTable t;
  t.add_column("job");
  t.add_column("state");
  for (const auto& k : c.axes)
    t.add_column(k, c.numeric_axes.count(k) ? TextTable::Align::right : TextTable::Align::left);
  for (const auto& k : c.numbers) t.add_column(k, TextTable::Align::right);
  for (const auto& j : jobs) {
    std::vector<std::string> cells = {j.name(), state_word(j.state())};
    for (const auto& k : c.axes) cells.push_back(axis_cell(j, k, false));
    for (const auto& k : c.numbers) {
      const std::optional<double> v = result_number(j, k);
      cells.push_back(v ? table_number(*v) : "");
    }
    t.add_row(std::move(cells));
  }
  std::cout << t.render();
  if (any_failure_reason(jobs)) {
    std::cout << "\n";
    for (const auto& j : jobs)
      if (!j.failure_reason().empty())
        std::cout << j.name() << "  " << state_word(j.state()) << ": " << one_line(j.failure_reason()) << "\n";
  }
  if (has_replicates(group_replicates(jobs)))
    std::cout << "\nreplicates combined (mean over a point's succeeded jobs, _se: standard error across them):\n"
              << grouped_table(jobs, axis_keys);
}

int cmd_results(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kResults, a);
  if (!p) return 2;
  const bool json = json_output(c, *p);
  const std::string format = p->value("--format", json ? "json" : "table");
  if (format != "table" && format != "csv" && format != "json")
    return usage_error(kResults, "--format = '" + format + "': must be table, csv or json");
  if (json && format != "json")
    return usage_error(kResults, "--json and --format " + format + " conflict: give one of them");
  std::vector<pb::Job> jobs;
  const grpc::Status st = all_jobs(c, sweep_name(p->positionals[0]), jobs, pb::JOB_VIEW_FULL);
  if (!st.ok()) return exit_for(st);
  pb::GetSweepRequest req;
  req.set_name(sweep_name(p->positionals[0]));
  pb::Sweep sweep;
  grpc::ClientContext ctx;
  c.context(ctx);
  if (const grpc::Status ss = c.stub->GetSweep(&ctx, req, &sweep); !ss.ok()) return exit_for(ss);
  const std::vector<std::string> axes(sweep.axis_keys().begin(), sweep.axis_keys().end());
  const bool grouped = p->has("--group");
  if (format == "json") grouped ? print_grouped_json(jobs, axes) : print_results_json(jobs);
  else if (format == "csv") grouped ? print_grouped_csv(jobs, axes) : print_results_csv(jobs, axes);
  else if (grouped) std::cout << grouped_table(jobs, axes);
  else print_results_table(jobs, axes);
  return 0;
}

// ---- download ----------------------------------------------------------------

const CommandSpec kDownload{"download", "SWEEP|JOB [-o DIR] [--overwrite]", {"-o"}, {"--overwrite"}, 1, 1,
                            "needs a sweep or job name"};

std::string errno_text() { return std::strerror(errno); }

// Reads a whole file; false if it cannot be read.
bool read_file(const fs::path& path, std::string& out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  out.assign(std::istreambuf_iterator<char>(in), {});
  return !in.bad();
}

bool write_all(int fd, const std::string& data) {
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t w = ::write(fd, data.data() + done, data.size() - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    done += static_cast<size_t>(w);
  }
  return true;
}

// Flushes a folder's entries (a rename in it) to disk.
bool sync_folder(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

// Writes `data` to `out` so that `out` is either the old file or the whole
// new one, also after a crash: a temporary file of this process (two
// downloads into one folder do not share it), fsync, rename, fsync of the
// folder. The temporary file is removed on any failure. Returns an error
// message, empty on success.
std::string write_durably(const fs::path& out, const std::string& data) {
  const fs::path tmp = out.string() + ".part." + std::to_string(::getpid());
  ::unlink(tmp.c_str());  // a leftover of a killed process that had our pid
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) return "cannot create " + tmp.string() + ": " + errno_text();
  std::string err;
  if (!write_all(fd, data)) err = "cannot write " + tmp.string() + ": " + errno_text();
  else if (::fsync(fd) != 0) err = "cannot flush " + tmp.string() + ": " + errno_text();
  if (::close(fd) != 0 && err.empty()) err = "cannot write " + tmp.string() + ": " + errno_text();
  if (err.empty() && ::rename(tmp.c_str(), out.c_str()) != 0)
    err = "cannot rename " + tmp.string() + " to " + out.string() + ": " + errno_text();
  if (!err.empty()) {
    ::unlink(tmp.c_str());
    return err;
  }
  // The file is in place; a failed folder fsync only weakens crash safety.
  if (!sync_folder(out.parent_path().empty() ? fs::path(".") : out.parent_path()))
    std::cerr << "wetbed download: warning: cannot flush the folder of " << out.string() << ": " << errno_text() << "\n";
  return {};
}

// Streams one job's result into memory and checks it; returns an exit code.
int fetch_result(const Cli& c, const pb::Job& j, std::string& data, std::string& sha) {
  pb::DownloadResultRequest req;
  req.set_name(j.name());
  grpc::ClientContext ctx;
  c.context(ctx, 3600);
  auto reader = c.stub->DownloadResult(&ctx, req);
  pb::DownloadResultResponse chunk;
  int64_t total = -1;
  while (reader->Read(&chunk)) {
    if (total < 0) {
      total = chunk.total_size_bytes();
      sha = chunk.sha256();
    }
    data += chunk.data();
  }
  const grpc::Status st = reader->Finish();
  if (!st.ok()) return exit_for(st);
  if (static_cast<int64_t>(data.size()) != total || wetbed::sha256_hex(data) != sha) {
    std::cerr << "wetbed download: " << j.name() << ": the file does not match its checksum (" << data.size()
              << " of " << total << " bytes); nothing written\n";
    return 6;
  }
  return 0;
}

// What download did with one job's file, for --json.
struct Downloaded {
  std::string job, state, path;
  std::string status;  // written, unchanged, skipped (no result) or error
  std::optional<int64_t> bytes;
  std::string sha256;
  int exit_code = 0;
  std::string json() const {
    return JsonObject()
        .str("job", job)
        .str("state", state)
        .raw("path", path.empty() ? "null" : json_string(path))
        .str("status", status)
        .raw("bytes", bytes ? std::to_string(*bytes) : "null")
        .raw("sha256", sha256.empty() ? "null" : json_string(sha256))
        .integer("exit_code", exit_code)
        .text();
  }
};

// Downloads one job's result into dir; returns an exit code. Prints the
// text line unless json; fills `d` either way.
int download_job(const Cli& c, const pb::Job& j, const fs::path& dir, bool overwrite, bool json, Downloaded& d) {
  std::string base = j.name();
  for (char& ch : base)
    if (ch == '/') ch = '-';
  const fs::path out = dir / (base + ".h5");
  d.job = j.name();
  d.state = state_name(j.state());
  d.path = out.string();
  d.status = "error";
  // A file already there: downloading the same again is harmless, replacing
  // one that differs (a result of another server, or edited) needs to be
  // asked for. Its SHA-256 against the job's record decides before any
  // transfer; a record without one is compared after the download.
  std::optional<std::string> old_sha;
  int64_t old_size = 0;
  std::error_code ec;
  const fs::file_status existing = fs::status(out, ec);
  if (fs::exists(existing)) {
    std::string old;
    if (!fs::is_regular_file(existing) || !read_file(out, old)) {
      std::cerr << "wetbed download: " << out.string() << " exists and cannot be read as a file; not replaced\n";
      return 7;
    }
    old_sha = wetbed::sha256_hex(old);
    old_size = static_cast<int64_t>(old.size());
  }
  const auto keep_existing = [&](const std::string& new_sha) -> std::optional<int> {
    if (!old_sha) return std::nullopt;
    if (*old_sha == new_sha) {
      d.status = "unchanged";
      d.bytes = old_size;
      d.sha256 = *old_sha;
      if (!json) std::cout << out.string() << " unchanged\n";
      return 0;
    }
    if (overwrite) return std::nullopt;
    std::cerr << "wetbed download: " << out.string()
              << " exists with other content; not replaced (use --overwrite to replace it)\n";
    return 7;
  };
  if (const std::string& recorded = j.result().file_sha256(); !recorded.empty())
    if (const auto rc = keep_existing(recorded)) return *rc;
  std::string data, sha;
  if (const int rc = fetch_result(c, j, data, sha); rc != 0) return rc;
  if (j.result().file_sha256().empty())
    if (const auto rc = keep_existing(sha)) return *rc;
  if (const std::string err = write_durably(out, data); !err.empty()) {
    std::cerr << "wetbed download: " << err << "\n";
    return 7;
  }
  d.status = "written";
  d.bytes = static_cast<int64_t>(data.size());
  d.sha256 = sha;
  if (!json) std::cout << out.string() << "  " << data.size() << " bytes  sha256 " << sha << "\n";
  return 0;
}

// "1 FAILED, 1 RUNNING" for the jobs of a sweep that have no result.
std::string skipped_states(const std::vector<pb::Job>& skipped) {
  std::map<std::string, int> by_state;
  for (const auto& j : skipped) ++by_state[state_word(j.state())];
  std::string s;
  for (const auto& [state, n] : by_state) s += (s.empty() ? "" : ", ") + std::to_string(n) + " " + state;
  return s;
}

int cmd_download(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kDownload, a);
  if (!p) return 2;
  const std::string& name = p->positionals[0];
  const fs::path dir = p->value("-o", ".");
  const bool json = json_output(c, *p);
  std::vector<pb::Job> jobs;
  if (is_job(name)) {
    pb::Job j;
    const grpc::Status st = get_job(c, name, &j);
    if (!st.ok()) return exit_for(st);
    if (j.state() != pb::Job::SUCCEEDED) {
      std::cerr << "wetbed download: " << j.name() << " is " << state_word(j.state()) << ": no result to download\n";
      return 4;
    }
    jobs.push_back(j);
  } else {
    const grpc::Status st = all_jobs(c, sweep_name(name), jobs, pb::JOB_VIEW_BASIC);
    if (!st.ok()) return exit_for(st);
  }
  std::vector<pb::Job> ready, skipped;
  for (const auto& j : jobs) (j.state() == pb::Job::SUCCEEDED ? ready : skipped).push_back(j);
  if (!skipped.empty())
    std::cerr << "wetbed download: skipped " << skipped.size() << (skipped.size() == 1 ? " job" : " jobs")
              << " without a result (" << skipped_states(skipped) << ")\n";
  std::vector<Downloaded> done;
  for (const auto& j : skipped) {
    Downloaded d;
    d.job = j.name();
    d.state = state_name(j.state());
    d.status = "skipped";
    done.push_back(d);
  }
  // One document for the whole command, written once every file is done.
  const auto print_json = [&] {
    if (!json) return;
    std::vector<std::string> rows;
    for (const auto& d : done) rows.push_back(d.json());
    std::cout << JsonObject().str("dir", dir.string()).raw("files", json_array(rows)).text() << "\n";
  };
  if (ready.empty()) {
    // Nothing written is no success: a script that goes on to read the
    // files must not find an empty folder.
    print_json();
    std::cerr << "wetbed download: " << sweep_name(name) << " has no result to download: no job of it has succeeded\n";
    return 4;
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) {
    std::cerr << "wetbed download: -o " << dir.string() << ": not a folder"
              << (ec ? " (" + ec.message() + ")" : std::string()) << "\n";
    return 7;
  }
  int rc = 0;
  for (const auto& j : ready) {
    Downloaded d;
    if (const int r = download_job(c, j, dir, p->has("--overwrite"), json, d); r != 0) {
      rc = r;
      d.status = "error";
      d.exit_code = r;
    }
    done.push_back(d);
  }
  print_json();
  return rc;
}

// ---- cancel, retry -----------------------------------------------------------

const CommandSpec kCancel{"cancel", "SWEEP|JOB", {}, {}, 1, 1, "needs a sweep or job name"};
const CommandSpec kRetry{"retry", "JOB | SWEEP --failed", {}, {"--failed"}, 1, 1,
                         "needs a job name (sweeps/N/jobs/K), or a sweep name with --failed"};

int cmd_cancel(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kCancel, a);
  if (!p) return 2;
  const bool json = json_output(c, *p);
  const std::string& name = p->positionals[0];
  grpc::ClientContext ctx;
  c.context(ctx);
  grpc::Status st;
  if (is_job(name)) {
    pb::CancelJobRequest req;
    req.set_name(name);
    pb::Job j;
    st = c.stub->CancelJob(&ctx, req, &j);
    if (st.ok() && json) std::cout << job_json(j, false) << "\n";
    else if (st.ok()) std::cout << j.name() << " " << state_word(j.state()) << "\n";
  } else {
    pb::CancelSweepRequest req;
    req.set_name(sweep_name(name));
    pb::Sweep s;
    st = c.stub->CancelSweep(&ctx, req, &s);
    if (st.ok() && json) std::cout << sweep_json(s).text() << "\n";
    else if (st.ok()) std::cout << s.name() << " " << sweep_state_word(s.state()) << "\n";
  }
  return st.ok() ? 0 : exit_for(st);
}

grpc::Status retry_job(const Cli& c, const std::string& name, pb::Job& out) {
  pb::RetryJobRequest req;
  req.set_name(name);
  grpc::ClientContext ctx;
  c.context(ctx);
  return c.stub->RetryJob(&ctx, req, &out);
}

// retry SWEEP --failed: every job of the sweep that FAILED, one RetryJob
// each (the server's own checks apply to each). A job that cannot be
// retried is reported and the others still go; the exit code is then that
// job's.
int retry_failed_jobs(const Cli& c, const std::string& sweep, bool json) {
  std::vector<pb::Job> jobs;
  if (const grpc::Status st = all_jobs(c, sweep, jobs, pb::JOB_VIEW_BASIC); !st.ok()) return exit_for(st);
  std::vector<std::string> rows;
  int rc = 0, queued = 0;
  for (const pb::Job& j : jobs) {
    if (j.state() != pb::Job::FAILED) continue;
    pb::Job again;
    if (const grpc::Status st = retry_job(c, j.name(), again); !st.ok()) {
      std::cerr << "wetbed retry: " << j.name() << ": " << st.error_message() << "\n";
      rc = exit_for(st);
      continue;
    }
    ++queued;
    if (json) rows.push_back(job_json(again, false));
    else std::cout << again.name() << " " << state_word(again.state()) << "\n";
  }
  if (json) std::cout << JsonObject().str("sweep", sweep).raw("jobs", json_array(rows)).text() << "\n";
  else if (queued == 0 && rc == 0) std::cout << sweep << ": no failed job to retry\n";
  return rc;
}

int cmd_retry(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kRetry, a);
  if (!p) return 2;
  const std::string& name = p->positionals[0];
  const bool json = json_output(c, *p);
  if (p->has("--failed")) {
    if (is_job(name))
      return usage_error(kRetry, "--failed takes a sweep (sweeps/N), not the job '" + name + "'");
    return retry_failed_jobs(c, sweep_name(name), json);
  }
  if (!is_job(name))
    return usage_error(kRetry, "'" + name + "' is not a job name (sweeps/N/jobs/K); a sweep's failed jobs: retry " +
                                   name + " --failed");
  pb::Job j;
  const grpc::Status st = retry_job(c, name, j);
  if (!st.ok()) return exit_for(st);
  if (json) std::cout << job_json(j, false) << "\n";
  else std::cout << j.name() << " " << state_word(j.state()) << "\n";
  return 0;
}

// ---- bundle ------------------------------------------------------------------

const CommandSpec kBundle{"bundle", "JOB -o DIR [--overwrite] [--no-result]", {"-o"}, {"--overwrite", "--no-result"},
                          1, 1, "needs a job name (sweeps/N/jobs/K)"};

// "sweeps/3" of "sweeps/3/jobs/7".
std::string sweep_of_job(const std::string& job) { return job.substr(0, job.find("/jobs/")); }

// Text for a cell of a Markdown table: on one line, '|' escaped.
std::string markdown_cell(const std::string& s) {
  std::string out;
  for (const char ch : one_line(s)) out += ch == '|' ? std::string("\\|") : std::string(1, ch);
  return out;
}

std::string time_text(bool has, const google::protobuf::Timestamp& t) {
  return has ? google::protobuf::util::TimeUtil::ToString(t) : std::string("-");
}

// The attempts as a Markdown table: who ran the job, where, how far, how it ended.
std::string attempts_markdown(const pb::Job& j) {
  if (j.attempts().empty()) return "No attempt has started.\n";
  std::string out =
      "| # | outcome | worker | host | Slurm job | started | ended | simulated t (s) | resumed | message |\n"
      "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& at : j.attempts()) {
    std::string slurm = at.has_slurm_job_id() ? at.slurm_job_id() : "-";
    if (at.has_slurm_array_task_id()) slurm += "_" + at.slurm_array_task_id();
    out += "| " + std::to_string(at.number()) + " | " + enum_word(outcome_name(at)) + " | " +
           markdown_cell(at.worker_id()) + " | " + markdown_cell(at.host()) + " | " + markdown_cell(slurm) + " | " +
           time_text(at.has_start_time(), at.start_time()) + " | " + time_text(at.has_end_time(), at.end_time()) +
           " | " + shortest(at.start_simulated_time_s()) + " -> " + shortest(at.end_simulated_time_s()) + " | " +
           (at.resumed_from_checkpoint() ? "yes" : "no") + " | " + markdown_cell(at.message()) + " |\n";
  }
  return out;
}

// The one command that replays the job: wetbed-worker run on the scene as
// run, from the bundle's folder.
std::string replay_script(const pb::Job& j) {
  return "#!/bin/sh\n"
         "# Replays " + j.name() + " locally: the scene as it ran (scene_hash " + j.scene_hash() + "),\n"
         "# its result written to replay.h5 beside this file. WETBED_WORKER names the\n"
         "# wetbed-worker binary when it is not on PATH; extra arguments go to it\n"
         "# (--threads N: the result is the same for any N).\n"
         "cd \"$(dirname \"$0\")\" && exec \"${WETBED_WORKER:-wetbed-worker}\" run scene.toml --out replay.h5 \"$@\"\n";
}

// What the bundle cannot hold, and where to look instead.
std::string missing_markdown(const pb::Job& j) {
  std::string out = "## Not in this bundle\n\n";
  if (j.has_checkpoint_simulated_time_s())
    out += "- The latest checkpoint: the server holds one at t = " + shortest(j.checkpoint_simulated_time_s()) +
           " s, under `checkpoints/" + sweep_of_job(j.name()).substr(7) +
           "/` in its data folder. SweepService has no call that gives a client a checkpoint, so it is "
           "not here; a copy from the server's folder resumes with `wetbed-worker run scene.toml --out "
           "replay.h5 --restart FILE`.\n";
  else
    out += "- A checkpoint: the server holds none of this job (a finished job's is removed; a job "
           "checkpoints every `checkpoint_every` minutes and when it stops).\n";
  out += "- Workers' logs: workers do not send their logs to the server (the API has no call for "
         "them). A worker's log is its stderr; for an attempt under Slurm, the job array's output "
         "file (`wetbed workers slurm` writes `wetbed-worker-JOB_TASK.log` in the folder it ran from, "
         "JOB_TASK as in the attempts' Slurm column). What the worker reported about each attempt is "
         "its message above.\n";
  return out;
}

std::string bundle_readme(const pb::Job& j, const pb::Sweep& sweep, const std::vector<std::string>& files,
                          const std::string& server) {
  std::string out = "# " + j.name() + "\n\n";
  out += "Bundled by `wetbed bundle` from the server " + server + " at " +
         google::protobuf::util::TimeUtil::ToString(google::protobuf::util::TimeUtil::GetCurrentTime()) + ".\n\n";
  out += "- state: " + state_word(j.state()) + ", attempts " + std::to_string(j.attempt_count()) + " of " +
         std::to_string(j.max_attempts()) + "\n";
  if (!j.failure_reason().empty()) out += "- reason: " + one_line(j.failure_reason()) + "\n";
  out += "- sweep: " + sweep.name() + " (" + sweep.display_name() + ")\n";
  std::string point;
  for (const auto& [k, v] : std::map<std::string, pb::SweepValue>(j.point().begin(), j.point().end()))
    if (k != "seed") point += (point.empty() ? "" : ", ") + k + " = " + value_exact(v);
  out += "- point: " + (point.empty() ? std::string("(none)") : point) + "; replicate " +
         std::to_string(j.replicate()) + ", seed " + std::to_string(j.seed()) + "\n";
  out += "- scene_hash: " + j.scene_hash() + "\n";
  if (j.has_resource_estimate()) out += "- needs: " + estimate_text(j.resource_estimate()) + " (estimate)\n";
  for (const char* key : {"solver_version", "solver_build", "resumed_from_build"}) {
    const auto it = j.result().texts().find(key);
    if (it != j.result().texts().end()) out += "- " + std::string(key) + ": " + it->second + "\n";
  }
  out += "\n## Files\n\n";
  const std::map<std::string, std::string> about = {
      {"README.md", "this file"},
      {"scene.toml", "the scene as run, every default filled in"},
      {"job.json", "the job with its attempts, as `wetbed --json status " + j.name() + "` prints it"},
      {"sweep.toml", "the sweep file the job came from"},
      {"replay.sh", "the one `wetbed-worker run` command that replays the job (below)"},
      {"result.h5", "the job's result file, checked against its SHA-256 " + j.result().file_sha256()}};
  for (const auto& f : files) out += "- `" + f + "`: " + about.at(f) + "\n";
  out += "\n## Replay\n\n    sh replay.sh    # wetbed-worker run scene.toml --out replay.h5\n\n";
  out += "The replay's `/summary/scene_hash` is the job's when the worker has the same solver version. "
         "With one build on one CPU type its `/final` and `/timeseries` equal the job's bit for bit, "
         "for any thread count.\n\n";
  out += "## Attempts\n\n" + attempts_markdown(j) + "\n";
  return out + missing_markdown(j);
}

// DIR ready for the bundle: made when missing; an existing one must be a
// folder, and empty unless `overwrite`. Returns an error message, "" when ready.
std::string prepare_bundle_dir(const fs::path& dir, bool overwrite) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return dir.string() + " exists and is not a folder";
    if (!overwrite && !fs::is_empty(dir, ec))
      return dir.string() + " is not empty; give another folder, or --overwrite to replace a bundle's files in it";
    return {};
  }
  fs::create_directories(dir, ec);
  if (ec) return "cannot make " + dir.string() + ": " + ec.message();
  return {};
}

// Lets whoever may read the file run it.
void make_executable(const fs::path& file) {
  std::error_code ec;
  const fs::perms p = fs::status(file, ec).permissions();
  if (ec) return;
  fs::perms add = fs::perms::owner_exec;
  if ((p & fs::perms::group_read) != fs::perms::none) add |= fs::perms::group_exec;
  if ((p & fs::perms::others_read) != fs::perms::none) add |= fs::perms::others_exec;
  fs::permissions(file, add, fs::perm_options::add, ec);
}

int cmd_bundle(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kBundle, a);
  if (!p) return 2;
  const std::string& name = p->positionals[0];
  if (!is_job(name)) return usage_error(kBundle, "'" + name + "' is not a job name (sweeps/N/jobs/K)");
  if (!p->has("-o")) return usage_error(kBundle, "needs -o DIR, the folder to write the bundle to");
  const fs::path dir = p->value("-o");
  pb::Job j;
  if (const grpc::Status st = get_job(c, name, &j); !st.ok()) return exit_for(st);
  pb::Sweep sweep;
  {
    pb::GetSweepRequest req;
    req.set_name(sweep_of_job(j.name()));
    grpc::ClientContext ctx;
    c.context(ctx);
    if (const grpc::Status st = c.stub->GetSweep(&ctx, req, &sweep); !st.ok()) return exit_for(st);
  }
  // The result first: a transfer that fails its checksum leaves no bundle.
  std::string result, sha;
  const bool with_result = j.state() == pb::Job::SUCCEEDED && !p->has("--no-result");
  if (with_result)
    if (const int rc = fetch_result(c, j, result, sha); rc != 0) return rc;
  if (const std::string err = prepare_bundle_dir(dir, p->has("--overwrite")); !err.empty()) {
    std::cerr << "wetbed bundle: -o " << err << "\n";
    return 7;
  }
  std::vector<std::pair<std::string, std::string>> files = {
      {"scene.toml", j.scene_toml()}, {"job.json", job_json(j, true) + "\n"}};
  if (!sweep.sweep_toml().empty()) files.emplace_back("sweep.toml", sweep.sweep_toml());
  files.emplace_back("replay.sh", replay_script(j));
  if (with_result) files.emplace_back("result.h5", result);
  std::vector<std::string> names = {"README.md"};
  for (const auto& f : files) names.push_back(f.first);
  files.emplace_back("README.md", bundle_readme(j, sweep, names, c.server));
  for (const auto& [file, content] : files) {
    if (const std::string err = write_durably(dir / file, content); !err.empty()) {
      std::cerr << "wetbed bundle: " << err << "\n";
      return 7;
    }
  }
  make_executable(dir / "replay.sh");
  if (json_output(c, *p)) {
    std::vector<std::string> listed;
    for (const auto& f : names) listed.push_back(json_string(f));
    std::cout << JsonObject()
                     .str("dir", dir.string())
                     .str("job", j.name())
                     .str("state", state_name(j.state()))
                     .raw("files", json_array(listed))
                     .boolean("checkpoint_on_server", j.has_checkpoint_simulated_time_s())
                     .text()
              << "\n";
  } else {
    std::cout << dir.string() << ": ";
    for (size_t i = 0; i < names.size(); ++i) std::cout << (i ? ", " : "") << names[i];
    std::cout << "\n";
  }
  return 0;
}

// ---- plot --------------------------------------------------------------------

const CommandSpec kPlot{"plot", "SWEEP --x AXIS --y QUANTITY -o FILE.png [--script FILE.gp]",
                        {"--x", "--y", "-o", "--script"}, {}, 1, 1, "needs a sweep name"};

// A gnuplot single-quoted string: nothing inside is special except the
// quote itself, written twice.
std::string gp_quote(const std::string& s) {
  std::string out = "'";
  for (const char ch : s) out += ch == '\'' ? std::string("''") : std::string(1, ch);
  return out + "'";
}

bool has_control_char(const std::string& s) {
  return std::any_of(s.begin(), s.end(), [](char ch) {
    const auto u = static_cast<unsigned char>(ch);
    return u < 0x20 || u == 0x7f;
  });
}

// A temporary file that removes itself: mkstemp, so its name is not
// predictable and never another process's.
class TempFile {
 public:
  explicit TempFile(const std::string& stem) {
    std::string pattern = (fs::temp_directory_path() / (stem + "-XXXXXX")).string();
    fd_ = ::mkstemp(pattern.data());
    if (fd_ < 0) throw fs::filesystem_error("cannot create a temporary file", fs::path(pattern),
                                            std::error_code(errno, std::generic_category()));
    path_ = pattern;
  }
  ~TempFile() {
    if (fd_ >= 0) ::close(fd_);
    ::unlink(path_.c_str());
  }
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  // Writes the whole content and closes the file.
  void write(const std::string& text) {
    const bool ok = write_all(fd_, text);
    const int closed = ::close(fd_);
    fd_ = -1;
    if (!ok || closed != 0)
      throw fs::filesystem_error("cannot write", path_, std::error_code(errno, std::generic_category()));
  }
  const std::string& path() const { return path_; }

 private:
  int fd_ = -1;
  std::string path_;
};

// Runs gnuplot on a script without a shell; returns its exit status (127
// when it cannot be started).
int run_gnuplot(const std::string& script) {
  std::vector<std::string> argv_s = {"gnuplot", script};
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  if (::posix_spawnp(&pid, "gnuplot", nullptr, nullptr, argv.data(), environ) != 0) return 127;
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

struct PlotPoint {
  double x, y, err;
  std::string job;
};

std::optional<double> numeric(const pb::SweepValue& v) {
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: return v.double_value();
    case pb::SweepValue::kInt64Value: return static_cast<double>(v.int64_value());
    case pb::SweepValue::kBoolValue: return v.bool_value() ? 1.0 : 0.0;
    default: return std::nullopt;
  }
}

// The _std partner of a summary value: slip_over_vt_mean -> slip_over_vt_std.
std::string error_key(const std::string& y) {
  if (y.size() > 5 && y.compare(y.size() - 5, 5, "_mean") == 0) return y.substr(0, y.size() - 5) + "_std";
  return y + "_std";
}

// plot --x: a product of powers of swept keys, "Bo*Lambda^0.25",
// "Bo Lambda^0.25" (a space multiplies), "Bo/phi^-0.5". A factor is a key
// ([A-Za-z_][A-Za-z0-9_]*) with an optional exponent '^' NUMBER (sign,
// decimals and an e-exponent allowed, optionally in parentheses); '/'
// divides by the next factor. A plain key is the one-factor case.
struct AxisFactor {
  std::string key;
  double power = 1.0;  // as written
  bool divide = false;
};

// The factors, or nothing with `error` saying what is wrong where.
std::optional<std::vector<AxisFactor>> parse_axis(const std::string& s, std::string& error) {
  const size_t n = s.size();
  size_t i = 0;
  const auto fail = [&](size_t pos, const std::string& what) {
    error = what + (pos >= n ? std::string(" at the end") : " at character " + std::to_string(pos + 1) + " ('" + s.substr(pos) + "')");
    return std::optional<std::vector<AxisFactor>>();
  };
  const auto is_alpha = [](char ch) { return std::isalpha(static_cast<unsigned char>(ch)) || ch == '_'; };
  const auto is_digit = [](char ch) { return std::isdigit(static_cast<unsigned char>(ch)) != 0; };
  const auto skip_spaces = [&] {
    const size_t from = i;
    while (i < n && s[i] == ' ') ++i;
    return i > from;
  };
  std::vector<AxisFactor> factors;
  bool divide = false;
  skip_spaces();
  for (;;) {
    if (i >= n || !is_alpha(s[i])) return fail(i, "expected a swept key");
    AxisFactor f;
    const size_t key_start = i;
    while (i < n && (is_alpha(s[i]) || is_digit(s[i]))) ++i;
    f.key = s.substr(key_start, i - key_start);
    f.divide = divide;
    bool spaced = skip_spaces();
    const bool has_power = i < n && s[i] == '^';
    if (has_power) {
      ++i;
      skip_spaces();
      const bool paren = i < n && s[i] == '(';
      if (paren) {
        ++i;
        skip_spaces();
      }
      const size_t num_start = i;
      if (i < n && (s[i] == '+' || s[i] == '-')) ++i;
      size_t digits = 0;
      while (i < n && is_digit(s[i])) ++i, ++digits;
      if (i < n && s[i] == '.') {
        ++i;
        while (i < n && is_digit(s[i])) ++i, ++digits;
      }
      if (digits == 0) return fail(num_start, "expected a number after '^'");
      if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        size_t k = i + 1;
        if (k < n && (s[k] == '+' || s[k] == '-')) ++k;
        const size_t exp_digits_start = k;
        while (k < n && is_digit(s[k])) ++k;
        if (k > exp_digits_start) i = k;
      }
      const std::optional<double> power = parse_double(s.substr(num_start, i - num_start));
      if (!power || !std::isfinite(*power)) return fail(num_start, "the exponent is out of range");
      f.power = *power;
      if (paren) {
        skip_spaces();
        if (i >= n || s[i] != ')') return fail(i, "expected ')'");
        ++i;
      }
      spaced = skip_spaces();
    }
    factors.push_back(f);
    if (i >= n) return factors;
    if (s[i] == '*' || s[i] == '/') {
      divide = s[i] == '/';
      ++i;
      skip_spaces();
    } else if (spaced) {
      divide = false;
    } else {
      return fail(i, has_power ? "expected '*', '/' or a space" : "expected '*', '/', '^' or a space");
    }
  }
}

// The gnuplot script of a plot, its points inline ($points), so that the
// file alone redraws it. The axes are autoscaled to the points with their
// error bars, then widened by 5 % of the range on every side, so no point or
// bar lies on the frame; the key goes below the plot, outside the data.
// noenhanced: names such as slip_over_vt_mean (and Lambda^0.25) are shown
// as typed, not with subscripts and superscripts.
std::string plot_script(const std::vector<PlotPoint>& points, const std::string& x, const std::string& y,
                        const std::string& err_key, const std::string& out) {
  std::string s = "set terminal png size 900,600 noenhanced\nset output " + gp_quote(out) + "\n";
  s += "set xlabel " + gp_quote(x) + "\nset ylabel " + gp_quote(y) + "\nset grid\n";
  s += "set autoscale fix\nset offsets graph 0.05, graph 0.05, graph 0.05, graph 0.05\n";
  s += "set key below center horizontal\n";
  s += "$points << EOD\n";
  for (const auto& pt : points) s += shortest(pt.x) + " " + shortest(pt.y) + " " + shortest(pt.err) + "\n";
  s += "EOD\n";
  s += "plot $points using 1:2:3 with yerrorbars pt 7 title " + gp_quote(y + " (error bars: " + err_key + ")") +
       ", $points using 1:2 with lines notitle\n";
  return s;
}

int cmd_plot(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kPlot, a);
  if (!p) return 2;
  const std::string x = p->value("--x"), y = p->value("--y"), out = p->value("-o");
  if (x.empty() || y.empty() || out.empty()) return usage_error(kPlot, "needs --x, --y and -o");
  // A newline would end the gnuplot string and start a command.
  const std::pair<const char*, std::string> checked[] = {{"--x", x}, {"--y", y}, {"-o", out},
                                                        {"--script", p->value("--script")}};
  for (const auto& [flag, v] : checked)
    if (has_control_char(v)) return usage_error(kPlot, std::string(flag) + " contains a control character");
  std::string parse_error;
  const std::optional<std::vector<AxisFactor>> factors = parse_axis(x, parse_error);
  if (!factors) return usage_error(kPlot, "--x '" + x + "': " + parse_error);
  std::vector<pb::Job> jobs;
  const grpc::Status st = all_jobs(c, sweep_name(p->positionals[0]), jobs, pb::JOB_VIEW_FULL);
  if (!st.ok()) return exit_for(st);
  // Every key must be one the sweep varies (its jobs' points).
  std::set<std::string> keys;
  for (const auto& j : jobs)
    for (const auto& kv : j.point()) keys.insert(kv.first);
  for (const auto& f : *factors) {
    if (keys.count(f.key)) continue;
    std::string list;
    for (const auto& k : keys) list += (list.empty() ? "" : ", ") + k;
    return usage_error(kPlot, "--x '" + x + "': '" + f.key + "' is not a swept key of this sweep (its axis keys: " +
                                  (list.empty() ? std::string("none") : list) + ")");
  }
  const std::string err_key = error_key(y);
  std::vector<PlotPoint> points;
  for (const auto& j : jobs) {
    auto py = j.result().numbers().find(y);
    if (py == j.result().numbers().end() || !std::isfinite(py->second)) continue;
    // x = product of the factors' powers, left to right; a power of 1 is
    // the value itself (a plain key plots its values unchanged).
    double xv = 1.0;
    std::string values;  // "Bo = 1, Lambda = 0" for messages
    bool complete = true;
    for (const auto& f : *factors) {
      auto px = j.point().find(f.key);
      if (px == j.point().end()) {
        complete = false;
        break;
      }
      const std::optional<double> v = numeric(px->second);
      if (!v) return usage_error(kPlot, "axis '" + f.key + "' is not a number (" + value_text(px->second) + ")");
      if (*v < 0 && f.power != std::floor(f.power))
        return usage_error(kPlot, j.name() + ": --x '" + x + "' needs " + f.key + " = " + shortest(*v) +
                                      " to the power " + shortest(f.power) +
                                      ", which is not a real number (a non-integer power of a negative value)");
      const double t = f.power == 1.0 ? *v : std::pow(*v, f.power);
      xv = f.divide ? xv / t : xv * t;  // 1 * t is t exactly
      values += (values.empty() ? "" : ", ") + f.key + " = " + shortest(*v);
    }
    if (!complete) continue;
    if (!std::isfinite(xv))
      return usage_error(kPlot, j.name() + ": --x '" + x + "' is " + shortest(xv) + " (" + values +
                                    "), not a finite number");
    auto pe = j.result().numbers().find(err_key);
    const double e = pe == j.result().numbers().end() || !std::isfinite(pe->second) ? 0.0 : pe->second;
    points.push_back({xv, py->second, e, j.name()});
  }
  if (points.empty()) {
    std::cerr << "wetbed plot: no finished job has axis '" << x << "' and summary value '" << y << "'\n";
    return 4;
  }
  // The line joins the points in file order: sorted, it does not zigzag.
  std::stable_sort(points.begin(), points.end(), [](const PlotPoint& l, const PlotPoint& r) { return l.x < r.x; });
  const std::string script = plot_script(points, x, y, err_key, out);
  if (p->has("--script")) {
    if (const std::string err = write_durably(p->value("--script"), script); !err.empty()) {
      std::cerr << "wetbed plot: --script: " << err << "\n";
      return 7;
    }
  }
  TempFile script_file("wetbed-plot");
  script_file.write(script);
  const int rc = run_gnuplot(script_file.path());
  if (rc != 0) {
    std::cerr << "wetbed plot: gnuplot failed (exit " << rc
              << (rc == 127 ? "; is the gnuplot-nox package installed?" : "") << ")\n";
    return 7;
  }
  if (json_output(c, *p)) {
    std::vector<std::string> rows;
    for (const auto& pt : points)
      rows.push_back(JsonObject().str("job", pt.job).num("x", pt.x).num("y", pt.y).num("error", pt.err).text());
    std::cout << JsonObject()
                     .str("file", out)
                     .str("x", x)
                     .str("y", y)
                     .str("error", err_key)
                     .raw("points", json_array(rows))
                     .text()
              << "\n";
  } else {
    std::cout << out << "  " << count_noun(static_cast<int64_t>(points.size()), "point") << "\n";
  }
  return 0;
}

// ---- main --------------------------------------------------------------------

// Global options, before the command. Returns an exit code when main must
// stop (--help, a usage error), nothing to go on.
struct Globals {
  std::string server_flag, tls_ca_flag;  // as given on the command line, for `workers`
};

std::optional<int> parse_globals(std::vector<std::string>& args, Cli& c, Globals& g) {
  static const std::set<std::string> kValueFlags = {"--server", "--tls-ca", "--token", "--token-file"};
  while (!args.empty() && args[0].size() > 1 && args[0][0] == '-') {
    std::string flag = args[0], value;
    size_t used = 1;
    if (flag == "--help" || flag == "-h") {
      std::cout << kUsage;
      return 0;
    }
    const size_t eq = flag.find('=');
    const bool inline_value = flag.rfind("--", 0) == 0 && eq != std::string::npos;
    if (inline_value) {
      value = flag.substr(eq + 1);
      flag = flag.substr(0, eq);
    }
    if (flag == "--json") {
      if (inline_value) {
        std::cerr << "wetbed: --json takes no value ('" << args[0] << "')\n\n" << kUsage;
        return 2;
      }
      c.json = true;
      args.erase(args.begin());
      continue;
    }
    if (!kValueFlags.count(flag)) {
      std::cerr << "wetbed: unknown option '" << args[0] << "'\n\n" << kUsage;
      return 2;
    }
    if (!inline_value && args.size() >= 2) {
      value = args[1];
      used = 2;
    }
    if (value.empty()) {
      std::cerr << "wetbed: " << flag << " needs a value\n\n" << kUsage;
      return 2;
    }
    if (flag == "--server") c.server = g.server_flag = value;
    else if (flag == "--tls-ca") c.tls_ca = g.tls_ca_flag = value;
    else if (flag == "--token") c.token = value;
    else {
      std::ifstream in(value);
      if (!(in >> c.token)) {
        std::cerr << "wetbed: cannot read token file " << value << "\n";
        return 2;
      }
    }
    args.erase(args.begin(), args.begin() + static_cast<std::ptrdiff_t>(used));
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
