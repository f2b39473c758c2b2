#include "ladder_service.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <type_traits>

#include "wetbed/core/errors.hpp"

namespace wetbed_bench {
namespace {

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string client_command(const ServiceClient& c, const std::vector<std::string>& args) {
  std::string cmd = shell_quote(c.client);
  if (!c.server.empty()) cmd += " --server " + shell_quote(c.server);
  if (!c.token_file.empty()) cmd += " --token-file " + shell_quote(c.token_file);
  for (const auto& a : args) cmd += " " + shell_quote(a);
  return cmd;
}

// Runs the client; its stdout, or SolverError with the exit code and what it said.
std::string run_client(const ServiceClient& c, const std::vector<std::string>& args) {
  const std::string cmd = client_command(c, args) + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) throw wetbed::SolverError("cannot run " + cmd);
  std::string out;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int rc = pclose(p);
  const int code = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  if (code != 0)
    throw wetbed::SolverError("`wetbed " + args.front() + "` exited " + std::to_string(code) + ": " + out);
  return out;
}

}  // namespace

std::string default_client_path() {
  char exe[4096];
  const ssize_t len = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (len > 0) {
    exe[len] = 0;
    const std::filesystem::path beside = std::filesystem::path(exe).parent_path() / "wetbed";
    if (std::filesystem::exists(beside)) return beside.string();
  }
  return "wetbed";
}

std::string toml_value(const wetbed::SceneValue& v) {
  return std::visit(
      [](const auto& x) -> std::string {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, bool>) {
          return x ? "true" : "false";
        } else if constexpr (std::is_same_v<T, int64_t>) {
          return std::to_string(x);
        } else if constexpr (std::is_same_v<T, double>) {
          char b[40];
          std::snprintf(b, sizeof b, "%.17g", x);
          std::string s = b;
          if (s.find_first_of(".eEn") == std::string::npos) s += ".0";  // 2 -> 2.0: a TOML float
          return s;
        } else if constexpr (std::is_same_v<T, std::string>) {
          std::string q = "\"";
          for (char c : x) q += c == '"' || c == '\\' ? std::string("\\") + c : std::string(1, c);
          return q + "\"";
        } else {
          return "[" + toml_value(wetbed::SceneValue{x.x}) + ", " + toml_value(wetbed::SceneValue{x.y}) + ", " +
                 toml_value(wetbed::SceneValue{x.z}) + "]";
        }
      },
      v);
}

std::string sweep_file_text(const std::string& name, const std::string& start_from, int replicates,
                            const wetbed::Scene& base, const std::vector<std::string>& leave_out,
                            const std::vector<std::map<std::string, wetbed::SceneValue>>& points) {
  std::ostringstream o;
  o << "# Written by wetbed-bench accuracy --server (docs/speed-vs-error.md); the bench submits it.\n"
    << "name = " << toml_value(wetbed::SceneValue{name}) << "\n";
  if (!start_from.empty()) o << "start_from = " << toml_value(wetbed::SceneValue{start_from}) << "\n";
  o << "\n[scene]\npreset = \"" << wetbed::preset_name(base.preset) << "\"\n";
  for (const auto& [key, value] : base.values) {
    bool skip = key == "preset";
    for (const auto& l : leave_out) skip |= l == key;
    if (!skip) o << key << " = " << toml_value(value) << "\n";
  }
  if (!points.empty() || replicates > 1) {
    o << "\n[sweep]\n";
    if (!points.empty()) o << "mode = \"list\"\n";
    if (replicates > 1) o << "replicates = " << replicates << "\n";
    for (const auto& p : points) {
      o << "\n[[sweep.points]]\n";
      for (const auto& [key, value] : p) o << key << " = " << toml_value(value) << "\n";
    }
  }
  return o.str();
}

std::string submit_sweep(const ServiceClient& c, const std::string& path) {
  const std::string out = run_client(c, {"submit", path});
  std::istringstream in(out);
  std::string sweep;
  in >> sweep;
  if (sweep.rfind("sweeps/", 0) != 0) throw wetbed::SolverError("`wetbed submit " + path + "` printed: " + out);
  return sweep;
}

void watch_sweep(const ServiceClient& c, const std::string& sweep) {
  // Its lines go to our stderr (a pipe or file: one line per state change).
  const std::string cmd = client_command(c, {"watch", sweep}) + " 1>&2";
  const int rc = std::system(cmd.c_str());
  const int code = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  if (code != 0)
    throw wetbed::SolverError("`wetbed watch " + sweep + "` exited " + std::to_string(code) +
                              (code == 1 ? " (a job failed: `wetbed status " + sweep + "` says why)"
                               : code == 8 ? " (a job was cancelled)"
                                           : ""));
}

std::vector<std::string> download_sweep(const ServiceClient& c, const std::string& sweep, const std::string& dir,
                                        int jobs) {
  std::filesystem::create_directories(dir);
  run_client(c, {"download", sweep, "-o", dir, "--overwrite"});
  std::vector<std::string> files;
  std::string stem = sweep;
  for (char& ch : stem)
    if (ch == '/') ch = '-';
  for (int k = 0; k < jobs; ++k) {
    const std::string f = (std::filesystem::path(dir) / (stem + "-jobs-" + std::to_string(k) + ".h5")).string();
    if (!std::filesystem::exists(f)) throw wetbed::SolverError("the download of " + sweep + " has no " + f);
    files.push_back(f);
  }
  return files;
}

}  // namespace wetbed_bench
