// Golden values of the force laws (computed from docs/model.md's formulas and
// Table 1 in double precision with Python 3, math.log/exp and ** for the
// powers; the inputs and intermediate values are given at each test) and
// the contact-law building blocks.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "wetbed/dem/bridge_mikami.hpp"
#include "wetbed/dem/bridge_willett.hpp"
#include "wetbed/dem/contact_tangential_coulomb.hpp"
#include "wetbed/dem/material.hpp"

using namespace wetbed;

// m = rho_p pi dp^3 / 6 = 1600 pi (1.45e-4)^3 / 6 = 2.5540101076134e-9 kg; head-on contact,
// m_eff = m/2, zeta = gamma_n / (2 m_eff): t_c = pi / sqrt(kn/m_eff - zeta^2) = 7.8453686762e-5 s
// (kn 2.05, gamma_n 3.43e-6), e = exp(-zeta t_c) = 0.8999984764.
TEST(Material, Table1DerivedFigures) {
  const Material m;
  EXPECT_NEAR(m.mass(), 2.5540101076e-9, 1e-18);
  EXPECT_NEAR(collision_time(m), 7.8453686762e-05, 1e-13);
  EXPECT_NEAR(restitution_coefficient(m), 0.89999848, 1e-8);
}

TEST(Material, OverdampedContactHasNoCollisionTime) {
  Material m;
  m.gamma_n = 1.0;
  EXPECT_TRUE(std::isinf(collision_time(m)));
}

// Mikami (study reading): V = 4 pi Lambda / 3, A = -1.1 V^-0.53, B = (-0.34 ln V - 0.96)
// theta^2 - 0.019 ln V + 0.48, C = 0.0042 ln V + 0.078, f/(pi r gamma) = exp(A h + B) + C,
// h_c = (1 + 0.5 theta) V^(1/3). Lambda 0.015, theta 0: V = 0.06283185307, e^B = 1.703318776,
// C = 0.0663773689, so e^B + C = 1.76969614513736 at contact; at h = 0.2, e^(0.2 A + B) + C.
TEST(Mikami, StudyCoefficientsLambda0015) {
  const double V = 4.0 * std::numbers::pi * 0.015 / 3.0;
  const auto law = MikamiBridgeLaw::from_volume(V, 0.0, MikamiCoefficients::Study);
  EXPECT_NEAR(law.A, -4.768231746728876, 1e-12);
  EXPECT_NEAR(std::log(law.exp_B), 0.5325785692719962, 1e-12);
  EXPECT_NEAR(law.C, 0.06637736889776927, 1e-14);
  EXPECT_NEAR(law.rupture_h, 0.39755140207189854, 1e-14);
  // At contact and overlapping: e^B + C.
  EXPECT_NEAR(law.force_over_pi_r_gamma(0.0), 1.76969614513736, 1e-12);
  EXPECT_NEAR(law.force_over_pi_r_gamma(-0.1), 1.76969614513736, 1e-12);
  EXPECT_NEAR(law.force_over_pi_r_gamma(0.2), 0.7227229816451785, 1e-12);
}

// Lambda 0.0015, theta 0: V = 0.006283185307, A = -16.15687462, e^B = 1.779491565,
// C = 0.05670651151, h_c = V^(1/3) = 0.1845270149.
TEST(Mikami, StudyCoefficientsLambda00015) {
  const double V = 4.0 * std::numbers::pi * 0.0015 / 3.0;
  const auto law = MikamiBridgeLaw::from_volume(V, 0.0, MikamiCoefficients::Study);
  EXPECT_NEAR(law.force_over_pi_r_gamma(0.0), 1.8361980768231243, 1e-12);
  EXPECT_NEAR(law.force_over_pi_r_gamma(0.2), 0.12700202940724364, 1e-12);
  EXPECT_NEAR(law.rupture_h, 0.18452701486440287, 1e-14);
}

