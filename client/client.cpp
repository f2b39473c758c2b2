// What the commands of `wetbed` share (client.hpp).
#include "client.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>

#include "format.hpp"
#include "wetbed/cli.hpp"
#include "wetbed/hash.hpp"

namespace wetbed::client {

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

int usage_error(const CommandSpec& spec, const std::string& message) {
  std::cerr << "wetbed " << spec.name << ": " << message << "\nusage: wetbed " << spec.name << " " << spec.usage
            << "\n";
  return 2;
}

// Splits a command's words (CLI11) into positionals and options; prints the
// refusal and returns nothing on a usage error. "--" ends the options.
// Every command also takes --json (the global option, given after the
// command), as a switch.
std::optional<ParsedArgs> parse_command(const CommandSpec& spec, const std::vector<std::string>& words) {
  CLI::App app(std::string("wetbed ") + spec.name, std::string("wetbed ") + spec.name);
  wetbed::cli::setup(app);
  ParsedArgs p;
  std::map<std::string, std::string> values;
  for (const std::string& flag : spec.value_flags) app.add_option(flag, values[flag]);
  for (const std::string& flag : spec.switches) app.add_flag(flag);
  if (!spec.switches.count("--json")) app.add_flag("--json");  // the global option, after the command
  std::vector<std::string> slots(spec.max_positionals);
  for (size_t i = 0; i < slots.size(); ++i) app.add_option("WORD" + std::to_string(i + 1), slots[i]);
  try {
    wetbed::cli::parse(app, words);
  } catch (const wetbed::cli::UsageError& e) {
    usage_error(spec, e.what());
    return std::nullopt;
  }
  for (const auto& [flag, value] : values)
    if (app.count(flag) > 0) p.values[flag] = value;
  for (const std::string& flag : spec.switches)
    if (app.count(flag) > 0) p.switches.insert(flag);
  if (app.count("--json") > 0) p.switches.insert("--json");
  for (size_t i = 0; i < slots.size(); ++i)
    if (app.count("WORD" + std::to_string(i + 1)) > 0) p.positionals.push_back(slots[i]);
  if (p.positionals.size() < spec.min_positionals) {
    usage_error(spec, spec.missing);
    return std::nullopt;
  }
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

// Text on one line: newlines and tabs of a message become spaces.
std::string one_line(std::string s) {
  for (char& ch : s)
    if (ch == '\n' || ch == '\r' || ch == '\t') ch = ' ';
  return s;
}

// "2 jobs: 0 queued, 1 running, 1 succeeded, 0 failed, 0 cancelled"
std::string counts_text(const pb::JobCounts& n) {
  return count_noun(n.total(), "job") + ": " + std::to_string(n.queued()) + " queued, " +
         std::to_string(n.leased() + n.running()) + " running, " + std::to_string(n.succeeded()) + " succeeded, " +
         std::to_string(n.failed()) + " failed, " + std::to_string(n.cancelled()) + " cancelled";
}

// "SUCCEEDED", "LEASE_EXPIRED", ...; "RUNNING" for an attempt not ended.
std::string outcome_name(const pb::Attempt& at) {
  if (at.outcome() == pb::ATTEMPT_OUTCOME_UNSPECIFIED && !at.has_end_time()) return "RUNNING";
  std::string n = pb::AttemptOutcome_Name(at.outcome());
  const std::string prefix = "ATTEMPT_OUTCOME_";
  return n.rfind(prefix, 0) == 0 ? n.substr(prefix.size()) : n;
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

namespace {

// Flushes a folder's entries (a rename in it) to disk.
bool sync_folder(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

}  // namespace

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

}  // namespace wetbed::client
