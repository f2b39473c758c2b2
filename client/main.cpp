// wetbed: the command-line client. Talks to wetbed-server only through the
// gRPC API in proto/ (service.md "Flow", step 6).
#include <fcntl.h>
#include <google/protobuf/util/time_util.h>
#include <grpcpp/grpcpp.h>
#include <spawn.h>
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
#include <iomanip>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "wetbed/sha256.hpp"
#include "workers_slurm.hpp"
#include "wetbed/v1/wetbed.grpc.pb.h"

extern char** environ;

namespace {

namespace pb = ::wetbed::v1;
namespace fs = std::filesystem;

const char* kUsage = R"(wetbed: submit and follow wetbed sweeps

Usage:
  wetbed [--server ADDR] [--token TOKEN | --token-file FILE] [--tls-ca FILE] [--json] COMMAND ...

Commands:
  submit SWEEP.toml [--request-id ID] [--no-reuse]
                                        submit a sweep file; prints the sweep name. Jobs whose
                                        scene_hash matches a succeeded job's take its result
                                        without running unless --no-reuse is given
  status [SWEEP | JOB]                  sweeps (or one sweep's jobs, or one job with its attempts)
  watch SWEEP [--interval S]            progress bars per job and overall until the sweep ends
                                        (S seconds between updates, 0.1..3600, default 2)
  results SWEEP [--format table|csv|json]
                                        one row per job: swept values and summary numbers
  download SWEEP|JOB [-o DIR] [--overwrite]
                                        result files, checked against their SHA-256, written
                                        atomically; an existing file with other content is kept
                                        unless --overwrite is given
  cancel SWEEP|JOB                      cancel queued and running jobs
  retry JOB                             queue a failed or cancelled job again
  retry SWEEP --failed                  queue every failed job of the sweep again
  workers slurm --server ADDR --count N [--cpus-per-worker C] [--time HH:MM:SS] [--partition P]
                [--dry-run]           start N workers as one Slurm job array (--help for more)
  plot SWEEP --x AXIS --y QUANTITY -o FILE.png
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
plot: file and points), except watch: one JSON object per line per update (newline-delimited).
Times are RFC 3339 strings (UTC), absent ones null; NaN and infinity are null. Not for workers.

Options take their value as the next word or after '=' (--format=csv).
Names: a sweep is "sweeps/N" or just N; a job is "sweeps/N/jobs/K".
Server and token: --server / $WETBED_SERVER (default 127.0.0.1:50051), --token / $WETBED_TOKEN
or --token-file (the server writes DATA_DIR/client.token). A server started with --tls-cert:
--tls-ca FILE / $WETBED_TLS_CA, the PEM CA (or server) certificate to verify it with.

Exit codes: 0 ok, 1 the sweep ended with failed jobs (watch), 2 usage error, 3 refused by the
server (invalid input: the message names the line and key), 4 not found (or a job without a
result to download), 5 cannot reach the server or the token was refused, 6 a downloaded file did
not match its checksum, 7 a local file could not be written or already exists with other content.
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

std::string state_name(pb::Job::State s) { return pb::Job::State_Name(s); }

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

// The shortest text that reads back as the same double (3e-07, 0.1, 42).
std::string shortest(double x) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

// JSON has no NaN or infinity: they become null.
std::string json_number(double x) { return std::isfinite(x) ? shortest(x) : "null"; }

// Length of the valid UTF-8 sequence at s[i] (1 to 4), or 0 when it is not
// one (a stray continuation byte, a truncated or overlong sequence, a
// surrogate, or above U+10FFFF).
size_t utf8_sequence(const std::string& s, size_t i) {
  const auto b = [&](size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = b(i);
  if (c < 0x80) return 1;
  size_t n = c >= 0xf0 && c <= 0xf4 ? 4 : c >= 0xe0 ? (c < 0xf0 ? 3 : 0) : c >= 0xc2 ? 2 : 0;
  if (n == 0 || i + n > s.size()) return 0;
  for (size_t k = 1; k < n; ++k)
    if ((b(i + k) & 0xc0) != 0x80) return 0;
  if (n == 3 && ((c == 0xe0 && b(i + 1) < 0xa0) || (c == 0xed && b(i + 1) >= 0xa0))) return 0;  // overlong, surrogate
  if (n == 4 && ((c == 0xf0 && b(i + 1) < 0x90) || (c == 0xf4 && b(i + 1) >= 0x90))) return 0;  // overlong, > U+10FFFF
  return n;
}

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
              << resp.sweep().job_counts().total() << " jobs";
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

void print_counts(const pb::JobCounts& n) {
  std::cout << n.total() << " jobs: " << n.queued() << " queued, " << n.leased() + n.running() << " running, "
            << n.succeeded() << " succeeded, " << n.failed() << " failed, " << n.cancelled() << " cancelled";
}

int status_all(const Cli& c, bool json) {
  std::vector<std::string> rows;  // --json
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
      std::cout << std::left << std::setw(12) << s.name() << std::setw(24) << s.display_name() << std::setw(10)
                << pb::Sweep::State_Name(s.state()) << " ";
      print_counts(s.job_counts());
      std::cout << "\n";
    }
    token = resp.next_page_token();
  } while (!token.empty());
  if (json) std::cout << JsonObject().raw("sweeps", json_array(rows)).text() << "\n";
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
  std::cout << j.name() << "  " << state_name(j.state()) << "  attempts " << j.attempt_count() << " of "
            << j.max_attempts() << "\n";
  for (const auto& [k, v] : j.point()) std::cout << "  " << k << " = " << value_text(v) << "\n";
  if (!j.failure_reason().empty()) std::cout << "  failure: " << j.failure_reason() << "\n";
  if (!j.reused_from().empty()) std::cout << "  reused from " << j.reused_from() << " (same scene_hash; not run)\n";
  if (!j.checkpoint_from().empty()) std::cout << "  checkpoint from " << j.checkpoint_from() << " (same scene_hash)\n";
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
    const bool running = at.outcome() == pb::ATTEMPT_OUTCOME_UNSPECIFIED && !at.has_end_time();
    std::cout << "  " << (running ? std::string("RUNNING") : pb::AttemptOutcome_Name(at.outcome())) << "  t " << at.start_simulated_time_s() << " -> "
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
  std::cout << s.name() << "  " << s.display_name() << "  " << pb::Sweep::State_Name(s.state()) << "\n  ";
  print_counts(s.job_counts());
  std::cout << "\n";
  std::vector<pb::Job> jobs;
  const grpc::Status js = all_jobs(c, s.name(), jobs, pb::JOB_VIEW_BASIC);
  if (!js.ok()) return exit_for(js);
  for (const auto& j : jobs) {
    std::cout << "  " << std::left << std::setw(22) << j.name() << std::setw(10) << state_name(j.state());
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

// Draws one frame (or, with json, writes one line); returns whether every
// job has finished.
bool draw_watch(const std::string& sweep, const std::vector<pb::Job>& jobs, bool tty, bool json, int64_t& failed) {
  int64_t done = 0;
  failed = 0;
  double total_fraction = 0.0;
  std::ostringstream o;
  for (const auto& j : jobs) {
    const bool finished = j.state() == pb::Job::SUCCEEDED || j.state() == pb::Job::FAILED ||
                          j.state() == pb::Job::CANCELLED;
    const double f = finished ? 1.0 : j.progress().fraction();
    total_fraction += f;
    done += finished;
    failed += j.state() == pb::Job::FAILED;
    o << std::left << std::setw(22) << j.name() << bar(f) << " " << std::setw(9) << state_name(j.state());
    if (j.progress().has_slip_over_vt()) {
      o << " slip/v_t " << std::setprecision(4) << j.progress().slip_over_vt();
      if (j.progress().has_slip_over_vt_sem()) o << " +- " << j.progress().slip_over_vt_sem();
    }
    o << "\n";
  }
  const double overall = jobs.empty() ? 1.0 : total_fraction / static_cast<double>(jobs.size());
  if (json) {
    watch_json_line(sweep, jobs, done, failed, overall);
    return done == static_cast<int64_t>(jobs.size());
  }
  o << "overall " << bar(overall, 40) << " " << done << "/" << jobs.size() << " finished\n";
  if (tty) std::cout << "\x1b[2J\x1b[H";
  std::cout << o.str() << std::flush;
  return done == static_cast<int64_t>(jobs.size());
}

int cmd_watch(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kWatch, a);
  if (!p) return 2;
  const std::optional<double> interval = watch_interval(*p);
  if (!interval) return 2;
  const std::string name = sweep_name(p->positionals[0]);
  const bool json = json_output(c, *p);
  const bool tty = !json && isatty(STDOUT_FILENO);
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
    int64_t failed = 0;
    if (draw_watch(name, jobs, tty, json, failed)) return failed > 0 ? 1 : 0;
    std::this_thread::sleep_for(std::chrono::duration<double>(*interval));
  }
}

