#pragma once
// Gas-particle drag laws (docs/model.md section 3), as small types so that the
// coupling loop can take the law as a template parameter. Each gives the
// drag coefficient K (kg/s) in f_d = K (u_g - v_p), finite at zero slip.
// A scene names its law (DragLaw); with_drag_law turns the name into the
// type, the one place where the laws are told apart.
#include <algorithm>
#include <cmath>
#include <numbers>
#include <optional>
#include <string_view>
#include <utility>

#include "wetbed/core/fast_math.hpp"

namespace wetbed {

struct GasProperties {
  double rho_g = 2.28;   // gas density, kg/m^3
  double mu_g = 2.5e-5;  // gas viscosity, Pa s
};

// Beetstra, van der Hoef & Kuipers (2007):
//   f_d = 3 pi mu_g dp (1-phi) (u_g - v_p) F(phi, Re),  Re = (1-phi) rho_g |u_g - v_p| dp / mu_g
struct BeetstraDrag {
  static constexpr const char* name = "beetstra";

  // The dimensionless drag F(phi, Re). At Re -> 0 the inertial term vanishes
  // (it goes as Re^0.657); it is dropped below Re = 1e-12 where the powers of
  // 0 would give inf * 0. Written without branches or libm calls so that the
  // drag loop vectorizes (wetbed/fast_math.hpp).
  [[gnu::always_inline]] static double F(double phi, double Re) {
    const double e = 1.0 - phi;
    const double stokes = 10.0 * phi / (e * e) + e * e * (1.0 + 1.5 * std::sqrt(phi));
    // The powers through one log and two exps:
    // Re^-0.343 and 10^(3 phi) Re^(-(1 + 4 phi)/2) = exp(3 phi ln 10 - (1 + 4 phi)/2 ln Re).
    const double re = fast::floor_at(Re, 1e-12);  // Re >= 0: a slip speed is a norm
    const double ln_re = fast::log(re);
    const double re_pow = fast::exp(-0.343 * ln_re);
    const double denominator_term = fast::exp(3.0 * phi * std::numbers::ln10 - 0.5 * (1.0 + 4.0 * phi) * ln_re);
    const double inertial =
        0.413 * re / (24.0 * e * e) * (1.0 / e + 3.0 * phi * e + 8.4 * re_pow) / (1.0 + denominator_term);
    // A product, not a branch: the compiler will not if-convert a branch
    // around the divisions above, and the loop would not vectorize.
    const double has_inertia = static_cast<double>(Re >= 1e-12);
    return stokes + has_inertia * inertial;
  }
  [[gnu::always_inline]] static double reynolds(double phi, double slip_speed, double dp, const GasProperties& gas) {
    return (1.0 - phi) * gas.rho_g * slip_speed * dp / gas.mu_g;
  }
  [[gnu::always_inline]] static double coefficient(double phi, double slip_speed, double dp, const GasProperties& gas) {
    return 3.0 * std::numbers::pi * gas.mu_g * dp * (1.0 - phi) * F(phi, reynolds(phi, slip_speed, dp, gas));
  }
};

// Wen & Yu (1966): f_d = (V_p/phi) beta (u_g - v_p),
//   beta = 0.75 C_d rho_g eps phi |u_g - v_p| eps^-2.65 / dp,
//   C_d = 24/Re (1 + 0.15 Re^0.687) for Re < 1000, else 0.44; Re = eps rho_g |u_g - v_p| dp / mu_g.
// C_d |u_g - v_p| is evaluated as 24 mu_g / (eps rho_g dp) (1 + 0.15 Re^0.687)
// below Re = 1000 so that zero slip gives the Stokes limit, not 0/0.
struct WenYuDrag {
  static constexpr const char* name = "wen-yu";

