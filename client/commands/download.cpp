// `wetbed download`: result files, checked against their SHA-256, written atomically.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>
#include <system_error>

#include "wetbed/hash.hpp"

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

// ---- download ----------------------------------------------------------------

const CommandSpec kDownload{"download", "SWEEP|JOB [-o DIR] [--overwrite]", {"-o"}, {"--overwrite"}, 1, 1,
                            "needs a sweep or job name"};

// What download did with one job's file, for --json.
struct Downloaded {
  std::string job, state, path;
  std::string status;  // written, unchanged, skipped (no result) or error
  std::optional<int64_t> bytes;
  std::string sha256;
  int exit_code = 0;
  Json json() const {
    return JsonObject()
        .str("job", job)
        .str("state", state)
        .raw("path", path.empty() ? Json() : Json(path))
        .str("status", status)
        .raw("bytes", bytes ? Json(*bytes) : Json())
        .raw("sha256", sha256.empty() ? Json() : Json(sha256))
        .integer("exit_code", exit_code)
        .json();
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

}  // namespace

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
    Json rows = Json::array();
    for (const auto& d : done) rows.push_back(d.json());
    std::cout << JsonObject().str("dir", dir.string()).raw("files", rows).text() << "\n";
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

}  // namespace wetbed::client
