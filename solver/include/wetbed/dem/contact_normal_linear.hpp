#pragma once
// Linear spring-dashpot normal contact (docs/model.md section 2):
//   f^n_ij = -kn delta_ij n_ij - gamma_n v^n_ij
// with n_ij the unit vector from i to j and v_ij the velocity of i's contact
// point relative to j's.
#include "wetbed/core/vec3.hpp"

namespace wetbed {

struct LinearNormalContact {
  double kn;       // N/m
  double gamma_n;  // kg/s

  // Signed normal force magnitude on i along -n_ij (positive = repulsive).
  // overlap in m, normal_speed = v_ij . n_ij in m/s (positive = approaching).
  double repulsion(double overlap, double normal_speed) const {
    return kn * overlap + gamma_n * normal_speed;
  }
  double elastic_energy(double overlap) const { return 0.5 * kn * overlap * overlap; }
};

}  // namespace wetbed
