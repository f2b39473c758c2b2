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

#include <fcntl.h>
#include <unistd.h>

#include <google/protobuf/util/time_util.h>

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"
#include "wetbed/sha256.hpp"

namespace wetbed::client {

namespace {

// ---- bundle ------------------------------------------------------------------

const CommandSpec kBundle{"bundle",
                          "JOB -o DIR [--overwrite] [--no-result] [--no-checkpoint]",
                          {"-o"},
                          {"--overwrite", "--no-result", "--no-checkpoint"},
                          1,
                          1,
                          "needs a job name (sweeps/N/jobs/K)"};

// The job's latest checkpoint as the bundle got it (or why not).
struct BundledCheckpoint {
  bool have = false;      // checkpoint.h5 is in the bundle
  double time_s = 0.0;    // its simulated time
  int64_t size = 0;
  std::string sha256;
  std::string why_not;    // when not: why, for README.md
};

// The name of attempt N's log in the bundle.
std::string log_file(const pb::Attempt& at) { return "attempt-" + std::to_string(at.number()) + ".log"; }

std::string bytes_text(int64_t n) {
  if (n < 1024) return std::to_string(n) + " bytes";
  char b[48];
  const double k = static_cast<double>(n) / 1024.0;
  if (k < 1024.0) std::snprintf(b, sizeof b, "%.1f KiB", k);
  else if (k < 1024.0 * 1024.0) std::snprintf(b, sizeof b, "%.1f MiB", k / 1024.0);
  else std::snprintf(b, sizeof b, "%.2f GiB", k / (1024.0 * 1024.0));
  return std::string(b) + " (" + std::to_string(n) + " bytes)";
}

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
      "| # | outcome | worker | host | Slurm job | started | ended | simulated t (s) | resumed | message | log |\n"
      "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& at : j.attempts()) {
    std::string slurm = at.has_slurm_job_id() ? at.slurm_job_id() : "-";
    if (at.has_slurm_array_task_id()) slurm += "_" + at.slurm_array_task_id();
    out += "| " + std::to_string(at.number()) + " | " + enum_word(outcome_name(at)) + " | " +
           markdown_cell(at.worker_id()) + " | " + markdown_cell(at.host()) + " | " + markdown_cell(slurm) + " | " +
           time_text(at.has_start_time(), at.start_time()) + " | " + time_text(at.has_end_time(), at.end_time()) +
           " | " + shortest(at.start_simulated_time_s()) + " -> " + shortest(at.end_simulated_time_s()) + " | " +
           (at.resumed_from_checkpoint() ? "yes" : "no") + " | " + markdown_cell(at.message()) + " | " +
           (!at.log_tail().empty()      ? "`" + log_file(at) + "`"
            : at.log_tail_bytes() > 0 ? "not sent (" + std::to_string(at.log_tail_bytes()) + " bytes)"
                                      : "-") +
           " |\n";
  }
  return out;
}

// Whether replay.sh resumes from the bundle's checkpoint: for a job that
// has not succeeded (a failure to reproduce from where it was; a
// succeeded job is replayed from t = 0, to compare with result.h5).
bool replay_resumes(const pb::Job& j, const BundledCheckpoint& ck) { return ck.have && j.state() != pb::Job::SUCCEEDED; }

// The one command that replays the job: wetbed-worker run on the scene as
// run, from the bundle's folder, from its checkpoint when replay_resumes.
std::string replay_script(const pb::Job& j, const BundledCheckpoint& ck) {
  const bool resume = replay_resumes(j, ck);
  return "#!/bin/sh\n"
         "# Replays " + j.name() + " locally: the scene as it ran (scene_hash " + j.scene_hash() + "),\n" +
         (resume ? "# resumed from checkpoint.h5, its latest checkpoint (t = " + shortest(ck.time_s) +
                       " s; a checkpoint of\n# another build of the solver needs --restart-any-build),\n"
                 : std::string()) +
         "# its result written to replay.h5 beside this file. WETBED_WORKER names the\n"
         "# wetbed-worker binary when it is not on PATH; extra arguments go to it\n"
         "# (--threads N: the result is the same for any N).\n"
         "cd \"$(dirname \"$0\")\" && exec \"${WETBED_WORKER:-wetbed-worker}\" run scene.toml --out replay.h5" +
         (resume ? " --restart checkpoint.h5" : "") + " \"$@\"\n";
}

