// docs/verification.md, DEM table: binary collisions (dry, oblique, wet) and the
// periodic boundary.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <numbers>

#include "wetbed/dem/bridge_mikami.hpp"
#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/io/state_blobs.hpp"

using namespace wetbed;

namespace {

RunResult collide(std::map<std::string, SceneValue> v) { return run_scene(make_scene(Preset::BinaryCollision, v)); }

double gamma_bo25() { return 25.0 * 1.45e-4 * 1.45e-4 * 1600.0 * 9.81 / 6.0; }

// Table 1 particles, wet CLBV at Bo 25 / Lambda 0.015, in a 3 mm periodic cube.
DemSettings wet_settings() {
  DemSettings s;
  s.box = {0.003, 0.003, 0.003};
  s.liquid.wet = true;
  s.liquid.surface_tension = gamma_bo25();
  s.liquid.Lambda = 0.015;
  return s;
}

}  // namespace

TEST(DryCollision, HeadOnRestitutionAndContactTime) {
  const RunResult r = collide({{"normal_speed", 0.1}});
  EXPECT_EQ(r.summary.number("captured"), 0);
  EXPECT_NEAR(r.summary.number("restitution"), 0.900, 0.005);
  EXPECT_NEAR(r.summary.number("contact_time_s"), 7.85e-5, 0.02 * 7.85e-5);
  // Head-on and frictional: no tangential motion or spin appears.
  EXPECT_NEAR(r.final_state.velocity[0].y, 0.0, 1e-15);
  EXPECT_NEAR(r.final_state.angular_velocity[0].z, 0.0, 1e-9);
}

TEST(DryCollision, RestitutionIndependentOfImpactSpeed) {
  // The linear spring-dashpot has a speed-independent restitution.
  const double e1 = collide({{"normal_speed", 0.02}}).summary.number("restitution");
  const double e2 = collide({{"normal_speed", 1.0}}).summary.number("restitution");
  EXPECT_NEAR(e1, e2, 2e-3);
}

namespace {
// Steps a dry frictional pair through one collision and integrates, from the
// engine's own forces, the normal and tangential parts of the force on
// particle 0 about the current contact normal.
struct ContactRecord {
  double normal_impulse = 0.0;      // integral of |f^n| dt, N s
  double tangential_impulse = 0.0;  // |integral of f^t dt|, N s
  double max_ratio = 0.0;           // max |f^t| / (mu |f^n|) over the contact
  double min_ratio = 1e300;         // min of the same
  double torque_impulse_z = 0.0;    // integral of r (n x f^t)_z dt, r = dp/2 the lever arm
  double spin_change_a = 0.0, spin_change_b = 0.0;  // rad/s about z
  int contact_steps = 0;
};

ContactRecord oblique(double vn, double vt, double spin) {
  DemSettings s;
  s.box = {0.003, 0.003, 0.003};
  const double dp = s.material.dp;
  ParticleInit init;
  init.position = {Vec3{0.0015 - 0.505 * dp, 0.0015, 0.0015}, Vec3{0.0015 + 0.505 * dp, 0.0015, 0.0015}};
  init.velocity = {Vec3{0.5 * vn, 0.5 * vt, 0}, Vec3{-0.5 * vn, -0.5 * vt, 0}};
  init.angular_velocity = {Vec3{0, 0, spin}, Vec3{0, 0, spin}};
  auto e = make_dem_engine(s, init);
  ContactRecord c;
  const double w0a = e->angular_velocity_of(0).z, w0b = e->angular_velocity_of(1).z;
  const double mu = s.material.mu_pp;
  for (int k = 0; k < 400; ++k) {
    const Vec3 d = e->position_of(1) - e->position_of(0);
    const double dist = norm(d);
    const Vec3 n = d * (1.0 / dist);
    const Vec3 f = e->force_of(0);
    const double fn = dot(f, n);
    const Vec3 ft = f - fn * n;
    if (dist < dp) {
      ++c.contact_steps;
      c.normal_impulse += std::abs(fn) * s.dt;
      c.tangential_impulse += ft.y * s.dt;  // f^t stays along y up to the tiny rotation of n
      const double ratio = norm(ft) / (mu * std::abs(fn));
      c.max_ratio = std::max(c.max_ratio, ratio);
      c.min_ratio = std::min(c.min_ratio, ratio);
      c.torque_impulse_z += 0.5 * dp * cross(n, ft).z * s.dt;
    }
    e->step(1);
  }
  c.tangential_impulse = std::abs(c.tangential_impulse);
  c.spin_change_a = e->angular_velocity_of(0).z - w0a;
  c.spin_change_b = e->angular_velocity_of(1).z - w0b;
  return c;
}
}  // namespace

