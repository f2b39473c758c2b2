#include "submission.hpp"

#include <nlohmann/json.hpp>

namespace wetbed {

namespace {

// Keys in order; reals print in shortest round-trip form and keep a '.' (so
// they read back as reals), non-finite reals as null (JSON has no Inf/NaN).
std::string point_json(const std::map<std::string, SceneValue>& point) {
  nlohmann::json out = nlohmann::json::object();
  struct V {
    nlohmann::json& slot;
    void operator()(bool b) const { slot = b; }
    void operator()(int64_t i) const { slot = i; }
    void operator()(double d) const { slot = d; }
    void operator()(const std::string& s) const { slot = s; }
    void operator()(const Vec3& a) const { slot = nlohmann::json::array({a[0], a[1], a[2]}); }
  };
  for (const auto& [k, v] : point) std::visit(V{out[k]}, v);
  return out.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

}  // namespace

NewSweep to_new_sweep(const SweepSpec& spec, const std::vector<SweepJob>& jobs) {
  NewSweep s;
  s.name = spec.name;
  s.preset = preset_name(spec.preset);
  s.priority = spec.priority;
  s.max_attempts = spec.max_attempts;
  s.checkpoint_every_s = spec.checkpoint_every_min * 60.0;
  s.reuse = spec.reuse;
  s.jobs.reserve(jobs.size());
  for (const SweepJob& j : jobs) {
    NewJob n;
    n.index = j.index;
    n.point_json = point_json(j.point);
    n.replicate = j.replicate;
    if (j.scene.has("seed")) n.seed = j.scene.integer("seed");
    n.scene_toml = j.scene_toml;
    n.scene_hash = j.scene_hash;
    n.estimate = {j.estimate.particles, j.estimate.cells, j.estimate.bytes};
    s.jobs.push_back(std::move(n));
  }
  return s;
}

NewSweep plan_sweep(const std::string& sweep_toml, const std::string& source_name, int64_t max_jobs,
                    int64_t max_job_bytes) {
  const SweepSpec spec = parse_sweep(sweep_toml, source_name.empty() ? "sweep" : source_name);
  return to_new_sweep(spec, expand_sweep(spec, max_jobs, max_job_bytes));
}

SubmitResult submit_sweep_file(Store& store, const std::string& request_id, const std::string& sweep_toml,
                               const std::string& source_name, int64_t max_jobs, int64_t now_ms,
                               int64_t max_job_bytes, bool no_reuse) {
  return store.submit_sweep(
      request_id, sweep_toml, source_name,
      [&] { return plan_sweep(sweep_toml, source_name, max_jobs, max_job_bytes); }, now_ms, no_reuse);
}

}  // namespace wetbed
