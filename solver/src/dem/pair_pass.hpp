#pragma once
// The pair pass: the pair law of one canonical pair, one particle's pair sum,
// and runs of particles through the pair lanes (pair_lanes.hpp).
//
// A part of DemSystem: dem_system.hpp declares every member and includes
// this file at its end.
#include "dem/dem_system.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
template <class HistoryAccess>
inline auto DemSystem<Friction, Cohesion, Coupled>::particle_force(int64_t i, HistoryAccess&& hist) const -> ParticleForce {
  ParticleForce out;
  const int32_t id_i = id_[i];
  for (int64_t e = offset_[i]; e < offset_[i + 1]; ++e) {
    const int64_t j = partner_[e];
    const bool i_is_a = id_i < id_[j];
    const int64_t a = i_is_a ? i : j;
    const int64_t b = i_is_a ? j : i;
    const Vec3 d = min_image(x_[b] - x_[a]);
    const double r2 = norm2(d);
    if (r2 >= dp2_ && flags_[e] == 0) {
      hist.untouched(e);
      continue;
    }
    History h = hist.load(e);
    const PairResult r = pair_force(a, b, d, r2, h);
    hist.store(e, h);
    if (i_is_a) {
      out.force += r.force_on_a;
      out.give += r.give_a;
    } else {
      out.force -= r.force_on_a;
      out.give += r.give_b;
    }
    if constexpr (Friction) out.torque += r.torque;
  }
  return out;
}

template <bool Friction, class Cohesion, bool Coupled>
inline auto DemSystem<Friction, Cohesion, Coupled>::load_history(int64_t e) const -> History {
  History h;
  h.flags = flags_[e];
  if constexpr (Friction) h.spring = spring_[e];
  if constexpr (Cohesion::wet && kLT) h.bridge = bridge_[e];
  return h;
}

template <bool Friction, class Cohesion, bool Coupled>
inline bool DemSystem<Friction, Cohesion, Coupled>::use_lanes() const {
  return pair_mode_ == PairMode::Lanes || (pair_mode_ == PairMode::Auto && dense_pairs_);
}

template <bool Friction, class Cohesion, bool Coupled>
inline void DemSystem<Friction, Cohesion, Coupled>::reserve_scratch() const {
  const size_t threads = static_cast<size_t>(omp_get_max_threads());
  if (scratch_.size() < threads) scratch_.resize(threads);
  for (auto& t : scratch_) {
    t.lanes.reserve_lanes(std::max(kRunLanes, max_entries_), kRunParticles);
    if (t.force.size() < static_cast<size_t>(kRunParticles)) t.force.resize(static_cast<size_t>(kRunParticles));
  }
}

template <bool Friction, class Cohesion, bool Coupled>
template <class Selection, class HistoryAccess>
inline int64_t DemSystem<Friction, Cohesion, Coupled>::pair_run(int64_t r, int64_t end, ThreadScratch& S, const HistoryAccess& hist) const {
  PairLanes& L = S.lanes;
  const int64_t cap = L.capacity();
  const int64_t r0 = r;
  // Raw pointers: stores through the lanes must not make the compiler
  // reload every vector's data pointer.
  int64_t* __restrict entry = L.entry.data();
  int64_t* __restrict lane_flags = L.flags.data();
  uint8_t* __restrict i_is_a_of = L.i_is_a.data();
  double* __restrict dx = L.dx.data();
  double* __restrict dy = L.dy.data();
  double* __restrict dz = L.dz.data();
  double* __restrict r2_of = L.r2.data();
  double* __restrict vrx = L.vrx.data();
  double* __restrict vry = L.vry.data();
  double* __restrict vrz = L.vrz.data();
  double* __restrict wsx = L.wsx.data();
  double* __restrict wsy = L.wsy.data();
  double* __restrict wsz = L.wsz.data();
  double* __restrict sx = L.sx.data();
  double* __restrict sy = L.sy.data();
  double* __restrict sz = L.sz.data();
  int32_t* __restrict lane_end = L.lane_end.data();
  const Vec3* __restrict x = x_.data();
  const Vec3* __restrict v = v_.data();
  const Vec3* __restrict w = w_.data();
  const int32_t* __restrict id = id_.data();
  const int32_t* __restrict partner = partner_.data();
  const uint8_t* __restrict stored_flags = flags_.data();
  const int64_t* __restrict offset = offset_.data();
  int64_t lanes = 0;
  for (int64_t p = 0; r < end && p < kRunParticles; ++r, ++p) {
    const int64_t i = Selection::index(*this, r);
    const int64_t e0 = offset[i], e1 = offset[i + 1];
    if (p > 0 && lanes + (e1 - e0) > cap) break;
    const int32_t id_i = id[i];
    for (int64_t e = e0; e < e1; ++e) {
      // The canonical pair as particle_force forms it, written out: a
      // shared helper returning it measured 1.5-2 % slower on the wet bed.
      const int64_t j = partner[e];
      const bool i_is_a = id_i < id[j];
      const int64_t a = i_is_a ? i : j;
      const int64_t b = i_is_a ? j : i;
      const Vec3 d = min_image(x[b] - x[a]);
      const double r2 = norm2(d);
      const uint8_t flags = stored_flags[e];
      hist.untouched(e);  // an active entry's history is stored below
      const bool active = !(r2 >= dp2_ && flags == 0);
      // Dry beds: almost every entry is inactive, a branch the predictor
      // learns. Wet beds: a coin toss, so every entry is written to the
      // next lane and kept only when active.
      if constexpr (!Cohesion::wet) {
        if (!active) continue;
      }
      entry[lanes] = e;
      i_is_a_of[lanes] = i_is_a;
      lane_flags[lanes] = flags;
      dx[lanes] = d.x;
      dy[lanes] = d.y;
      dz[lanes] = d.z;
      r2_of[lanes] = r2;
      const Vec3 v_rel = v[a] - v[b];
      vrx[lanes] = v_rel.x;
      vry[lanes] = v_rel.y;
      vrz[lanes] = v_rel.z;
      if constexpr (Friction) {
        const Vec3 w_sum = w[a] + w[b];
        wsx[lanes] = w_sum.x;
        wsy[lanes] = w_sum.y;
        wsz[lanes] = w_sum.z;
        const Vec3& spring = spring_[e];
        sx[lanes] = spring.x;
        sy[lanes] = spring.y;
        sz[lanes] = spring.z;
      }
      lanes += active;
    }
    lane_end[p] = static_cast<int32_t>(lanes);
  }
  if constexpr (Cohesion::wet) {
    contact_lanes<Friction, true>(L, lanes, pair_constants_, cohesion_.law.rupture_h);
    bridge_lanes(L, lanes, cohesion_.law, cohesion_.pi_r_gamma);
  } else {
    contact_lanes<Friction, false>(L, lanes, pair_constants_, 0.0);
  }
  for (int64_t k = 0; k < lanes; ++k) hist.store_lane(entry[k], L, k);
  const double* __restrict fx = L.fx.data();
  const double* __restrict fy = L.fy.data();
  const double* __restrict fz = L.fz.data();
  const double* __restrict tx = L.tx.data();
  const double* __restrict ty = L.ty.data();
  const double* __restrict tz = L.tz.data();
  int64_t k = 0;
  for (int64_t p = 0; p < r - r0; ++p) {
    ParticleForce out;
    for (; k < lane_end[p]; ++k) {
      const Vec3 f{fx[k], fy[k], fz[k]};
      if (i_is_a_of[k]) out.force += f;
      else out.force -= f;
      if constexpr (Friction) out.torque += Vec3{tx[k], ty[k], tz[k]};
    }
    S.force[static_cast<size_t>(p)] = out;
  }
  return r;
}