TEST(ObliqueCollision, SlidingFollowsTheCoulombLimit) {
  // Surface speed from spin (the centres approach head-on, so the contact
  // normal stays along x): relative tangential speed 2 r w = 1 m/s, far more
  // than the 3.5 mu (1 + e) vn = 0.33 m/s that friction can take out, so the
  // contact slides from the first step to the last.
  const double r = 0.5 * 1.45e-4;
  const ContactRecord c = oblique(0.1, 0.0, 0.5 / r);
  ASSERT_GT(c.contact_steps, 50);
  EXPECT_NEAR(c.max_ratio, 1.0, 1e-9);
  EXPECT_NEAR(c.min_ratio, 1.0, 1e-9);
  EXPECT_NEAR(c.tangential_impulse, 0.5 * c.normal_impulse, 1e-3 * c.normal_impulse);
}

TEST(ObliqueCollision, StickingStaysBelowTheLimit) {
  // A slow sliding speed: the spring holds the contact below the limit for
  // part of it; the tangential force never exceeds mu |f^n|.
  const ContactRecord c = oblique(0.1, 0.01, 0.0);
  ASSERT_GT(c.contact_steps, 50);
  EXPECT_LE(c.max_ratio, 1.0 + 1e-9);
  EXPECT_LT(c.min_ratio, 0.9);
  EXPECT_LE(c.tangential_impulse, 0.5 * c.normal_impulse);
  EXPECT_GT(c.tangential_impulse, 0.0);
}

TEST(ObliqueCollision, SpinConsistentWithTangentialImpulse) {
  const double r = 0.5 * 1.45e-4;
  const double I = Material{}.inertia();
  for (auto [vt, spin] : {std::pair{0.01, 0.0}, std::pair{0.05, 0.0}, std::pair{0.0, 0.5 / r}}) {
    const ContactRecord c = oblique(0.1, vt, spin);
    // Leapfrog: the spin change is exactly the sum of torque kicks.
    EXPECT_NEAR(c.spin_change_a, c.torque_impulse_z / I, 1e-9 * std::abs(c.torque_impulse_z / I)) << vt;
    EXPECT_DOUBLE_EQ(c.spin_change_a, c.spin_change_b) << "equal spheres get the same spin";
    // And the torque is r x the tangential impulse (r = dp/2; 2 % for the
    // turn of n, which the y-only impulse leaves out).
    EXPECT_NEAR(std::abs(c.spin_change_a), r * c.tangential_impulse / I, 0.02 * r * c.tangential_impulse / I) << vt;
  }
}

// The spin an oblique impact leaves (normal 0.1 m/s, tangential 0.01 to
// 0.3 m/s: sticking, partly sliding, sliding), against LAMMPS 29 Sep 2021
// pair gran/hooke/history from the same start (scripts/bench/oblique-spin.sh).
// wetbed has its slider and its lever arm (the radius), so the spins agree
// to a few 1e-6; the spring kept at kt |t| = mu |f^n| along t (the law before
// 2026-12-22) left 1089.6 rad/s at 0.1 m/s, LAMMPS's slider with a lever arm
// of dist/2 857.9 (LIGGGHTS 3.8, which has that lever and its own slider: 867.0).
TEST(ObliqueCollision, SpinMatchesLammpsGranHookeHistory) {
  const std::pair<double, double> lammps[] = {
      {0.01, -85.38275928}, {0.05, -428.9268364}, {0.1, -852.7940558}, {0.3, -1151.219174}};
  for (auto [vt, spin] : lammps) {
    const RunResult r = collide({{"normal_speed", 0.1}, {"tangential_speed", vt}});
    EXPECT_NEAR(r.final_state.angular_velocity[0].z, spin, 1e-4 * std::abs(spin)) << vt;
    EXPECT_EQ(r.final_state.angular_velocity[1].z, r.final_state.angular_velocity[0].z) << vt;
  }
}

