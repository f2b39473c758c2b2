// What a job reports (docs/verification.md, analysis table): filtered drag on
// uniform fields, the coarse-grid correction, the scene hash, and a small wet
// fluidized run end to end with the full summary contract.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>

#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/analysis/filtered_drag.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/analysis/steady_state.hpp"
#include "wetbed/sha256.hpp"

using namespace wetbed;

namespace {

GasGrid small_grid() {
  GasGrid g;
  g.n[0] = 9;
  g.n[1] = 12;
  g.n[2] = 9;
  g.h = 3.07 * 1.45e-4;
  return g;
}

}  // namespace

TEST(FilteredDrag, BoxFilterKeepsConstantsAndTheTotal) {
  const GasGrid g = small_grid();
  std::vector<double> one(static_cast<size_t>(g.cells()), 2.5), spike(one.size(), 0.0);
  spike[static_cast<size_t>(g.index(0, 0, 0))] = 1.0;  // at a corner: the filter must wrap
  const auto f1 = box_filter(one, g, 5);
  for (double v : f1) EXPECT_NEAR(v, 2.5, 1e-13);
  const auto f2 = box_filter(spike, g, 3);
  double total = 0.0;
  for (double v : f2) total += v;
  EXPECT_NEAR(total, 1.0, 1e-13);
  EXPECT_NEAR(f2[static_cast<size_t>(g.index(8, 11, 8))], 1.0 / 27.0, 1e-15);  // periodic neighbour
  EXPECT_EQ(f2[static_cast<size_t>(g.index(2, 0, 0))], 0.0);
  EXPECT_THROW(box_filter(one, g, 4), SceneError);
}

TEST(FilteredDrag, UniformFieldsGiveRatioOneForEveryFilterAndBin) {
  const GasGrid g = small_grid();
  FilteredDragLaw law;
  FilteredDragSettings s;
  s.filter_cells = {1, 3, 5, 7, 9};
  const int nb = s.bins();
  ASSERT_EQ(nb, 26);  // 0.65 / 0.025
  // One uniform snapshot at the centre of every phi bin: together they fill
  // every bin of every filter, each with the 200 particles of its snapshot.
  const int n_particles = 200;
  std::vector<FilteredDragSample> samples;
  for (int b = 0; b < nb; ++b) {
    const double phi = (b + 0.5) * s.bin_width;
    std::vector<GasCellState> cells(static_cast<size_t>(g.cells()));
    const Vec3 u{0.01, 0.4, -0.02};
    for (auto& c : cells) {
      c.phi = phi;
      c.velocity = u;
      c.pressure_gradient = {0.0, -50.0, 0.0};
    }
    FilteredDragParticles p;
    const Vec3 L = g.box();
    for (int i = 0; i < n_particles; ++i) {
      const double a = 0.618034 * i;
      p.position.push_back({std::fmod(a, 1.0) * L.x, std::fmod(1.7 * a, 1.0) * L.y, std::fmod(2.3 * a, 1.0) * L.z});
      const Vec3 v{0.0, 0.05 * std::sin(a), 0.001 * i};
      p.velocity.push_back(v);
      p.drag_coefficient.push_back(law.K(phi, norm(u - v)));
      p.gas_velocity.push_back(u);
    }
    samples.push_back(sample_filtered_drag(p, g, cells, law, s, 1.0));
  }
  const FilteredDragTable t = reduce_filtered_drag(samples, 0.0, s, g, law.dp);
  ASSERT_EQ(t.count.size(), s.filter_cells.size() * static_cast<size_t>(nb));
  ASSERT_EQ(t.beta_over_micro_inf.size(), static_cast<size_t>(nb));
  for (int b = 0; b < nb; ++b) {
    const double phi = (b + 0.5) * s.bin_width;
    for (size_t f = 0; f < s.filter_cells.size(); ++f) {
      const size_t q = f * static_cast<size_t>(nb) + static_cast<size_t>(b);
      ASSERT_EQ(t.count[q], n_particles) << "phi " << phi << " filter " << s.filter_cells[f];
      EXPECT_NEAR(t.beta_over_micro[q], 1.0, 1e-12) << "phi " << phi << " filter " << s.filter_cells[f];
      // beta = phi K / V_p for the law at the sampled slip: positive and finite.
      EXPECT_GT(t.beta[q], 0.0) << "phi " << phi << " filter " << s.filter_cells[f];
      EXPECT_TRUE(std::isfinite(t.beta[q])) << "phi " << phi << " filter " << s.filter_cells[f];
    }
    EXPECT_NEAR(t.beta_over_micro_inf[static_cast<size_t>(b)], 1.0, 1e-12) << "phi " << phi;
  }
}

