#pragma once
// Quiet flight (docs/dem-model.md, "Quiet flight"): windows of steps in which
// particles that no pair force can reach fly on their own.
//
// A part of DemSystem: dem_system.hpp declares every member and includes
// this file at its end.
#include "dem/dem_system.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
inline int64_t DemSystem<Friction, Cohesion, Coupled>::fly_window(int64_t window) {
  if (plain_windows_left_ > 0) {
    --plain_windows_left_;
    return plain_steps(window);
  }
  if (!(last_vmax_ > 0.0)) last_vmax_ = std::sqrt(largest_squared_speed());
  const double guard = kGuardOverWindowDrift * last_vmax_ * static_cast<double>(window) * s_.dt;
  if (guard <= 0.0 || !sort_quiet(guard)) {
    plain_windows_left_ = kPlainWindowsAfterBusy;
    return plain_steps(window);
  }
  if (!fly_quiet(window)) return plain_steps(window);
  double window_drift = 0.0;
  for (int64_t k = 0; k < window; ++k) {
    const double vmax = std::sqrt(std::max(advance<ActiveParticles>(), quiet_vmax2_[k]));
    window_drift += vmax * s_.dt;
    const bool rebuild_due = finish_step(vmax);
    // The next step's forces need 2 drift < guard; the margin covers rounding.
    const bool guard_reached = 2.0 * window_drift >= 0.999 * guard;
    if (k + 1 == window || rebuild_due || guard_reached) {
      land_quiet(k + 1, window);
      if (rebuild_due) rebuild();
      return k + 1;
    }
  }
  return window;
}

template <bool Friction, class Cohesion, bool Coupled>
inline double DemSystem<Friction, Cohesion, Coupled>::largest_squared_speed() const {
  double vmax2 = 0.0;
#pragma omp parallel for schedule(static) reduction(max : vmax2)
  for (int64_t i = 0; i < n_; ++i) vmax2 = std::max(vmax2, norm2(v_[i]));
  return vmax2;
}

template <bool Friction, class Cohesion, bool Coupled>
inline bool DemSystem<Friction, Cohesion, Coupled>::sort_quiet(double guard) {
  const double quiet_range = dp_ + guard;
  const double quiet_range2 = quiet_range * quiet_range;
  const size_t n = static_cast<size_t>(n_);
  quiet_mark_.resize(n);
  // Sized once: a resize that grows a vector writes every new entry.
  if (quiet_.size() != n) {
    quiet_.resize(n);
    active_.resize(n);
  }
  const int threads = omp_get_max_threads();
  sort_counts_.assign(static_cast<size_t>(threads) + 1, 0);
  // Each thread marks a block of particles and counts its quiet ones; the
  // lists are then filled block by block, in index order.
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num(), team = omp_get_num_threads();
    const int64_t first = n_ * t / team, end = n_ * (t + 1) / team;
    int64_t quiet_count = 0;
    for (int64_t i = first; i < end; ++i) {
      uint8_t quiet = 1;
      const Vec3 xi = x_[i];
      for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) {
        const bool far = flags_[e] == 0 && norm2(min_image(x_[partner_[e]] - xi)) >= quiet_range2;
        quiet &= static_cast<uint8_t>(far);
      }
      quiet_mark_[i] = quiet;
      quiet_count += quiet;
    }
    sort_counts_[static_cast<size_t>(t) + 1] = quiet_count;
#pragma omp barrier
    int64_t q = 0;
    for (int k = 0; k <= t; ++k) q += sort_counts_[static_cast<size_t>(k)];
    int64_t a = first - q;
    for (int64_t i = first; i < end; ++i) {
      if (quiet_mark_[i]) quiet_[q++] = static_cast<int32_t>(i);
      else active_[a++] = static_cast<int32_t>(i);
    }
  }
  int64_t quiet_total = 0;
  for (const int64_t c : sort_counts_) quiet_total += c;
  quiet_count_ = quiet_total;
  active_count_ = n_ - quiet_total;
  return static_cast<double>(quiet_total) >= kMinQuietShare * static_cast<double>(n_);
}

template <bool Friction, class Cohesion, bool Coupled>
inline bool DemSystem<Friction, Cohesion, Coupled>::fly_one(int64_t i, int64_t steps, Vec3& x, Vec3& v, double* vmax2) const {
  const double dt = s_.dt;
  const Vec3 g = s_.gravity;
  bool ok = true;
  for (int64_t k = 0; k < steps; ++k) {
    Vec3 force{};
    if constexpr (Coupled) {
      force += (drag_velocity_[i] - v) * drag_coefficient_[i];
    }
    v = v + (force * inv_mass_ + g) * dt;
    x = wrap(x + v * dt);
    ok = ok && all_finite(x) && all_finite(v);
    if (vmax2) vmax2[k] = std::max(vmax2[k], norm2(v));
  }
  return ok;
}

template <bool Friction, class Cohesion, bool Coupled>
inline bool DemSystem<Friction, Cohesion, Coupled>::fly_quiet(int64_t window) {
  const int64_t nq = quiet_count_;
  if (quiet_x_.size() != static_cast<size_t>(n_)) {
    quiet_x_.resize(static_cast<size_t>(n_));
    quiet_v_.resize(static_cast<size_t>(n_));
  }
  x_next_.resize(x_.size());
  v_next_.resize(v_.size());
  if constexpr (Friction) w_next_.resize(w_.size());
  if constexpr (kLT) liquid_next_.resize(free_liquid_.size());
  std::fill(quiet_vmax2_, quiet_vmax2_ + kMaxWindow, 0.0);
  int bad = 0;
#pragma omp parallel reduction(| : bad)
  {
    double vmax2[kMaxWindow] = {};
#pragma omp for schedule(static)
    for (int64_t r = 0; r < nq; ++r) {
      const int64_t i = quiet_[r];
      Vec3 x = x_[i], v = v_[i];
      bad |= !fly_one(i, window, x, v, vmax2);
      quiet_x_[r] = x;
      quiet_v_[r] = v;
      x_next_[i] = x_[i];
      v_next_[i] = v_[i];
      if constexpr (Friction) w_next_[i] = w_[i];
      if constexpr (kLT) liquid_next_[i] = free_liquid_[i];
    }
    // The largest value does not depend on the order the threads add theirs.
#pragma omp critical(wetbed_quiet_vmax)
    for (int64_t k = 0; k < window; ++k) quiet_vmax2_[k] = std::max(quiet_vmax2_[k], vmax2[k]);
  }
  return !bad;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::land_quiet(int64_t steps, int64_t window) {
  const int64_t nq = quiet_count_;
#pragma omp parallel for schedule(static)
  for (int64_t r = 0; r < nq; ++r) {
    const int64_t i = quiet_[r];
    if (steps == window) {
      x_[i] = quiet_x_[r];
      v_[i] = quiet_v_[r];
    } else {
      fly_one(i, steps, x_[i], v_[i], nullptr);
    }
    if constexpr (Friction) w_[i] = w_[i] + Vec3{} * (inv_inertia_ * s_.dt);
    if constexpr (kLT) free_liquid_[i] = free_liquid_[i] - 0.0;
  }
  quiet_particle_steps_ += steps * nq;
}

}  // namespace wetbed::detail
