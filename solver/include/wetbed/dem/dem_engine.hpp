#pragma once
// The DEM engine: equal spheres in a fully periodic box, linear
// spring-dashpot contacts, optional Coulomb friction, optional capillary
// bridges (docs/model.md section 2). The physics is chosen at construction and
// compiled into the pair kernel; this interface hides which variant runs.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "wetbed/dem/bridge_mikami.hpp"
#include "wetbed/dem/material.hpp"
#include "wetbed/io/state_blobs.hpp"
#include "wetbed/core/vec3.hpp"

namespace wetbed {

enum class BridgeLaw { Mikami, Willett };
enum class LiquidModel { ConstantVolume, Transfer };

struct LiquidSettings {
  bool wet = false;
  double surface_tension = 0.0;  // gamma, N/m
  double Lambda = 0.0;           // bridge (CLBV) or initial free (LT) liquid over V_p
  double theta = 0.0;            // contact angle, rad
  BridgeLaw law = BridgeLaw::Mikami;
  MikamiCoefficients reading = MikamiCoefficients::Study;
  LiquidModel model = LiquidModel::ConstantVolume;
};

struct DemSettings {
  Vec3 box{0.008, 0.032, 0.008};  // periodic box lengths, m
  Material material;
  Vec3 gravity{0.0, 0.0, 0.0};  // m/s^2
  double dt = 1e-6;             // particle time step, s
  double skin = 0.25 * 1.45e-4; // Verlet skin, m
  bool friction = true;
  LiquidSettings liquid;
};

struct ParticleInit {
  std::vector<Vec3> position;          // m, inside [0, L)
  std::vector<Vec3> velocity;          // m/s
  std::vector<Vec3> angular_velocity;  // rad/s; empty = at rest
};

struct DemDiagnostics {
  double kinetic_energy = 0.0;     // translational, J
  double rotational_energy = 0.0;  // J
  double elastic_energy = 0.0;     // springs of open contacts, J
  Vec3 momentum;                   // kg m/s
  double momentum_scale = 0.0;     // sum m |v|, kg m/s (for relative checks)
  int64_t contacts = 0;            // pairs in contact
  int64_t bridges = 0;             // liquid bridges
  int64_t interacting_pairs = 0;   // pairs in contact or bridged or both, each pair once
  double max_overlap = 0.0;        // m
  double liquid_free = 0.0;        // m^3 on particles (LT) or 0
  double liquid_bridges = 0.0;     // m^3 in bridges
};

// Particle data in id order (ids are 0..N-1, the order of ParticleInit).
struct ParticleSnapshot {
  std::vector<Vec3> position;
  std::vector<Vec3> velocity;          // synchronised to the current time
  std::vector<Vec3> angular_velocity;  // synchronised to the current time
  std::vector<double> free_liquid;     // LT only
};

struct BridgePair {
  int64_t a, b;  // particle ids, a < b
  double volume;  // m^3
};

// Per-particle arrays the gas coupling reads and writes, in the engine's
// internal (cell-sorted) order. Valid until the next step(); the order changes
// at neighbour rebuilds.
struct CouplingArrays {
  int64_t n = 0;
  const Vec3* position = nullptr;      // m
  const int32_t* id = nullptr;         // particle id of each internal index
  Vec3* velocity = nullptr;            // half-step velocity, m/s; impulses are added here
  Vec3* drag_velocity = nullptr;       // gas velocity at the particle, m/s
  double* drag_coefficient = nullptr;  // K in f_d = K (u - v), kg/s
  // x_0 - v_0 dt_p (m) from the position x_0 (wrapped) and half-step
  // velocity v_0 at the start of the current gas step, which the coupling
  // sets after its kick: with it the displacement gives the sum of the
  // velocities the drag saw (cfd_dem.cpp, deposit). One array instead of
  // x_0 and v_0: the coupling streams 24 bytes less per particle each way.
  Vec3* start_offset = nullptr;
};

class DemEngine {
 public:
  virtual ~DemEngine() = default;
  // Advances n particle steps. Throws SolverError on NaN/Inf.
  virtual void step(int64_t n) = 0;
  virtual double time() const = 0;
  virtual int64_t steps_done() const = 0;
  virtual int64_t particle_count() const = 0;
  virtual DemDiagnostics diagnostics() const = 0;
  virtual ParticleSnapshot snapshot() const = 0;
  virtual std::vector<BridgePair> bridge_list() const = 0;
  // Position and synchronised velocity of one particle (by id).
  virtual Vec3 position_of(int64_t id) const = 0;
  virtual Vec3 velocity_of(int64_t id) const = 0;
  virtual Vec3 angular_velocity_of(int64_t id) const = 0;
  // Total pair force (N, gravity excluded) on one particle at the current state.
  virtual Vec3 force_of(int64_t id) const = 0;
  virtual int64_t neighbor_rebuilds() const = 0;
  // Particle steps taken in quiet flight (docs/dem-model.md): steps of
  // particles out of reach of any pair force, taken without the pair pass.
  virtual int64_t quiet_particle_steps() const = 0;
  // Test and benchmark hook: quiet flight on (the default) or off. The
  // results are the same bits either way.
  virtual void set_quiet_flight(bool on) = 0;
  // Test and benchmark hook: how the pair pass evaluates the pair law
  // (docs/dem-model.md, "Pair lanes"). The results are the same bits in
  // every mode; liquid transfer always takes one pair at a time.
  enum class PairMode {
    Auto,            // lanes where pairs are dense (the default)
    Lanes,           // always lanes
    OnePairAtATime,  // never lanes
  };
  virtual void set_pair_mode(PairMode mode) = 0;
  // The fraction of the particles each thread took in the last step: cut by
  // the threads' measured speeds (wetbed/load_balance.hpp), so uneven
  // fractions mean uneven cores. Empty before the first step.
  virtual std::vector<double> thread_shares() const = 0;
  virtual double cutoff() const = 0;
  // "dry", "dry-frictionless", "wet-clbv-mikami", ... : the compiled variant.
  virtual std::string variant() const = 0;
  // Test hook: overwrite one particle's velocity (by id). Used to check that
  // a poisoned value stops the run with the particle and step named.
  virtual void set_velocity(int64_t id, const Vec3& v) = 0;

  // True for the variants compiled with the gas drag term.
  virtual bool coupled() const = 0;
  // Throws SolverError for an uncoupled variant.
  virtual CouplingArrays coupling_arrays() = 0;
  // Sum of m v over the stored (half-step) velocities: the momentum the
  // integrator carries, which the coupling conserves exactly with the gas.
  virtual Vec3 stored_momentum() const = 0;

  // The whole internal state, bytes as they are, for checkpoints.
  virtual StateBlobs save_state() const = 0;
  // Restores a state saved by the same variant with the same particle count.
  virtual void load_state(const StateBlobs& state) = 0;
};

// Builds the engine variant matching the settings. Throws SceneError when the
// box cannot hold the interaction cut-off (minimum image needs L >= 2 r_c).
// `coupled` compiles in the gas drag term (CouplingArrays).
std::unique_ptr<DemEngine> make_dem_engine(const DemSettings& settings, const ParticleInit& init,
                                           bool coupled = false);

}  // namespace wetbed
