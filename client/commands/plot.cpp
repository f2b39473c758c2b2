// `wetbed plot`: a summary number against a swept axis, with gnuplot.
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>
#include <cerrno>
#include <system_error>

#include "plot_axis.hpp"

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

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

}  // namespace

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
    Json rows = Json::array();
    for (const auto& pt : points)
      rows.push_back(JsonObject().str("job", pt.job).num("x", pt.x).num("y", pt.y).num("error", pt.err).json());
    std::cout << JsonObject()
                     .str("file", out)
                     .str("x", x)
                     .str("y", y)
                     .str("error", err_key)
                     .raw("points", rows)
                     .text()
              << "\n";
  } else {
    std::cout << out << "  " << count_noun(static_cast<int64_t>(points.size()), "point") << "\n";
  }
  return 0;
}

}  // namespace wetbed::client
