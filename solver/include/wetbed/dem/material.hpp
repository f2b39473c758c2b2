#pragma once
// Particle material and contact parameters (docs/model.md section 2, Table 1).
#include <cmath>
#include <numbers>

namespace wetbed {

struct Material {
  double dp = 1.45e-4;       // particle diameter, m
  double rho_p = 1600.0;     // particle density, kg/m^3
  double kn = 2.05;          // normal spring constant, kg/s^2 (N/m)
  double gamma_n = 3.43e-6;  // normal damping, kg/s
  double kt = 0.586;         // tangential spring constant, kg/s^2
  double gamma_t = 3.43e-6;  // tangential damping, kg/s
  double mu_pp = 0.5;        // particle-particle friction coefficient

  double radius() const { return 0.5 * dp; }
  double volume() const { return std::numbers::pi / 6.0 * dp * dp * dp; }
  double mass() const { return rho_p * volume(); }
  // Solid sphere: I = m dp^2 / 10.
  double inertia() const { return 0.1 * mass() * dp * dp; }
};

// Duration of a head-on linear spring-dashpot contact between two equal
// spheres (reduced mass m/2): t_c = pi / sqrt(kn/m_eff - (gamma_n / (2 m_eff))^2).
// Returns +inf when the contact is over-damped.
inline double collision_time(const Material& m) {
  const double m_eff = 0.5 * m.mass();
  const double zeta = m.gamma_n / (2.0 * m_eff);
  const double omega2 = m.kn / m_eff - zeta * zeta;
  return omega2 > 0.0 ? std::numbers::pi / std::sqrt(omega2) : INFINITY;
}

// Normal restitution of the same contact: e = exp(-zeta t_c).
inline double restitution_coefficient(const Material& m) {
  const double m_eff = 0.5 * m.mass();
  const double zeta = m.gamma_n / (2.0 * m_eff);
  return std::exp(-zeta * collision_time(m));
}

}  // namespace wetbed
