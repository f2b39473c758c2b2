#pragma once
// DemSystem<Friction, Cohesion>: the compiled DEM variants behind DemEngine.
//
// Design notes (why it is written this way):
// - Structure of arrays: one contiguous array per particle quantity, particles
//   re-sorted by cell at every neighbour-list rebuild for locality.
// - Full (both-way) Verlet lists. Each particle sums its own pair forces in a
//   fixed neighbour order and writes only its own data, so no atomics are
//   needed and results are identical for any thread count. Both directed
//   entries of a pair run the same kernel on the pair in canonical order
//   (lower id first) and hold bitwise-identical history, so the force on j is
//   exactly minus the force on i. (Evaluating each pair once and handing the
//   partner its share measured slower on large or dilute beds:
//   docs/performance.md, thirteenth pass.)
// - Leapfrog (kick-drift), which is velocity Verlet with the half kicks of
//   consecutive steps merged: stored velocities live at half steps and are
//   synchronised (v(n) = v(n-1/2) + a(n) dt/2) only for output. Forces see
//   the half-step velocity, as in LAMMPS' velocity Verlet.
// - Pair history (tangential spring, bridge flag, LT bridge liquid) is carried
//   through rebuilds and re-sorting by matching partner ids.
// - Coupled variants add the gas drag K_i (u_i - v_i) in the fused pass, with
//   u_i and K_i set by the coupling once per gas step and the half-step
//   velocity of the sub-step. The coupling records x_0 - v_0 dt for each
//   particle at the start of the gas step; with it it recovers the sum
//   of the velocities the drag saw from the displacement (cfd_dem.cpp), so
//   the gas is given the impulse the particles received without a per-sub-step
//   accumulation (which cost about 15 % of the coupled pass in memory traffic).
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <sstream>
#include <type_traits>
#include <vector>

#include "core/balanced_split.hpp"
#include "core/parallel.hpp"
#include "core/periodic_box.hpp"
#include "dem/pair_lanes.hpp"
#include "wetbed/dem/cohesion.hpp"
#include "wetbed/dem/contact_normal_linear.hpp"
#include "wetbed/dem/contact_tangential_coulomb.hpp"
#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/errors.hpp"

namespace wetbed::detail {

template <bool Friction, class Cohesion, bool Coupled>
class DemSystem final : public DemEngine {
  static constexpr uint8_t kContact = 1;
  static constexpr uint8_t kBridge = 2;
  static constexpr bool kLT = Cohesion::transfers_liquid;
  using PairData = typename Cohesion::PairData;
  using Spring = std::conditional_t<Friction, Vec3, Empty>;

  // Pair history of one directed neighbour entry, canonical orientation.
  // Kept as separate arrays so that entries without history cost one byte.
  struct History {
    uint8_t flags = 0;
    [[no_unique_address]] Spring spring{};
    [[no_unique_address]] PairData bridge{};
  };

 public:
  DemSystem(const DemSettings& s, const ParticleInit& init, Cohesion cohesion, double fixed_rupture_h)
      : s_(s), cohesion_(cohesion), fixed_rupture_h_(fixed_rupture_h) {
    const Material& m = s.material;
    n_ = static_cast<int64_t>(init.position.size());
    if (n_ >= (int64_t{1} << 31)) throw SceneError("more than 2^31 particles are not supported");
    dp_ = m.dp;
    dp2_ = dp_ * dp_;
    radius_ = m.radius();
    inv_mass_ = 1.0 / m.mass();
    inv_inertia_ = 1.0 / m.inertia();
    normal_ = LinearNormalContact{m.kn, m.gamma_n};
    tangential_ = CoulombTangentialContact{m.kt, m.gamma_t, m.mu_pp};
    pair_constants_ = PairConstants{dp_, radius_, s.dt, m.kn, m.gamma_n, m.kt, m.gamma_t, m.mu_pp};
    box_ = s.box;
    half_box_ = box_ * 0.5;
    const size_t n = static_cast<size_t>(n_);

    x_ = init.position;
    for (auto& p : x_) p = wrap(p);
    v_ = init.velocity;
    v_.resize(n);
    w_ = init.angular_velocity;
    w_.resize(n);
    id_.resize(n);
    std::iota(id_.begin(), id_.end(), 0);
    if constexpr (kLT) free_liquid_.assign(n, s.liquid.Lambda * m.volume());
    if constexpr (Coupled) {
      drag_velocity_.assign(n, Vec3{});
      start_offset_.resize(n);
      for (size_t i = 0; i < n; ++i) start_offset_[i] = x_[i] - v_[i] * s.dt;
      drag_coefficient_.assign(n, 0.0);
    }
    for (const auto& p : x_)
      if (!all_finite(p)) throw SceneError("initial particle position is not finite");
    rebuild();
    // Start the leapfrog: v(-1/2) = v(0) - a(0) dt/2, with a(0) evaluated on
    // a copy of the (empty) history so the first real step sees it fresh.
    evaluate_forces();
    const double half_dt = 0.5 * s_.dt;
    for (int64_t i = 0; i < n_; ++i) {
      v_[i] -= acceleration(i) * half_dt;
      if constexpr (Friction) w_[i] -= t_[i] * (inv_inertia_ * half_dt);
    }
    forces_valid_ = false;
  }

