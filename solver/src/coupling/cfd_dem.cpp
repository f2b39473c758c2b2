// CFD-DEM coupling: see cfd_dem.hpp for the macro step and its conservation.
#include "wetbed/coupling/cfd_dem.hpp"

#include <omp.h>

#include <cstddef>
#include <cstring>
#include <type_traits>
#include <cmath>
#include <numbers>
#include <sstream>

#include "core/balanced_split.hpp"
#include "core/parallel.hpp"
#include "core/lap_timer.hpp"
#include "core/team_size_tuner.hpp"
#include "wetbed/core/errors.hpp"

namespace wetbed {

using detail::deterministic_sum;

// GasCellState's ten doubles (velocity, velocity_change, pressure_gradient,
// phi, in that order and unpadded) as 8 + 2 lanes for the gather.
using CellLanes8 = double __attribute__((vector_size(64)));
using CellLanes2 = double __attribute__((vector_size(16)));
static_assert(sizeof(GasCellState) == 10 * sizeof(double) && std::is_standard_layout_v<GasCellState>);
static_assert(offsetof(GasCellState, velocity_change) == 3 * sizeof(double) &&
              offsetof(GasCellState, pressure_gradient) == 6 * sizeof(double) &&
              offsetof(GasCellState, phi) == 9 * sizeof(double));


struct CfdDem::LoopSplits {
  detail::BalancedSplit scatter, sums, gather;
  detail::TeamSizeTuner gas_team;  // the gas step's threads: the team or one
};

namespace {
// The calling thread's team size for the regions it opens, until the guard
// goes (also when the gas step throws).
class TeamSizeGuard {
 public:
  explicit TeamSizeGuard(int threads) : restore_(omp_get_max_threads()) {
    if (threads != restore_) omp_set_num_threads(threads);
  }
  ~TeamSizeGuard() {
    if (omp_get_max_threads() != restore_) omp_set_num_threads(restore_);
  }
  TeamSizeGuard(const TeamSizeGuard&) = delete;
  TeamSizeGuard& operator=(const TeamSizeGuard&) = delete;

