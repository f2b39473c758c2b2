#include "convert.hpp"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/util/json_util.h>

#include <nlohmann/json.hpp>
#include <google/protobuf/util/time_util.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <cmath>
#include <variant>

#include "spec_toml.hpp"

namespace wetbed::server {

void invalid_argument(const std::string& message) { throw RpcError(grpc::StatusCode::INVALID_ARGUMENT, message); }

// ---- resource names ------------------------------------------------------

std::string sweep_name(int64_t sweep_id) { return "sweeps/" + std::to_string(sweep_id); }
std::string job_name(int64_t sweep_id, int64_t index) {
  return sweep_name(sweep_id) + "/jobs/" + std::to_string(index);
}

bool parse_decimal(std::string_view s, int64_t& out) {
  if (s.empty() || s.size() > 19) return false;
  if (s.size() > 1 && s[0] == '0') return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

namespace {

std::string quoted(const std::string& s) {
  constexpr size_t kMax = 120;
  return "'" + (s.size() > kMax ? s.substr(0, kMax) + "..." : s) + "'";
}

}  // namespace

int64_t parse_sweep_name(const std::string& name, const std::string& field) {
  if (name.empty()) invalid_argument(field + " is required: a sweep name \"sweeps/{sweep}\"");
  const std::string_view prefix = "sweeps/";
  int64_t id = 0;
  if (name.compare(0, prefix.size(), prefix) != 0 || !parse_decimal(std::string_view(name).substr(prefix.size()), id) ||
      id < 1)
    invalid_argument(field + " " + quoted(name) +
                     " is not a sweep name: expected \"sweeps/{sweep}\" with {sweep} a decimal id >= 1");
  return id;
}

JobName parse_job_name(const std::string& name, const std::string& field) {
  if (name.empty()) invalid_argument(field + " is required: a job name \"sweeps/{sweep}/jobs/{job}\"");
  const auto bad = [&] {
    invalid_argument(field + " " + quoted(name) +
                     " is not a job name: expected \"sweeps/{sweep}/jobs/{job}\" with {sweep} a decimal id >= 1 "
                     "and {job} the job's decimal index >= 0");
  };
  const std::string_view v(name);
  const std::string_view prefix = "sweeps/";
  if (v.substr(0, prefix.size()) != prefix) bad();
  const size_t slash = v.find('/', prefix.size());
  if (slash == std::string_view::npos) bad();
  const std::string_view jobs = "/jobs/";
  if (v.substr(slash, jobs.size()) != jobs) bad();
  JobName out;
  if (!parse_decimal(v.substr(prefix.size(), slash - prefix.size()), out.sweep_id) || out.sweep_id < 1) bad();
  if (!parse_decimal(v.substr(slash + jobs.size()), out.index)) bad();
  return out;
}

// ---- messages ------------------------------------------------------------

void set_time(google::protobuf::Timestamp* ts, int64_t ms) {
  *ts = google::protobuf::util::TimeUtil::MillisecondsToTimestamp(ms);
}

namespace {

// One value of a stored point (store.cpp, point_json): true/false, an
// integer, a real (null: a non-finite one), a string, or [x, y, z].
pb::SweepValue point_value(const std::string& key, const nlohmann::json& j, const std::string& text) {
  const auto real = [&](const nlohmann::json& x) {
    if (x.is_null()) return std::nan("");
    if (!x.is_number()) throw std::runtime_error("stored point JSON " + text + ": " + key + " holds a non-number");
    return x.get<double>();
  };
  pb::SweepValue v;
  if (j.is_boolean()) {
    v.set_bool_value(j.get<bool>());
  } else if (j.is_number_integer()) {
    v.set_int64_value(j.get<int64_t>());
  } else if (j.is_number() || j.is_null()) {
    v.set_double_value(real(j));
  } else if (j.is_string()) {
    v.set_string_value(j.get<std::string>());
  } else if (j.is_array() && j.size() == 3) {
    v.mutable_vector_value()->set_x(real(j[0]));
    v.mutable_vector_value()->set_y(real(j[1]));
    v.mutable_vector_value()->set_z(real(j[2]));
  } else {
    throw std::runtime_error("stored point JSON " + text + ": " + key + " holds an unexpected value");
  }
  return v;
}

pb::SweepValue sweep_value(const SceneValue& v) {
  pb::SweepValue out;
  struct V {
    pb::SweepValue& o;
    void operator()(bool b) const { o.set_bool_value(b); }
    void operator()(int64_t i) const { o.set_int64_value(i); }
    void operator()(double d) const { o.set_double_value(d); }
    void operator()(const std::string& s) const { o.set_string_value(s); }
    void operator()(const Vec3& a) const {
      o.mutable_vector_value()->set_x(a[0]);
      o.mutable_vector_value()->set_y(a[1]);
      o.mutable_vector_value()->set_z(a[2]);
    }
  };
  std::visit(V{out}, v);
  return out;
}

// A scene enum's value for its text by the proto's rule (prefix dropped,
// lower-case, '_' -> '-'); nullptr if none matches.
const google::protobuf::EnumValueDescriptor* enum_value_for(const google::protobuf::EnumDescriptor* e,
                                                            const std::string& text) {
  std::string prefix;
  for (int i = 0; i < e->value_count(); ++i) {
    const std::string& n = e->value(i)->name();
    const std::string suffix = "UNSPECIFIED";
    if (e->value(i)->number() == 0 && n.size() >= suffix.size() &&
        n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0)
      prefix = n.substr(0, n.size() - suffix.size());
  }
  std::string name = prefix;
  for (char c : text) name += c == '-' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return e->FindValueByName(name);
}

// Sets the Scene field named `key` to `v` where the types agree (a real key
// also takes an integer, as in TOML); false if there is no such field or the
// types do not fit.
bool set_scene_field(pb::Scene* scene, const std::string& key, const SceneValue& v) {
  using google::protobuf::FieldDescriptor;
  const FieldDescriptor* f = scene->GetDescriptor()->FindFieldByName(key);
  if (!f || f->is_repeated()) return false;
  const google::protobuf::Reflection* r = scene->GetReflection();
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE:
      if (const auto* d = std::get_if<double>(&v)) r->SetDouble(scene, f, *d);
      else if (const auto* i = std::get_if<int64_t>(&v)) r->SetDouble(scene, f, static_cast<double>(*i));
      else return false;
      return true;
    case FieldDescriptor::CPPTYPE_INT64:
      if (const auto* i = std::get_if<int64_t>(&v)) {
        r->SetInt64(scene, f, *i);
      } else if (const auto* d = std::get_if<double>(&v);
                 d && *d == std::trunc(*d) && std::abs(*d) < 9.2e18) {  // Nx = 36.0: the solver takes it
        r->SetInt64(scene, f, static_cast<int64_t>(*d));
      } else {
        return false;
      }
      return true;
    case FieldDescriptor::CPPTYPE_BOOL:
      if (const auto* b = std::get_if<bool>(&v)) r->SetBool(scene, f, *b);
      else return false;
      return true;
    case FieldDescriptor::CPPTYPE_STRING:
      if (const auto* s = std::get_if<std::string>(&v)) r->SetString(scene, f, *s);
      else return false;
      return true;
    case FieldDescriptor::CPPTYPE_ENUM: {
      const auto* s = std::get_if<std::string>(&v);
      if (!s) return false;
      const auto* ev = enum_value_for(f->enum_type(), *s);
      if (!ev) return false;
      r->SetEnum(scene, f, ev);
      return true;
    }
    case FieldDescriptor::CPPTYPE_MESSAGE: {
      const auto* a = std::get_if<Vec3>(&v);
      if (!a || f->message_type() != pb::Vec3::descriptor()) return false;
      auto* m = static_cast<pb::Vec3*>(r->MutableMessage(scene, f));
      m->set_x((*a)[0]);
      m->set_y((*a)[1]);
      m->set_z((*a)[2]);
      return true;
    }
    default:
      return false;
  }
}

}  // namespace

google::protobuf::Map<std::string, pb::SweepValue> point_values(const std::string& point_json) {
  google::protobuf::Map<std::string, pb::SweepValue> out;
  if (point_json.empty()) return out;
  const nlohmann::json j = nlohmann::json::parse(point_json, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw std::runtime_error("stored point JSON " + point_json + " is not an object");
  for (const auto& [key, value] : j.items()) out[key] = point_value(key, value, point_json);
  return out;
}

void fill_spec(const SweepSpec& spec, pb::SweepSpec* out) {
  out->set_name(spec.name);
  out->set_max_attempts(spec.max_attempts);
  out->set_priority(spec.priority);
  out->set_checkpoint_every(spec.checkpoint_every_min);
  out->set_reuse(spec.reuse);
  if (!spec.start_from.empty()) out->set_start_from(spec.start_from);
  out->set_replicates(spec.replicates);
  pb::Scene* base = out->mutable_base();
  if (const auto* ev = enum_value_for(pb::Preset_descriptor(), preset_name(spec.preset)))
    base->set_preset(static_cast<pb::Preset>(ev->number()));
  for (const auto& [key, value] : spec.base) set_scene_field(base, key, value);
  if (spec.mode == "zip") out->set_mode(pb::SweepSpec::ZIP);
  else if (spec.mode == "list") out->set_mode(pb::SweepSpec::LIST);
  else out->set_mode(pb::SweepSpec::CARTESIAN);
  if (spec.mode == "list") {
    size_t n = 0;
    for (const SweepAxis& a : spec.axes) n = std::max(n, a.values.size());
    for (size_t p = 0; p < n; ++p) {
      pb::SweepPoint* point = out->add_points();
      for (const SweepAxis& a : spec.axes)
        if (p < a.values.size()) (*point->mutable_values())[a.key] = sweep_value(a.values[p]);
    }
  } else {
    for (const SweepAxis& a : spec.axes) {
      pb::SweepAxis* axis = out->add_axes();
      axis->set_key(a.key);
      for (const SceneValue& v : a.values) *axis->add_values() = sweep_value(v);
    }
  }
}

pb::Sweep::State sweep_state(const SweepRecord& s) {
  const StateCounts& c = s.counts;
  if (s.cancelled) return pb::Sweep::CANCELLED;
  if (c.total() == 0 || c.queued == c.total()) return pb::Sweep::QUEUED;
  if (c.succeeded + c.failed + c.cancelled == c.total()) {
    if (c.failed > 0) return pb::Sweep::FAILED;
    if (c.cancelled > 0) return pb::Sweep::CANCELLED;
    return pb::Sweep::SUCCEEDED;
  }
  return pb::Sweep::RUNNING;
}

pb::Sweep to_sweep(const SweepRecord& s, int64_t running) {
  pb::Sweep out;
  out.set_name(sweep_name(s.id));
  out.set_display_name(s.name);
  out.set_state(sweep_state(s));
  pb::JobCounts* c = out.mutable_job_counts();
  c->set_queued(s.counts.queued);
  c->set_leased(s.counts.leased - running);
  c->set_running(running);
  c->set_succeeded(s.counts.succeeded);
  c->set_failed(s.counts.failed);
  c->set_cancelled(s.counts.cancelled);
  c->set_total(s.counts.total());
  set_time(out.mutable_create_time(), s.created_at_ms);
  if (!is_spec_toml(s.sweep_toml)) out.set_sweep_toml(s.sweep_toml);  // "" for a typed spec
  out.set_max_attempts(s.max_attempts);
  out.set_priority(s.priority);
  out.set_checkpoint_every(s.checkpoint_every_s / 60.0);
  out.set_reuse(s.reuse);
  out.set_request_id(s.request_id);
  try {
    const SweepSpec spec = parse_sweep(s.sweep_toml, s.source_name.empty() ? "sweep" : s.source_name);
    fill_spec(spec, out.mutable_spec());
    for (const SweepAxis& a : spec.axes) out.add_axis_keys(a.key);
  } catch (const SweepError&) {
    // Stored sweeps were accepted by this parser; a newer parser that
    // refuses an old file leaves spec and axis_keys empty.
  }
  return out;
}

pb::Job::State job_state(const JobRecord& j) {
  switch (j.state) {
    case JobState::Queued: return pb::Job::QUEUED;
    case JobState::Leased: return j.progress ? pb::Job::RUNNING : pb::Job::LEASED;
    case JobState::Succeeded: return pb::Job::SUCCEEDED;
    case JobState::Failed: return pb::Job::FAILED;
    case JobState::Cancelled: return pb::Job::CANCELLED;
  }
  return pb::Job::STATE_UNSPECIFIED;
}

namespace {

pb::AttemptOutcome outcome_of(const std::string& s) {
  if (s == "succeeded") return pb::ATTEMPT_OUTCOME_SUCCEEDED;
  if (s == "failed") return pb::ATTEMPT_OUTCOME_FAILED;
  if (s == "lease expired") return pb::ATTEMPT_OUTCOME_LEASE_EXPIRED;
  if (s == "released") return pb::ATTEMPT_OUTCOME_RELEASED;
  if (s == "cancelled") return pb::ATTEMPT_OUTCOME_CANCELLED;
  return pb::ATTEMPT_OUTCOME_UNSPECIFIED;
}

}  // namespace

pb::Job to_job(const JobRecord& j, pb::JobView view, const std::vector<AttemptRecord>& attempts) {
  pb::Job out;
  out.set_name(job_name(j.sweep_id, j.index));
  out.set_index(j.index);
  *out.mutable_point() = point_values(j.point_json);
  out.set_replicate(j.replicate);
  out.set_seed(j.seed.value_or(0));
  if (view == pb::JOB_VIEW_FULL) out.set_scene_toml(j.scene_toml);
  out.set_scene_hash(j.scene_hash);
  out.set_state(job_state(j));
  out.set_attempt_count(j.attempts);
  out.set_max_attempts(j.max_attempts);
  if (j.progress) {
    pb::Progress* p = out.mutable_progress();
    p->set_simulated_time_s(j.progress->sim_time);
    p->set_t_end_s(j.progress->t_end);
    p->set_fraction(j.progress->fraction);
    if (j.progress->slip) p->set_slip_over_vt(*j.progress->slip);
    if (j.progress->slip_sem) p->set_slip_over_vt_sem(*j.progress->slip_sem);
    if (j.progress_at_ms) set_time(p->mutable_update_time(), *j.progress_at_ms);
  }
  if (j.state == JobState::Succeeded) {
    pb::ResultSummary* r = out.mutable_result();
    if (!j.summary_json.empty()) *r = summary_from_json(j.summary_json);
    r->set_file_size_bytes(j.result_size);
    r->set_file_sha256(j.result_sha256);
  }
  if (j.state == JobState::Failed) out.set_failure_reason(j.failure_reason);
  if (j.state == JobState::Cancelled)
    out.set_failure_reason(j.failure_reason.empty() ? "cancelled by the user" : j.failure_reason);
  if (view == pb::JOB_VIEW_FULL) {
    // Log tails (when the caller read them) of the newest attempts, up to
    // kMaxJobLogBytes in all, so that a job retried many times still fits
    // in one message; older ones keep only their size.
    std::vector<bool> with_log(attempts.size(), false);
    size_t budget = kMaxJobLogBytes;
    for (size_t k = attempts.size(); k-- > 0;) {
      const size_t n = attempts[k].log_tail.size();
      if (n == 0 || n > budget) continue;
      with_log[k] = true;
      budget -= n;
    }
    for (size_t k = 0; k < attempts.size(); ++k) {
      const AttemptRecord& a = attempts[k];
      pb::Attempt* o = out.add_attempts();
      o->set_number(a.number);
      o->set_worker_id(a.worker.worker);
      o->set_host(a.worker.host);
      if (!a.worker.slurm_job_id.empty()) o->set_slurm_job_id(a.worker.slurm_job_id);
      if (a.worker.slurm_array_task_id) o->set_slurm_array_task_id(std::to_string(*a.worker.slurm_array_task_id));
      set_time(o->mutable_start_time(), a.started_at_ms);
      if (a.ended_at_ms) set_time(o->mutable_end_time(), *a.ended_at_ms);
      o->set_outcome(outcome_of(a.outcome));
      o->set_start_simulated_time_s(a.start_sim_time);
      o->set_end_simulated_time_s(a.sim_time_covered);
      o->set_resumed_from_checkpoint(a.resumed);
      o->set_message(a.message);
      o->set_log_tail_bytes(a.log_tail_bytes);
      if (with_log[k]) o->set_log_tail(a.log_tail);
    }
  }
  if (j.checkpoint) {
    out.set_checkpoint_simulated_time_s(j.checkpoint->sim_time);
    out.set_checkpoint_size_bytes(j.checkpoint->size);
  }
  out.set_resumed_attempts(j.resumed_attempts);
  if (j.reused_from) out.set_reused_from(job_name(j.reused_from->sweep_id, j.reused_from->index));
  if (j.checkpoint_from) out.set_checkpoint_from(job_name(j.checkpoint_from->sweep_id, j.checkpoint_from->index));
  if (j.start_from) out.set_start_from(job_name(j.start_from->sweep_id, j.start_from->index));
  if (j.estimate) {
    pb::ResourceEstimate* e = out.mutable_resource_estimate();
    e->set_particles(j.estimate->particles);
    e->set_cells(j.estimate->cells);
    e->set_memory_bytes(j.estimate->bytes);
  }
  set_time(out.mutable_create_time(), j.created_at_ms);
  set_time(out.mutable_update_time(), j.updated_at_ms);
  return out;
}

Progress from_progress(const pb::Progress& p, const std::string& field) {
  const auto text = [](double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return std::string(buf);
  };
  const auto nonnegative = [&](const char* name, double v) {
    if (!std::isfinite(v) || v < 0)
      invalid_argument(field + "." + name + " = " + text(v) + " is out of range: it must be finite and >= 0");
  };
  nonnegative("simulated_time_s", p.simulated_time_s());
  nonnegative("t_end_s", p.t_end_s());
  nonnegative("wall_seconds", p.wall_seconds());
  if (!(p.fraction() >= 0.0 && p.fraction() <= 1.0))
    invalid_argument(field + ".fraction = " + text(p.fraction()) + " is out of range: 0 <= fraction <= 1");
  Progress out;
  out.sim_time = p.simulated_time_s();
  out.t_end = p.t_end_s();
  out.fraction = p.fraction();
  // The running estimates are optional: one that is not a finite number (no
  // estimate yet) is dropped rather than failing the heartbeat.
  if (p.has_slip_over_vt() && std::isfinite(p.slip_over_vt())) out.slip = p.slip_over_vt();
  if (p.has_slip_over_vt_sem() && std::isfinite(p.slip_over_vt_sem()) && p.slip_over_vt_sem() >= 0)
    out.slip_sem = p.slip_over_vt_sem();
  return out;
}

std::string summary_to_json(const pb::ResultSummary& s) {
  google::protobuf::util::JsonPrintOptions opts;
  opts.preserve_proto_field_names = true;
  std::string out;
  const auto st = google::protobuf::util::MessageToJsonString(s, &out, opts);
  if (!st.ok()) throw std::runtime_error("cannot write the result summary as JSON: " + std::string(st.message()));
  return out;
}

pb::ResultSummary summary_from_json(const std::string& json) {
  pb::ResultSummary s;
  google::protobuf::util::JsonParseOptions opts;
  opts.ignore_unknown_fields = true;
  const auto st = google::protobuf::util::JsonStringToMessage(json, &s, opts);
  if (!st.ok()) throw std::runtime_error("stored result summary is not valid: " + std::string(st.message()));
  return s;
}

}  // namespace wetbed::server