// What the bundle holds of the checkpoint and the logs, what it lacks, and
// where to look instead.
std::string checkpoint_and_logs_markdown(const pb::Job& j, const BundledCheckpoint& ck) {
  std::string out = "## Checkpoint and logs\n\n";
  if (ck.have)
    out += "- `checkpoint.h5`: the job's latest checkpoint, at t = " + shortest(ck.time_s) + " s, " +
           bytes_text(ck.size) + ", checked against its SHA-256 " + ck.sha256 + ". " +
           (replay_resumes(j, ck) ? "`replay.sh` resumes from it."
                                  : "`replay.sh` replays from t = 0; `wetbed-worker run scene.toml --out "
                                    "resumed.h5 --restart checkpoint.h5` resumes from it.") +
           "\n";
  else
    out += "- No checkpoint: " + ck.why_not + "\n";
  std::string sent, unsent, left_out;
  int unsent_count = 0, left_out_count = 0;
  for (const auto& at : j.attempts()) {
    const std::string n = std::to_string(at.number());
    if (!at.log_tail().empty()) sent += (sent.empty() ? "" : ", ") + ("`" + log_file(at) + "`");
    else if (at.log_tail_bytes() > 0) left_out += (left_out_count++ ? ", " : "") + n;
    else unsent += (unsent_count++ ? ", " : "") + n;
  }
  if (!sent.empty())
    out += "- " + sent + ": the end of the worker's log (its stderr) of that attempt, as the worker sent it "
           "when the attempt failed or it gave the job back (at most 64 KiB: a longer log lost its "
           "beginning, said on its first line).\n";
  if (!left_out.empty())
    out += std::string(left_out_count == 1 ? "- The log of attempt " : "- The logs of attempts ") + left_out +
           (left_out_count == 1 ? " is stored" : " are stored") +
           " on the server but left out of its answer, which carries at most 1 MiB of logs (the newest "
           "attempts').\n";
  if (!unsent.empty() || j.attempts().empty())
    out += "- Workers' logs" +
           (unsent.empty() ? std::string() : (unsent_count == 1 ? " of attempt " : " of attempts ") + unsent) +
           ": none was sent. A worker sends the end of its log only when an attempt fails or it gives the "
           "job back; a succeeded attempt's, a running one's and a lost worker's (its lease expired) stay "
           "with the worker: its stderr, for an attempt under Slurm the job array's output file (`wetbed "
           "workers slurm` writes `wetbed-worker-JOB_TASK.log` in the folder it ran from, JOB_TASK as in "
           "the attempts' Slurm column). What the worker reported about each attempt is its message above.\n";
  return out;
}

std::string bundle_readme(const pb::Job& j, const pb::Sweep& sweep, const std::vector<std::string>& files,
                          const std::string& server, const BundledCheckpoint& ck) {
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
      {"result.h5", "the job's result file, checked against its SHA-256 " + j.result().file_sha256()},
      {"checkpoint.h5", "the job's latest checkpoint (the solver's restart file), checked against its SHA-256"}};
  for (const auto& f : files) {
    const auto it = about.find(f);
    out += "- `" + f + "`: " + (it != about.end() ? it->second : "the end of the worker's log of that attempt") + "\n";
  }
  const bool resume = replay_resumes(j, ck);
  out += "\n## Replay\n\n    sh replay.sh    # wetbed-worker run scene.toml --out replay.h5" +
         std::string(resume ? " --restart checkpoint.h5" : "") + "\n\n";
  if (resume)
    out += "It resumes from the job's latest checkpoint (t = " + shortest(ck.time_s) +
           " s), so that a failure shows where it happened. A checkpoint of another build of the solver "
           "is refused unless `sh replay.sh --restart-any-build`.\n\n";
  out += "The replay's `/summary/scene_hash` is the job's when the worker has the same solver version. "
         "With one build on one CPU type its `/final` and `/timeseries` equal the job's bit for bit, "
         "for any thread count";
  out += resume ? " (and a resumed run equals an uninterrupted one).\n\n" : ".\n\n";
  out += "## Attempts\n\n" + attempts_markdown(j) + "\n";
  return out + checkpoint_and_logs_markdown(j, ck);
}

// DIR ready for the bundle: made when missing (*made then true); an
// existing one must be a folder, and empty unless `overwrite`. Returns an
// error message, "" when ready.
std::string prepare_bundle_dir(const fs::path& dir, bool overwrite, bool* made) {
  std::error_code ec;
  *made = false;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return dir.string() + " exists and is not a folder";
    if (!overwrite && !fs::is_empty(dir, ec))
      return dir.string() + " is not empty; give another folder, or --overwrite to replace a bundle's files in it";
    return {};
  }
  fs::create_directories(dir, ec);
  if (ec) return "cannot make " + dir.string() + ": " + ec.message();
  *made = true;
  return {};
}