 private:
  int restore_;
};
}  // namespace

int substeps_for(double dt_gas, double dt_particle) {
  const double r = dt_gas / dt_particle;
  const long k = std::lround(r);
  if (k < 1 || std::abs(r - static_cast<double>(k)) > 1e-9 * r) {
    std::ostringstream o;
    o << "scene key 'dt_g' = " << dt_gas << " s is not a whole multiple of dt_p = " << dt_particle
      << " s (the particles take dt_g / dt_p sub-steps per gas step)";
    throw SceneError(o.str());
  }
  return static_cast<int>(k);
}

CfdDem::CfdDem(const CfdDemSettings& settings, const ParticleInit& init)
    : s_(settings), splits_(std::make_unique<LoopSplits>()) {
  const Material& m = s_.dem.material;
  vp_ = m.volume();
  mass_ = m.mass();
  substeps_ = substeps_for(s_.gas.dt, s_.dem.dt);
  const GasGrid& g = s_.gas.grid;
  const Vec3 box = g.box();
  if (g.cells() >= (int64_t{1} << 31) || g.n[2] > 65535)
    throw SceneError("gas grids of 2^31 cells or more (or more than 65535 cells along z) are not supported");
  for (int d = 0; d < 3; ++d) {
    if (std::abs(box[d] - s_.dem.box[d]) > 1e-9 * s_.dem.box[d])
      throw SceneError("the gas grid does not cover the particle box");
  }
  // Mean pressure gradient: G = rho_mix g balances the suspension's weight;
  // one-way runs balance the gas alone (the particle is then in quiescent gas).
  const double volume = box.x * box.y * box.z;
  const double phi_mean = static_cast<double>(init.position.size()) * vp_ / volume;
  const double rho_mix = phi_mean * m.rho_p + (1.0 - phi_mean) * s_.gas.rho_g;
  s_.gas.gravity = s_.gravity;
  s_.gas.mean_pressure_gradient = s_.gravity * (s_.coupling == CouplingMode::OneWay ? s_.gas.rho_g : rho_mix);
  // The particles feel m g - V_p G: an effective gravity g - G / rho_p.
  s_.dem.gravity = s_.gravity - s_.gas.mean_pressure_gradient * (1.0 / m.rho_p);
  dem_ = make_dem_engine(s_.dem, init, /*coupled=*/true);

  exchange_.resize(g.cells());
  GasExchange ex0;
  ex0.resize(g.cells());
  deposit(ex0);
  gas_ = std::make_unique<GasSolver>(s_.gas, ex0.phi, s_.initial_gas_velocity);
  kick_and_update_drag(/*kick=*/false);
  coupling_phases_ = {};  // the start is no step
}

CfdDem::~CfdDem() = default;

double CfdDem::seconds_coupling() const {
  return coupling_phases_.deposit + coupling_phases_.deposit_sums + coupling_phases_.gather;
}

int CfdDem::gas_threads() const { return splits_->gas_team.chosen(); }

double CfdDem::time() const { return static_cast<double>(gas_steps_) * s_.gas.dt; }

void CfdDem::step(int64_t gas_steps) {
  for (int64_t k = 0; k < gas_steps; ++k) {
    detail::LapTimer phase;
    if (s_.coupling != CouplingMode::Held) dem_->step(substeps_);
    sec_dem_ += phase.lap();
    deposit(exchange_);  // it times its own passes, as the gather does
    phase.lap();
    const int gas_threads = splits_->gas_team.threads(omp_get_max_threads());
    {
      const TeamSizeGuard team(gas_threads);
      last_report_ = gas_->step(exchange_);
    }
    ++gas_steps_;
    const double gas_seconds = phase.lap();
    splits_->gas_team.record(gas_threads, gas_seconds);
    sec_gas_ += gas_seconds;
    kick_and_update_drag(/*kick=*/s_.coupling == CouplingMode::TwoWay);
  }
}

// Per cell: phi, beta = sum W K / V_cell, S = sum W f_avg / V_cell with f_avg
// the particle's sub-step-averaged drag K (u_i - <v_i>).
//
// <v_i> is the mean of the half-step velocities v_0 .. v_{S-1} the drag saw
// in the S sub-steps. The positions moved by dt (v_1 + ... + v_S), so
// sum_{k<S} v_k = (x_S - x_0) / dt - v_S + v_0 = (x_S - c) / dt - v_S with
// c = x_0 - v_0 dt, which the coupling recorded at the start of the step
// (x_S - c by minimum image). Against an explicit running sum this costs the
// position round-off, about ulp(L) / (S dt) ~ 1e-12 m/s in <v_i> (the
// mixture-momentum test still holds to 1e-13 of the momentum scale), and
// saves the coupled DEM pass a read-modify-write stream per sub-step.
//
// The particles, in engine order, are cut into kDepositChunks fixed chunks;
// each chunk scatters into its own grid (no atomics, cache-resident), and the
// grids are then summed per cell in chunk order. The chunks do not depend on
// the thread count, so neither do the sums; more threads than chunks leave
// the extra threads idle in this loop. Each thread takes a contiguous run of
// chunks (then of z-layers for the sums, of particles for the gather), cut
// by the threads' measured speeds (balanced_split.hpp).
void CfdDem::deposit(GasExchange& ex) {
  detail::LapTimer phase;
  const CouplingArrays a = dem_->coupling_arrays();
  const GasGrid& g = s_.gas.grid;
  const int64_t cells = g.cells();
  const double inv_v = 1.0 / g.cell_volume();
  const bool feeds_gas = s_.coupling != CouplingMode::OneWay;
  const bool moving = s_.coupling != CouplingMode::Held;
  const double inv_sub = 1.0 / substeps_;
  const double inv_dt = 1.0 / s_.dem.dt;
  const Vec3 box = s_.dem.box, half_box = box * 0.5;
  place_.resize(static_cast<size_t>(a.n));  // kept for the gather after the gas step
  if (!feeds_gas) {
    const TrilinearKernel::Placer placer(g);
    for (int64_t i = 0; i < a.n; ++i) place_[i] = placer(a.position[i]);
    std::fill(ex.phi.begin(), ex.phi.end(), 0.0);
    std::fill(ex.beta.begin(), ex.beta.end(), 0.0);
    std::fill(ex.force.begin(), ex.force.end(), Vec3{});
    coupling_phases_.deposit += phase.lap();
    return;
  }
  const double phi_per_particle = vp_ * inv_v;
  const int64_t chunk = (a.n + kDepositChunks - 1) / kDepositChunks;
  const int64_t layer = int64_t{g.n[0]} * g.n[1];
  const int nz = g.n[2];
  const int layer_words = (nz + 63) / 64;
  // Zero when first sized; the sums below clear what the scatter wrote.
  chunk_grid_.resize(static_cast<size_t>(kDepositChunks * cells));
  chunk_layers_.assign(static_cast<size_t>(kDepositChunks * layer_words), 0);
  const TrilinearKernel::Placer placer(g);
  // Particles are in the engine's cell order (z slowest), so a chunk touches
  // only the z-layers of its slab: only those are summed (and cleared).
  detail::for_each_range(splits_->scatter, kDepositChunks, 1, [&](int64_t first_chunk, int64_t end_chunk) {
    for (int q = static_cast<int>(first_chunk); q < end_chunk; ++q) {
      DepositCell* grid = chunk_grid_.data() + q * cells;
      uint64_t* touched = chunk_layers_.data() + q * layer_words;
      const int64_t begin = std::min(a.n, q * chunk), end = std::min(a.n, (q + 1) * chunk);
      // The kernel places, kept for the gather after the gas step (the
      // positions do not change in between), and the chunk's z-layers marked
      // for the sums; then the deposit. The chunk grids start at zero (the
      // sums below clear them), so no clearing pass runs first. (One fused
      // pass for places and deposit measured slower: 0.97 against 0.93 of the
      // old coupling time.) The marks are a bit set on this thread's stack,
      // copied out once: a byte store may alias anything (the compiler would
      // reload every invariant after it), and the chunks' shared marks,
      // written per particle, made two threads fight over one cache line.
      uint64_t marks[kMaxLayerWords] = {};
      TrilinearKernel::Place* const place = place_.data();
      TrilinearKernel::place_all(placer, a.position + begin, end - begin, place + begin);
      for (int64_t i = begin; i < end; ++i) {
        const int lo_z = place[i].lo_z, hi_z = TrilinearKernel::hi_z(place[i]);
        marks[lo_z >> 6] |= uint64_t{1} << (lo_z & 63);
        marks[hi_z >> 6] |= uint64_t{1} << (hi_z & 63);
      }
      for (int64_t i = begin; i < end; ++i) {
        const double kv = a.drag_coefficient[i] * inv_v;
        Vec3 v_avg = a.velocity[i];
        if (moving) {
          Vec3 dx = a.position[i] - a.start_offset[i];
          // Minimum image by selects (no branches; the same values as
          // wrap_delta: d - L * 1, d - L * 0 and d - L * (-1) are exact).
          for (int d = 0; d < 3; ++d)
            dx[d] -= box[d] * static_cast<double>((dx[d] > half_box[d]) - (dx[d] < -half_box[d]));
          v_avg = (dx * inv_dt - a.velocity[i]) * inv_sub;
        }
        const Vec3 f = (a.drag_velocity[i] - v_avg) * kv;
        const DepositCell q_i = {phi_per_particle, kv, f.x, f.y, f.z, 0.0, 0.0, 0.0};
        TrilinearKernel::for_each_corner(place_[i], g, [&](int64_t c, double w) { grid[c] += q_i * w; });
      }
      std::copy(marks, marks + layer_words, touched);
    }
  });
  coupling_phases_.deposit += phase.lap();
  // The sums, in chunk order. Each chunk cell read is cleared in the same
  // pass, while its line is in cache: the chunk grids are all zero again for
  // the next deposit, which then writes into them without a clearing pass.
  detail::for_each_range(splits_->sums, nz, 1, [&](int64_t first_layer, int64_t end_layer) {
    for (int z = static_cast<int>(first_layer); z < end_layer; ++z) {
      DepositCell* touching[kDepositChunks];
      int count = 0;
      for (int q = 0; q < kDepositChunks; ++q)
        if (layer_touched(q, z)) touching[count++] = chunk_grid_.data() + q * cells + z * layer;
      for (int64_t in_layer = 0; in_layer < layer; ++in_layer) {
        DepositCell sum = {};
        for (int k = 0; k < count; ++k) {
          sum += touching[k][in_layer];
          touching[k][in_layer] = DepositCell{};
        }
        const int64_t c = z * layer + in_layer;
        ex.phi[c] = sum[0];
        ex.beta[c] = sum[1];
        ex.force[c] = Vec3{sum[2], sum[3], sum[4]};
      }
    }
  });
  coupling_phases_.deposit_sums += phase.lap();
}

void CfdDem::kick_and_update_drag(bool kick) {
  detail::LapTimer phase;
  // The law and the correction as template parameters: the drag pass then
  // has neither branch nor call inside its loop, and vectorizes.
  const bool corrected = s_.drag_correction > 0.0;
  with_drag_law(s_.drag, [&](auto law) {
    using Law = decltype(law);
    if (corrected) update_drag_coefficients<Law, true>(kick);
    else update_drag_coefficients<Law, false>(kick);
  });
  coupling_phases_.gather += phase.lap();
}

// Impulses of the finished gas step (pressure and the implicit drag
// correction), then the drag coefficient and gas velocity of the next one.
// Two passes: the kernel gather (irregular memory access), then |u - v| and
// the drag law alone over contiguous arrays, which the compiler vectorizes
// (the law has no branches and no libm calls, wetbed/fast_math.hpp). Cutting
// the passes into L1-sized blocks of particles, so that the scratch arrays
// never reach memory, measured no faster (0.94 against 0.93 of the old
// coupling time in alternating runs).
template <class Drag, bool Corrected>
void CfdDem::update_drag_coefficients(bool kick) {
  const CouplingArrays a = dem_->coupling_arrays();
  const GasGrid& g = s_.gas.grid;
  const auto& cells = gas_->cell_state();
  const GasProperties gp{s_.gas.rho_g, s_.gas.mu_g};
  const double dp = s_.dem.material.dp;
  const double dt = s_.gas.dt;
  const bool sees_phi = s_.coupling != CouplingMode::OneWay;
  const bool held = s_.coupling == CouplingMode::Held;
  const double inv_m = 1.0 / mass_;
  const double dt_particle = s_.dem.dt;
  // The drag correction K (u^{n+1} - u^n) is given back only when the gas
  // took it out (its implicit drag; without it the gas keeps that momentum).
  const double implicit_drag = s_.gas.implicit_drag ? 1.0 : 0.0;
  phi_at_.resize(static_cast<size_t>(a.n));
  for (auto& s : slip_at_) s.resize(static_cast<size_t>(a.n));
  double* const phi_at = phi_at_.data();
  double* const slip_x = slip_at_[0].data();
  double* const slip_y = slip_at_[1].data();
  double* const slip_z = slip_at_[2].data();
  // One range for both passes: no thread waits for another's particles.
  detail::for_each_range(splits_->gather, a.n, 16, [&](int64_t first, int64_t end) {
    for (int64_t i = first; i < end; ++i) {
      // The record's ten doubles in two vectors: per corner two vector
      // multiply-adds instead of ten scalar ones, each lane the same fused
      // w * value + sum, in the same corner order.
      CellLanes8 s0{};
      CellLanes2 s1{};
      TrilinearKernel::for_each_corner(place_[i], g, [&](int64_t c, double w) {
        CellLanes8 v0;
        CellLanes2 v1;
        std::memcpy(&v0, &cells[c].velocity, sizeof v0);
        std::memcpy(&v1, &cells[c].pressure_gradient.z, sizeof v1);
        s0 += v0 * w;
        s1 += v1 * w;
      });
      const Vec3 u{s0[0], s0[1], s0[2]}, du{s0[3], s0[4], s0[5]}, gradp{s0[6], s0[7], s1[0]};
      const double phi = s1[1];
      // The new velocity stays in registers: read back from a.velocity after
      // the store (the arrays may alias, as far as the compiler knows), its
      // upper half waited on the store buffer in every iteration.
      Vec3 v = a.velocity[i];
      // The multiply-adds here and in start_offset are written out: left to
      // the compiler, whether a lane was fused changed with unrelated edits
      // of this function (the y and z lanes of start_offset, vectorised as a
      // pair, were not fused, the x lane was), and with it the results' last
      // bits.
      if (kick && !held) {
        const double K = a.drag_coefficient[i] * implicit_drag, scale = dt * inv_m;
        for (int d = 0; d < 3; ++d) v[d] = std::fma(std::fma(-gradp[d], vp_, du[d] * K), scale, v[d]);
        a.velocity[i] = v;
      }
      phi_at[i] = sees_phi ? phi : 0.0;
      const Vec3 slip = u - v;
      slip_x[i] = slip.x;
      slip_y[i] = slip.y;
      slip_z[i] = slip.z;
      a.drag_velocity[i] = u;
      const Vec3 x = a.position[i];
      a.start_offset[i] = Vec3{std::fma(-v.x, dt_particle, x.x), std::fma(-v.y, dt_particle, x.y),
                               std::fma(-v.z, dt_particle, x.z)};
    }
    double* const K = a.drag_coefficient;
#pragma omp simd
    for (int64_t i = first; i < end; ++i) {
      // |u - v| here rather than in the gather: the square root vectorizes.
      const double slip = norm(Vec3{slip_x[i], slip_y[i], slip_z[i]});
      double k = Drag::coefficient(phi_at[i], slip, dp, gp);
      if constexpr (Corrected) k *= s_.drag_correction * dry_filtered_drag_correction(phi_at[i]);
      K[i] = k;
    }
  });
}

CoupledDiagnostics CfdDem::diagnostics() const {
  CoupledDiagnostics d;
  d.dem = dem_->diagnostics();
  const double n = static_cast<double>(dem_->particle_count());
  d.gas_favre = gas_->favre_velocity();
  d.gas_momentum = gas_->momentum();
  d.particle_momentum = dem_->stored_momentum();
  if (n > 0) {
    d.particle_mean = d.dem.momentum * (1.0 / (n * mass_));
    const double mean_v2 = 2.0 * d.dem.kinetic_energy / (n * mass_);
    d.granular_temperature = std::max(0.0, (mean_v2 - norm2(d.particle_mean)) / 3.0);
  }
  d.slip = d.gas_favre - d.particle_mean;
  return d;
}

StateBlobs CfdDem::save_state() const {
  StateBlobs b;
  for (auto& [name, bytes] : dem_->save_state().items) b.items.emplace_back("dem/" + name, bytes);
  for (auto& [name, bytes] : gas_->save_state().items) b.items.emplace_back("gas/" + name, bytes);
  b.put_value("gas_steps", gas_steps_);
  return b;
}

void CfdDem::load_state(const StateBlobs& b) {
  StateBlobs dem, gas;
  for (const auto& [name, bytes] : b.items) {
    if (name.rfind("dem/", 0) == 0) dem.items.emplace_back(name.substr(4), bytes);
    else if (name.rfind("gas/", 0) == 0) gas.items.emplace_back(name.substr(4), bytes);
  }
  dem_->load_state(dem);
  gas_->load_state(gas);
  gas_steps_ = b.get_value<int64_t>("gas_steps");
}

void CfdDem::refresh_coupling() {
  const CouplingArrays a = dem_->coupling_arrays();
  const TrilinearKernel::Placer placer(s_.gas.grid);
  place_.resize(static_cast<size_t>(a.n));
  for (int64_t i = 0; i < a.n; ++i) place_[i] = placer(a.position[i]);
  kick_and_update_drag(/*kick=*/false);
}

void CfdDem::load_particle_state(const StateBlobs& b, const Vec3& gas_velocity) {
  StateBlobs dem;
  for (const auto& [name, bytes] : b.items)
    if (name.rfind("dem/", 0) == 0) dem.items.emplace_back(name.substr(4), bytes);
  dem_->load_state(dem);
  gas_steps_ = b.get_value<int64_t>("gas_steps");
  GasExchange ex0;
  ex0.resize(s_.gas.grid.cells());
  deposit(ex0);
  gas_ = std::make_unique<GasSolver>(s_.gas, ex0.phi, gas_velocity);
  kick_and_update_drag(/*kick=*/false);  // places from the deposit
}

}  // namespace wetbed