TEST(ObliqueCollision, ZeroRelativeTangentialVelocityIsFinite) {
  // Spinning particles whose surface speeds cancel the sliding: v_t = 0 at contact.
  const RunResult r = collide({{"normal_speed", 0.1}, {"spin_a", Vec3{0, 0, 100.0}}, {"spin_b", Vec3{0, 0, -100.0}}});
  for (const auto& v : r.final_state.velocity) EXPECT_TRUE(all_finite(v));
  for (const auto& w : r.final_state.angular_velocity) EXPECT_TRUE(all_finite(w));
}

TEST(WetCollision, ForceAtContactIsPiRGammaTimesExpBPlusC) {
  DemSettings s = wet_settings();
  s.material.gamma_n = 0.0;  // the leapfrog's half-step velocity would add a damping force
  ParticleInit init;
  const double dp = s.material.dp;
  // Touching (overlap 1e-12 dp): the bridge forms at once; the contact spring
  // force kn * 1.45e-16 m is 1e-9 of the bridge force.
  init.position = {Vec3{0.001, 0.0015, 0.0015}, Vec3{0.001 + dp * (1 - 1e-12), 0.0015, 0.0015}};
  init.velocity = {Vec3{}, Vec3{}};
  auto e = make_dem_engine(s, init);
  const double r = 0.5 * dp;
  // Mikami at contact, study reading, Lambda 0.015, theta 0: V = 4 pi Lambda / 3 = 0.06283185307,
  // e^B + C with B = -0.019 ln V + 0.48, C = 0.0042 ln V + 0.078: 1.703318776 + 0.0663773689
  // (tests/test_force_laws.cpp, Mikami.StudyCoefficientsLambda0015).
  const double expected = std::numbers::pi * r * s.liquid.surface_tension * 1.76969614513736;
  EXPECT_NEAR(e->force_of(0).x, expected, 1e-8 * expected);  // pulled towards +x, its partner
  EXPECT_NEAR(e->force_of(1).x, -expected, 1e-8 * expected);
  EXPECT_EQ(e->diagnostics().bridges, 1);
}

TEST(WetCollision, BridgeRupturesAtTheLianGapNotBefore) {
  const DemSettings s = wet_settings();
  const double dp = s.material.dp, r = 0.5 * dp;
  // Lian rupture gap over r at theta 0: V^(1/3), V = 4 pi 0.015 / 3 (Lambda 0.015).
  const double h_c = 0.39755140207189854;
  ParticleInit init;
  init.position = {Vec3{0.001, 0.0015, 0.0015}, Vec3{0.001 + dp * (1 - 1e-9), 0.0015, 0.0015}};
  init.velocity = {Vec3{-0.5, 0, 0}, Vec3{0.5, 0, 0}};  // separating fast enough to escape
  auto e = make_dem_engine(s, init);
  ASSERT_EQ(e->diagnostics().bridges, 1);
  bool ruptured = false;
  double last_bridged_h = 0.0;
  for (int k = 0; k < 400 && !ruptured; ++k) {
    e->step(1);
    const double h = (norm(e->position_of(1) - e->position_of(0)) - dp) / r;
    if (e->diagnostics().bridges == 1) {
      EXPECT_LE(h, h_c) << "bridge still there beyond h_c";
      last_bridged_h = h;
    } else {
      EXPECT_GT(h, h_c) << "bridge ruptured before h_c";
      ruptured = true;
    }
  }
  EXPECT_TRUE(ruptured);
  EXPECT_GT(last_bridged_h, 0.95 * h_c);  // it held until just before the rupture gap
}

