// docs/verification.md, gas and coupling table: drag laws against golden values
// at several (phi, Re), computed from docs/model.md's formulas (see below), the
// single-particle terminal velocity and the homogeneous-suspension
// force-balance slip of Table 1.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "wetbed/coupling/drag.hpp"

using namespace wetbed;

namespace {
constexpr double kDp = 1.45e-4;
const GasProperties kGas{2.28, 2.5e-5};
}  // namespace

// Golden values: docs/model.md section 3's formulas evaluated in double
// precision (Python 3, ** for the powers), independently of the code's
// fast::log/exp. Beetstra:
//   F = 10 phi/(1-phi)^2 + (1-phi)^2 (1 + 1.5 phi^0.5)                       ("Stokes" part)
//     + 0.413 Re/(24 (1-phi)^2) [1/(1-phi) + 3 phi (1-phi) + 8.4 Re^-0.343]
//                               / [1 + 10^(3 phi) Re^(-(1 + 4 phi)/2)]      (inertial part)
// (phi, Re) = (0.05, 1): 1.759224323 + 0.07583478386; (0.10, 6.7): 2.428784637 + 0.5365475437;
// (0.30, 20): 7.015025059 + 2.748432009; (0.55, 0.5): 27.58826086 + 0.004242210538;
// (0, 6.7): 1 + 0.4469817224 (the single-particle Re_t of Table 1).
TEST(Beetstra, GoldenValuesOfF) {
  EXPECT_NEAR(BeetstraDrag::F(0.05, 1.0), 1.8350591068145097, 1e-13);
  EXPECT_NEAR(BeetstraDrag::F(0.10, 6.7), 2.965332180634511, 1e-13);
  EXPECT_NEAR(BeetstraDrag::F(0.30, 20.0), 9.763457068134958, 1e-12);
  EXPECT_NEAR(BeetstraDrag::F(0.55, 0.5), 27.592503066744026, 1e-11);
  EXPECT_NEAR(BeetstraDrag::F(0.0, 6.7), 1.4469817223646975, 1e-13);
}

TEST(Beetstra, StokesLimitAtZeroSlipIsFinite) {
  // phi -> 0, Re -> 0: F = 1, Stokes drag 3 pi mu dp.
  EXPECT_DOUBLE_EQ(BeetstraDrag::F(0.0, 0.0), 1.0);
  const double k = BeetstraDrag::coefficient(0.0, 0.0, kDp, kGas);
  EXPECT_NEAR(k, 3.0 * std::numbers::pi * kGas.mu_g * kDp, 1e-20);
  EXPECT_TRUE(std::isfinite(BeetstraDrag::coefficient(0.4, 0.0, kDp, kGas)));
}

// Wen & Yu, K = (V_p/phi) beta = V_p 0.75 C_d rho_g eps |slip| eps^-2.65 / dp,
// Re = eps rho_g |slip| dp / mu_g, C_d = 24/Re (1 + 0.15 Re^0.687) below Re 1000,
// else 0.44; dp 1.45e-4 m (V_p = 1.5962563e-12 m^3), rho_g 2.28, mu_g 2.5e-5.
// (phi, slip) = (0.05, 0.35 m/s): Re 4.39698, C_d 7.722910820; (0.30, 0.10): Re 0.92568,
// C_d 29.61496544; (0.10, 100): Re 1190.16, C_d 0.44. Same evaluation as above (the last
// value is Python's 9.855604634187968e-07, 2e-22 from the one written, within 1e-18).
TEST(WenYu, GoldenValuesOfTheCoefficient) {
  EXPECT_NEAR(WenYuDrag::coefficient(0.05, 0.35, kDp, kGas), 5.537781966302275e-08, 1e-20);
  EXPECT_NEAR(WenYuDrag::coefficient(0.30, 0.10, kDp, kGas), 1.0042230862990797e-07, 1e-20);
  // Above Re = 1000: constant C_d = 0.44.
  EXPECT_NEAR(WenYuDrag::coefficient(0.10, 100.0, kDp, kGas), 9.855604634187966e-07, 1e-18);
  EXPECT_TRUE(std::isfinite(WenYuDrag::coefficient(0.1, 0.0, kDp, kGas)));
}

TEST(Drag, TerminalVelocityOfTable1) {
  const double vt = terminal_velocity<BeetstraDrag>(kDp, 1600.0, 9.81, kGas);
  EXPECT_NEAR(vt, 0.506, 0.001);
  EXPECT_NEAR(BeetstraDrag::reynolds(0.0, vt, kDp, kGas), 6.7, 0.01);
  EXPECT_NEAR(vt * vt / (kDp * 9.81), 180.0, 0.5);  // Froude number
}

TEST(Drag, HomogeneousSuspensionSlipForceBalance) {
  EXPECT_NEAR(homogeneous_slip<BeetstraDrag>(0.05, kDp, 1600.0, 9.81, kGas), 0.3502, 0.0002);
  EXPECT_NEAR(homogeneous_slip<BeetstraDrag>(0.10, kDp, 1600.0, 9.81, kGas), 0.2727, 0.0002);
  EXPECT_NEAR(homogeneous_slip<BeetstraDrag>(0.15, kDp, 1600.0, 9.81, kGas), 0.2151, 0.0002);
}
