#pragma once
// Willett et al. (2000), Langmuir 16, 9396: closed-form capillary force
// between two equal spheres (their simple approximation for small contact
// angles),
//   F = 2 pi R gamma cos(theta) / (1 + 2.1 S+ + 10 S+^2),  S+ = (S/2) sqrt(R / V_b)
// with S the surface gap. In the units of the Mikami law (h = S/R,
// V = V_b/R^3): S+ = h / (2 sqrt(V)) and F / (pi R gamma) = 2 cos(theta) / (...).
// Rupture: Lian et al. (1993), as for the Mikami law.
#include <algorithm>
#include <cmath>

#include "wetbed/dem/bridge_mikami.hpp"

namespace wetbed {

struct WillettBridgeLaw {
  double two_cos_theta = 2.0;
  double inv_two_sqrt_v = 0.0;  // 1 / (2 sqrt(V)), V = V_b / R^3
  double rupture_h = 0.0;

  static WillettBridgeLaw from_volume(double volume_over_r3, double theta, MikamiCoefficients /*unused*/) {
    WillettBridgeLaw law;
    law.two_cos_theta = 2.0 * std::cos(theta);
    law.inv_two_sqrt_v = 0.5 / std::sqrt(volume_over_r3);
    law.rupture_h = lian_rupture_gap(volume_over_r3, theta);
    return law;
  }
  double force_over_pi_r_gamma(double h) const {
    const double s = std::max(h, 0.0) * inv_two_sqrt_v;
    return two_cos_theta / (1.0 + 2.1 * s + 10.0 * s * s);
  }
};

}  // namespace wetbed
