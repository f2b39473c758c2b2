// `wetbed submit`: a sweep file to the server.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>
#include <fstream>

#include "wetbed/hash.hpp"

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

// ---- submit ------------------------------------------------------------------

const CommandSpec kSubmit{"submit", "SWEEP.toml [--request-id ID] [--no-reuse]", {"--request-id"}, {"--no-reuse"}, 1, 1,
                          "needs a sweep file"};

}  // namespace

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

}  // namespace wetbed::client