// Streams the job's latest checkpoint (DownloadJobCheckpoint) into `out`,
// durably (a temporary file of this process, fsync, rename), checking that
// the chunks are contiguous, no more than the announced size, and that the
// whole matches its size and SHA-256; nothing stays on a mismatch. Returns
// an exit code: 0 with `ck` filled (or ck.why_not when the server has no
// checkpoint to give: none any more, or a server without the call), 6 a
// checksum mismatch, 7 a local file, else the failed call's.
int fetch_checkpoint(const Cli& c, const pb::Job& j, const fs::path& out, BundledCheckpoint& ck) {
  const fs::path tmp = out.string() + ".part." + std::to_string(::getpid());
  ::unlink(tmp.c_str());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) {
    std::cerr << "wetbed bundle: cannot create " << tmp.string() << ": " << errno_text() << "\n";
    return 7;
  }
  struct Remove {
    const fs::path& p;
    int fd;
    bool keep = false;
    ~Remove() {
      if (fd >= 0) ::close(fd);
      if (!keep) ::unlink(p.c_str());
    }
  } guard{tmp, fd};
  pb::DownloadJobCheckpointRequest req;
  req.set_name(j.name());
  grpc::ClientContext ctx;
  c.context(ctx, 3600);
  auto reader = c.stub->DownloadJobCheckpoint(&ctx, req);
  pb::DownloadCheckpointResponse chunk;
  Sha256Stream hash;
  int64_t total = -1, got = 0;
  std::string problem;
  while (reader->Read(&chunk)) {
    if (total < 0) {
      total = chunk.total_size_bytes();
      ck.sha256 = chunk.sha256();
      ck.time_s = chunk.simulated_time_s();
    }
    if (chunk.offset() != got) problem = "its chunks are not contiguous";
    else if (got + static_cast<int64_t>(chunk.data().size()) > total) problem = "it has more bytes than announced";
    if (!problem.empty()) {
      ctx.TryCancel();  // the rest is of no use
      break;
    }
    if (!write_all(fd, chunk.data())) {
      std::cerr << "wetbed bundle: cannot write " << tmp.string() << ": " << errno_text() << "\n";
      ctx.TryCancel();
      reader->Finish();
      return 7;
    }
    hash.update(chunk.data().data(), chunk.data().size());
    got += static_cast<int64_t>(chunk.data().size());
  }
  const grpc::Status st = reader->Finish();
  if (!st.ok() && problem.empty()) {
    if (st.error_code() == grpc::StatusCode::NOT_FOUND || st.error_code() == grpc::StatusCode::UNIMPLEMENTED) {
      ck.why_not = st.error_code() == grpc::StatusCode::NOT_FOUND
                       ? "the server held one when the bundle began, but none when it was fetched (" +
                             one_line(st.error_message()) + ")."
                       : "the server has no call that gives a client a checkpoint (an older wetbed-server); "
                         "it holds one at t = " + shortest(j.checkpoint_simulated_time_s()) + " s under `checkpoints/" +
                             sweep_of_job(j.name()).substr(7) + "/` in its data folder.";
      return 0;
    }
    return exit_for(st);
  }
  const std::string digest = hash.hex_digest();
  if (!problem.empty() || got != total || digest != ck.sha256) {
    std::cerr << "wetbed bundle: the checkpoint of " << j.name() << " does not match its checksum ("
              << (problem.empty() ? std::to_string(got) + " of " + std::to_string(total) + " bytes" : problem)
              << "); nothing written\n";
    return 6;
  }
  const int f = guard.fd;
  guard.fd = -1;
  if (::fsync(f) != 0 || ::close(f) != 0 || ::rename(tmp.c_str(), out.c_str()) != 0) {
    std::cerr << "wetbed bundle: cannot write " << out.string() << ": " << errno_text() << "\n";
    return 7;
  }
  guard.keep = true;
  ck.have = true;
  ck.size = total;
  return 0;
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
  bool made = false;
  if (const std::string err = prepare_bundle_dir(dir, p->has("--overwrite"), &made); !err.empty()) {
    std::cerr << "wetbed bundle: -o " << err << "\n";
    return 7;
  }
  // The checkpoint streams to its file (it may be large); one that fails
  // its checksum leaves no bundle either.
  BundledCheckpoint ck;
  if (!j.has_checkpoint_simulated_time_s())
    ck.why_not = "the server holds none of this job (a job checkpoints every `checkpoint_every` minutes of its "
                 "sweep and when it stops; a job that took another's result has none).";
  else if (p->has("--no-checkpoint"))
    ck.why_not = "left out with --no-checkpoint; the server holds one at t = " +
                 shortest(j.checkpoint_simulated_time_s()) + " s (" + bytes_text(j.checkpoint_size_bytes()) + ").";
  else if (const int rc = fetch_checkpoint(c, j, dir / "checkpoint.h5", ck); rc != 0) {
    std::error_code ec;
    if (made) fs::remove(dir, ec);  // only when empty
    return rc;
  }
  std::vector<std::pair<std::string, std::string>> files = {
      {"scene.toml", j.scene_toml()}, {"job.json", json_text(job_json(j, true)) + "\n"}};
  if (!sweep.sweep_toml().empty()) files.emplace_back("sweep.toml", sweep.sweep_toml());
  files.emplace_back("replay.sh", replay_script(j, ck));
  if (with_result) files.emplace_back("result.h5", result);
  for (const auto& at : j.attempts())
    if (!at.log_tail().empty()) files.emplace_back(log_file(at), at.log_tail());
  std::vector<std::string> names = {"README.md"};
  for (const auto& f : files) names.push_back(f.first);
  if (ck.have) names.push_back("checkpoint.h5");
  files.emplace_back("README.md", bundle_readme(j, sweep, names, c.server, ck));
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
                     .raw("checkpoint_simulated_time_s", ck.have ? json_number(ck.time_s) : Json())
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
