#pragma once
// Diagnostics: energies, contact and bridge counts, and the forces at the current
// state, evaluated on demand for output (never inside a step).
//
// A part of DemSystem: dem_system.hpp declares every member and includes
// this file at its end.
#include "dem/dem_system.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
inline DemDiagnostics DemSystem<Friction, Cohesion, Coupled>::diagnostics() const {
  evaluate_forces();
  DemDiagnostics d;
  const double m = 1.0 / inv_mass_;
  const double inertia = 1.0 / inv_inertia_;
  struct Sums {
    double ke = 0, re = 0, ee = 0, pscale = 0, lf = 0, lb = 0;
    Vec3 p;
    int64_t contacts = 0, bridges = 0, pairs = 0;
    Sums& operator+=(const Sums& o) {
      ke += o.ke; re += o.re; ee += o.ee; pscale += o.pscale; lf += o.lf; lb += o.lb;
      p += o.p; contacts += o.contacts; bridges += o.bridges; pairs += o.pairs;
      return *this;
    }
  };
  const Sums s = deterministic_sum<Sums>(n_, [&](int64_t i) {
    Sums r;
    const Vec3 v = synced_velocity(i);
    const Vec3 w = synced_angular_velocity(i);
    r.ke = 0.5 * m * norm2(v);
    r.re = 0.5 * inertia * norm2(w);
    r.p = v * m;
    r.pscale = m * norm(v);
    // Free liquid after the current state's bridge events, consistent with
    // the peek's bridge volumes.
    if constexpr (kLT) r.lf = free_liquid_[i] - peek_give_[i];
    for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) {
      const uint8_t f = peek_flags_[e];
      if (f == 0 || id_[i] > id_[partner_[e]]) continue;  // count each pair once
      ++r.pairs;
      if (f & kContact) {
        ++r.contacts;
        const double overlap = dp_ - norm(pair_delta(i, partner_[e]));
        if (overlap > 0.0) r.ee += normal_.elastic_energy(overlap);
        if constexpr (Friction) r.ee += tangential_.elastic_energy(spring_[e]);
      }
      if (f & kBridge) {
        ++r.bridges;
        if constexpr (kLT) r.lb += peek_volume_[e];
      }
    }
    return r;
  });
  d.kinetic_energy = s.ke;
  d.rotational_energy = s.re;
  d.elastic_energy = s.ee;
  d.momentum = s.p;
  d.momentum_scale = s.pscale;
  d.contacts = s.contacts;
  d.bridges = s.bridges;
  d.interacting_pairs = s.pairs;
  d.liquid_free = s.lf;
  d.liquid_bridges = s.lb;
  if constexpr (Cohesion::wet && !kLT)
    d.liquid_bridges = static_cast<double>(s.bridges) * s_.liquid.Lambda * s_.material.volume();
  double max_overlap = 0.0;
#pragma omp parallel for reduction(max : max_overlap) schedule(static)
  for (int64_t i = 0; i < n_; ++i) {
    for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) {
      if (!(peek_flags_[e] & kContact)) continue;
      max_overlap = std::max(max_overlap, dp_ - norm(pair_delta(i, partner_[e])));
    }
  }
  d.max_overlap = max_overlap;
  return d;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::evaluate_forces() const {
  if (forces_valid_) return;
  f_.resize(static_cast<size_t>(n_));
  t_.resize(static_cast<size_t>(n_));
  peek_flags_.resize(flags_.size());
  if constexpr (kLT) {
    peek_volume_.resize(flags_.size());
    peek_give_.resize(static_cast<size_t>(n_));
  }
  const PeekHistory peek{this};
  bool one_pair_at_a_time = true;
  if constexpr (kLanes) {
    one_pair_at_a_time = !use_lanes();
    if (!one_pair_at_a_time) forces_in_lanes();
  }
  if (one_pair_at_a_time) {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n_; ++i) {
      const ParticleForce pf = particle_force(i, peek);
      f_[i] = pf.force;
      t_[i] = pf.torque;
      if constexpr (kLT) peek_give_[i] = pf.give;
    }
  }
  forces_valid_ = true;
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::forces_in_lanes() const {
  const PeekHistory peek{this};
  reserve_scratch();
#pragma omp parallel
  {
    ThreadScratch& S = scratch_[static_cast<size_t>(omp_get_thread_num())];
    const int64_t t = omp_get_thread_num(), team = omp_get_num_threads();
    const int64_t begin = n_ * t / team, end = n_ * (t + 1) / team;
    for (int64_t r = begin; r < end;) {
      const int64_t run_end = pair_run<AllParticles>(r, end, S, peek);
      for (int64_t i = r; i < run_end; ++i) {
        f_[i] = S.force[static_cast<size_t>(i - r)].force;
        t_[i] = S.force[static_cast<size_t>(i - r)].torque;
      }
      r = run_end;
    }
  }
}

}  // namespace wetbed::detail