// ---- results -----------------------------------------------------------------

const CommandSpec kResults{"results", "SWEEP [--format table|csv|json]", {"--format"}, {}, 1, 1, "needs a sweep name"};

// The summary numbers worth a column, in this order, when any job has them.
const char* kPreferred[] = {"slip_over_vt_mean", "slip_over_vt_std", "slip_over_vt_sem", "steady", "Z_mean", "Z_std",
                            "agglomerate_mean_size", "agglomerate_weighted_size", "domain_limited", "v_t",
                            "restitution", "contact_time_s", "Z_final", "t_end_s", "wall_seconds"};

void print_results_json(const std::vector<pb::Job>& jobs) {
  std::cout << "[";
  for (size_t r = 0; r < jobs.size(); ++r) {
    const auto& j = jobs[r];
    std::cout << (r ? ",\n " : "\n ") << "{\"job\": " << json_string(j.name())
              << ", \"state\": " << json_string(state_name(j.state()));
    // Keys sorted within the point and within the numbers: a protobuf map's
    // order is unspecified and may change from run to run.
    const std::string point = json_map(j.point(), [](const pb::SweepValue& v) { return json_value(v); });
    const std::string numbers = json_map(j.result().numbers(), [](double x) { return json_number(x); });
    for (const std::string* o : {&point, &numbers})
      if (o->size() > 2) std::cout << ", " << o->substr(1, o->size() - 2);
    std::cout << "}";
  }
  std::cout << "\n]\n";
}

