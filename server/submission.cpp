#include "submission.hpp"

#include <nlohmann/json.hpp>

#include "wetbed/run/branch.hpp"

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

NewSweep to_new_sweep(const SweepSpec& spec, const std::vector<SweepJob>& jobs,
                      const std::optional<BranchStart>& start) {
  NewSweep s;
  s.name = spec.name;
  s.preset = preset_name(spec.preset);
  s.priority = spec.priority;
  s.max_attempts = spec.max_attempts;
  s.checkpoint_every_s = spec.checkpoint_every_min * 60.0;
  s.reuse = spec.reuse;
  s.start = start;
  s.jobs.reserve(jobs.size());
  for (const SweepJob& j : jobs) {
    NewJob n;
    n.index = j.index;
    n.point_json = point_json(j.point);
    n.replicate = j.replicate;
    if (j.scene.has("seed")) n.seed = j.scene.integer("seed");
    n.scene_toml = j.scene_toml;
    // A branch's hash holds its branch point (branch.hpp), as its result's will.
    n.scene_hash =
        start ? branched_scene_hash(j.scene_toml, BranchPoint{start->run_hash, start->time_s}) : j.scene_hash;
    n.estimate = {j.estimate.particles, j.estimate.cells, j.estimate.bytes};
    s.jobs.push_back(std::move(n));
  }
  return s;
}

NewSweep plan_sweep(const std::string& sweep_toml, const std::string& source_name, int64_t max_jobs,
                    int64_t max_job_bytes, const StartResolver& resolve) {
  const SweepSpec spec = parse_sweep(sweep_toml, source_name.empty() ? "sweep" : source_name);
  const std::vector<SweepJob> jobs = expand_sweep(spec, max_jobs, max_job_bytes);
  std::optional<BranchStart> start;
  if (!spec.start_from.empty()) {
    if (!resolve)
      throw SweepError(spec.source + ": start_from = \"" + spec.start_from +
                       "\": no stored jobs to branch from here (only a server resolves start_from)");
    start = resolve(spec, jobs);
  }
  return to_new_sweep(spec, jobs, start);
}

SubmitResult submit_sweep_file(Store& store, const std::string& request_id, const std::string& sweep_toml,
                               const std::string& source_name, int64_t max_jobs, int64_t now_ms,
                               int64_t max_job_bytes, bool no_reuse, const StartResolver& resolve,
                               const CheckpointLinker& link) {
  return store.submit_sweep(
      request_id, sweep_toml, source_name,
      [&] { return plan_sweep(sweep_toml, source_name, max_jobs, max_job_bytes, resolve); }, now_ms, no_reuse, link);
}

}  // namespace wetbed
