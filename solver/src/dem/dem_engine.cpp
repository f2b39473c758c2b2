// Picks the compiled DEM variant for a scene's physics (docs/model.md section 5:
// the hot loops contain only the physics the scene uses).
#include <cmath>
#include <numbers>

#include "dem/dem_system.hpp"

namespace wetbed {
namespace {

template <bool Friction, class Cohesion>
std::unique_ptr<DemEngine> build(const DemSettings& s, const ParticleInit& init, Cohesion c, double rupture_h,
                                 bool coupled) {
  if (coupled) return std::make_unique<detail::DemSystem<Friction, Cohesion, true>>(s, init, c, rupture_h);
  return std::make_unique<detail::DemSystem<Friction, Cohesion, false>>(s, init, c, rupture_h);
}

template <class Cohesion>
std::unique_ptr<DemEngine> with_friction(const DemSettings& s, const ParticleInit& init, Cohesion c,
                                         double rupture_h, bool coupled) {
  const bool friction = s.friction && s.material.mu_pp > 0.0 && (s.material.kt > 0.0 || s.material.gamma_t > 0.0);
  if (friction) return build<true>(s, init, c, rupture_h, coupled);
  return build<false>(s, init, c, rupture_h, coupled);
}

template <class Law>
std::unique_ptr<DemEngine> with_law(const DemSettings& s, const ParticleInit& init, bool coupled) {
  const LiquidSettings& l = s.liquid;
  const double r = s.material.radius();
  const double pi_r_gamma = std::numbers::pi * r * l.surface_tension;
  if (l.model == LiquidModel::ConstantVolume) {
    ConstantVolumeBridge<Law> c;
    // V = V_b / r^3 = 4 pi Lambda / 3 for V_b = Lambda V_p.
    c.law = Law::from_volume(4.0 * std::numbers::pi * l.Lambda / 3.0, l.theta, l.reading);
    c.pi_r_gamma = pi_r_gamma;
    return with_friction(s, init, c, c.law.rupture_h, coupled);
  }
  LiquidTransferBridge<Law> c;
  c.pi_r_gamma = pi_r_gamma;
  c.r3 = r * r * r;
  c.theta = l.theta;
  c.reading = l.reading;
  c.min_volume = 1e-9 * s.material.volume();
  return with_friction(s, init, c, 0.0, coupled);
}

}  // namespace

std::unique_ptr<DemEngine> make_dem_engine(const DemSettings& s, const ParticleInit& init, bool coupled) {
  if (!s.liquid.wet) return with_friction(s, init, DryCohesion{}, 0.0, coupled);
  if (s.liquid.law == BridgeLaw::Mikami) return with_law<MikamiBridgeLaw>(s, init, coupled);
  return with_law<WillettBridgeLaw>(s, init, coupled);
}

}  // namespace wetbed
