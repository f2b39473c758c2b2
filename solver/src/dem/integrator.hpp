#pragma once
// The integrator: fused leapfrog steps through the pair pass, the drift bound
// and the rebuilds it calls for.
//
// A part of DemSystem: dem_system.hpp declares every member and includes
// this file at its end.
#include "dem/dem_system.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::step(int64_t nsteps) {
  int64_t done = 0;
  while (done < nsteps) {
    const int64_t window = std::min(nsteps - done, kMaxWindow);
    done += quiet_flight_ ? fly_window(window) : plain_steps(window);
  }
}

template <bool Friction, class Cohesion, bool Coupled>
template <class Selection>
inline double DemSystem<Friction, Cohesion, Coupled>::advance() {
  if constexpr (kLanes) {
    if (use_lanes()) return advance_with<Selection, true>();
  }
  return advance_with<Selection, false>();
}

template <bool Friction, class Cohesion, bool Coupled>
template <class Selection, bool Lanes>
inline double DemSystem<Friction, Cohesion, Coupled>::advance_with() {
  const double dt = s_.dt;
  const double w_scale = inv_inertia_ * dt;
  const Vec3 g = s_.gravity;
  x_next_.resize(x_.size());
  v_next_.resize(v_.size());
  if constexpr (Friction) w_next_.resize(w_.size());
  if constexpr (kLT) liquid_next_.resize(free_liquid_.size());
  double vmax2 = 0.0;
  int bad = 0;
  const LiveHistory live{this};
  const int64_t items = Selection::count(*this);
  if constexpr (Lanes) reserve_scratch();
  advance_split_.begin(omp_get_max_threads(), items);
#pragma omp parallel reduction(max : vmax2) reduction(| : bad)
  {
    const double started = omp_get_wtime();
    const auto [begin, end] = advance_split_.range(items, 16);
    [[maybe_unused]] ThreadScratch* S = Lanes ? &scratch_[static_cast<size_t>(omp_get_thread_num())] : nullptr;
    [[maybe_unused]] int64_t run_begin = begin, run_end = begin;
    for (int64_t r = begin; r < end; ++r) {
      const int64_t i = Selection::index(*this, r);
      ParticleForce pf;
      if constexpr (Lanes) {
        if (r == run_end) {
          run_begin = r;
          run_end = pair_run<Selection>(r, end, *S, live);
        }
        pf = S->force[static_cast<size_t>(r - run_begin)];
      } else {
        pf = particle_force(i, live);
      }
      Vec3 force = pf.force;
      if constexpr (Coupled) {
        force += (drag_velocity_[i] - v_[i]) * drag_coefficient_[i];
      }
      const Vec3 v = v_[i] + (force * inv_mass_ + g) * dt;
      const Vec3 x = wrap(x_[i] + v * dt);
      v_next_[i] = v;
      x_next_[i] = x;
      bool ok = all_finite(x) && all_finite(v);
      if constexpr (Friction) {
        const Vec3 w = w_[i] + pf.torque * w_scale;
        w_next_[i] = w;
        ok = ok && all_finite(w);
      }
      if constexpr (kLT) liquid_next_[i] = free_liquid_[i] - pf.give;
      vmax2 = std::max(vmax2, norm2(v));
      bad |= !ok;
    }
    advance_split_.record(omp_get_wtime() - started);
  }
  advance_split_.rebalance();
  if (bad) report_non_finite();
  x_.swap(x_next_);
  v_.swap(v_next_);
  if constexpr (Friction) w_.swap(w_next_);
  if constexpr (kLT) free_liquid_.swap(liquid_next_);
  forces_valid_ = false;
  return vmax2;
}

template <bool Friction, class Cohesion, bool Coupled>
inline int64_t DemSystem<Friction, Cohesion, Coupled>::plain_steps(int64_t count) {
  for (int64_t k = 0; k < count; ++k) {
    const double vmax = std::sqrt(advance<AllParticles>());
    if (finish_step(vmax)) rebuild();
  }
  return count;
}

template <bool Friction, class Cohesion, bool Coupled>
inline bool DemSystem<Friction, Cohesion, Coupled>::finish_step(double vmax) {
  time_ = static_cast<double>(++steps_) * s_.dt;
  last_vmax_ = vmax;
  drift_bound_ += vmax * s_.dt;
  return 2.0 * drift_bound_ > s_.skin;
}

}  // namespace wetbed::detail
