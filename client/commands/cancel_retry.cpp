// `wetbed cancel` and `wetbed retry`.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

// ---- cancel, retry -----------------------------------------------------------

const CommandSpec kCancel{"cancel", "SWEEP|JOB", {}, {}, 1, 1, "needs a sweep or job name"};
const CommandSpec kRetry{"retry", "JOB | SWEEP --failed", {}, {"--failed"}, 1, 1,
                         "needs a job name (sweeps/N/jobs/K), or a sweep name with --failed"};

}  // namespace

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
    if (st.ok() && json) std::cout << json_text(job_json(j, false)) << "\n";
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

namespace {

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
  Json rows = Json::array();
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
  if (json) std::cout << JsonObject().str("sweep", sweep).raw("jobs", rows).text() << "\n";
  else if (queued == 0 && rc == 0) std::cout << sweep << ": no failed job to retry\n";
  return rc;
}

}  // namespace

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
  if (json) std::cout << json_text(job_json(j, false)) << "\n";
  else std::cout << j.name() << " " << state_word(j.state()) << "\n";
  return 0;
}

}  // namespace wetbed::client