// Public reading, Lambda 0.015, theta 0: B = -0.0082 ln V + 0.48 = 0.5026918036,
// C = 0.0018 ln V + 0.078 = 0.07301887238; e^B + C = 1.653165283 + 0.07301887238.
TEST(Mikami, PublicReadingIsLog10OfTheStudy) {
  const double V = 4.0 * std::numbers::pi * 0.015 / 3.0;
  const auto pub = MikamiBridgeLaw::from_volume(V, 0.0, MikamiCoefficients::Public);
  EXPECT_NEAR(pub.force_over_pi_r_gamma(0.0), 1.726184155425473, 1e-12);
  const auto study = MikamiBridgeLaw::from_volume(V, 0.0, MikamiCoefficients::Study);
  EXPECT_GT(study.force_over_pi_r_gamma(0.0), pub.force_over_pi_r_gamma(0.0));
  // Same A and rupture gap: only B and C differ.
  EXPECT_DOUBLE_EQ(pub.A, study.A);
  EXPECT_DOUBLE_EQ(pub.rupture_h, study.rupture_h);
}

// Lambda 0.015, theta 0.5 rad: B = (-0.34 ln V - 0.96) 0.25 - 0.019 ln V + 0.48 = 0.5277984844,
// h_c = 1.25 V^(1/3) = 0.4969392526, e^B + C = 1.695196197 + 0.0663773689.
TEST(Mikami, ContactAngleEntersBAndRuptureGap) {
  const double V = 4.0 * std::numbers::pi * 0.015 / 3.0;
  const auto law = MikamiBridgeLaw::from_volume(V, 0.5, MikamiCoefficients::Study);
  EXPECT_NEAR(std::log(law.exp_B), 0.5277984844361896, 1e-12);
  EXPECT_NEAR(law.rupture_h, 0.49693925258987315, 1e-14);
  EXPECT_NEAR(law.force_over_pi_r_gamma(0.0), 1.7615735656602107, 1e-12);
}

// Willett, Lambda 0.015, theta 0: F/(pi R gamma) = 2 cos(theta) / (1 + 2.1 S+ + 10 S+^2),
// S+ = h / (2 sqrt(V)) = 0.3989422804 at h = 0.2; h_c as for Mikami (Lian).
TEST(Willett, ClosedFormEqualSpheres) {
  const double V = 4.0 * std::numbers::pi * 0.015 / 3.0;
  const auto law = WillettBridgeLaw::from_volume(V, 0.0, MikamiCoefficients::Study);
  EXPECT_DOUBLE_EQ(law.force_over_pi_r_gamma(0.0), 2.0);  // 2 pi R gamma at contact
  EXPECT_NEAR(law.force_over_pi_r_gamma(0.2), 0.5832046021359906, 1e-12);
  EXPECT_NEAR(law.rupture_h, 0.39755140207189854, 1e-14);
}

TEST(Coulomb, StickingBelowTheLimit) {
  const CoulombTangentialContact c{0.586, 3.43e-6, 0.5};
  Vec3 spring{1e-7, 0, 0};
  const Vec3 f = c.force(spring, Vec3{}, 1.0);
  EXPECT_DOUBLE_EQ(f.x, -0.586e-7);
  EXPECT_DOUBLE_EQ(spring.x, 1e-7);
}

// Sliding, the LAMMPS gran/hooke/history rescale (docs/dem-model.md): the
// whole trial force -kt t - gamma_t v^t goes onto the limit mu |f^n| along its
// own direction, and the spring becomes t' = s t + (s - 1) (gamma_t / kt) v^t,
// s = limit / |trial|. Hand-computed: t = (1e-3, 0, 0) m, v^t = (0.01, 0, 0) m/s,
// |f^n| = 1e-4 N: trial = -5.860343e-4 N, limit 5e-5 N, s = 0.08531923814015664
TEST(Coulomb, SlidingCapsAndRescalesTheSpring) {
  const CoulombTangentialContact c{0.586, 3.43e-6, 0.5};
  Vec3 spring{1e-3, 0, 0};
  const double fn = 1e-4;
  const Vec3 f = c.force(spring, Vec3{0.01, 0, 0}, fn);
  EXPECT_NEAR(f.x, -5e-5, 1e-19);
  EXPECT_EQ(f.y, 0.0);
  const double s = 5e-5 / 5.860343e-4;
  EXPECT_NEAR(spring.x, s * 1e-3 + (s - 1.0) * (3.43e-6 / 0.586) * 0.01, 1e-18);
  EXPECT_NEAR(spring.x, 8.526569965870308e-05, 1e-19);  // below limit / kt = 8.532e-5 m
}