  // Steps in windows of at most kMaxWindow; within a window the particles
  // that no pair force can reach fly on their own (quiet flight, below).
  void step(int64_t nsteps) override {
    int64_t done = 0;
    while (done < nsteps) {
      const int64_t window = std::min(nsteps - done, kMaxWindow);
      done += quiet_flight_ ? fly_window(window) : plain_steps(window);
    }
  }

  double time() const override { return time_; }
  int64_t quiet_particle_steps() const override { return quiet_particle_steps_; }
  void set_quiet_flight(bool on) override { quiet_flight_ = on; }
  void set_pair_mode(PairMode mode) override { pair_mode_ = mode; }
  int64_t steps_done() const override { return steps_; }
  int64_t particle_count() const override { return n_; }
  int64_t neighbor_rebuilds() const override { return rebuilds_; }
  std::vector<double> thread_shares() const override { return advance_split_.shares(); }
  double cutoff() const override { return cutoff_; }

  std::string variant() const override {
    std::string v = Cohesion::wet ? "wet" : "dry";
    if constexpr (Cohesion::wet) {
      v += kLT ? "-lt" : "-clbv";
      v += s_.liquid.law == BridgeLaw::Mikami ? "-mikami" : "-willett";
    }
    if (!Friction) v += "-frictionless";
    if (Coupled) v += "-coupled";
    return v;
  }

  bool coupled() const override { return Coupled; }

  CouplingArrays coupling_arrays() override {
    if constexpr (!Coupled) {
      throw SolverError("the DEM variant '" + variant() + "' has no gas coupling");
    } else {
      forces_valid_ = false;  // the caller may change velocities or drag
      return CouplingArrays{n_,
                            x_.data(),
                            id_.data(),
                            v_.data(),
                            drag_velocity_.data(),
                            drag_coefficient_.data(),
                            start_offset_.data()};
    }
  }

  Vec3 stored_momentum() const override {
    const double m = 1.0 / inv_mass_;
    return deterministic_sum<Vec3>(n_, [&](int64_t i) { return v_[i] * m; });
  }