// The extrapolation to infinite filter size is the intercept of the line in
// 1 / (k h), not the mean over the filters: samples whose ratio is
// a_b + c_b / (k h) per bin, with c_b large enough that the mean is far from
// a_b, must give a_b. With the ratio of sums and the per-particle mean of
// ratios equal here (one particle value per filter and bin), both follow the
// line.
TEST(FilteredDrag, ExtrapolationIsTheInterceptInOneOverFilterSize) {
  const GasGrid g = small_grid();
  FilteredDragSettings s;
  s.filter_cells = {3, 5, 7, 9};
  const int nf = 4, nb = s.bins();
  FilteredDragSample smp;
  smp.time = 1.0;
  const size_t fb = static_cast<size_t>(nf * nb);
  for (auto* v : {&smp.numerator, &smp.slip, &smp.micro, &smp.phi, &smp.ratio_sum}) v->assign(fb, 0.0);
  smp.count.assign(fb, 0);
  smp.near_zero.assign(fb, 0);
  smp.ratio_count.assign(fb, 0);
  const auto intercept = [](int b) { return 0.2 + 0.01 * b; };
  const auto slope = [&](int b) { return (0.3 + 0.02 * b) * g.h; };  // ratio change per 1/(k h), m^-1 h
  for (int f = 0; f < nf; ++f)
    for (int b = 0; b < nb; ++b) {
      const size_t q = static_cast<size_t>(f * nb + b);
      const double x = 1.0 / (s.filter_cells[static_cast<size_t>(f)] * g.h);
      const double ratio = intercept(b) + slope(b) * x;
      const int64_t n = 10 + f;
      smp.count[q] = n;
      smp.micro[q] = 2.0e-9 * static_cast<double>(n);
      smp.numerator[q] = ratio * smp.micro[q];
      smp.slip[q] = 0.1 * static_cast<double>(n);
      smp.phi[q] = (b + 0.5) * s.bin_width * static_cast<double>(n);
      smp.ratio_sum[q] = ratio * static_cast<double>(n);
      smp.ratio_count[q] = n;
    }
  const FilteredDragTable t = reduce_filtered_drag({smp}, 0.0, s, g, 1.45e-4);
  for (int b = 0; b < nb; ++b) {
    double mean = 0.0;
    for (int f = 0; f < nf; ++f) {
      const size_t q = static_cast<size_t>(f * nb + b);
      const double x = 1.0 / (s.filter_cells[static_cast<size_t>(f)] * g.h);
      EXPECT_NEAR(t.beta_over_micro[q], intercept(b) + slope(b) * x, 1e-12);
      EXPECT_NEAR(t.beta_over_micro_particle_mean[q], intercept(b) + slope(b) * x, 1e-12);
      EXPECT_EQ(t.particle_mean_count[q], 10 + f);
      mean += t.beta_over_micro[q] / nf;
    }
    EXPECT_NEAR(t.beta_over_micro_inf[static_cast<size_t>(b)], intercept(b), 1e-12) << "bin " << b;
    ASSERT_GT(mean - intercept(b), 0.05) << "the test needs a mean away from the intercept";
  }
}