void print_results_table(const std::vector<pb::Job>& jobs, bool csv) {
  std::vector<std::string> axes, columns;
  std::set<std::string> seen_axes, present;
  for (const auto& j : jobs) {
    for (const auto& [k, v] : j.point())
      if (seen_axes.insert(k).second) axes.push_back(k);
    for (const auto& [k, v] : j.result().numbers()) present.insert(k);
  }
  for (const char* k : kPreferred)
    if (present.count(k)) columns.push_back(k);
  const char* sep = csv ? "," : "  ";
  const auto cell = [&](const std::string& s, size_t w) {
    if (csv) return s;
    std::string t = s;
    if (t.size() < w) t += std::string(w - t.size(), ' ');
    return t;
  };
  std::cout << cell("job", 20) << sep << cell("state", 9);
  for (const auto& k : axes) std::cout << sep << cell(k, 12);
  for (const auto& k : columns) std::cout << sep << cell(k, 12);
  std::cout << "\n";
  for (const auto& j : jobs) {
    std::cout << cell(j.name(), 20) << sep << cell(state_name(j.state()), 9);
    for (const auto& k : axes) {
      auto it = j.point().find(k);
      std::cout << sep << cell(it == j.point().end() ? "" : value_text(it->second), 12);
    }
    for (const auto& k : columns) {
      auto it = j.result().numbers().find(k);
      std::ostringstream v;
      if (it != j.result().numbers().end()) v << std::setprecision(6) << it->second;
      std::cout << sep << cell(v.str(), 12);
    }
    std::cout << "\n";
  }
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
  if (format == "json") print_results_json(jobs);
  else print_results_table(jobs, format == "csv");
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
  for (const auto& j : skipped) ++by_state[state_name(j.state())];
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
      std::cerr << "wetbed download: " << j.name() << " is " << state_name(j.state()) << ": no result to download\n";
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
    print_json();
    return 0;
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
    else if (st.ok()) std::cout << j.name() << " " << state_name(j.state()) << "\n";
  } else {
    pb::CancelSweepRequest req;
    req.set_name(sweep_name(name));
    pb::Sweep s;
    st = c.stub->CancelSweep(&ctx, req, &s);
    if (st.ok() && json) std::cout << sweep_json(s).text() << "\n";
    else if (st.ok()) std::cout << s.name() << " " << pb::Sweep::State_Name(s.state()) << "\n";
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
    else std::cout << again.name() << " " << state_name(again.state()) << "\n";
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
  else std::cout << j.name() << " " << state_name(j.state()) << "\n";
  return 0;
}

// ---- plot --------------------------------------------------------------------

const CommandSpec kPlot{"plot", "SWEEP --x AXIS --y QUANTITY -o FILE.png", {"--x", "--y", "-o"}, {}, 1, 1,
                        "needs a sweep name"};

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

int cmd_plot(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kPlot, a);
  if (!p) return 2;
  const std::string x = p->value("--x"), y = p->value("--y"), out = p->value("-o");
  if (x.empty() || y.empty() || out.empty()) return usage_error(kPlot, "needs --x, --y and -o");
  // A newline would end the gnuplot string and start a command.
  const std::pair<const char*, std::string> checked[] = {{"--x", x}, {"--y", y}, {"-o", out}};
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
  std::string data;
  for (const auto& pt : points) data += shortest(pt.x) + " " + shortest(pt.y) + " " + shortest(pt.err) + "\n";
  TempFile data_file("wetbed-plot"), script_file("wetbed-plot");
  data_file.write(data);
  // noenhanced: names such as slip_over_vt_mean (and Lambda^0.25) are shown
  // as typed, not with subscripts and superscripts.
  script_file.write("set terminal png size 900,600 noenhanced\nset output " + gp_quote(out) + "\nset xlabel " +
                    gp_quote(x) + "\nset ylabel " + gp_quote(y) + "\nset grid\nplot " + gp_quote(data_file.path()) +
                    " using 1:2:3 with yerrorbars pt 7 title " + gp_quote(y + " (error bars: " + err_key + ")") +
                    ", '' using 1:2 with lines notitle\n");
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
    std::cout << out << "  " << points.size() << " points\n";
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
      {"download", cmd_download}, {"cancel", cmd_cancel}, {"retry", cmd_retry}, {"plot", cmd_plot}};
  const auto it = commands.find(cmd);
  if (it == commands.end()) {
    std::cerr << "wetbed: unknown command '" << cmd << "'\n\n" << kUsage;
    return 2;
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
      std::cout << kUsage;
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
