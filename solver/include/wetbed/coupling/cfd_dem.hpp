#pragma once
// Two-way coupled CFD-DEM (docs/model.md section 3): the DEM engine sub-steps
// dt_p with the gas frozen, its drag re-evaluated every sub-step from the
// particle's current velocity; then the gas takes one dt_g step with the
// sub-step-averaged exchange.
//
// One macro step, and why it conserves the mixture momentum to round-off:
//  1. DEM sub-steps: each particle feels m g - V_p G + K_i (u_i - v_i) plus
//     contacts; K_i and u_i are frozen over the step. The mean of the
//     velocities the drag used follows from the displacement since the
//     recorded start of the step (cfd_dem.cpp, deposit).
//  2. Deposition at the end positions with the trilinear kernel: phi, the drag
//     coefficient per volume beta, and the averaged drag per volume S.
//  3. Gas step (GasSolver) with drag implicit through beta.
//  4. The particles receive, as impulses at the same positions, the pressure
//     force -V_p grad p' dt_g and K_i du_i dt_g, the counterpart of the gas's
//     implicit drag correction beta (u^{n+1} - u^n). Gas and particles then
//     exchange equal and opposite impulses term by term.
//  5. New K_i (drag law at the interpolated phi and current slip) and u_i.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/coupling/drag.hpp"
#include "wetbed/gas/gas.hpp"
#include "wetbed/coupling/interpolation_kernel.hpp"

namespace wetbed {

enum class CouplingMode {
  TwoWay,   // the gas feels the particles' volume and drag
  OneWay,   // the gas is not fed the particles (phi or drag); G = rho_g g
  Held,     // particles fixed in place at rest (homogeneous-suspension check)
};

struct CfdDemSettings {
  DemSettings dem;  // gravity is ignored: it comes from `gravity` and G
  GasSettings gas;  // mean_pressure_gradient is computed from the particles
  Vec3 gravity{0.0, -9.81, 0.0};
  DragLaw drag = DragLaw::Beetstra;
  CouplingMode coupling = CouplingMode::TwoWay;
  Vec3 initial_gas_velocity;  // m/s, uniform
  // Coarse-grid correction: 0 = none, otherwise the drag is multiplied by
  // drag_correction * H_dry(phi) (1 for dry-filtered, c_wet for wet-filtered;
  // dry_filtered_drag_correction, drag.hpp).
  double drag_correction = 0.0;
};

struct CoupledDiagnostics {
  DemDiagnostics dem;
  Vec3 gas_favre;      // Favre-averaged gas velocity, m/s
  Vec3 particle_mean;  // mean particle velocity, m/s
  Vec3 slip;           // gas_favre - particle_mean
  double granular_temperature = 0.0;  // (1/3) <|v - <v>|^2>, m^2/s^2
  Vec3 gas_momentum;                  // kg m/s
  Vec3 particle_momentum;             // stored (half-step) particle momentum, kg m/s
};

// Wall seconds of the coupling so far (this process), by pass; they add up
// to seconds_coupling().
struct CouplingPhaseSeconds {
  double deposit = 0.0;       // kernel places and the scatter of phi, beta and the drag into the chunk grids
  double deposit_sums = 0.0;  // the chunk grids summed per cell, in chunk order
  double gather = 0.0;        // the pressure and drag kicks, the interpolation and the drag law
};

class CfdDem {
 public:
  CfdDem(const CfdDemSettings& settings, const ParticleInit& init);
  ~CfdDem();

  // Advances n gas steps (n * substeps particle steps).
  void step(int64_t gas_steps = 1);

  double time() const;
  int64_t gas_steps() const { return gas_steps_; }
  int substeps() const { return substeps_; }
  DemEngine& dem() { return *dem_; }
  const DemEngine& dem() const { return *dem_; }
  GasSolver& gas() { return *gas_; }
  const GasSolver& gas() const { return *gas_; }
  const GasStepReport& last_gas_report() const { return last_report_; }
  CoupledDiagnostics diagnostics() const;
  double mean_pressure_gradient_y() const { return gas_->settings().mean_pressure_gradient.y; }
  // Seconds spent in the DEM sub-steps, the gas solve and the coupling.
  double seconds_dem() const { return sec_dem_; }
  double seconds_gas() const { return sec_gas_; }
  double seconds_coupling() const;  // the sum of coupling_phase_seconds()
  const CouplingPhaseSeconds& coupling_phase_seconds() const { return coupling_phases_; }
  // Threads the gas step runs on now: the team's, or one where that measured
  // faster (solver/src/core/team_size_tuner.hpp).
  int gas_threads() const;

  StateBlobs save_state() const;
  void load_state(const StateBlobs& state);
  // Branching a run (docs/model.md, "Branching a run"). After load_state of
  // a state saved with another dt_p or drag correction: the drag
  // coefficients, the gas velocity at the particles and the sub-step start
  // offsets again from the loaded gas, with this object's settings (for an
  // unchanged scene the values loaded, bit for bit).
  void refresh_coupling();
  // Loads the particles and step count of a state (its dem/ items and
  // gas_steps; its gas items are not read: they may be of another grid) and
  // starts the gas afresh from the particles on this object's grid, as the
  // constructor does: phi deposited by the kernel, the velocity uniform at
  // gas_velocity, p' = 0, no Adams-Bashforth history; then refresh_coupling.
  void load_particle_state(const StateBlobs& state, const Vec3& gas_velocity);

 private:
  void deposit(GasExchange& ex);
  void kick_and_update_drag(bool kick);
  template <class Drag, bool Corrected>
  void update_drag_coefficients(bool kick);

  CfdDemSettings s_;
  int substeps_ = 1;
  double vp_ = 0.0, mass_ = 0.0;
  std::unique_ptr<DemEngine> dem_;
  std::unique_ptr<GasSolver> gas_;
  GasStepReport last_report_;
  int64_t gas_steps_ = 0;
  // Per particle: the kernel place, from the deposit to the next gather.
  std::vector<TrilinearKernel::Place> place_;
  // Per particle, between the gather and the drag-law passes of a gas step:
  // interpolated phi and u - v (m/s) at its place.
  std::vector<double> phi_at_, slip_at_[3];
  // Deposition scratch.
  // Per cell: phi, beta, force x, y, z and three zero lanes, one aligned
  // 64-byte vector: a corner's deposit is one vector multiply-add into one
  // cache line instead of five scalar ones into a record straddling two.
  using DepositCell = double __attribute__((vector_size(64)));
  static constexpr int kDepositChunks = 8;
  std::vector<DepositCell> chunk_grid_;
  std::vector<uint64_t> chunk_layers_;  // per chunk, a bit set of the z-layers touched this step
  static constexpr int kMaxLayerWords = 65536 / 64;  // the constructor refuses more than 65535 layers
  bool layer_touched(int chunk, int z) const {
    const size_t words = static_cast<size_t>((s_.gas.grid.n[2] + 63) / 64);
    return (chunk_layers_[chunk * words + static_cast<size_t>(z >> 6)] >> (z & 63)) & 1;
  }
  GasExchange exchange_;
  // Per-thread ranges of the deposit, its sums and the gather
  // (solver/src/core/balanced_split.hpp).
  struct LoopSplits;
  std::unique_ptr<LoopSplits> splits_;
  double sec_dem_ = 0.0, sec_gas_ = 0.0;
  CouplingPhaseSeconds coupling_phases_;
};

// Sub-steps per gas step: dt_g / dt_p, which must be a whole number.
int substeps_for(double dt_gas, double dt_particle);

}  // namespace wetbed
