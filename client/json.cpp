// The client's JSON output (--json): json.hpp.
#include "json.hpp"

#include <google/protobuf/util/time_util.h>

#include <cmath>
#include <cstdio>

#include "client.hpp"
#include "format.hpp"

namespace wetbed::client {

// JSON has no NaN or infinity: they become null.
std::string json_number(double x) { return std::isfinite(x) ? shortest(x) : "null"; }

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (size_t i = 0; i < s.size(); ++i) {
    const char ch = s[i];
    const auto u = static_cast<unsigned char>(ch);
    if (u >= 0x80) {
      // JSON text is UTF-8 (RFC 8259): a byte that starts no valid sequence
      // (a local file name in another encoding) becomes U+FFFD.
      const size_t n = utf8_sequence(s, i);
      if (n == 0) {
        out += "\xEF\xBF\xBD";
      } else {
        out.append(s, i, n);
        i += n - 1;
      }
      continue;
    }
    switch (ch) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      default:
        if (u < 0x20 || u == 0x7f) {
          char hex[8];
          std::snprintf(hex, sizeof hex, "\\u%04x", u);
          out += hex;
        } else {
          out += ch;
        }
    }
  }
  return out + "\"";
}

std::string json_value(const pb::SweepValue& v) {
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: return json_number(v.double_value());
    case pb::SweepValue::kInt64Value: return std::to_string(v.int64_value());
    case pb::SweepValue::kStringValue: return json_string(v.string_value());
    case pb::SweepValue::kBoolValue: return v.bool_value() ? "true" : "false";
    case pb::SweepValue::kVectorValue: {
      const auto& p = v.vector_value();
      return "[" + json_number(p.x()) + ", " + json_number(p.y()) + ", " + json_number(p.z()) + "]";
    }
    default: return "null";
  }
}

std::string json_array(const std::vector<std::string>& items) {
  std::string out = "[";
  for (size_t i = 0; i < items.size(); ++i) out += (i ? ", " : "") + items[i];
  return out + "]";
}

// RFC 3339 in UTC ("2024-05-01T12:00:00.250Z"); null when not set.
std::string json_time(bool has, const google::protobuf::Timestamp& t) {
  return has ? json_string(google::protobuf::util::TimeUtil::ToString(t)) : "null";
}

std::string counts_json(const pb::JobCounts& n) {
  return JsonObject()
      .integer("total", n.total())
      .integer("queued", n.queued())
      .integer("leased", n.leased())
      .integer("running", n.running())
      .integer("succeeded", n.succeeded())
      .integer("failed", n.failed())
      .integer("cancelled", n.cancelled())
      .text();
}

JsonObject sweep_json(const pb::Sweep& s) {
  std::vector<std::string> keys;
  for (const auto& k : s.axis_keys()) keys.push_back(json_string(k));
  JsonObject o;
  o.str("name", s.name())
      .str("display_name", s.display_name())
      .str("state", pb::Sweep::State_Name(s.state()))
      .raw("job_counts", counts_json(s.job_counts()))
      .raw("axis_keys", json_array(keys))
      .integer("max_attempts", s.max_attempts())
      .integer("priority", s.priority())
      .num("checkpoint_every", s.checkpoint_every())
      .boolean("reuse", s.reuse())
      .str("request_id", s.request_id())
      .raw("create_time", json_time(s.has_create_time(), s.create_time()))
      .raw("update_time", json_time(s.has_update_time(), s.update_time()));
  return o;
}

std::string optional_json(bool has, double x) { return has ? json_number(x) : "null"; }

std::string progress_json(const pb::Job& j) {
  if (!j.has_progress()) return "null";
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
      .text();
}

// The result's numbers, units, file size and checksum (texts such as
// scene_toml are left out); null without a result.
std::string result_json(const pb::Job& j) {
  if (!j.has_result()) return "null";
  const pb::ResultSummary& r = j.result();
  return JsonObject()
      .raw("numbers", json_map(r.numbers(), [](double x) { return json_number(x); }))
      .raw("units", json_map(r.units(), [](const std::string& u) { return json_string(u); }))
      .integer("file_size_bytes", r.file_size_bytes())
      .str("file_sha256", r.file_sha256())
      .text();
}

std::string attempt_json(const pb::Attempt& at) {
  return JsonObject()
      .integer("number", at.number())
      .str("outcome", outcome_name(at))
      .str("message", at.message())
      .str("worker_id", at.worker_id())
      .str("host", at.host())
      .raw("slurm_job_id", at.has_slurm_job_id() ? json_string(at.slurm_job_id()) : "null")
      .raw("slurm_array_task_id", at.has_slurm_array_task_id() ? json_string(at.slurm_array_task_id()) : "null")
      .raw("start_time", json_time(at.has_start_time(), at.start_time()))
      .raw("end_time", json_time(at.has_end_time(), at.end_time()))
      .num("start_simulated_time_s", at.start_simulated_time_s())
      .num("end_simulated_time_s", at.end_simulated_time_s())
      .boolean("resumed_from_checkpoint", at.resumed_from_checkpoint())
      .text();
}

// One job; with `full`, also its scene and attempts (JOB_VIEW_FULL).
std::string job_json(const pb::Job& j, bool full) {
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
                                 .text()
                           : std::string("null"))
      .raw("checkpoint_simulated_time_s",
           optional_json(j.has_checkpoint_simulated_time_s(), j.checkpoint_simulated_time_s()))
      .str("failure_reason", j.failure_reason())
      .raw("progress", progress_json(j))
      .raw("result", result_json(j))
      .str("scene_hash", j.scene_hash())
      .str("reused_from", j.reused_from())
      .str("checkpoint_from", j.checkpoint_from())
      .raw("create_time", json_time(j.has_create_time(), j.create_time()))
      .raw("update_time", json_time(j.has_update_time(), j.update_time()));
  if (full) {
    std::vector<std::string> attempts;
    for (const auto& at : j.attempts()) attempts.push_back(attempt_json(at));
    o.raw("attempts", json_array(attempts)).str("scene_toml", j.scene_toml());
  }
  return o.text();
}

}  // namespace wetbed::client
