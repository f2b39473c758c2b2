#pragma once
// Tangential spring-dashpot with a Coulomb slider (Cundall & Strack 1979),
// docs/model.md section 2:
//   f^t = -kt t - gamma_t v^t                 if |f^t| < mu |f^n|
//   f^t = mu |f^n| f_trial/|f_trial|, f_trial = -kt t - gamma_t v^t,
//         t rescaled so that -kt t - gamma_t v^t = f^t              otherwise
// t is pair history: the tangential displacement of i relative to j.
#include <cmath>

#include "wetbed/core/vec3.hpp"

namespace wetbed {

struct CoulombTangentialContact {
  double kt;       // N/m
  double gamma_t;  // kg/s
  double mu;       // friction coefficient

  // Rotates the stored spring into the current tangent plane, keeping its
  // length (the pair may have rotated since the last step), then adds this
  // step's tangential displacement. spring in m, tangential_velocity in m/s.
  static void advance_spring(Vec3& spring, const Vec3& n, const Vec3& tangential_velocity, double dt) {
    const double len2_old = norm2(spring);
    if (len2_old > 0.0) {
      spring -= dot(spring, n) * n;
      const double len2_new = norm2(spring);
      if (len2_new > 0.0) spring *= std::sqrt(len2_old / len2_new);
    }
    spring += tangential_velocity * dt;
  }

  // Tangential force on i (N). normal_force_magnitude is |f^n| of the contact
  // alone: the bridge force never enters the Coulomb limit. Sliding (the
  // trial force over the limit) scales the whole trial force onto the limit,
  // keeping its direction, and leaves the spring that gives that force with
  // this step's damping, -kt t' - gamma_t v^t = s (-kt t - gamma_t v^t):
  //   t' = s t + (s - 1) (gamma_t / kt) v^t,   s = mu |f^n| / |trial|
  // (LAMMPS gran/hooke/history's rescale; docs/dem-model.md says why).
  Vec3 force(Vec3& spring, const Vec3& tangential_velocity, double normal_force_magnitude) const {
    const Vec3 trial = -kt * spring - gamma_t * tangential_velocity;
    const double limit = mu * normal_force_magnitude;
    const double trial2 = norm2(trial);
    if (trial2 <= limit * limit) return trial;
    const double scale = limit / std::sqrt(trial2);
    // kt = 0: the spring carries no force and is left as it is.
    if (kt > 0.0) spring = scale * spring + ((scale - 1.0) * gamma_t / kt) * tangential_velocity;
    return scale * trial;
  }
  double elastic_energy(const Vec3& spring) const { return 0.5 * kt * norm2(spring); }
};

}  // namespace wetbed