template <bool Friction, class Cohesion, bool Coupled>
inline auto DemSystem<Friction, Cohesion, Coupled>::pair_force(int64_t a, int64_t b, const Vec3& d, double r2, History& h) const -> PairResult {
  PairResult out;
  const double dist = std::sqrt(r2);
  // Unit vector from a to b; +y for centres at one point (only duplicated
  // input puts them there), which would otherwise make it 0/0.
  const Vec3 n = dist > 0.0 ? d * (1.0 / dist) : Vec3{0.0, 1.0, 0.0};
  const double overlap = dp_ - dist;
  if (overlap > 0.0) {
    h.flags |= kContact;
    // Lever arm from each centre to the contact, for the surface velocity
    // and the torque: the radius, as in LAMMPS gran/hooke/history (the
    // stiff-particle limit; docs/dem-model.md, tangential slider).
    const double arm = radius_;
    Vec3 v_rel = v_[a] - v_[b];
    if constexpr (Friction) v_rel += arm * cross(w_[a] + w_[b], n);
    const double vn = dot(v_rel, n);  // > 0: approaching
    const double repulsion = normal_.repulsion(overlap, vn);
    out.force_on_a = -repulsion * n;
    if constexpr (Friction) {
      const Vec3 vt = v_rel - vn * n;
      CoulombTangentialContact::advance_spring(h.spring, n, vt, s_.dt);
      const Vec3 ft = tangential_.force(h.spring, vt, std::abs(repulsion));
      out.force_on_a += ft;
      out.torque = arm * cross(n, ft);
    }
    if constexpr (Cohesion::wet) {
      if (!(h.flags & kBridge)) {
        double free_a = 0.0, free_b = 0.0;
        if constexpr (kLT) {
          free_a = free_liquid_[a];
          free_b = free_liquid_[b];
        }
        if (cohesion_.form(h.bridge, free_a, free_b, out.give_a, out.give_b)) h.flags |= kBridge;
      }
    }
  } else {
    h.flags &= static_cast<uint8_t>(~kContact);
    if constexpr (Friction) h.spring = Vec3{};
  }
  if constexpr (Cohesion::wet) {
    if (h.flags & kBridge) {
      const auto& law = cohesion_.law_of(h.bridge);
      const double gap_h = -overlap / radius_;
      if (gap_h > law.rupture_h) {
        h.flags &= static_cast<uint8_t>(~kBridge);
        if constexpr (kLT) {
          out.give_a = out.give_b = -0.5 * h.bridge.volume;
          h.bridge = PairData{};
        }
      } else {
        out.force_on_a += (cohesion_.pi_r_gamma * law.force_over_pi_r_gamma(gap_h)) * n;
      }
    }
  }
  return out;
}

}  // namespace wetbed::detail
