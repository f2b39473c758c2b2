// Hard cases for the coupled solver (docs/model.md section 6): dense beds (phi
// 0.3, 0.5 and 0.6, the local phi of dense clusters), a
// denser gas, particles on periodic faces and overlapping at the start, and a
// poisoned value. Each must run with finite, bounded outputs or stop with a
// message naming what went wrong. (The DEM-only hard cases live beside the
// DEM tests: stiff contacts, the time-step limit, LT liquid over long runs.)
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"

using namespace wetbed;

namespace {

Scene dense_scene(double phi) {
  return make_scene(Preset::Fluidized, {{"cell_size", 4.4515e-4},
                                        {"Nx", int64_t{4}},
                                        {"Ny", int64_t{16}},
                                        {"Nz", int64_t{4}},
                                        {"phi", phi},
                                        {"t_end", 0.01},
                                        {"output_every", int64_t{100}},
                                        {"filter_cells", std::string("3")},
                                        {"filter_every", 0.001}});
}

}  // namespace

class DenseFluidization : public ::testing::TestWithParam<double> {};

TEST_P(DenseFluidization, RunsWithBoundedOverlapsEnergyAndDrag) {
  const double phi = GetParam();
  const RunResult r = run_scene(dense_scene(phi));
  const TimeSeries& ts = r.timeseries;
  EXPECT_NEAR(r.summary.number("phi_actual"), phi, 0.01);
  for (size_t k = 0; k < ts.size(); ++k) {
    ASSERT_TRUE(std::isfinite(ts.slip_over_vt[k])) << "sample " << k;
    EXPECT_LT(ts.max_overlap_over_dp[k], 0.05) << "sample " << k;
    EXPECT_LT(ts.granular_temperature[k], 1e-2) << "sample " << k;  // no energy blow-up
    EXPECT_LE(ts.continuity_residual[k], 2e-8) << "sample " << k;
    EXPECT_GT(ts.slip_over_vt[k], 0.0);
    EXPECT_LT(ts.slip_over_vt[k], 2.0);
  }
  for (double b : r.filtered_drag.beta_over_micro) EXPECT_TRUE(std::isfinite(b));
  // Drag bounded: the bed stays balanced for the whole 0.01 s (100 gas steps
  // of 1e-4 s, many drag relaxation times: explicit drag would diverge within
  // a few at phi 0.6). The slip stays within 10 % of the homogeneous start
  // (measured: within 2.5 %), and the particles, held up by the gas, do not
  // gain a mean velocity (measured: 2e-6 to 3.4e-6 m/s, the half-step offset
  // g_eff dt_p / 2).
  double most_v = 0.0;
  for (size_t k = 0; k < ts.size(); ++k) {
    most_v = std::max(most_v, norm(ts.particle_velocity_mean[k]));
    EXPECT_NEAR(ts.slip_over_vt[k] / ts.slip_over_vt.front(), 1.0, 0.1) << "sample " << k;
  }
  EXPECT_LT(most_v, 1e-3 * r.summary.number("v_t"));
  std::printf("phi %.2f: %zu samples to t = %.4f s, slip/v_t first %.4f last %.4f, max |<v_p>| %.3e m/s, "
              "clamped max %.0f\n",
              phi, ts.size(), ts.time.back(), ts.slip_over_vt.front(), ts.slip_over_vt.back(), most_v,
              r.summary.number("phi_clamped_cells_max"));
}

INSTANTIATE_TEST_SUITE_P(Phi, DenseFluidization, ::testing::Values(0.3, 0.5, 0.6));

// The study's strongest cohesion, Bo 200 with Lambda 0.015, in a small box
// (9.2 x 36.8 x 9.2 dp, 298 particles): the bridges soon join most particles
// into one agglomerate that spans the periodic box, and the run must say so
// (domain_limited) while its outputs stay finite and bounded.
TEST(StrongestCohesion, Bond200RunsAndIsFlaggedDomainLimited) {
  const Scene s = make_scene(Preset::Fluidized, {{"cell_size", 4.4515e-4},
                                                 {"Nx", int64_t{3}},
                                                 {"Ny", int64_t{12}},
                                                 {"Nz", int64_t{3}},
                                                 {"phi", 0.05},
                                                 {"Bo", 200.0},
                                                 {"Lambda", 0.015},
                                                 {"t_end", 0.15},
                                                 {"output_every", int64_t{100}},
                                                 {"filter_cells", std::string("3")},
                                                 {"filter_every", 0.01},
                                                 {"agglomerate_every", 0.01},
                                                 {"seed", int64_t{5}}});
  const RunResult r = run_scene(s);
  const TimeSeries& ts = r.timeseries;
  EXPECT_EQ(r.summary.number("domain_limited"), 1.0);
  EXPECT_EQ(r.summary.number("largest_spans_width"), 1.0);  // docs/model.md's own test: the largest spans the width
  const double n = r.summary.number("particles");
  // Most particles end up in the spanning agglomerate.
  EXPECT_GT(r.summary.number("agglomerate_weighted_size"), 0.5 * n);
  EXPECT_GT(r.summary.number("Z_mean"), 2.0);
  for (size_t k = 0; k < ts.size(); ++k) {
    ASSERT_TRUE(std::isfinite(ts.slip_over_vt[k])) << "sample " << k;
    ASSERT_TRUE(std::isfinite(ts.kinetic_energy[k])) << "sample " << k;
    EXPECT_LT(ts.max_overlap_over_dp[k], 0.05) << "sample " << k;
    EXPECT_LT(ts.granular_temperature[k], 1e-2) << "sample " << k;
    EXPECT_LE(ts.continuity_residual[k], 2e-8) << "sample " << k;
  }
  for (const auto& it : r.summary.items) {
    if (const auto* d = std::get_if<double>(&it.value)) {
      EXPECT_FALSE(std::isnan(*d)) << it.name;
    }
  }
}

