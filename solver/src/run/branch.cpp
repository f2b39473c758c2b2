#include "wetbed/run/branch.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>

#include "wetbed/core/errors.hpp"
#include "wetbed/io/build_info.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/sha256.hpp"

namespace wetbed {
namespace {

const char* const kNumerical[] = {"dt_p", "dt_g", "drag_correction", "c_wet", "pressure_tol", "allow_large_dt",
                                  "Nx",   "Ny",   "Nz",              "cell_size"};
const char* const kRun[] = {"t_end",        "output_every",   "sem_tol",     "sem_min_time",      "filter_cells",
                            "filter_phi_bin", "filter_every", "agglomerate_every", "snapshot_every"};
const char* const kReplicate[] = {"branch_seed", "branch_kick"};
const char* const kGrid[] = {"Nx", "Ny", "Nz", "cell_size"};
const char* const kFilters[] = {"filter_cells", "filter_phi_bin", "filter_every"};

template <size_t N>
bool listed(const char* const (&list)[N], const std::string& key) {
  return std::find_if(std::begin(list), std::end(list), [&](const char* k) { return key == k; }) != std::end(list);
}

// The shortest text that reads back as the same double.
std::string number_text(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

std::string value_text(const SceneValue& v) {
  struct V {
    std::string operator()(bool b) const { return b ? "true" : "false"; }
    std::string operator()(int64_t i) const { return std::to_string(i); }
    std::string operator()(double d) const { return number_text(d); }
    std::string operator()(const std::string& s) const { return "\"" + s + "\""; }
    std::string operator()(const Vec3& a) const {
      return "[" + number_text(a.x) + ", " + number_text(a.y) + ", " + number_text(a.z) + "]";
    }
  };
  return std::visit(V{}, v);
}

// Why a key that is not physics must still match (appended to the refusal).
std::string why_fixed(const std::string& key) {
  if (key == "seed") return " (the checkpoint's particles were placed with it)";
  if (key == "neighbor_skin_over_dp") return " (the checkpoint's neighbour lists were built with it)";
  return "";
}

}  // namespace

BranchRole branch_role(const std::string& key) {
  if (listed(kNumerical, key)) return BranchRole::Numerical;
  if (listed(kRun, key)) return BranchRole::Run;
  if (listed(kReplicate, key)) return BranchRole::Replicate;
  return BranchRole::Physical;
}

std::string branch_keys(BranchRole role) {
  std::string out;
  for (const auto& spec : scene_schema())
    if (branch_role(spec.name) == role) out += (out.empty() ? "" : ", ") + spec.name;
  return out;
}

bool BranchPlan::changed(const std::string& key) const {
  return std::any_of(changes.begin(), changes.end(), [&](const SceneChange& c) { return c.key == key; });
}

bool BranchPlan::grid_changed() const {
  return std::any_of(changes.begin(), changes.end(), [](const SceneChange& c) { return listed(kGrid, c.key); });
}

bool BranchPlan::filters_changed() const {
  return grid_changed() ||
         std::any_of(changes.begin(), changes.end(), [](const SceneChange& c) { return listed(kFilters, c.key); });
}

std::string BranchPlan::text() const {
  std::string out;
  for (const SceneChange& c : changes) out += (out.empty() ? "" : ", ") + c.key + " " + c.from + " -> " + c.to;
  return out;
}

BranchPlan plan_branch(const Scene& from, const Scene& to, const std::string& where) {
  BranchPlan plan;
  std::vector<std::string> refused;
  const auto differ = [&](const std::string& key, const SceneValue& a, const SceneValue& b) {
    if (key == "Lx" || key == "Ly" || key == "Lz") {
      const double x = std::get<double>(a), y = std::get<double>(b);
      return std::abs(x - y) > 1e-12 * std::max(std::abs(x), std::abs(y));
    }
    return value_text(a) != value_text(b);
  };
  if (from.preset != to.preset)
    refused.push_back("'preset' = \"" + std::string(preset_name(to.preset)) + "\" here, \"" +
                      preset_name(from.preset) + "\" in the checkpoint");
  else
    for (const auto& [key, value] : to.values) {
      const auto it = from.values.find(key);
      if (it == from.values.end() || key == "t_end" || !differ(key, it->second, value)) continue;
      if (branch_role(key) == BranchRole::Physical)
        refused.push_back("'" + key + "' = " + value_text(value) + " here, " + value_text(it->second) +
                          " in the checkpoint" + why_fixed(key));
      else
        plan.changes.push_back({key, value_text(it->second), value_text(value)});
    }
  if (!refused.empty()) {
    std::string list;
    for (size_t k = 0; k < refused.size(); ++k)
      list += (k == 0 ? "" : k + 1 == refused.size() ? " and " : ", ") + refused[k];
    throw SceneError(where + "the checkpoint belongs to another scene: scene key" + (refused.size() > 1 ? "s " : " ") +
                     list + "; physical keys must match the checkpoint (a branch may change only " +
                     branch_keys(BranchRole::Numerical) + ", " + branch_keys(BranchRole::Run) + ", and " +
                     branch_keys(BranchRole::Replicate) + ")");
  }
  return plan;
}

double apply_branch_kick(std::vector<Vec3>& v, const std::vector<int32_t>& id, uint64_t seed, double rms) {
  const size_t n = v.size();
  if (id.size() != n) throw SolverError("branch kick: " + std::to_string(id.size()) + " ids for " + std::to_string(n) + " particles");
  if (n == 0) return 0.0;
  std::vector<size_t> index_of_id(n, n);
  for (size_t i = 0; i < n; ++i) {
    const auto k = static_cast<size_t>(id[i]);
    if (id[i] < 0 || k >= n || index_of_id[k] != n) throw SolverError("branch kick: the particle ids are not 0 .. N-1");
    index_of_id[k] = i;
  }
  // Drawn and summed serially in id order: the same kicks for any storage
  // order and thread count.
  Random rng(seed);
  std::vector<Vec3> kick(n);
  Vec3 sum{};
  for (size_t k = 0; k < n; ++k) {
    const double x = rng.normal(), y = rng.normal(), z = rng.normal();
    kick[k] = Vec3{rms * x, rms * y, rms * z};
    sum += kick[k];
  }
  const Vec3 mean = sum * (1.0 / static_cast<double>(n));
  double square = 0.0;
  for (size_t k = 0; k < n; ++k) {
    const Vec3 dv = kick[k] - mean;
    square += dot(dv, dv);
    v[index_of_id[k]] += dv;
  }
  return std::sqrt(square / (3.0 * static_cast<double>(n)));
}

std::string branch_seed_without_checkpoint(int64_t branch_seed) {
  return "scene key 'branch_seed' = " + std::to_string(branch_seed) +
         " needs a checkpoint to branch from (wetbed-worker run --restart CKPT, or a sweep's start_from): it seeds "
         "the velocity kick at the branch point, and a run from the initial state has none; give branch_seed = 0 "
         "(the default) or a checkpoint";
}

std::pair<int64_t, double> steps_at(double t, double dt) {
  const double whole = std::floor(t / dt + 1e-9);
  const int64_t k = static_cast<int64_t>(whole);
  const double rest = t - static_cast<double>(k) * dt;
  return {k, rest > 1e-9 * dt ? rest : 0.0};
}

int64_t steps_to(double t_end, double origin, double dt) {
  if (origin == 0.0) return std::llround(t_end / dt);
  return std::max<int64_t>(0, static_cast<int64_t>(std::ceil((t_end - origin) / dt - 1e-9)));
}

BranchPoint branch_point(const Checkpoint& cp) {
  BranchPoint p;
  if (cp.state.has("run/scene_hash")) {
    std::vector<char> text;
    cp.state.get("run/scene_hash", text);
    p.run_hash.assign(text.begin(), text.end());
  } else {
    p.run_hash = scene_hash(cp.scene_toml);
  }
  if (cp.state.has("run/time")) {
    p.time_s = cp.state.get_value<double>("run/time");
  } else if (cp.state.has("gas_steps")) {  // a coupled run's checkpoint of an older build
    p.time_s = static_cast<double>(cp.state.get_value<int64_t>("gas_steps")) *
               parse_scene(cp.scene_toml, "checkpoint").real("dt_g");
  } else if (cp.state.has("time")) {  // a DEM-only run's
    p.time_s = cp.state.get_value<double>("time");
  }
  return p;
}

std::string branched_scene_hash(const std::string& scene_toml, const BranchPoint& from) {
  char time[40];
  std::snprintf(time, sizeof time, "%.17g", from.time_s);
  return sha256_hex(scene_toml + "branched_from_scene_hash = \"" + from.run_hash + "\"\nbranched_from_time_s = " +
                    time + "\nsolver_version = \"" + solver_version() + "\"\n");
}

}  // namespace wetbed