  [[gnu::always_inline]] static double reynolds(double phi, double slip_speed, double dp, const GasProperties& gas) {
    return (1.0 - phi) * gas.rho_g * slip_speed * dp / gas.mu_g;
  }
  [[gnu::always_inline]] static double coefficient(double phi, double slip_speed, double dp, const GasProperties& gas) {
    const double eps = 1.0 - phi;
    const double Re = reynolds(phi, slip_speed, dp, gas);
    // Both regimes evaluated, one selected (fast::select, fast::floor_at):
    // written with ?:, GCC made branches of them and the drag loop ran scalar.
    const double viscous = 24.0 * gas.mu_g / (eps * gas.rho_g * dp) * (1.0 + 0.15 * fast::pow(fast::floor_at(Re, 1e-300), 0.687));
    const double newton = 0.44 * slip_speed;
    const double cd_times_slip = fast::select(Re < 1000.0, viscous, newton);
    const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
    return vp * 0.75 * cd_times_slip * gas.rho_g * eps * fast::pow(eps, -2.65) / dp;
  }
};

enum class DragLaw { Beetstra, WenYu };

// Every law, in the order a scene's drag_law lists them (the first is its default).
inline constexpr DragLaw kDragLaws[] = {DragLaw::Beetstra, DragLaw::WenYu};

// f(BeetstraDrag{}) or f(WenYuDrag{}): the law's type for a law chosen at
// run time. The laws are stateless, so f takes the value only for its type
// (`[&](auto law) { return law.coefficient(...); }` or `decltype(law)`).
template <class F>
decltype(auto) with_drag_law(DragLaw law, F&& f) {
  switch (law) {
    case DragLaw::WenYu: return std::forward<F>(f)(WenYuDrag{});
    case DragLaw::Beetstra: break;
  }
  return std::forward<F>(f)(BeetstraDrag{});
}

// The law's name in scene files ("beetstra", "wen-yu").
inline const char* drag_law_name(DragLaw law) {
  return with_drag_law(law, [](auto drag) -> const char* { return decltype(drag)::name; });
}

// The law a scene file names; nullopt for a name that is none of them.
inline std::optional<DragLaw> drag_law_from_name(std::string_view name) {
  for (const DragLaw law : kDragLaws)
    if (name == drag_law_name(law)) return law;
  return std::nullopt;
}

// The study's dry filtered-drag correction for a 9.2 dp filter (docs/model.md
// section 4), H_dry = 1 - 1.2 phi - 6.6 phi^2 + 17 phi^3, fitted for phi in
// [0.05, 0.5]: below 0.05 the polynomial continues smoothly to H(0) = 1, above
// 0.5 phi is held at 0.5. A coarse-grid correction multiplies the law's drag
// by drag_correction * H_dry(phi) (CfdDemSettings).
inline double dry_filtered_drag_correction(double phi) {
  const double p = phi > 0.5 ? 0.5 : phi;
  return 1.0 - 1.2 * p - 6.6 * p * p + 17.0 * p * p * p;
}

// Slip speed at which the drag on one particle equals `force` (N), by
// bisection on the monotonic f_d(slip).
template <class Drag>
double slip_for_force(double force, double phi, double dp, const GasProperties& gas) {
  double lo = 0.0, hi = 1.0;
  while (Drag::coefficient(phi, hi, dp, gas) * hi < force) hi *= 2.0;
  for (int k = 0; k < 200; ++k) {
    const double mid = 0.5 * (lo + hi);
    (Drag::coefficient(phi, mid, dp, gas) * mid < force ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

// Single-particle terminal velocity: drag balances weight minus buoyancy.
template <class Drag>
double terminal_velocity(double dp, double rho_p, double g, const GasProperties& gas) {
  const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
  return slip_for_force<Drag>(vp * (rho_p - gas.rho_g) * g, 0.0, dp, gas);
}

// Homogeneous-suspension slip: with the mean pressure gradient G = rho_mix g
// each particle's drag balances V_p (rho_p - rho_mix) g. drag_factor: the
// particles feel drag_factor times the law's drag (a coarse-grid correction).
template <class Drag>
double homogeneous_slip(double phi, double dp, double rho_p, double g, const GasProperties& gas,
                        double drag_factor = 1.0) {
  const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
  const double rho_mix = phi * rho_p + (1.0 - phi) * gas.rho_g;
  return slip_for_force<Drag>(vp * (rho_p - rho_mix) * g / drag_factor, phi, dp, gas);
}

}  // namespace wetbed