TEST(WetCollision, SlowImpactCapturedFastImpactSeparates) {
  const std::map<std::string, SceneValue> wet = {{"Bo", 25.0}, {"Lambda", 0.015}};
  auto slow = wet;
  slow["normal_speed"] = 0.01;
  auto fast = wet;
  fast["normal_speed"] = 1.0;
  const RunResult rs = collide(slow), rf = collide(fast);
  EXPECT_EQ(rs.summary.number("captured"), 1);
  EXPECT_EQ(rs.timeseries.bridges.back(), 1);
  EXPECT_EQ(rf.summary.number("captured"), 0);
  EXPECT_EQ(rf.summary.text_or("stop_reason", ""), "separated");
  // The bridge dissipates energy on the way out: below the dry restitution.
  EXPECT_GT(rf.summary.number("restitution"), 0.0);
  EXPECT_LT(rf.summary.number("restitution"), 0.9);
}

TEST(WetCollision, WillettAndLiquidTransferVariantsRun) {
  for (const char* law : {"mikami", "willett"}) {
    for (const char* model : {"clbv", "lt"}) {
      const RunResult r = collide({{"Bo", 25.0}, {"Lambda", 0.015}, {"normal_speed", 0.01},
                                   {"bridge_law", std::string(law)}, {"liquid_model", std::string(model)}});
      EXPECT_EQ(r.summary.number("captured"), 1) << law << " " << model;
    }
  }
}

// The Willett law inside the engine, not only as a formula: a bridged pair
// pulled apart (no damping, no contact) feels pi r gamma 2 / (1 + 2.1 S+ +
// 10 S+^2), S+ = h / (2 sqrt(V)), at the gap its positions give.
TEST(WetCollision, WillettForceInTheEngineAtAKnownGap) {
  DemSettings s = wet_settings();
  s.liquid.law = BridgeLaw::Willett;
  s.material.gamma_n = 0.0;
  const double dp = s.material.dp, r = 0.5 * dp;
  ParticleInit init;
  init.position = {Vec3{0.001, 0.0015, 0.0015}, Vec3{0.001 + dp * (1 - 1e-9), 0.0015, 0.0015}};
  init.velocity = {Vec3{-0.05, 0, 0}, Vec3{0.05, 0, 0}};
  auto e = make_dem_engine(s, init);
  const double V = 4.0 * std::numbers::pi * 0.015 / 3.0;  // V_b / r^3 for Lambda 0.015
  int checked = 0;
  for (int k = 0; k < 120; ++k) {
    e->step(1);
    const double h = (norm(e->position_of(1) - e->position_of(0)) - dp) / r;
    if (h < 0.02) continue;  // still touching, or too close for a clean gap
    ASSERT_EQ(e->diagnostics().bridges, 1) << "h = " << h;
    const double splus = h / (2.0 * std::sqrt(V));
    const double expected = std::numbers::pi * r * s.liquid.surface_tension * 2.0 / (1.0 + 2.1 * splus + 10.0 * splus * splus);
    EXPECT_NEAR(e->force_of(0).x, expected, 1e-9 * expected) << "h = " << h;
    EXPECT_NEAR(e->force_of(1).x, -expected, 1e-9 * expected) << "h = " << h;
    ++checked;
  }
  EXPECT_GT(checked, 20);
  // And it is not the Mikami force at that gap (a law switch that fell back
  // to the default would pass the check above only by coincidence).
  const double h = (norm(e->position_of(1) - e->position_of(0)) - dp) / r;
  const MikamiBridgeLaw mikami = MikamiBridgeLaw::from_volume(V, 0.0, MikamiCoefficients::Study);
  const double mikami_force = std::numbers::pi * r * s.liquid.surface_tension * mikami.force_over_pi_r_gamma(h);
  EXPECT_GT(std::fabs(e->force_of(0).x - mikami_force), 0.01 * mikami_force);
}

