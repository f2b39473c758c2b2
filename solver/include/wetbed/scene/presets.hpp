#pragma once
// Initial particle states of the scene presets.
#include <cstdint>

#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/scene/scene.hpp"

namespace wetbed {

// Deterministic generator (splitmix64 seeding a xoshiro256** stream) so that
// initial states are the same on every platform and standard library.
class Random {
 public:
  explicit Random(uint64_t seed);
  uint64_t next();
  double uniform();  // [0, 1)
  double normal();   // standard normal (Box-Muller)

 private:
  uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// N = round(phi V_box / V_p).
int64_t particle_count_for(double phi, const Vec3& box, double dp);

// Random non-overlapping positions (random sequential addition on a cell
// grid). Throws SceneError when the packing is too dense to place them.
std::vector<Vec3> random_positions(int64_t n, const Vec3& box, double dp, Random& rng);

// Lattice sites (simple cubic, or face-centred cubic when simple cubic sites
// would be closer than dp), a random subset when there are more sites than
// particles, each jittered without overlap: for phi where random insertion
// cannot reach.
std::vector<Vec3> jittered_lattice(int64_t n, const Vec3& box, double dp, Random& rng);

// Gaussian velocities with the given rms per component and zero mean.
std::vector<Vec3> random_velocities(int64_t n, double rms, Random& rng);

ParticleInit initial_state(const Scene& scene);

}  // namespace wetbed