// The two estimators differ where particles differ: two particles in one
// bin with per-particle ratios 1 and 3 and different filtered slips. The
// ratio of sums weights them by K_micro slip, the per-particle mean does not.
TEST(FilteredDrag, RatioOfSumsAndMeanOfRatiosAreBothReported) {
  const GasGrid g = small_grid();
  FilteredDragLaw law;
  FilteredDragSettings s;
  s.filter_cells = {1};  // the filtered fields are the cell fields
  std::vector<GasCellState> cells(static_cast<size_t>(g.cells()));
  const Vec3 u{0.0, 0.5, 0.0};
  for (auto& c : cells) {
    c.phi = 0.11;  // mid-bin: rounding in the interpolation cannot move a particle across an edge
    c.velocity = u;
  }
  FilteredDragParticles p;
  p.position = {g.box() * 0.31, g.box() * 0.62};
  p.velocity = {Vec3{0.0, 0.4, 0.0}, Vec3{0.0, 0.1, 0.0}};  // filtered slips 0.1 and 0.4 m/s
  p.gas_velocity = {u, u};
  const double K1 = law.K(0.11, 0.1), K2 = law.K(0.11, 0.4);
  // numerator_i = K_i (u - v)_y; ratio_i = K_i / K_micro,i: 1 for the first, 3 for the second.
  p.drag_coefficient = {K1, 3.0 * K2};
  const FilteredDragTable t = reduce_filtered_drag({sample_filtered_drag(p, g, cells, law, s, 0.0)}, 0.0, s, g, law.dp);
  const int bin = static_cast<int>(0.11 / s.bin_width);
  const size_t q = static_cast<size_t>(bin);
  ASSERT_EQ(t.count[q], 2);
  EXPECT_EQ(t.particle_mean_count[q], 2);
  EXPECT_NEAR(t.beta_over_micro_particle_mean[q], 2.0, 1e-9);
  const double sums = (K1 * 0.1 + 3.0 * K2 * 0.4) / (K1 * 0.1 + K2 * 0.4);
  EXPECT_NEAR(t.beta_over_micro[q], sums, 1e-9);
  EXPECT_GT(std::fabs(sums - 2.0), 0.1) << "the test needs estimators that differ";
}

TEST(FilteredDrag, ACellStateOfTheWrongSizeIsRefused) {
  const GasGrid g = small_grid();
  FilteredDragSettings s;
  s.filter_cells = {3};
  std::vector<GasCellState> cells(static_cast<size_t>(g.cells() - 1));
  FilteredDragParticles p;
  try {
    sample_filtered_drag(p, g, cells, FilteredDragLaw{}, s, 0.0);
    FAIL() << "a cell state one cell short was accepted";
  } catch (const SolverError& e) {
    EXPECT_NE(std::string(e.what()).find(std::to_string(g.cells() - 1) + " cells"), std::string::npos) << e.what();
  }
}

TEST(FilteredDrag, NearZeroSlipIsCountedNotNaN) {
  const GasGrid g = small_grid();
  FilteredDragLaw law;
  FilteredDragSettings s;
  s.filter_cells = {3};
  std::vector<GasCellState> cells(static_cast<size_t>(g.cells()));
  for (auto& c : cells) c.phi = 0.1;  // gas at rest
  FilteredDragParticles p;
  p.position = {g.box() * 0.3, g.box() * 0.6};
  p.velocity = {Vec3{}, Vec3{}};  // zero slip
  p.drag_coefficient = {law.K(0.1, 0.0), law.K(0.1, 0.0)};
  p.gas_velocity = {Vec3{}, Vec3{}};
  const FilteredDragTable t = reduce_filtered_drag({sample_filtered_drag(p, g, cells, law, s, 0.0)}, 0.0, s, g, law.dp);
  int64_t counted = 0, near_zero = 0;
  for (size_t q = 0; q < t.count.size(); ++q) {
    counted += t.count[q];
    near_zero += t.near_zero_slip[q];
    EXPECT_TRUE(std::isfinite(t.beta[q]));
    EXPECT_TRUE(std::isfinite(t.beta_over_micro[q]));
  }
  EXPECT_EQ(counted, 2);
  EXPECT_EQ(near_zero, 2);
  for (size_t q = 0; q < t.count.size(); ++q) {
    EXPECT_EQ(t.particle_mean_count[q], 0) << "near-zero slips are left out of the per-particle mean";
    EXPECT_EQ(t.beta_over_micro_particle_mean[q], 0.0);
  }
}

