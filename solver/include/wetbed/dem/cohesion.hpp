#pragma once
// Cohesion policies for the DEM pair kernel, chosen at compile time so that a
// dry scene compiles no bridge code and a constant-volume scene no liquid
// bookkeeping (docs/model.md section 5). Each policy says how a bridge forms and
// which force law it uses; the kernel does the rest.
#include <cmath>
#include <limits>

#include "wetbed/dem/bridge_mikami.hpp"
#include "wetbed/dem/bridge_willett.hpp"

namespace wetbed {

struct Empty {};

struct DryCohesion {
  static constexpr bool wet = false;
  static constexpr bool transfers_liquid = false;
  using PairData = Empty;
};

// Constant liquid bridge volume (CLBV): every bridge holds V_b = Lambda V_p,
// so all bridges share one law and the pair history is a single flag.
template <class Law>
struct ConstantVolumeBridge {
  static constexpr bool wet = true;
  static constexpr bool transfers_liquid = false;
  using PairData = Empty;

  Law law;
  double pi_r_gamma = 0.0;  // pi r gamma, N

  bool form(PairData&, double, double, double&, double&) const { return true; }
  const Law& law_of(const PairData&) const { return law; }
};

// Liquid transfer (LT), the study's Appendix A after Shi & McCarthy (2008):
// on contact each particle gives the fraction 0.5 (1 - sqrt(3)/2) of its free
// liquid to the bridge, so V_b = 0.5 (V_f,i + V_f,j)(1 - sqrt(3)/2); on
// rupture each particle takes back V_b / 2 (an exact binary halving, so the
// total is conserved to round-off). Each bridge keeps its own law.
template <class Law>
struct LiquidTransferBridge {
  static constexpr bool wet = true;
  static constexpr bool transfers_liquid = true;
  static constexpr double share = 0.5 * (1.0 - 0.86602540378443864676);  // 0.5 (1 - sqrt(3)/2)

  struct PairData {
    Law law;
    double volume = 0.0;  // bridge liquid, m^3
  };

  double pi_r_gamma = 0.0;
  double r3 = 0.0;  // r^3, m^3
  double theta = 0.0;
  MikamiCoefficients reading = MikamiCoefficients::Study;
  // Bridges below this volume (m^3) are not formed: the regression has no
  // meaning as V -> 0 (ln V diverges). Set to 1e-9 V_p.
  double min_volume = 0.0;

  bool form(PairData& d, double free_a, double free_b, double& give_a, double& give_b) const {
    give_a = share * free_a;
    give_b = share * free_b;
    const double v = give_a + give_b;
    if (!(v >= min_volume)) {
      give_a = give_b = 0.0;
      return false;
    }
    d.volume = v;
    d.law = Law::from_volume(v / r3, theta, reading);
    return true;
  }
  const Law& law_of(const PairData& d) const { return d.law; }
};

}  // namespace wetbed
