// CFD-DEM coupling: see cfd_dem.hpp for the macro step and its conservation.
#include "wetbed/cfd_dem.hpp"

#include <chrono>
#include <cstddef>
#include <cstring>
#include <type_traits>
#include <cmath>
#include <numbers>
#include <sstream>

#include "dem_system.hpp"  // deterministic_sum
#include "wetbed/errors.hpp"

namespace wetbed {

using detail::deterministic_sum;

// GasCellState's ten doubles (velocity, velocity_change, pressure_gradient,
// phi, in that order and unpadded) as 4 + 4 + 2 lanes for the gather.
using CellLanes4 = double __attribute__((vector_size(32)));
using CellLanes2 = double __attribute__((vector_size(16)));
static_assert(sizeof(GasCellState) == 10 * sizeof(double) && std::is_standard_layout_v<GasCellState>);
static_assert(offsetof(GasCellState, velocity_change) == 3 * sizeof(double) &&
              offsetof(GasCellState, pressure_gradient) == 6 * sizeof(double) &&
              offsetof(GasCellState, phi) == 9 * sizeof(double));


namespace {
using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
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

CfdDem::CfdDem(const CfdDemSettings& settings, const ParticleInit& init) : s_(settings) {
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
}

CfdDem::~CfdDem() = default;

double CfdDem::time() const { return static_cast<double>(gas_steps_) * s_.gas.dt; }

double CfdDem::terminal_velocity() const {
  const GasProperties gp{s_.gas.rho_g, s_.gas.mu_g};
  const Material& m = s_.dem.material;
  const double g = norm(s_.gravity);
  return s_.drag == DragLaw::Beetstra ? wetbed::terminal_velocity<BeetstraDrag>(m.dp, m.rho_p, g, gp)
                                      : wetbed::terminal_velocity<WenYuDrag>(m.dp, m.rho_p, g, gp);
}

void CfdDem::step(int64_t gas_steps) {
  for (int64_t k = 0; k < gas_steps; ++k) {
    auto t0 = Clock::now();
    if (s_.coupling != CouplingMode::Held) dem_->step(substeps_);
    sec_dem_ += seconds_since(t0);

    t0 = Clock::now();
    deposit(exchange_);
    sec_coupling_ += seconds_since(t0);

    t0 = Clock::now();
    last_report_ = gas_->step(exchange_);
    ++gas_steps_;
    sec_gas_ += seconds_since(t0);

    t0 = Clock::now();
    kick_and_update_drag(/*kick=*/s_.coupling == CouplingMode::TwoWay);
    sec_coupling_ += seconds_since(t0);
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
// the extra threads idle in this loop.
void CfdDem::deposit(GasExchange& ex) {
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
    return;
  }
  const double phi_per_particle = vp_ * inv_v;
  const int64_t chunk = (a.n + kDepositChunks - 1) / kDepositChunks;
  const int64_t layer = int64_t{g.n[0]} * g.n[1];
  const int nz = g.n[2];
  const int layer_words = (nz + 63) / 64;
  chunk_grid_.resize(static_cast<size_t>(kDepositChunks * cells));
  chunk_layers_.assign(static_cast<size_t>(kDepositChunks * layer_words), 0);
  const TrilinearKernel::Placer placer(g);
  // Particles are in the engine's cell order (z slowest), so a chunk touches
  // only the z-layers of its slab: only those are cleared and summed.
#pragma omp parallel for schedule(static, 1)
  for (int q = 0; q < kDepositChunks; ++q) {
    DepositCell* grid = chunk_grid_.data() + q * cells;
    uint64_t* touched = chunk_layers_.data() + q * layer_words;
    const int64_t begin = q * chunk, end = std::min(a.n, (q + 1) * chunk);
    // The kernel places, kept for the gather after the gas step (the
    // positions do not change in between). The chunk's layers are marked in
    // a bit set on this thread's stack and copied out once: a byte store may
    // alias anything (the compiler would reload every invariant after it),
    // and the chunks' shared marks, written per particle, made two threads
    // fight over one cache line.
    uint64_t marks[kMaxLayerWords] = {};
    TrilinearKernel::Place* const place = place_.data();
    const Vec3* const position = a.position;
    for (int64_t i = begin; i < end; ++i) {
      const TrilinearKernel::Place p = placer(position[i]);
      const int lo_z = p.lo_z, hi_z = TrilinearKernel::hi_z(p);
      marks[lo_z >> 6] |= uint64_t{1} << (lo_z & 63);
      marks[hi_z >> 6] |= uint64_t{1} << (hi_z & 63);
      place[i] = p;
    }
    std::copy(marks, marks + layer_words, touched);
    for (int z = 0; z < nz; ++z)
      if (layer_touched(q, z)) std::fill(grid + z * layer, grid + (z + 1) * layer, DepositCell{});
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
      TrilinearKernel::for_each_corner(place_[i], g, [&](int64_t c, double w) {
        DepositCell& d = grid[c];
        d.phi += w * phi_per_particle;
        d.beta += w * kv;
        d.force += f * w;
      });
    }
  }
#pragma omp parallel for schedule(static) collapse(2)
  for (int z = 0; z < nz; ++z)
    for (int64_t in_layer = 0; in_layer < layer; ++in_layer) {
      const int64_t c = z * layer + in_layer;
      DepositCell sum;
      for (int q = 0; q < kDepositChunks; ++q) {
        if (!layer_touched(q, z)) continue;
        const DepositCell& d = chunk_grid_[q * cells + c];
        sum.phi += d.phi;
        sum.beta += d.beta;
        sum.force += d.force;
      }
      ex.phi[c] = sum.phi;
      ex.beta[c] = sum.beta;
      ex.force[c] = sum.force;
    }
}

void CfdDem::kick_and_update_drag(bool kick) {
  const bool corrected = s_.drag_correction > 0.0;
  if (s_.drag == DragLaw::Beetstra) {
    if (corrected) update_drag_coefficients<BeetstraDrag, true>(kick);
    else update_drag_coefficients<BeetstraDrag, false>(kick);
  } else {
    if (corrected) update_drag_coefficients<WenYuDrag, true>(kick);
    else update_drag_coefficients<WenYuDrag, false>(kick);
  }
}

// Impulses of the finished gas step (pressure and the implicit drag
// correction), then the drag coefficient and gas velocity of the next one.
// Two passes: the kernel gather (irregular memory access), then |u - v| and
// the drag law alone over contiguous arrays, which the compiler vectorizes
// (the law has no branches and no libm calls, wetbed/fast_math.hpp).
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
  phi_at_.resize(static_cast<size_t>(a.n));
  for (auto& s : slip_at_) s.resize(static_cast<size_t>(a.n));
  double* const phi_at = phi_at_.data();
  double* const slip_x = slip_at_[0].data();
  double* const slip_y = slip_at_[1].data();
  double* const slip_z = slip_at_[2].data();
#pragma omp parallel
  {
#pragma omp for schedule(static)
    for (int64_t i = 0; i < a.n; ++i) {
      // The record's ten doubles in three short vectors: per corner three
      // vector multiply-adds instead of ten scalar ones, each lane the same
      // fused w * value + sum as before, in the same corner order.
      CellLanes4 s0{}, s1{};
      CellLanes2 s2{};
      TrilinearKernel::for_each_corner(place_[i], g, [&](int64_t c, double w) {
        CellLanes4 v0, v1;
        CellLanes2 v2;
        std::memcpy(&v0, &cells[c].velocity, sizeof v0);
        std::memcpy(&v1, &cells[c].velocity_change.y, sizeof v1);
        std::memcpy(&v2, &cells[c].pressure_gradient.z, sizeof v2);
        s0 += v0 * w;
        s1 += v1 * w;
        s2 += v2 * w;
      });
      const Vec3 u{s0[0], s0[1], s0[2]}, du{s0[3], s1[0], s1[1]}, gradp{s1[2], s1[3], s2[0]};
      const double phi = s2[1];
      if (kick && !held) a.velocity[i] += (du * a.drag_coefficient[i] - gradp * vp_) * (dt * inv_m);
      phi_at[i] = sees_phi ? phi : 0.0;
      const Vec3 slip = u - a.velocity[i];
      slip_x[i] = slip.x;
      slip_y[i] = slip.y;
      slip_z[i] = slip.z;
      a.drag_velocity[i] = u;
      a.start_offset[i] = a.position[i] - a.velocity[i] * dt_particle;
    }
    // The same static partition as above, so no thread waits for another's particles.
    double* const K = a.drag_coefficient;
#pragma omp for simd schedule(static)
    for (int64_t i = 0; i < a.n; ++i) {
      // |u - v| here rather than in the gather: the square root vectorizes.
      const double slip = norm(Vec3{slip_x[i], slip_y[i], slip_z[i]});
      double k = Drag::coefficient(phi_at[i], slip, dp, gp);
      if constexpr (Corrected) k *= s_.drag_correction * dry_filtered_drag_correction(phi_at[i]);
      K[i] = k;
    }
  }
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

}  // namespace wetbed