// Liquid transfer (docs/model.md section 2): on contact each partner gives
// 0.5 (1 - sqrt(3)/2) of its free liquid, so V_b = (V_i + V_j)(1 - sqrt(3)/2) / 2;
// at rupture each takes back half the bridge. Unequal free liquids, so a
// wrong split at either event would show.
TEST(WetCollision, LiquidTransferSplitsAtFormationAndRupture) {
  DemSettings s = wet_settings();
  s.liquid.model = LiquidModel::Transfer;
  const double dp = s.material.dp;
  ParticleInit init;
  init.position = {Vec3{0.001, 0.0015, 0.0015}, Vec3{0.001 + dp * (1 - 1e-9), 0.0015, 0.0015}};
  init.velocity = {Vec3{-0.5, 0, 0}, Vec3{0.5, 0, 0}};  // fast enough to break the bridge
  auto e = make_dem_engine(s, init);
  const double vp = s.material.volume();
  const double Va = 0.02 * vp, Vb = 0.005 * vp;
  StateBlobs state = e->save_state();
  std::vector<int32_t> id;
  std::vector<double> free_liquid;
  state.get("id", id);
  state.get("free_liquid", free_liquid);
  for (size_t i = 0; i < id.size(); ++i) free_liquid[i] = id[i] == 0 ? Va : Vb;
  for (auto& [name, bytes] : state.items)
    if (name == "free_liquid") std::memcpy(bytes.data(), free_liquid.data(), bytes.size());
  e->load_state(state);

  const double share = 0.5 * (1.0 - std::sqrt(3.0) / 2.0);
  e->step(1);
  ASSERT_EQ(e->diagnostics().bridges, 1);
  const std::vector<BridgePair> bridges = e->bridge_list();
  ASSERT_EQ(bridges.size(), 1u);
  EXPECT_NEAR(bridges[0].volume, (Va + Vb) * (1.0 - std::sqrt(3.0) / 2.0) / 2.0, 1e-14 * vp);
  ParticleSnapshot snap = e->snapshot();
  EXPECT_NEAR(snap.free_liquid[0], (1.0 - share) * Va, 1e-14 * vp);
  EXPECT_NEAR(snap.free_liquid[1], (1.0 - share) * Vb, 1e-14 * vp);
  int k = 0;
  while (e->diagnostics().bridges == 1 && k++ < 400) e->step(1);
  ASSERT_EQ(e->diagnostics().bridges, 0) << "the bridge should have ruptured";
  snap = e->snapshot();
  const double half_bridge = 0.5 * share * (Va + Vb);
  EXPECT_NEAR(snap.free_liquid[0], (1.0 - share) * Va + half_bridge, 1e-14 * vp);
  EXPECT_NEAR(snap.free_liquid[1], (1.0 - share) * Vb + half_bridge, 1e-14 * vp);
  EXPECT_NEAR(snap.free_liquid[0] + snap.free_liquid[1], Va + Vb, 1e-14 * vp);
}

namespace {
// Two particles approaching along x at the given centre (positions wrapped).
std::unique_ptr<DemEngine> pair_at(double cx, bool wet) {
  DemSettings s = wet_settings();
  s.liquid.wet = wet;
  const double dp = s.material.dp;
  ParticleInit init;
  init.position = {Vec3{cx - 0.51 * dp, 0.0015, 0.0015}, Vec3{cx + 0.51 * dp, 0.0015, 0.0015}};
  for (auto& p : init.position) p.x = p.x < 0 ? p.x + s.box.x : p.x;
  init.velocity = {Vec3{0.05, 0.02, 0}, Vec3{-0.05, -0.02, 0}};
  s.skin = 0.01 * dp;  // frequent rebuilds during the contact
  return make_dem_engine(s, init);
}
}  // namespace

