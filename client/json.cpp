// The client's JSON output (--json): json.hpp.
#include "json.hpp"

#include <google/protobuf/util/time_util.h>

#include <cmath>

#include "client.hpp"
#include "format.hpp"

namespace wetbed::client {

// JSON has no NaN or infinity: they become null.
std::string json_text(const Json& j) { return j.dump(-1, ' ', false, Json::error_handler_t::replace); }

Json json_number(double x) { return std::isfinite(x) ? Json(x) : Json(); }

Json json_value(const pb::SweepValue& v) {
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: return json_number(v.double_value());
    case pb::SweepValue::kInt64Value: return v.int64_value();
    case pb::SweepValue::kStringValue: return v.string_value();
    case pb::SweepValue::kBoolValue: return v.bool_value();
    case pb::SweepValue::kVectorValue: {
      const auto& p = v.vector_value();
      return Json::array({json_number(p.x()), json_number(p.y()), json_number(p.z())});
    }
    default: return Json();
  }
}

// RFC 3339 in UTC ("2024-05-01T12:00:00.250Z"); null when not set.
Json json_time(bool has, const google::protobuf::Timestamp& t) {
  return has ? Json(google::protobuf::util::TimeUtil::ToString(t)) : Json();
}

Json counts_json(const pb::JobCounts& n) {
  return JsonObject()
      .integer("total", n.total())
      .integer("queued", n.queued())
      .integer("leased", n.leased())
      .integer("running", n.running())
      .integer("succeeded", n.succeeded())
      .integer("failed", n.failed())
      .integer("cancelled", n.cancelled())
      .json();
}

JsonObject sweep_json(const pb::Sweep& s) {
  Json keys = Json::array();
  for (const auto& k : s.axis_keys()) keys.push_back(k);
  JsonObject o;
  o.str("name", s.name())
      .str("display_name", s.display_name())
      .str("state", pb::Sweep::State_Name(s.state()))
      .raw("job_counts", counts_json(s.job_counts()))
      .raw("axis_keys", keys)
      .integer("max_attempts", s.max_attempts())
      .integer("priority", s.priority())
      .num("checkpoint_every", s.checkpoint_every())
      .boolean("reuse", s.reuse())
      .str("request_id", s.request_id())
      .raw("create_time", json_time(s.has_create_time(), s.create_time()))
      .raw("update_time", json_time(s.has_update_time(), s.update_time()));
  return o;
}

Json optional_json(bool has, double x) { return has ? json_number(x) : Json(); }

Json progress_json(const pb::Job& j) {
  if (!j.has_progress()) return Json();
  const pb::Progress& g = j.progress();
  return JsonObject()
      .num("fraction", g.fraction())
      .num("simulated_time_s", g.simulated_time_s())
      .num("t_end_s", g.t_end_s())
      .raw("slip_over_vt", optional_json(g.has_slip_over_vt(), g.slip_over_vt()))
      .raw("slip_over_vt_sem", optional_json(g.has_slip_over_vt_sem(), g.slip_over_vt_sem()))
      .boolean("steady", g.steady())
      .num("wall_seconds", g.wall_seconds())
      .raw("update_time", json_time(g.has_update_time(), g.update_time()))
      .json();
}

// The result's numbers, units, file size and checksum (texts such as
// scene_toml are left out); null without a result.
Json result_json(const pb::Job& j) {
  if (!j.has_result()) return Json();
  const pb::ResultSummary& r = j.result();
  return JsonObject()
      .raw("numbers", json_map(r.numbers(), [](double x) { return json_number(x); }))
      .raw("units", json_map(r.units(), [](const std::string& u) { return Json(u); }))
      .integer("file_size_bytes", r.file_size_bytes())
      .str("file_sha256", r.file_sha256())
      .json();
}

Json attempt_json(const pb::Attempt& at) {
  return JsonObject()
      .integer("number", at.number())
      .str("outcome", outcome_name(at))
      .str("message", at.message())
      .str("worker_id", at.worker_id())
      .str("host", at.host())
      .raw("slurm_job_id", at.has_slurm_job_id() ? Json(at.slurm_job_id()) : Json())
      .raw("slurm_array_task_id", at.has_slurm_array_task_id() ? Json(at.slurm_array_task_id()) : Json())
      .raw("start_time", json_time(at.has_start_time(), at.start_time()))
      .raw("end_time", json_time(at.has_end_time(), at.end_time()))
      .num("start_simulated_time_s", at.start_simulated_time_s())
      .num("end_simulated_time_s", at.end_simulated_time_s())
      .boolean("resumed_from_checkpoint", at.resumed_from_checkpoint())
      .integer("log_tail_bytes", at.log_tail_bytes())
      .json();
}

// One job; with `full`, also its scene and attempts (JOB_VIEW_FULL).
Json job_json(const pb::Job& j, bool full) {
  JsonObject o;
  o.str("name", j.name())
      .integer("index", j.index())
      .str("state", state_name(j.state()))
      .raw("point", json_map(j.point(), [](const pb::SweepValue& v) { return json_value(v); }))
      .integer("replicate", j.replicate())
      .integer("seed", j.seed())
      .integer("attempt_count", j.attempt_count())
      .integer("max_attempts", j.max_attempts())
      .integer("resumed_attempts", j.resumed_attempts())
      .raw("estimate", j.has_resource_estimate()
                           ? JsonObject()
                                 .integer("particles", j.resource_estimate().particles())
                                 .integer("cells", j.resource_estimate().cells())
                                 .integer("memory_bytes", j.resource_estimate().memory_bytes())
                                 .json()
                           : Json())
      .raw("checkpoint_simulated_time_s",
           optional_json(j.has_checkpoint_simulated_time_s(), j.checkpoint_simulated_time_s()))
      .raw("checkpoint_size_bytes", j.has_checkpoint_size_bytes() ? Json(j.checkpoint_size_bytes()) : Json())
      .str("failure_reason", j.failure_reason())
      .raw("progress", progress_json(j))
      .raw("result", result_json(j))
      .str("scene_hash", j.scene_hash())
      .str("reused_from", j.reused_from())
      .str("checkpoint_from", j.checkpoint_from())
      .raw("create_time", json_time(j.has_create_time(), j.create_time()))
      .raw("update_time", json_time(j.has_update_time(), j.update_time()));
  if (full) {
    Json attempts = Json::array();
    for (const auto& at : j.attempts()) attempts.push_back(attempt_json(at));
    o.raw("attempts", attempts).str("scene_toml", j.scene_toml());
  }
  return o.json();
}

}  // namespace wetbed::client