TEST(CoarseGridCorrection, DryPolynomialGoldenValues) {
  EXPECT_DOUBLE_EQ(dry_filtered_drag_correction(0.0), 1.0);
  EXPECT_NEAR(dry_filtered_drag_correction(0.05), 0.925625, 1e-15);
  EXPECT_NEAR(dry_filtered_drag_correction(0.3), 1 - 0.36 - 0.594 + 0.459, 1e-15);
  EXPECT_NEAR(dry_filtered_drag_correction(0.5), 0.875, 1e-15);
  EXPECT_NEAR(dry_filtered_drag_correction(0.6), 0.875, 1e-15);  // held at the fit's end
}

TEST(CoarseGridCorrection, HeldSuspensionSlipRisesAsTheDragIsReduced) {
  // Held lattice (as in the homogeneous-suspension check), wet-filtered with
  // c_wet = 0.5: the drag per slip is c_wet H_dry(phi) times the law's, so the
  // balance slip solves K_law(phi, s) s H = V_p (rho_p - rho_mix) g.
  const double dp = 1.45e-4, phi = 0.10, vp = std::numbers::pi / 6 * dp * dp * dp;
  const double a = std::cbrt(vp / phi);
  CfdDemSettings s;
  s.gas.grid.n[0] = s.gas.grid.n[1] = s.gas.grid.n[2] = 3;
  s.gas.grid.h = 2.0 * a;
  s.dem.box = s.gas.grid.box();
  s.coupling = CouplingMode::Held;
  const double c_wet = 0.5;
  s.drag_correction = c_wet;
  ParticleInit init;
  for (int k = 0; k < 6; ++k)
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 6; ++i) init.position.push_back(Vec3{(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a});
  init.velocity.assign(init.position.size(), Vec3{});
  CfdDem sim(s, init);
  sim.step(6000);
  const double H = c_wet * dry_filtered_drag_correction(phi);
  const GasProperties gp;
  const double rho_mix = phi * 1600 + (1 - phi) * gp.rho_g;
  const double target = vp * (1600 - rho_mix) * 9.81 / H;
  const double slip = slip_for_force<BeetstraDrag>(target, phi, dp, gp);
  EXPECT_NEAR(sim.diagnostics().slip.y / slip, 1.0, 1e-3);
  EXPECT_GT(slip, 0.2727 * 1.5);  // well above the uncorrected 0.2727 m/s
}