TEST(PeriodicBoundary, PairAcrossTheFaceMovesLikeThePairInside) {
  for (bool wet : {false, true}) {
    auto inside = pair_at(0.0015, wet);
    auto across = pair_at(0.0, wet);  // straddles x = 0 = L
    for (int k = 0; k < 300; ++k) {
      inside->step(1);
      across->step(1);
      Vec3 d_in = inside->position_of(1) - inside->position_of(0);
      Vec3 d_ac = across->position_of(1) - across->position_of(0);
      d_ac.x -= 0.003 * std::nearbyint(d_ac.x / 0.003);
      ASSERT_NEAR(d_in.x, d_ac.x, 1e-15) << "step " << k;
      ASSERT_NEAR(d_in.y, d_ac.y, 1e-15);
      for (int id = 0; id < 2; ++id) {
        ASSERT_NEAR(inside->velocity_of(id).x, across->velocity_of(id).x, 1e-12);
        ASSERT_NEAR(inside->velocity_of(id).y, across->velocity_of(id).y, 1e-12);
        ASSERT_NEAR(inside->angular_velocity_of(id).z, across->angular_velocity_of(id).z, 1e-6);
      }
    }
    EXPECT_EQ(inside->diagnostics().bridges, across->diagnostics().bridges);
  }
}

TEST(PairHistory, SurvivesNeighbourRebuildsAndResorting) {
  // The same oblique wet collision with a skin that forces a rebuild every
  // few steps and with one so wide that none happens: with two particles the
  // summation order is the same, so the trajectories must agree bitwise,
  // tangential spring and bridge included.
  const auto run = [](double skin_over_dp) {
    return collide({{"normal_speed", 0.05}, {"tangential_speed", 0.02}, {"Bo", 25.0}, {"Lambda", 0.015},
                    {"neighbor_skin_over_dp", skin_over_dp}, {"t_end", 0.001}});
  };
  const RunResult few = run(1.5), many = run(0.005);
  EXPECT_GT(many.summary.number("neighbor_rebuilds"), 20 * few.summary.number("neighbor_rebuilds"));
  for (int id = 0; id < 2; ++id) {
    EXPECT_EQ(few.final_state.velocity[id].x, many.final_state.velocity[id].x);
    EXPECT_EQ(few.final_state.velocity[id].y, many.final_state.velocity[id].y);
    EXPECT_EQ(few.final_state.angular_velocity[id].z, many.final_state.angular_velocity[id].z);
  }
  EXPECT_EQ(few.timeseries.bridges.back(), many.timeseries.bridges.back());
}

// Making a scene checks its time step (scene.hpp): a scene in hand can be run.
TEST(TimeStep, RefusedAboveATenthOfTheCollisionTimeWithTheLimit) {
  const std::string expected =
      "scene key 'dt_p' = 1e-06 s is above the stability limit: the collision time is 7.841e-06 s, so dt_p must "
      "be <= t_c / 10 = 7.841e-07 s (set allow_large_dt = true to run anyway)";
  try {
    make_scene(Preset::BinaryCollision, {{"kn", 205.0}});
    FAIL() << "dt_p = 1e-6 s must be refused with kn x 100";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.what(), expected);  // t_c / 10 with gamma_n unchanged
  }
  // The same message from a scene file: not prefixed by its name.
  try {
    parse_scene("preset = \"binary-collision\"\nkn = 205.0\n", "stiff.toml");
    FAIL() << "dt_p = 1e-6 s must be refused with kn x 100";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.what(), expected);
  }
  // Accepted with the time step chosen from the collision time, or overridden.
  EXPECT_NO_THROW(make_scene(Preset::BinaryCollision, {{"kn", 205.0}, {"dt_p", 1e-7}}));
  EXPECT_NO_THROW(make_scene(Preset::BinaryCollision, {{"kn", 205.0}, {"allow_large_dt", true}}));
}

TEST(TimeStep, StiffContactRunsWithTheSmallerStep) {
  const RunResult r = collide({{"kn", 205.0}, {"gamma_n", 3.43e-5}, {"dt_p", 1e-7}, {"normal_speed", 0.1}});
  // kn x100 and gamma_n x10 keep zeta t_c and so the restitution.
  EXPECT_NEAR(r.summary.number("restitution"), 0.900, 0.005);
  EXPECT_NEAR(r.summary.number("contact_time_s"), 7.845e-6, 0.02 * 7.845e-6);
}

