// `wetbed status` and `wetbed watch`: sweeps and jobs, once or until a sweep ends.
#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>
#include <chrono>
#include <cstdio>
#include <thread>

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

// ---- status ------------------------------------------------------------------

const CommandSpec kStatus{"status", "[SWEEP | JOB]", {}, {}, 0, 1, ""};

void print_counts(const pb::JobCounts& n) { std::cout << counts_text(n); }

int status_all(const Cli& c, bool json) {
  Json rows = Json::array();  // --json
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
        rows.push_back(sweep_json(s).json());
        continue;
      }
      table.add_row({s.name(), s.display_name(), sweep_state_word(s.state()), counts_text(s.job_counts())});
    }
    token = resp.next_page_token();
  } while (!token.empty());
  if (json) std::cout << JsonObject().raw("sweeps", rows).text() << "\n";
  else std::cout << table.render(false);
  return 0;
}

int status_job(const Cli& c, const std::string& name, bool json) {
  pb::Job j;
  const grpc::Status st = get_job(c, name, &j);
  if (!st.ok()) return exit_for(st);
  if (json) {
    std::cout << json_text(job_json(j, true)) << "\n";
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
    Json rows = Json::array();
    for (const auto& j : jobs) rows.push_back(job_json(j, false));
    std::cout << sweep_json(s).raw("jobs", rows).text() << "\n";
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

}  // namespace

int cmd_status(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kStatus, a);
  if (!p) return 2;
  const bool json = json_output(c, *p);
  if (p->positionals.empty()) return status_all(c, json);
  const std::string& name = p->positionals[0];
  return is_job(name) ? status_job(c, name, json) : status_sweep(c, name, json);
}

namespace {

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
  Json rows = Json::array();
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
                       .json());
  }
  std::cout << JsonObject()
                   .str("sweep", sweep)
                   .integer("total", static_cast<int64_t>(jobs.size()))
                   .integer("finished", done)
                   .integer("failed", failed)
                   .num("fraction", overall)
                   .boolean("done", done == static_cast<int64_t>(jobs.size()))
                   .raw("jobs", rows)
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

}  // namespace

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

}  // namespace wetbed::client