TEST(SceneHash, Sha256OfKnownStrings) {
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(sha256_hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(FluidizedRun, WetSummaryHasTheFullContractWithFiniteValues) {
  const Scene scene = make_scene(Preset::Fluidized, {{"cell_size", 3.07 * 1.45e-4},
                                                     {"Nx", int64_t{6}},
                                                     {"Ny", int64_t{24}},
                                                     {"Nz", int64_t{6}},
                                                     {"phi", 0.05},
                                                     {"Bo", 25.0},
                                                     {"Lambda", 0.0015},
                                                     {"t_end", 0.02},
                                                     {"output_every", int64_t{100}},
                                                     {"filter_cells", std::string("1 3 5")},
                                                     {"filter_every", 0.002},
                                                     {"agglomerate_every", 0.002},
                                                     {"snapshot_every", 0.01}});
  const RunResult r = run_scene(scene);
  for (const char* k : {"slip_over_vt_mean", "slip_over_vt_std", "slip_over_vt_sem", "steady_start_s", "t_end_s",
                        "Z_mean", "Z_std", "agglomerate_mean_size", "agglomerate_weighted_size", "v_t",
                        "wall_seconds", "particle_steps"}) {
    ASSERT_NE(r.summary.find(k), nullptr) << k;
    EXPECT_TRUE(std::isfinite(r.summary.number(k))) << k;
  }
  for (const char* k : {"stop_reason", "solver_version", "scene_toml", "scene_hash", "domain_limited"})
    EXPECT_NE(r.summary.find(k), nullptr) << k;
  EXPECT_EQ(r.summary.text_or("scene_hash", "").size(), 64u);
  EXPECT_GT(r.summary.number("Z_mean"), 0.0);
  EXPECT_GT(r.summary.number("agglomerate_mean_size"), 1.9);  // at least pairs
  EXPECT_GE(r.summary.number("agglomerate_weighted_size"), r.summary.number("agglomerate_mean_size"));
  EXPECT_GT(r.summary.number("slip_over_vt_mean"), 0.3);
  EXPECT_LT(r.summary.number("slip_over_vt_mean"), 2.0);
  ASSERT_TRUE(r.has_filtered_drag);
  EXPECT_EQ(r.filtered_drag.filter_cells, (std::vector<int>{1, 3, 5}));
  int64_t total = 0;
  for (int64_t c : r.filtered_drag.count) total += c;
  EXPECT_GT(total, 0);
  for (double b : r.filtered_drag.beta_over_micro) EXPECT_TRUE(std::isfinite(b));
  EXPECT_EQ(r.snapshots.size(), 2u);
  EXPECT_EQ(r.snapshots[0].position.size(), static_cast<size_t>(r.summary.number("particles")));
}

TEST(FluidizedRun, SemTolStopsTheRunOnceSteady) {
  // A small soft-contact box (kn / 100 allows dt_p = 2e-5 s) so that a noisy
  // slip history long enough for the batch-means error takes a second.
  const Scene scene = make_scene(Preset::Fluidized, {{"cell_size", 4.4515e-4}, {"Nx", int64_t{4}}, {"Ny", int64_t{16}},
                                                     {"Nz", int64_t{4}}, {"kn", 0.0205}, {"kt", 0.00586},
                                                     {"gamma_n", 3.43e-7}, {"gamma_t", 3.43e-7}, {"dt_p", 2e-5},
                                                     {"dt_g", 1e-4}, {"t_end", 2.0}, {"output_every", int64_t{50}},
                                                     {"sem_tol", 0.02}});
  const RunResult r = run_scene(scene);
  EXPECT_EQ(r.summary.text_or("stop_reason", ""), "sem_tol");
  EXPECT_LT(r.summary.number("t_end_s"), 2.0);
  EXPECT_EQ(r.summary.number("steady"), 1.0);
  EXPECT_GT(r.summary.number("slip_over_vt_sem"), 0.0);
  EXPECT_LT(r.summary.number("slip_over_vt_sem"), 0.02);
  EXPECT_GT(r.summary.number("slip_over_vt_std"), r.summary.number("slip_over_vt_sem"));
  // A sem_tol stop needs a window that no longer drifts; the slope and its
  // error are reported either way.
  EXPECT_EQ(r.summary.number("slip_drifting"), 0.0);
  EXPECT_GT(r.summary.number("slip_over_vt_slope_sem"), 0.0);
  EXPECT_LE(std::fabs(r.summary.number("slip_over_vt_slope")),
            student_t_975(static_cast<int64_t>(r.summary.number("sem_batches")) - 2) *
                r.summary.number("slip_over_vt_slope_sem"));
  // sem_min_time: the same run may not stop before it, and then stops at the
  // first sample after it that meets the tolerance.
  const double first_stop = r.summary.number("t_end_s");
  std::map<std::string, SceneValue> later = scene.values;
  later["sem_min_time"] = first_stop + 0.1;
  const RunResult r2 = run_scene(make_scene(Preset::Fluidized, later));
  EXPECT_EQ(r2.summary.text_or("stop_reason", ""), "sem_tol");
  EXPECT_GE(r2.summary.number("t_end_s"), first_stop + 0.1);
  EXPECT_LT(r2.summary.number("t_end_s"), 2.0);
  EXPECT_LT(r2.summary.number("slip_over_vt_sem"), 0.02);
}