// Without friction the spins are not integrated, but they are still the
// given particles' own after the cell sort reorders the particles (the
// engine's first rebuild puts them in cell order, here the reverse of
// theirs).
TEST(Frictionless, SpinsStayWithTheirParticlesThroughTheCellSort) {
  DemSettings s;
  s.box = {0.003, 0.003, 0.003};
  s.friction = false;
  ParticleInit init;
  for (int k = 0; k < 6; ++k) {
    init.position.push_back(Vec3{0.0025 - 0.0004 * k, 0.0025 - 0.0004 * k, 0.0025 - 0.0004 * k});
    init.velocity.push_back(Vec3{});
    init.angular_velocity.push_back(Vec3{1.0 + k, -2.0 * k, 0.5 * k});
  }
  auto e = make_dem_engine(s, init);
  e->step(10);
  const ParticleSnapshot snap = e->snapshot();
  for (int64_t id = 0; id < 6; ++id) {
    EXPECT_EQ(e->angular_velocity_of(id), init.angular_velocity[id]) << "particle " << id;
    EXPECT_EQ(snap.angular_velocity[id], init.angular_velocity[id]) << "particle " << id;
  }
}

// Two centres given at the same point (duplicated input): pushed apart along
// y, never NaN (docs/model.md section 6: overlapping starts run finite).
TEST(CoincidentCentres, ArePushedApartWithoutNaN) {
  DemSettings s;
  s.box = {0.003, 0.003, 0.003};
  ParticleInit init;
  init.position = {Vec3{0.0015, 0.0015, 0.0015}, Vec3{0.0015, 0.0015, 0.0015}};
  init.velocity = {Vec3{}, Vec3{}};
  auto e = make_dem_engine(s, init);
  e->step(20);
  const Vec3 a = e->position_of(0), b = e->position_of(1);
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE(std::isfinite(a[k]) && std::isfinite(b[k]));
  }
  EXPECT_EQ(a.x, b.x);
  EXPECT_EQ(a.z, b.z);
  EXPECT_GT(std::abs(b.y - a.y), 1e-9) << "not pushed apart";
}

// A damaged checkpoint of the right variant and particle count stops the
// load with a message naming the item, before any array is used.
TEST(EngineState, ADamagedCheckpointIsRefusedNamingTheItem) {
  DemSettings s;
  s.box = {0.003, 0.003, 0.003};
  ParticleInit init;
  for (int k = 0; k < 4; ++k) {
    init.position.push_back(Vec3{0.0005 + 0.0006 * k, 0.0015, 0.0015});
    init.velocity.push_back(Vec3{0.01 * k, 0.0, 0.0});
  }
  auto e = make_dem_engine(s, init);
  e->step(5);
  const StateBlobs good = e->save_state();
  const auto damaged = [&](const std::string& item, const auto& change) {
    StateBlobs b = good;
    for (auto& [name, bytes] : b.items)
      if (name == item) change(bytes);
    auto fresh = make_dem_engine(s, init);
    try {
      fresh->load_state(b);
      ADD_FAILURE() << "loaded a checkpoint with a damaged '" << item << "'";
    } catch (const SolverError& err) {
      EXPECT_NE(std::string(err.what()).find("'" + item + "'"), std::string::npos) << err.what();
    }
  };
  damaged("x", [](std::vector<unsigned char>& bytes) { bytes.resize(bytes.size() - sizeof(Vec3)); });
  damaged("flags", [](std::vector<unsigned char>& bytes) { bytes.push_back(0); });
  damaged("id", [](std::vector<unsigned char>& bytes) { std::fill(bytes.begin(), bytes.end(), 0); });
  // The undamaged one loads and goes on exactly as the original.
  auto copy = make_dem_engine(s, init);
  copy->load_state(good);
  copy->step(5);
  e->step(5);
  for (int64_t id = 0; id < 4; ++id) EXPECT_EQ(copy->position_of(id), e->position_of(id));
}
