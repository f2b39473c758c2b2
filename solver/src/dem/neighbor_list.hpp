#pragma once
// The neighbour list: cell sort, Verlet list build and the pair history
// carried through rebuilds.
//
// A part of DemSystem: dem_system.hpp declares every member and includes
// this file at its end.
#include "dem/dem_system.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
inline double DemSystem<Friction, Cohesion, Coupled>::max_rupture_h() const {
  if constexpr (!Cohesion::wet) {
    return 0.0;
  } else if constexpr (!kLT) {
    return fixed_rupture_h_;
  } else {
    // The largest bridge that could form: both partners at the current
    // maximum free liquid. Existing bridges keep their own h_c.
    double max_free = 0.0, max_h = 0.0;
    for (int64_t i = 0; i < n_; ++i) max_free = std::max(max_free, free_liquid_[i]);
    const double vmax = 2.0 * Cohesion::share * max_free;
    if (vmax > 0.0) max_h = lian_rupture_gap(vmax / cohesion_.r3, s_.liquid.theta);
    for (size_t e = 0; e < flags_.size(); ++e)
      if (flags_[e] & kBridge) max_h = std::max(max_h, bridge_[e].law.rupture_h);
    return max_h;
  }
}

template <bool Friction, class Cohesion, bool Coupled>
template <class T>
inline void DemSystem<Friction, Cohesion, Coupled>::permute(std::vector<T>& v, const std::vector<int32_t>& perm, std::vector<T>& scratch) {
  if (v.empty()) return;
  scratch.resize(v.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n_; ++i) scratch[i] = v[perm[i]];
  v.swap(scratch);
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::rebuild() {
  cutoff_ = dp_ + max_rupture_h() * radius_ + s_.skin;
  for (int k = 0; k < 3; ++k) {
    if (box_[k] < 2.0 * cutoff_) {
      std::ostringstream msg;
      msg << "box length L" << "xyz"[k] << " = " << box_[k] << " m is below twice the interaction cut-off ("
          << 2.0 * cutoff_ << " m = 2 (dp + rupture gap + skin)); enlarge the box";
      // Only liquid transfer grows the cut-off during a run: a particle
      // collecting liquid makes longer bridges possible.
      if (steps_ > 0)
        msg << " (at step " << steps_ << ", t = " << time_
            << " s: liquid transfer moved enough liquid onto some particles that a bridge could now reach "
            << max_rupture_h() * radius_ << " m; the box fitted at the start)";
      throw SceneError(msg.str());
    }
    ncell_[k] = std::max(1, static_cast<int>(std::floor(box_[k] / cutoff_)));
    inv_cell_[k] = ncell_[k] / box_[k];
  }
  const int64_t ncells = int64_t{ncell_[0]} * ncell_[1] * ncell_[2];
  const size_t n = static_cast<size_t>(n_);

  // Counting sort by cell: the new order is cell order (x fastest).
  cell_.resize(n);
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n_; ++i) cell_[i] = static_cast<int32_t>(cell_index(x_[i]));
  cell_start_.assign(static_cast<size_t>(ncells + 1), 0);
  for (int64_t i = 0; i < n_; ++i) ++cell_start_[cell_[i] + 1];
  for (int64_t c = 0; c < ncells; ++c) cell_start_[c + 1] += cell_start_[c];
  perm_.resize(n);  // new index -> old index
  {
    std::vector<int32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
    for (int64_t i = 0; i < n_; ++i) perm_[fill[cell_[i]]++] = static_cast<int32_t>(i);
  }

  gather_active_history();
  // Lanes pay where pairs are many (a wet bed: 3.6 active entries per
  // particle); a dilute dry bed (0.016) steps faster one pair at a time,
  // its few active entries skipped by a well-predicted branch. The same
  // bits either way.
  dense_pairs_ = static_cast<double>(act_offset_.back()) >= kLanesFromActivePerParticle * static_cast<double>(n_);

  permute(x_, perm_, vec_scratch_);
  permute(v_, perm_, vec_scratch_);
  // Also without friction: there the spins stay as given and are not
  // integrated, but they are still reported per particle id.
  permute(w_, perm_, vec_scratch_);
  permute(id_, perm_, int_scratch_);
  if constexpr (kLT) permute(free_liquid_, perm_, real_scratch_);
  if constexpr (Coupled) {
    permute(drag_velocity_, perm_, vec_scratch_);
    permute(start_offset_, perm_, vec_scratch_);
    permute(drag_coefficient_, perm_, real_scratch_);
  }
  index_of_id_.resize(n);
  for (int64_t i = 0; i < n_; ++i) index_of_id_[id_[i]] = static_cast<int32_t>(i);

  build_neighbor_list();
  drift_bound_ = 0.0;
  forces_valid_ = false;
  ++rebuilds_;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::gather_active_history() {
  const size_t n = static_cast<size_t>(n_);
  act_offset_.assign(n + 1, 0);
  if (flags_.empty()) {
    act_partner_.clear();
    act_hist_.clear();
    return;
  }
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n_; ++i) {
    int64_t c = 0;
    for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) c += flags_[e] != 0;
    act_offset_[i + 1] = c;
  }
  for (size_t i = 0; i < n; ++i) act_offset_[i + 1] += act_offset_[i];
  act_partner_.resize(static_cast<size_t>(act_offset_[n]));
  act_hist_.resize(static_cast<size_t>(act_offset_[n]));
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n_; ++i) {
    int64_t a = act_offset_[i];
    for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) {
      if (flags_[e] == 0) continue;
      act_partner_[a] = id_[partner_[e]];
      act_hist_[a++] = load_history(e);
    }
  }
}

