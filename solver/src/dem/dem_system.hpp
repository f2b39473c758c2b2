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
//
// This file declares the class; one file per concern defines its members
// (included at the end): neighbor_list.hpp, pair_pass.hpp, integrator.hpp,
// quiet_flight.hpp, state_io.hpp, diagnostics.hpp.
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
  void step(int64_t nsteps) override;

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

  // ---- state and output (state_io.hpp, diagnostics.hpp) ----------------------
  StateBlobs save_state() const override;

  void load_state(const StateBlobs& b) override;

  // A checkpoint's arrays must fit the engine they are loaded into (one
  // written by this variant for this particle count can still be damaged):
  // checked before any is used, so a bad file stops with a message instead
  // of reading past an array.
  void check_loaded_sizes() const;

  DemDiagnostics diagnostics() const override;

  ParticleSnapshot snapshot() const override;

  std::vector<BridgePair> bridge_list() const override;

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

  // ---- pair pass (pair_pass.hpp, pair_lanes.hpp) -----------------------------
  // Sums the pair forces on particle i; the history passed in is updated
  // (the real step) or a scratch copy (a peek for diagnostics).
  template <class HistoryAccess>
  ParticleForce particle_force(int64_t i, HistoryAccess&& hist) const;

  History load_history(int64_t e) const;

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

  bool use_lanes() const;

  void reserve_scratch() const;

  // The pair forces of the selected particles from r on, a run of them:
  // their active entries (those particle_force evaluates) go into lanes,
  // the law runs over the lanes, the history goes back through hist, and
  // each particle's forces are summed in entry order, as particle_force
  // sums them, into S.force. Returns the end of the run.
  template <class Selection, class HistoryAccess>
  int64_t pair_run(int64_t r, int64_t end, ThreadScratch& S, const HistoryAccess& hist) const;

  // ---- integrator (integrator.hpp) -------------------------------------------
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
  double advance();

  template <class Selection, bool Lanes>
  double advance_with();

  // One step of every particle through the pair pass, then the time, the
  // drift bound and the rebuild it may call for.
  int64_t plain_steps(int64_t count);

  // Time, step count and drift bound after a step whose largest speed was
  // vmax; true when the neighbour list must be rebuilt. No particle has moved
  // further than the sum of the largest speeds times dt since the last build;
  // a pair's separation changes by at most twice that, which must stay below
  // the skin.
  bool finish_step(double vmax);

  // ---- quiet flight (quiet_flight.hpp) ---------------------------------------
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
  int64_t fly_window(int64_t window);

  double largest_squared_speed() const;

  // Splits the particles into quiet_ and active_ for a window with this
  // guard (m). False when too few are quiet to be worth a window.
  bool sort_quiet(double guard);

  // One quiet particle's steps from (x, v), as advance() takes them with a
  // zero pair force; vmax2[k] collects the squared speed after step k.
  // False when a value became non-finite.
  bool fly_one(int64_t i, int64_t steps, Vec3& x, Vec3& v, double* vmax2) const;

  // Flies every quiet particle through the window into quiet_x_, quiet_v_,
  // with the largest squared speed of each step in quiet_vmax2_, and gives
  // the second buffers the quiet particles' start values (the pair pass
  // writes only the active ones, and swaps). False on a non-finite value:
  // the window is then stepped plainly, which reports it.
  bool fly_quiet(int64_t window);

  // Writes the quiet particles' state after `steps` of the window's steps:
  // the flown end state, or the first steps flown again from the start
  // (which both buffers still hold) when the window ended early. Their spins
  // and liquid take a zero torque and a zero give, as in advance().
  void land_quiet(int64_t steps, int64_t window);

  // ---- forces for output (diagnostics.hpp) -----------------------------------
  // Forces and torques at the current positions and half-step velocities,
  // exactly as the next step will compute them, without touching the pair
  // history: what output needs to synchronise velocities and count pairs.
  void evaluate_forces() const;

  // evaluate_forces over pair lanes: each thread a block of the particles.
  void forces_in_lanes() const;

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

  // ---- neighbour list (neighbor_list.hpp) ------------------------------------
  // Bridge rupture gap over radius that the cut-off must cover now and until
  // the next rebuild.
  double max_rupture_h() const;

  template <class T>
  void permute(std::vector<T>& v, const std::vector<int32_t>& perm, std::vector<T>& scratch);

  void rebuild();

  // The active history of the old list, keyed by partner id, per particle in
  // old order: counted, offsets summed, then filled, each particle's part by
  // whichever thread has it (it was one serial pass).
  void gather_active_history();

  // True when the pair (i, j) held a bridge before this rebuild (j by new
  // index, history keyed by i's old index).
  bool had_bridge(int64_t i, int64_t j) const;

  // Entries: every pair within dp + skin (it may touch before the next
  // rebuild, and bridges form only on contact), plus the pairs that hold a
  // bridge, out to the rupture gap + skin. Unbridged pairs between the two
  // ranges cannot interact before the next rebuild, so wet lists stay about
  // as short as dry ones. One search pass into a fixed-stride scratch list
  // (restarted with a wider stride on overflow), then compaction into CSR and
  // history transfer.
  void build_neighbor_list();

  int64_t cell_index(const Vec3& p) const;

  // Calls f(j) for every particle j != i in the cells around i's cell. With
  // fewer than three cells along an axis the periodic images coincide, so the
  // stencil along that axis is reduced to the distinct cells.
  template <class F>
  void for_each_candidate(int64_t i, F&& f) const;

  // ---- the pair law (pair_pass.hpp) ------------------------------------------
  struct PairResult {
    Vec3 force_on_a;
    Vec3 torque;          // the same on a and b (equal radii, contact point midway)
    double give_a = 0.0;  // LT: liquid a gives (+) or takes back (-), m^3
    double give_b = 0.0;
  };

  // The pair law for the canonical pair (a = lower id, b). d = x_b - x_a
  // (minimum image), r2 = |d|^2. Updates the pair history h.
  PairResult pair_force(int64_t a, int64_t b, const Vec3& d, double r2, History& h) const;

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

// The member functions, one file per concern (docs/architecture.md).
#include "dem/pair_pass.hpp"
#include "dem/integrator.hpp"
#include "dem/quiet_flight.hpp"
#include "dem/neighbor_list.hpp"
#include "dem/state_io.hpp"
#include "dem/diagnostics.hpp"
