#pragma once
// Mikami et al. (1998) regression for the capillary force of a pendular
// liquid bridge between equal spheres, with the Lian et al. (1993) rupture
// distance (docs/model.md section 2):
//   |f_b| = pi r gamma ( exp(A h + B) + C ),  r = dp/2, h = surface gap / r
//   A = -1.1 V^-0.53
//   B = (-0.34 ln V - 0.96) theta^2 - 0.019 ln V + 0.48      ("study" reading)
//   C = 0.0042 ln V + 0.078                                  V = V_b / r^3
//   h_c = (1 + 0.5 theta) V^(1/3)
// The "public" reading uses the coefficients that public codes print,
// -0.148, -0.0082 and 0.0018: the study's numbers divided by ln 10 (its "ln"
// read as log10), rounded as published.
#include <algorithm>
#include <cmath>

namespace wetbed {

enum class MikamiCoefficients { Study, Public };

// Lian et al. (1993): rupture gap over particle radius.
inline double lian_rupture_gap(double volume_over_r3, double theta) {
  return (1.0 + 0.5 * theta) * std::cbrt(volume_over_r3);
}

struct MikamiBridgeLaw {
  double A = 0.0;
  double exp_B = 0.0;  // e^B, kept so the hot loop evaluates one exp
  double C = 0.0;
  double rupture_h = 0.0;  // h_c, rupture gap over radius

  static MikamiBridgeLaw from_volume(double volume_over_r3, double theta, MikamiCoefficients reading) {
    const double lnV = std::log(volume_over_r3);
    const bool study = reading == MikamiCoefficients::Study;
    const double b1 = study ? -0.34 : -0.148, b2 = study ? -0.019 : -0.0082, c1 = study ? 0.0042 : 0.0018;
    MikamiBridgeLaw law;
    law.A = -1.1 * std::pow(volume_over_r3, -0.53);
    const double B = (b1 * lnV - 0.96) * theta * theta + b2 * lnV + 0.48;
    law.exp_B = std::exp(B);
    law.C = c1 * lnV + 0.078;
    law.rupture_h = lian_rupture_gap(volume_over_r3, theta);
    return law;
  }
  // |f_b| / (pi r gamma); overlapping pairs (h <= 0) take the value at h = 0,
  // without the exp (e^0 = 1 exactly, so the same bits): in a developed wet
  // bed most bridges are between touching particles. A NaN gap still goes
  // through the exp and stays NaN.
  double force_over_pi_r_gamma(double h) const {
    if (h <= 0.0) return exp_B + C;
    return exp_B * std::exp(A * h) + C;
  }
};

}  // namespace wetbed