template <bool Friction, class Cohesion, bool Coupled>
inline bool DemSystem<Friction, Cohesion, Coupled>::had_bridge(int64_t i, int64_t j) const {
  const int64_t o = perm_[i];
  const int32_t pid = id_[j];
  for (int64_t a = act_offset_[o]; a < act_offset_[o + 1]; ++a)
    if (act_partner_[a] == pid) return act_hist_[a].flags & kBridge;
  return false;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::build_neighbor_list() {
  const double rc2 = cutoff_ * cutoff_;
  const double contact_range = dp_ + s_.skin;
  const double rc_contact2 = contact_range * contact_range;
  const size_t n = static_cast<size_t>(n_);
  count_.resize(n);
  for (;;) {
    scratch_list_.resize(n * static_cast<size_t>(stride_));
    int overflow = 0;
#pragma omp parallel for schedule(static) reduction(| : overflow)
    for (int64_t i = 0; i < n_; ++i) {
      int32_t* out = scratch_list_.data() + i * stride_;
      int32_t c = 0;
      const Vec3 xi = x_[i];
      for_each_candidate(i, [&](int64_t j) {
        const double d2 = norm2(min_image(x_[j] - xi));
        bool keep = d2 < rc_contact2;
        if constexpr (Cohesion::wet) keep = keep || (d2 < rc2 && had_bridge(i, j));
        if (keep) {
          if (c < stride_) out[c] = static_cast<int32_t>(j);
          ++c;
        }
      });
      count_[i] = c;
      overflow |= c > stride_;
    }
    if (!overflow) break;
    stride_ *= 2;
  }
  offset_.resize(n + 1);
  offset_[0] = 0;
  max_entries_ = 0;
  for (int64_t i = 0; i < n_; ++i) {
    offset_[i + 1] = offset_[i] + count_[i];
    max_entries_ = std::max<int64_t>(max_entries_, count_[i]);
  }
  const size_t entries = static_cast<size_t>(offset_[n_]);
  partner_.resize(entries);
  flags_.assign(entries, 0);
  if constexpr (Friction) spring_.assign(entries, Vec3{});
  if constexpr (kLT) bridge_.assign(entries, PairData{});
  int64_t lost = 0;
#pragma omp parallel for schedule(static) reduction(+ : lost)
  for (int64_t i = 0; i < n_; ++i) {
    const int32_t* in = scratch_list_.data() + i * stride_;
    const int64_t base = offset_[i];
    for (int32_t k = 0; k < count_[i]; ++k) partner_[base + k] = in[k];
    const int64_t o = perm_[i];
    const int64_t a0 = act_offset_[o], a1 = act_offset_[o + 1];
    if (a0 == a1) continue;
    int64_t found = 0;
    for (int64_t e = base; e < offset_[i + 1]; ++e) {
      const int32_t pid = id_[partner_[e]];
      for (int64_t a = a0; a < a1; ++a) {
        if (act_partner_[a] != pid) continue;
        const History& h = act_hist_[a];
        flags_[e] = h.flags;
        if constexpr (Friction) spring_[e] = h.spring;
        if constexpr (kLT) bridge_[e] = h.bridge;
        ++found;
        break;
      }
    }
    lost += (a1 - a0) - found;
  }
  if (lost != 0) {
    throw SolverError("pair history lost at neighbour rebuild (step " + std::to_string(steps_) + ", " +
                      std::to_string(lost) + " entries): a pair moved beyond the cut-off between rebuilds");
  }
  peek_flags_.assign(entries, 0);
}

template <bool Friction, class Cohesion, bool Coupled>
inline int64_t DemSystem<Friction, Cohesion, Coupled>::cell_index(const Vec3& p) const {
  int c[3];
  for (int k = 0; k < 3; ++k) c[k] = std::clamp(static_cast<int>(p[k] * inv_cell_[k]), 0, ncell_[k] - 1);
  return (int64_t{c[2]} * ncell_[1] + c[1]) * ncell_[0] + c[0];
}

template <bool Friction, class Cohesion, bool Coupled>
template <class F>
inline void DemSystem<Friction, Cohesion, Coupled>::for_each_candidate(int64_t i, F&& f) const {
  int lo[3], cnt[3], c[3];
  for (int k = 0; k < 3; ++k) {
    c[k] = std::clamp(static_cast<int>(x_[i][k] * inv_cell_[k]), 0, ncell_[k] - 1);
    if (ncell_[k] >= 3) {
      lo[k] = c[k] - 1;
      cnt[k] = 3;
    } else {
      lo[k] = 0;
      cnt[k] = ncell_[k];
    }
  }
  const auto wrap_cell = [](int v, int n) { return v < 0 ? v + n : (v >= n ? v - n : v); };
  for (int a = 0; a < cnt[2]; ++a) {
    const int cz = wrap_cell(lo[2] + a, ncell_[2]);
    for (int b = 0; b < cnt[1]; ++b) {
      const int cy = wrap_cell(lo[1] + b, ncell_[1]);
      const int64_t row = (int64_t{cz} * ncell_[1] + cy) * ncell_[0];
      for (int d = 0; d < cnt[0]; ++d) {
        const int64_t cc = row + wrap_cell(lo[0] + d, ncell_[0]);
        const int32_t end = cell_start_[cc + 1];
        for (int32_t j = cell_start_[cc]; j < end; ++j)
          if (j != i) f(j);
      }
    }
  }
}

}  // namespace wetbed::detail
