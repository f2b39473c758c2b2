#pragma once
// Between the store's records (server/store.hpp) and the API's messages
// (proto/wetbed/v1/wetbed.proto): resource names, times, jobs, sweeps,
// progress and result summaries. No RPC logic here.
#include <grpcpp/support/status.h>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "store.hpp"
#include "sweep.hpp"
#include "wetbed/v1/wetbed.pb.h"

namespace wetbed::server {

namespace pb = ::wetbed::v1;

// An RPC failure with its status code and message; the services turn it into
// a grpc::Status.
class RpcError : public std::runtime_error {
 public:
  RpcError(grpc::StatusCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  grpc::StatusCode code() const { return code_; }

 private:
  grpc::StatusCode code_;
};

[[noreturn]] void invalid_argument(const std::string& message);

// ---- resource names ------------------------------------------------------

std::string sweep_name(int64_t sweep_id);                  // "sweeps/7"
std::string job_name(int64_t sweep_id, int64_t index);     // "sweeps/7/jobs/3"

struct JobName {
  int64_t sweep_id = 0;
  int64_t index = 0;
};

// A canonical decimal: digits only, no leading zero unless it is "0", fits int64.
bool parse_decimal(std::string_view s, int64_t& out);

// Parse "sweeps/{sweep}" / "sweeps/{sweep}/jobs/{job}" (decimal, no sign, no
// leading zeros); INVALID_ARGUMENT naming `field` otherwise.
int64_t parse_sweep_name(const std::string& name, const std::string& field);
JobName parse_job_name(const std::string& name, const std::string& field);

// ---- messages ------------------------------------------------------------

void set_time(google::protobuf::Timestamp* ts, int64_t ms);

// The store's point JSON ({"Bo": 5.0, "seed": 7, ...}, as written by the
// store) as typed values. Throws std::runtime_error for text it did not write.
google::protobuf::Map<std::string, pb::SweepValue> point_values(const std::string& point_json);

// The sweep as the server read it (axes as explicit values: linspace and
// logspace are already expanded by the parser).
void fill_spec(const SweepSpec& spec, pb::SweepSpec* out);

// Job counts and the sweep's overall state. `running` is how many of the
// LEASED jobs have reported progress.
pb::Sweep to_sweep(const SweepRecord& s, int64_t running);
pb::Sweep::State sweep_state(const SweepRecord& s);

// The most bytes of attempts' log tails one Job message carries.
inline constexpr size_t kMaxJobLogBytes = size_t(1) << 20;

// view FULL adds scene_toml and the attempts, with the log tails that
// `attempts` hold (read with them: Store::list_attempts with_logs), newest
// first up to kMaxJobLogBytes.
pb::Job to_job(const JobRecord& j, pb::JobView view, const std::vector<AttemptRecord>& attempts = {});
pb::Job::State job_state(const JobRecord& j);

// The store's Progress from a report; INVALID_ARGUMENT naming `field` for
// values that are not finite or out of range.
Progress from_progress(const pb::Progress& p, const std::string& field);

// The result summary as stored (JSON of the message) and back.
std::string summary_to_json(const pb::ResultSummary& s);
pb::ResultSummary summary_from_json(const std::string& json);

}  // namespace wetbed::server