TEST(DenserGas, TenTimesTheGasDensitySettlesAtItsTerminalVelocity) {
  // Re_t rises from 6.7 to about 40: the inertial part of the Beetstra law.
  const Scene s = make_scene(Preset::Sedimentation, {{"rho_g", 22.8}, {"coupling", std::string("one-way")},
                                                     {"dt_p", 1e-5}, {"dt_g", 1e-4}, {"allow_large_dt", true},
                                                     {"t_end", 0.3}, {"output_every", int64_t{100}}});
  const RunResult r = run_scene(s);
  const double vt = r.summary.number("v_t");
  EXPECT_LT(vt, 0.4);  // denser gas: lower terminal velocity than 0.506 m/s
  EXPECT_NEAR(r.timeseries.slip_over_vt.back(), 1.0, 0.01) << "v_t " << vt;
}

TEST(CoupledStart, ParticlesOnPeriodicFacesAndOverlappingRunFinite) {
  CfdDemSettings s;
  s.gas.grid.n[0] = s.gas.grid.n[1] = s.gas.grid.n[2] = 4;
  s.gas.grid.h = 3.07 * 1.45e-4;
  s.dem.box = s.gas.grid.box();
  const Vec3 L = s.dem.box;
  ParticleInit init;
  init.position = {Vec3{0.0, 0.0, 0.0},                                 // on three faces
                   Vec3{std::nextafter(L.x, 0.0), 0.5 * L.y, 0.5 * L.z},  // just below the upper face
                   Vec3{0.5 * L.x, 0.5 * L.y, 0.5 * L.z},
                   Vec3{0.5 * L.x + 0.99 * 1.45e-4, 0.5 * L.y, 0.5 * L.z}};  // 1 % overlap
  init.velocity.assign(init.position.size(), Vec3{});
  CfdDem sim(s, init);
  sim.step(50);
  const CoupledDiagnostics d = sim.diagnostics();
  EXPECT_TRUE(std::isfinite(d.slip.y));
  EXPECT_TRUE(std::isfinite(d.dem.kinetic_energy));
  for (int64_t id = 0; id < 4; ++id) {
    const Vec3 x = sim.dem().position_of(id);
    for (int k = 0; k < 3; ++k) {
      EXPECT_GE(x[k], 0.0);
      EXPECT_LT(x[k], L[k]);
    }
  }
}

TEST(CoupledNaN, PoisonedVelocityStopsNamingParticleAndStep) {
  CfdDemSettings s;
  s.gas.grid.n[0] = s.gas.grid.n[1] = s.gas.grid.n[2] = 4;
  s.gas.grid.h = 3.07 * 1.45e-4;
  s.dem.box = s.gas.grid.box();
  ParticleInit init;
  for (int i = 0; i < 8; ++i) init.position.push_back(s.dem.box * (0.1 + 0.1 * i));
  init.velocity.assign(init.position.size(), Vec3{});
  CfdDem sim(s, init);
  sim.step(3);
  sim.dem().set_velocity(5, Vec3{0.0, NAN, 0.0});
  try {
    sim.step(3);
    FAIL() << "expected a SolverError";
  } catch (const SolverError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("particle 5"), std::string::npos) << msg;
    EXPECT_NE(msg.find("step"), std::string::npos) << msg;
    EXPECT_NE(msg.find("non-finite velocity"), std::string::npos) << msg;  // the quantity
  }
}

#include "wetbed/scene/presets.hpp"

TEST(LatticeStart, DenseStartsDoNotOverlap) {
  const double dp = 1.45e-4;
  const Vec3 box{4 * 4.4515e-4, 16 * 4.4515e-4, 4 * 4.4515e-4};
  for (double phi : {0.3, 0.5, 0.6}) {
    Random rng(3);
    const int64_t n = particle_count_for(phi, box, dp);
    const std::vector<Vec3> x = jittered_lattice(n, box, dp, rng);
    ASSERT_EQ(static_cast<int64_t>(x.size()), n);
    double closest = INFINITY;
    for (size_t i = 0; i < x.size(); ++i)
      for (size_t j = i + 1; j < x.size(); ++j) {
        Vec3 d = x[j] - x[i];
        for (int k = 0; k < 3; ++k) d[k] -= box[k] * std::nearbyint(d[k] / box[k]);
        closest = std::min(closest, norm2(d));
      }
    EXPECT_GE(std::sqrt(closest), dp) << "phi " << phi;
  }
}