  StateBlobs save_state() const override {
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

  void load_state(const StateBlobs& b) override {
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

  // A checkpoint's arrays must fit the engine they are loaded into (one
  // written by this variant for this particle count can still be damaged):
  // checked before any is used, so a bad file stops with a message instead
  // of reading past an array.
  void check_loaded_sizes() const {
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

  DemDiagnostics diagnostics() const override {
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

  ParticleSnapshot snapshot() const override {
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

  std::vector<BridgePair> bridge_list() const override {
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

  Vec3 position_of(int64_t id) const override { return x_[index_of_id_[id]]; }
  Vec3 velocity_of(int64_t id) const override {
    evaluate_forces();
    return synced_velocity(index_of_id_[id]);
  }
  Vec3 angular_velocity_of(int64_t id) const override {
    evaluate_forces();
    return synced_angular_velocity(index_of_id_[id]);
  }
  Vec3 force_of(int64_t id) const override {
    evaluate_forces();
    return f_[index_of_id_[id]];
  }
  void set_velocity(int64_t id, const Vec3& v) override {
    evaluate_forces();
    const int64_t i = index_of_id_[id];
    v_[i] = v - acceleration(i) * (0.5 * s_.dt);
    forces_valid_ = false;
  }

 private:
  Vec3 acceleration(int64_t i) const {
    Vec3 a = f_[i] * inv_mass_ + s_.gravity;
    if constexpr (Coupled) a += (drag_velocity_[i] - v_[i]) * (drag_coefficient_[i] * inv_mass_);
    return a;
  }
  Vec3 synced_velocity(int64_t i) const { return v_[i] + acceleration(i) * (0.5 * s_.dt); }
  Vec3 synced_angular_velocity(int64_t i) const {
    if constexpr (Friction) return w_[i] + t_[i] * (0.5 * s_.dt * inv_inertia_);
    return w_[i];
  }

  Vec3 wrap(Vec3 p) const {
    p.x = wrap_position(p.x, box_.x);
    p.y = wrap_position(p.y, box_.y);
    p.z = wrap_position(p.z, box_.z);
    return p;
  }
  Vec3 min_image(Vec3 d) const {
    d.x = wrap_delta(d.x, box_.x, half_box_.x);
    d.y = wrap_delta(d.y, box_.y, half_box_.y);
    d.z = wrap_delta(d.z, box_.z, half_box_.z);
    return d;
  }
  // Separation vector from the lower-id particle to the other, minimum image.
  Vec3 pair_delta(int64_t i, int64_t j) const {
    return id_[i] < id_[j] ? min_image(x_[j] - x_[i]) : min_image(x_[i] - x_[j]);
  }

  struct ParticleForce {
    Vec3 force, torque;
    double give = 0.0;  // LT: liquid this particle gives to (+) or takes from (-) bridges, m^3
  };

  // Sums the pair forces on particle i; the history passed in is updated
  // (the real step) or a scratch copy (a peek for diagnostics).
  template <class HistoryAccess>
  ParticleForce particle_force(int64_t i, HistoryAccess&& hist) const {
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

  History load_history(int64_t e) const {
    History h;
    h.flags = flags_[e];
    if constexpr (Friction) h.spring = spring_[e];
    if constexpr (Cohesion::wet && kLT) h.bridge = bridge_[e];
    return h;
  }

  // History access for the real step: read and write the entry in place.
  struct LiveHistory {
    DemSystem* self;
    History load(int64_t e) const { return self->load_history(e); }
    void store(int64_t e, const History& h) const {
      self->flags_[e] = h.flags;
      if constexpr (Friction) self->spring_[e] = h.spring;
      if constexpr (kLT) self->bridge_[e] = h.bridge;
    }
    void store_lane(int64_t e, const PairLanes& L, int64_t k) const {
      self->flags_[e] = static_cast<uint8_t>(L.flags[k]);
      if constexpr (Friction) self->spring_[e] = Vec3{L.sx[k], L.sy[k], L.sz[k]};
    }
    void untouched(int64_t) const {}
  };
  // History access for a peek: the stored history is left as it is; the
  // updated flags (and LT volumes) go to the peek arrays for diagnostics.
  struct PeekHistory {
    const DemSystem* self;
    History load(int64_t e) const { return self->load_history(e); }
    void store(int64_t e, const History& h) const {
      self->peek_flags_[e] = h.flags;
      if constexpr (kLT) self->peek_volume_[e] = h.bridge.volume;
    }
    void store_lane(int64_t e, const PairLanes& L, int64_t k) const {
      self->peek_flags_[e] = static_cast<uint8_t>(L.flags[k]);
    }
    void untouched(int64_t e) const { self->peek_flags_[e] = 0; }
  };

  // Pair lanes (pair_lanes.hpp) for every variant but liquid transfer, whose
  // bridges form and rupture with per-pair liquid bookkeeping and stay with
  // the scalar pair_force.
  static constexpr bool kLanes = !kLT;
  static_assert(PairLanes::kContact == kContact && PairLanes::kBridge == kBridge, "lanes keep the history's flags");
  // A run: at most kRunParticles particles with at most kRunLanes active
  // entries between them (more when one particle alone has more): about
  // 120 KB of lanes per thread, in the level-2 cache. Measured on the
  // developed wet bed, one thread: runs of 16/64 took 2.80-2.90 s of DEM per
  // 2000 steps, 32/128 2.44-2.52, 64/256 2.18-2.26, 128/512 2.06-2.14,
  // 256/1024 2.06-2.14 (docs/performance.md, fifteenth pass).
  static constexpr int64_t kRunParticles = 128;
  static constexpr int64_t kRunLanes = 512;
  struct ThreadScratch {
    PairLanes lanes;
    std::vector<ParticleForce> force;  // per particle of the run
  };

  bool use_lanes() const {
    return pair_mode_ == PairMode::Lanes || (pair_mode_ == PairMode::Auto && dense_pairs_);
  }

  void reserve_scratch() const {
    const size_t threads = static_cast<size_t>(omp_get_max_threads());
    if (scratch_.size() < threads) scratch_.resize(threads);
    for (auto& t : scratch_) {
      t.lanes.reserve_lanes(std::max(kRunLanes, max_entries_), kRunParticles);
      if (t.force.size() < static_cast<size_t>(kRunParticles)) t.force.resize(static_cast<size_t>(kRunParticles));
    }
  }

  // The pair forces of the selected particles from r on, a run of them:
  // their active entries (those particle_force evaluates) go into lanes,
  // the law runs over the lanes, the history goes back through hist, and
  // each particle's forces are summed in entry order, as particle_force
  // sums them, into S.force. Returns the end of the run.
  template <class Selection, class HistoryAccess>
  int64_t pair_run(int64_t r, int64_t end, ThreadScratch& S, const HistoryAccess& hist) const {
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

  // All particles, or those of active_ only (quiet flight).
  struct AllParticles {
    static int64_t count(const DemSystem& s) { return s.n_; }
    static int64_t index(const DemSystem&, int64_t r) { return r; }
  };
  struct ActiveParticles {
    static int64_t count(const DemSystem& s) { return s.active_count_; }
    static int64_t index(const DemSystem& s, int64_t r) { return s.active_[r]; }
  };

  // The fused step: forces at x(n) from the half-step velocities, then
  // v(n+1/2) = v(n-1/2) + a(n) dt and x(n+1) = x(n) + v(n+1/2) dt, written to
  // the second buffers (neighbours still read the old ones). Returns the
  // largest squared speed; checks every new value for NaN/Inf. Each thread
  // takes a contiguous run of the selected particles sized by its measured
  // speed (balanced_split.hpp): a particle's update reads only the old
  // buffers, so the cuts change no value.
  template <class Selection>
  double advance() {
    if constexpr (kLanes) {
      if (use_lanes()) return advance_with<Selection, true>();
    }
    return advance_with<Selection, false>();
  }

  template <class Selection, bool Lanes>
  double advance_with() {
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

  // One step of every particle through the pair pass, then the time, the
  // drift bound and the rebuild it may call for.
  int64_t plain_steps(int64_t count) {
    for (int64_t k = 0; k < count; ++k) {
      const double vmax = std::sqrt(advance<AllParticles>());
      if (finish_step(vmax)) rebuild();
    }
    return count;
  }

  // Time, step count and drift bound after a step whose largest speed was
  // vmax; true when the neighbour list must be rebuilt. No particle has moved
  // further than the sum of the largest speeds times dt since the last build;
  // a pair's separation changes by at most twice that, which must stay below
  // the skin.
  bool finish_step(double vmax) {
    time_ = static_cast<double>(++steps_) * s_.dt;
    last_vmax_ = vmax;
    drift_bound_ += vmax * s_.dt;
    return 2.0 * drift_bound_ > s_.skin;
  }

  // Quiet flight (docs/dem-model.md, "Quiet flight"). A particle whose every
  // neighbour entry is without history and further than dp + guard feels no
  // pair force while the window's drift stays below guard / 2: its pair sum
  // would be exactly zero. Such particles take the window's steps in
  // registers, with the same arithmetic as advance() (drag and gravity
  // only), instead of one pass through memory per step; the others step
  // through the pair pass. Pairs with a quiet partner read its position at
  // the window's start, which is still further than dp from them. The quiet
  // particles' speeds of each step join the step's largest speed, so drift
  // bound, rebuilds and every bit of the result are those of plain steps.
  // Returns the steps taken: fewer than `window` when a rebuild falls due or
  // the drift reaches the guard, after which the next window starts.
  int64_t fly_window(int64_t window) {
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

  double largest_squared_speed() const {
    double vmax2 = 0.0;
#pragma omp parallel for schedule(static) reduction(max : vmax2)
    for (int64_t i = 0; i < n_; ++i) vmax2 = std::max(vmax2, norm2(v_[i]));
    return vmax2;
  }

  // Splits the particles into quiet_ and active_ for a window with this
  // guard (m). False when too few are quiet to be worth a window.
  bool sort_quiet(double guard) {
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

  // One quiet particle's steps from (x, v), as advance() takes them with a
  // zero pair force; vmax2[k] collects the squared speed after step k.
  // False when a value became non-finite.
  bool fly_one(int64_t i, int64_t steps, Vec3& x, Vec3& v, double* vmax2) const {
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

  // Flies every quiet particle through the window into quiet_x_, quiet_v_,
  // with the largest squared speed of each step in quiet_vmax2_, and gives
  // the second buffers the quiet particles' start values (the pair pass
  // writes only the active ones, and swaps). False on a non-finite value:
  // the window is then stepped plainly, which reports it.
  bool fly_quiet(int64_t window) {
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

  // Writes the quiet particles' state after `steps` of the window's steps:
  // the flown end state, or the first steps flown again from the start
  // (which both buffers still hold) when the window ended early. Their spins
  // and liquid take a zero torque and a zero give, as in advance().
  void land_quiet(int64_t steps, int64_t window) {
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

  // Forces and torques at the current positions and half-step velocities,
  // exactly as the next step will compute them, without touching the pair
  // history: what output needs to synchronise velocities and count pairs.
  void evaluate_forces() const {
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

  // evaluate_forces over pair lanes: each thread a block of the particles.
  void forces_in_lanes() const {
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

  [[noreturn]] void report_non_finite() const {
    for (int64_t i = 0; i < n_; ++i) {
      const char* what = nullptr;
      if (!all_finite(v_next_[i])) what = "velocity";
      else if (Friction && !all_finite(w_next_[i])) what = "angular_velocity";
      else if (!all_finite(x_next_[i])) what = "position";
      if (what) {
        std::ostringstream msg;
        msg << "non-finite " << what << " of particle " << id_[i] << " at step " << steps_ + 1
            << " (t = " << time_ + s_.dt << " s): position (" << x_[i].x << ", " << x_[i].y << ", " << x_[i].z
            << ") m, velocity before the step (" << v_[i].x << ", " << v_[i].y << ", " << v_[i].z
            << ") m/s, after (" << v_next_[i].x << ", " << v_next_[i].y << ", " << v_next_[i].z << ") m/s";
        throw SolverError(msg.str());
      }
    }
    throw SolverError("non-finite value detected at step " + std::to_string(steps_ + 1));
  }

  // Bridge rupture gap over radius that the cut-off must cover now and until
  // the next rebuild.
  double max_rupture_h() const {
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

  template <class T>
  void permute(std::vector<T>& v, const std::vector<int32_t>& perm, std::vector<T>& scratch) {
    if (v.empty()) return;
    scratch.resize(v.size());
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n_; ++i) scratch[i] = v[perm[i]];
    v.swap(scratch);
  }

  void rebuild() {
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

  // The active history of the old list, keyed by partner id, per particle in
  // old order: counted, offsets summed, then filled, each particle's part by
  // whichever thread has it (it was one serial pass).
  void gather_active_history() {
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

  // True when the pair (i, j) held a bridge before this rebuild (j by new
  // index, history keyed by i's old index).
  bool had_bridge(int64_t i, int64_t j) const {
    const int64_t o = perm_[i];
    const int32_t pid = id_[j];
    for (int64_t a = act_offset_[o]; a < act_offset_[o + 1]; ++a)
      if (act_partner_[a] == pid) return act_hist_[a].flags & kBridge;
    return false;
  }

  // Entries: every pair within dp + skin (it may touch before the next
  // rebuild, and bridges form only on contact), plus the pairs that hold a
  // bridge, out to the rupture gap + skin. Unbridged pairs between the two
  // ranges cannot interact before the next rebuild, so wet lists stay about
  // as short as dry ones. One search pass into a fixed-stride scratch list
  // (restarted with a wider stride on overflow), then compaction into CSR and
  // history transfer.
  void build_neighbor_list() {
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

  int64_t cell_index(const Vec3& p) const {
    int c[3];
    for (int k = 0; k < 3; ++k) c[k] = std::clamp(static_cast<int>(p[k] * inv_cell_[k]), 0, ncell_[k] - 1);
    return (int64_t{c[2]} * ncell_[1] + c[1]) * ncell_[0] + c[0];
  }

  // Calls f(j) for every particle j != i in the cells around i's cell. With
  // fewer than three cells along an axis the periodic images coincide, so the
  // stencil along that axis is reduced to the distinct cells.
  template <class F>
  void for_each_candidate(int64_t i, F&& f) const {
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

  struct PairResult {
    Vec3 force_on_a;
    Vec3 torque;          // the same on a and b (equal radii, contact point midway)
    double give_a = 0.0;  // LT: liquid a gives (+) or takes back (-), m^3
    double give_b = 0.0;
  };

  // The pair law for the canonical pair (a = lower id, b). d = x_b - x_a
  // (minimum image), r2 = |d|^2. Updates the pair history h.
  PairResult pair_force(int64_t a, int64_t b, const Vec3& d, double r2, History& h) const {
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

  DemSettings s_;
  Cohesion cohesion_;
  double fixed_rupture_h_ = 0.0;
  LinearNormalContact normal_{};
  CoulombTangentialContact tangential_{};
  PairConstants pair_constants_{};  // the same laws' constants, for pair lanes
  int64_t n_ = 0;
  double dp_ = 0, dp2_ = 0, radius_ = 0, inv_mass_ = 0, inv_inertia_ = 0;
  Vec3 box_, half_box_;

  // Particles (structure of arrays, cell-sorted). v_, w_ at half steps.
  std::vector<Vec3> x_, v_, w_;
  std::vector<Vec3> x_next_, v_next_, w_next_;
  BalancedSplit advance_split_;  // the fused step's particle ranges per thread
  std::vector<int32_t> id_, index_of_id_;
  std::vector<double> free_liquid_, liquid_next_;
  // Coupled variants: gas velocity at the particle (m/s) and drag coefficient
  // (kg/s), frozen over a gas step; x_0 - v_0 dt at the start of the gas
  // step (set by the coupling, CouplingArrays::start_offset).
  std::vector<Vec3> drag_velocity_, start_offset_;
  std::vector<double> drag_coefficient_;
  // Forces at the current state, evaluated on demand for output.
  mutable std::vector<Vec3> f_, t_;
  mutable std::vector<uint8_t> peek_flags_;
  mutable std::vector<double> peek_volume_;
  mutable std::vector<double> peek_give_;  // LT: liquid each particle gives at the current state's events
  mutable bool forces_valid_ = false;

  // Neighbour list (CSR) and pair history (one entry per directed pair).
  std::vector<int64_t> offset_;
  std::vector<int32_t> partner_;
  std::vector<uint8_t> flags_;
  std::vector<Spring> spring_;
  std::vector<PairData> bridge_;

  // Rebuild scratch, kept to avoid reallocating.
  int ncell_[3] = {1, 1, 1};
  double inv_cell_[3] = {1, 1, 1};
  std::vector<int32_t> cell_start_, cell_, perm_, count_, scratch_list_, int_scratch_;
  std::vector<Vec3> vec_scratch_;
  std::vector<double> real_scratch_;
  std::vector<int64_t> act_offset_;
  std::vector<int32_t> act_partner_;
  std::vector<History> act_hist_;
  int32_t stride_ = 16;
  int64_t max_entries_ = 0;  // the most entries of one particle
  mutable std::vector<ThreadScratch> scratch_;  // per thread, pair lanes
  double cutoff_ = 0.0;
  double drift_bound_ = 0.0;

  double time_ = 0.0;
  int64_t steps_ = 0;
  int64_t rebuilds_ = 0;

  // Quiet flight (fly_window). A window is at most one gas step of the
  // default scene (10 particle steps). The guard is 3 times the drift the
  // last step's largest speed gives over the window, so a window ends early
  // only when speeds grow by half within it. Below 80 % of the particles
  // quiet the window is stepped plainly (same results): a developed wet bed
  // with a fifth quiet ran 4 % slower in windows, the full-size developed
  // dry bed with 73 % quiet 1.5 % slower, the small one with 87 % 1.09x
  // faster (docs/performance.md); the next 16 windows then skip the sorting
  // too, re-checking every 160 steps.
  static constexpr int64_t kMaxWindow = 10;
  static constexpr double kGuardOverWindowDrift = 3.0;
  static constexpr double kMinQuietShare = 0.8;
  static constexpr int kPlainWindowsAfterBusy = 16;
  int plain_windows_left_ = 0;
  bool quiet_flight_ = true;
  PairMode pair_mode_ = PairMode::Auto;
  // Pair lanes from this many entries with history per particle (at the
  // last rebuild) on: docs/performance.md, fifteenth pass.
  static constexpr double kLanesFromActivePerParticle = 0.5;
  bool dense_pairs_ = false;
  double last_vmax_ = 0.0;  // largest half-step speed of the last step, m/s
  int64_t quiet_particle_steps_ = 0;
  std::vector<uint8_t> quiet_mark_;
  std::vector<int32_t> quiet_, active_;  // n entries; the first quiet_count_, active_count_ hold the lists
  int64_t quiet_count_ = 0, active_count_ = 0;
  std::vector<int64_t> sort_counts_;  // quiet particles per thread's block
  std::vector<Vec3> quiet_x_, quiet_v_;
  double quiet_vmax2_[kMaxWindow] = {};
};

}  // namespace wetbed::detail