// Spring along x, sliding along y: the force is the trial force's direction
// (not the spring's), and the stored spring turns with it. Hand-computed:
// trial = (-5.86e-6, -6.86e-8, 0) N, |trial| = 5.86040151866747e-6 N,
// limit 5e-6 N, s = 0.8531838619031846.
TEST(Coulomb, SlidingForceFollowsTheTrialForceAndTheSpringGivesIt) {
  const CoulombTangentialContact c{0.586, 3.43e-6, 0.5};
  Vec3 spring{1e-5, 0, 0};
  const Vec3 vt{0, 0.02, 0};
  const Vec3 f = c.force(spring, vt, 1e-5);
  EXPECT_NEAR(f.x, -4.999657430752661e-06, 1e-20);
  EXPECT_NEAR(f.y, -5.852841292655847e-08, 1e-22);
  EXPECT_NEAR(norm(f), 5e-6, 1e-20);
  EXPECT_NEAR(spring.x, 8.531838619031847e-06, 1e-20);
  EXPECT_NEAR(spring.y, -1.7187008657750064e-08, 1e-22);
  // The stored spring with this step's damping gives the returned force.
  const Vec3 again = -c.kt * spring - c.gamma_t * vt;
  EXPECT_NEAR(again.x, f.x, 1e-20);
  EXPECT_NEAR(again.y, f.y, 1e-22);
}

// The spring alone is below the limit (kt |t| = 4.8052e-6 N < 5e-6 N) and the
// damping pushes the trial force over it (5.1482e-6 N). Scaling the spring to
// kt |t| = mu |f^n| (the law before 2026-12-22) would stretch it to 8.5324e-6 m
// and raise its elastic energy from 1.970e-11 J to 2.133e-11 J in a step that
// dissipates; the rescale shortens it to 7.947098976109217e-6 m.
TEST(Coulomb, DampingOverTheLimitDoesNotStretchTheSpring) {
  const CoulombTangentialContact c{0.586, 3.43e-6, 0.5};
  Vec3 spring{8.2e-6, 0, 0};
  const double energy_before = c.elastic_energy(spring);
  const Vec3 f = c.force(spring, Vec3{0.1, 0, 0}, 1e-5);
  EXPECT_NEAR(f.x, -5e-6, 1e-20);
  EXPECT_NEAR(spring.x, 7.947098976109217e-06, 1e-20);
  EXPECT_LT(c.elastic_energy(spring), energy_before);
}

// kt = 0: the slider alone, along the damping force; no division by kt.
TEST(Coulomb, SlidingWithoutASpringIsFinite) {
  const CoulombTangentialContact c{0.0, 3.43e-6, 0.5};
  Vec3 spring{1e-6, 0, 0};
  const Vec3 f = c.force(spring, Vec3{0, 1.0, 0}, 1e-6);
  EXPECT_TRUE(all_finite(f));
  EXPECT_TRUE(all_finite(spring));
  EXPECT_NEAR(f.y, -5e-7, 1e-21);
  EXPECT_EQ(f.x, 0.0);
}

TEST(Coulomb, SpringRotatesIntoTheTangentPlaneKeepingItsLength) {
  Vec3 spring{0, 1e-6, 0};
  const Vec3 n = Vec3{0, 1, 1} * (1.0 / std::sqrt(2.0));  // the pair has turned by 45 degrees
  CoulombTangentialContact::advance_spring(spring, n, Vec3{}, 1e-6);
  EXPECT_NEAR(dot(spring, n), 0.0, 1e-20);
  EXPECT_NEAR(norm(spring), 1e-6, 1e-20);
}

TEST(Coulomb, ZeroSpringZeroVelocityGivesNoForceAndNoNaN) {
  const CoulombTangentialContact c{0.586, 3.43e-6, 0.5};
  Vec3 spring{};
  const Vec3 f = c.force(spring, Vec3{}, 0.0);
  EXPECT_TRUE(all_finite(f));
  EXPECT_EQ(norm(f), 0.0);
}
