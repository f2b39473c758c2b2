// `wetbed bundle`: one job to reproduce or report, in a folder.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>
#include <system_error>
#include <utility>

#include <google/protobuf/util/time_util.h>

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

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

}  // namespace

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
      {"scene.toml", j.scene_toml()}, {"job.json", json_text(job_json(j, true)) + "\n"}};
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
    const Json listed = names;
    std::cout << JsonObject()
                     .str("dir", dir.string())
                     .str("job", j.name())
                     .str("state", state_name(j.state()))
                     .raw("files", listed)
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

}  // namespace wetbed::client
