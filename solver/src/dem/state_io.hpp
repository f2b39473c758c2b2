#pragma once
// Saving and loading the engine state (checkpoints), snapshots and the bridge list.
//
// A part of DemSystem: dem_system.hpp declares every member and includes
// this file at its end.
#include "dem/dem_system.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
inline StateBlobs DemSystem<Friction, Cohesion, Coupled>::save_state() const {
  StateBlobs b;
  const std::string name = variant();
  b.put("variant", std::vector<char>(name.begin(), name.end()));
  b.put("x", x_);
  b.put("v", v_);
  b.put("w", w_);
  b.put("id", id_);
  b.put("free_liquid", free_liquid_);
  b.put("drag_velocity", drag_velocity_);
  b.put("start_offset", start_offset_);
  b.put("drag_coefficient", drag_coefficient_);
  b.put("offset", offset_);
  b.put("partner", partner_);
  b.put("flags", flags_);
  b.put("spring", spring_);
  b.put("bridge", bridge_);
  b.put("ncell", std::vector<int>(ncell_, ncell_ + 3));
  b.put("inv_cell", std::vector<double>(inv_cell_, inv_cell_ + 3));
  b.put_value("stride", stride_);
  b.put_value("cutoff", cutoff_);
  b.put_value("drift_bound", drift_bound_);
  b.put_value("time", time_);
  b.put_value("steps", steps_);
  b.put_value("rebuilds", rebuilds_);
  return b;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::load_state(const StateBlobs& b) {
  std::vector<char> name;
  b.get("variant", name);
  if (std::string(name.begin(), name.end()) != variant())
    throw SolverError("checkpoint is of DEM variant '" + std::string(name.begin(), name.end()) +
                      "', the scene builds '" + variant() + "'");
  std::vector<int32_t> ids;
  b.get("id", ids);
  if (static_cast<int64_t>(ids.size()) != n_)
    throw SolverError("checkpoint holds " + std::to_string(ids.size()) + " particles, the scene " +
                      std::to_string(n_));
  id_ = ids;
  b.get("x", x_);
  b.get("v", v_);
  b.get("w", w_);
  b.get("free_liquid", free_liquid_);
  b.get("drag_velocity", drag_velocity_);
  if (b.has("start_offset")) {
    b.get("start_offset", start_offset_);
  } else if constexpr (Coupled) {
    // Checkpoints before start_offset kept x_0 and v_0.
    std::vector<Vec3> x0, v0;
    b.get("start_position", x0);
    b.get("start_velocity", v0);
    start_offset_.resize(x0.size());
    for (size_t i = 0; i < x0.size() && i < v0.size(); ++i) start_offset_[i] = x0[i] - v0[i] * s_.dt;
  }
  b.get("drag_coefficient", drag_coefficient_);
  b.get("offset", offset_);
  b.get("partner", partner_);
  b.get("flags", flags_);
  b.get("spring", spring_);
  b.get("bridge", bridge_);
  std::vector<int> nc;
  std::vector<double> ic;
  b.get("ncell", nc);
  b.get("inv_cell", ic);
  for (int k = 0; k < 3; ++k) {
    ncell_[k] = nc.at(k);
    inv_cell_[k] = ic.at(k);
  }
  stride_ = b.get_value<int32_t>("stride");
  cutoff_ = b.get_value<double>("cutoff");
  drift_bound_ = b.get_value<double>("drift_bound");
  time_ = b.get_value<double>("time");
  steps_ = b.get_value<int64_t>("steps");
  rebuilds_ = b.get_value<int64_t>("rebuilds");
  check_loaded_sizes();
  index_of_id_.resize(static_cast<size_t>(n_));
  for (int64_t i = 0; i < n_; ++i) index_of_id_[id_[i]] = static_cast<int32_t>(i);
  peek_flags_.assign(flags_.size(), 0);
  max_entries_ = 0;
  for (int64_t i = 0; i < n_; ++i) max_entries_ = std::max(max_entries_, offset_[i + 1] - offset_[i]);
  const auto with_history = std::count_if(flags_.begin(), flags_.end(), [](uint8_t f) { return f != 0; });
  dense_pairs_ = static_cast<double>(with_history) >= kLanesFromActivePerParticle * static_cast<double>(n_);
  forces_valid_ = false;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::check_loaded_sizes() const {
  const auto expect = [](const char* item, size_t got, size_t want) {
    if (got != want)
      throw SolverError("checkpoint item '" + std::string(item) + "' has " + std::to_string(got) +
                        " entries, expected " + std::to_string(want));
  };
  const size_t n = static_cast<size_t>(n_);
  expect("x", x_.size(), n);
  expect("v", v_.size(), n);
  expect("w", w_.size(), n);
  if constexpr (kLT) expect("free_liquid", free_liquid_.size(), n);
  if constexpr (Coupled) {
    expect("drag_velocity", drag_velocity_.size(), n);
    expect("start_offset", start_offset_.size(), n);
    expect("drag_coefficient", drag_coefficient_.size(), n);
  }
  expect("offset", offset_.size(), n + 1);
  const int64_t entries = offset_.empty() ? 0 : offset_.back();
  for (size_t i = 0; i < n; ++i)
    if (offset_[i] < 0 || offset_[i] > offset_[i + 1]) throw SolverError("checkpoint item 'offset' is not sorted");
  expect("partner", partner_.size(), static_cast<size_t>(entries));
  expect("flags", flags_.size(), static_cast<size_t>(entries));
  if constexpr (Friction) expect("spring", spring_.size(), static_cast<size_t>(entries));
  if constexpr (kLT) expect("bridge", bridge_.size(), static_cast<size_t>(entries));
  for (const int32_t p : partner_)
    if (p < 0 || p >= n_) throw SolverError("checkpoint item 'partner' names particle " + std::to_string(p));
  std::vector<char> seen(n, 0);
  for (const int32_t id : id_) {
    if (id < 0 || id >= n_ || seen[static_cast<size_t>(id)])
      throw SolverError("checkpoint item 'id' is not a permutation of the particles");
    seen[static_cast<size_t>(id)] = 1;
  }
}

template <bool Friction, class Cohesion, bool Coupled>
inline ParticleSnapshot DemSystem<Friction, Cohesion, Coupled>::snapshot() const {
  evaluate_forces();
  ParticleSnapshot s;
  const size_t n = static_cast<size_t>(n_);
  s.position.resize(n);
  s.velocity.resize(n);
  s.angular_velocity.resize(n);
  if constexpr (kLT) s.free_liquid.resize(n);
  for (int64_t i = 0; i < n_; ++i) {
    const auto k = static_cast<size_t>(id_[i]);
    s.position[k] = x_[i];
    s.velocity[k] = synced_velocity(i);
    s.angular_velocity[k] = synced_angular_velocity(i);
    if constexpr (kLT) s.free_liquid[k] = free_liquid_[i] - peek_give_[i];
  }
  return s;
}

template <bool Friction, class Cohesion, bool Coupled>
inline std::vector<BridgePair> DemSystem<Friction, Cohesion, Coupled>::bridge_list() const {
  std::vector<BridgePair> out;
  if constexpr (Cohesion::wet) {
    evaluate_forces();
    const double clbv_volume = s_.liquid.Lambda * s_.material.volume();
    for (int64_t i = 0; i < n_; ++i) {
      for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) {
        const int64_t j = partner_[e];
        if (!(peek_flags_[e] & kBridge) || id_[i] > id_[j]) continue;
        double vol = clbv_volume;
        if constexpr (kLT) vol = peek_volume_[e];
        out.push_back({id_[i], id_[j], vol});
      }
    }
    std::sort(out.begin(), out.end(),
              [](const BridgePair& p, const BridgePair& q) { return p.a != q.a ? p.a < q.a : p.b < q.b; });
  }
  return out;
}

}  // namespace wetbed::detail
