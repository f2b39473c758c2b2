// Gas-particle coupling (docs/verification.md, gas and coupling table): single
// particle settling, homogeneous suspension slip, mixture momentum, restart.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <numbers>

#include "small_scenes.hpp"
#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/coupling/drag.hpp"
#include "wetbed/core/load_balance.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/io/state_blobs.hpp"

#include <unistd.h>
#include <cstdio>

using namespace wetbed;

namespace {

constexpr double kDp = 1.45e-4;

CfdDemSettings cubic_box(int cells_per_axis_x, int cells_y, int cells_z, double cell_over_dp) {
  CfdDemSettings s;
  s.gas.grid.n[0] = cells_per_axis_x;
  s.gas.grid.n[1] = cells_y;
  s.gas.grid.n[2] = cells_z;
  s.gas.grid.h = cell_over_dp * kDp;
  s.dem.box = s.gas.grid.box();
  s.dem.skin = 0.25 * kDp;
  return s;
}

double terminal_velocity_beetstra() {
  return terminal_velocity<BeetstraDrag>(kDp, 1600.0, 9.81, GasProperties{});
}

// One particle released at rest; returns the vertical slip (gas Favre mean
// minus particle velocity) averaged over the last quarter of the run.
double settle_one_particle(CouplingMode mode, double cell_over_dp, int cells) {
  CfdDemSettings s = cubic_box(cells, cells, cells, cell_over_dp);
  s.coupling = mode;
  // No contacts: the time steps only need to resolve the relaxation time
  // v_t / g = 0.05 s.
  s.dem.dt = 1e-5;
  s.gas.dt = 1e-4;
  ParticleInit init;
  init.position = {s.dem.box * 0.5};
  init.velocity = {Vec3{}};
  CfdDem sim(s, init);
  const int steps = 4000;  // 0.4 s, eight particle relaxation times
  double sum = 0.0;
  int count = 0;
  for (int n = 0; n < steps; ++n) {
    sim.step();
    if (n >= 3 * steps / 4) {
      sum += sim.diagnostics().slip.y;
      ++count;
    }
  }
  return sum / count;
}

}  // namespace

TEST(Settling, OneWayCoupledReachesTheTerminalVelocityWithinOnePercent) {
  const double vt = terminal_velocity_beetstra();
  const double slip = settle_one_particle(CouplingMode::OneWay, 12.0, 4);
  std::printf("one-way settling: slip %.5f m/s, v_t %.5f m/s, ratio %.5f\n", slip, vt, slip / vt);
  EXPECT_NEAR(slip / vt, 1.0, 0.01) << "slip " << slip << " v_t " << vt;
}

TEST(Settling, TwoWayExcessShrinksAsCellsGrow) {
  const double vt = terminal_velocity_beetstra();
  // The same box (48 dp) on cells of 3, 6 and 12 dp.
  const double s3 = settle_one_particle(CouplingMode::TwoWay, 3.0, 16) / vt;
  const double s6 = settle_one_particle(CouplingMode::TwoWay, 6.0, 8) / vt;
  const double s12 = settle_one_particle(CouplingMode::TwoWay, 12.0, 4) / vt;
  RecordProperty("slip_over_vt_3dp", std::to_string(s3));
  RecordProperty("slip_over_vt_6dp", std::to_string(s6));
  RecordProperty("slip_over_vt_12dp", std::to_string(s12));
  std::printf("two-way single particle: slip / v_t = %.4f (3 dp cells), %.4f (6 dp), %.4f (12 dp)\n", s3, s6, s12);
  // Every grid sees the particle's own wake: slip above v_t. On 3 dp cells the
  // particle's own deposited phi (about 0.002 at its position) raises the
  // Beetstra F by a few per cent through its sqrt(phi) term, which offsets
  // part of the excess, so only the coarsest grid is required to be the
  // smallest (docs/gas-model.md discusses the numbers).
  EXPECT_GT(s3, 1.0);
  EXPECT_GT(s6, 1.0);
  EXPECT_GT(s12, 1.0);
  EXPECT_LT(s12, std::min(s3, s6));
  EXPECT_LT(s12, 1.05);
}

namespace {

// Particles held on a simple cubic lattice of spacing a = h / 2 (so the
// deposited phi is uniform), gas starting at rest.
double held_suspension_slip(double phi) {
  const double vp = std::numbers::pi / 6 * kDp * kDp * kDp;
  const double a = std::cbrt(vp / phi);
  CfdDemSettings s = cubic_box(3, 3, 3, 2.0 * a / kDp);
  s.coupling = CouplingMode::Held;
  ParticleInit init;
  for (int k = 0; k < 6; ++k)
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 6; ++i) init.position.push_back(Vec3{(i + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a});
  init.velocity.assign(init.position.size(), Vec3{});
  CfdDem sim(s, init);
  sim.step(4000);  // 0.04 s: many gas-drag relaxation times (about 2 ms at phi 0.05)
  return sim.diagnostics().slip.y;
}

}  // namespace

TEST(HomogeneousSuspension, SlipReachesTheForceBalanceAtThreeSolidsFractions) {
  const double expected[3] = {0.3502, 0.2727, 0.2151};
  const double phis[3] = {0.05, 0.10, 0.15};
  for (int k = 0; k < 3; ++k) {
    const double slip = held_suspension_slip(phis[k]);
    std::printf("held suspension phi %.2f: slip %.5f m/s (force balance %.4f)\n", phis[k], slip, expected[k]);
    EXPECT_NEAR(slip / expected[k], 1.0, 0.01) << "phi " << phis[k] << ": slip " << slip;
    // And the exact balance of the drag law itself, to 1e-4.
    const double balance = homogeneous_slip<BeetstraDrag>(phis[k], kDp, 1600.0, 9.81, GasProperties{});
    EXPECT_NEAR(slip / balance, 1.0, 1e-4) << "phi " << phis[k];
  }
}

namespace {

// A small fluidized box: 6 x 24 x 6 cells of 3.07 dp, phi 0.05 (about 2400
// particles), gas at the homogeneous slip, particles at rest.
CfdDemSettings small_fluidized(double phi, ParticleInit& init, uint64_t seed = 7) {
  CfdDemSettings s = cubic_box(6, 24, 6, 3.07);
  Random rng(seed);
  const int64_t n = particle_count_for(phi, s.dem.box, kDp);
  init.position = random_positions(n, s.dem.box, kDp, rng);
  init.velocity.assign(static_cast<size_t>(n), Vec3{});
  s.initial_gas_velocity = {0.0, homogeneous_slip<BeetstraDrag>(phi, kDp, 1600.0, 9.81, GasProperties{}), 0.0};
  return s;
}

}  // namespace

// With the implicit drag (the default) and with it off (the gas then drops
// its beta (u^{n+1} - u^n) term, so the particles must not get it back as an
// impulse either; at phi 0.05 the explicit drag is stable at this dt_g).
class MixtureMomentum : public ::testing::TestWithParam<bool> {};

TEST_P(MixtureMomentum, ConservedWhenThePressureGradientBalancesTheWeight) {
  ParticleInit init;
  CfdDemSettings s = small_fluidized(0.05, init);
  s.gas.implicit_drag = GetParam();
  s.initial_gas_velocity = Vec3{};  // out of balance: particles fall, the gas is pushed up
  CfdDem sim(s, init);
  const auto total = [&] {
    const CoupledDiagnostics d = sim.diagnostics();
    return d.gas_momentum + d.particle_momentum;
  };
  const Vec3 p0 = total();
  const double n = static_cast<double>(sim.dem().particle_count());
  const double mass = s.dem.material.mass();
  double max_drift = 0.0, scale = 0.0;
  for (int k = 0; k < 30; ++k) {
    sim.step(10);
    const CoupledDiagnostics d = sim.diagnostics();
    scale = std::max(scale, n * mass * norm(d.particle_mean) + norm(d.gas_momentum));
    max_drift = std::max(max_drift, norm(total() - p0));
  }
  // The particles picked up momentum (so the check is not trivial) ...
  EXPECT_GT(norm(sim.diagnostics().particle_mean), 1e-3);
  // ... and the mixture total stayed put to round-off (measured 1.9e-15 of
  // the scale, with <v> from the displacement; 1.6e-15 with a running sum).
  EXPECT_LT(max_drift, 1e-13 * scale) << "drift " << max_drift << " scale " << scale;
}

INSTANTIATE_TEST_SUITE_P(Drag, MixtureMomentum, ::testing::Values(true, false),
                         [](const ::testing::TestParamInfo<bool>& p) { return p.param ? "Implicit" : "Explicit"; });

TEST(GasCoupling, ContinuityHeldEveryStepOfAFluidizedRun) {
  ParticleInit init;
  CfdDemSettings s = small_fluidized(0.05, init);
  s.gas.pressure_tol = 1e-9;
  CfdDem sim(s, init);
  double most = 0.0;
  for (int k = 0; k < 60; ++k) {
    sim.step();
    const GasStepReport& r = sim.last_gas_report();
    most = std::max(most, r.continuity_residual / s.gas.pressure_tol);
    ASSERT_EQ(r.phi_clamped_cells, 0);
  }
  // The projected field's defect is the CG's final residual (|r| < tol |b|),
  // so it is held to the tolerance itself, as in the gas-only tests
  // (measured: 0.23 tol at most).
  std::printf("coupled continuity: largest residual %.4f x pressure_tol\n", most);
  EXPECT_LE(most, 1.001);
  EXPECT_GT(most, 0.0);
}

namespace {

std::vector<unsigned char> positions_bytes(const CfdDem& sim) {
  const ParticleSnapshot snap = sim.dem().snapshot();
  std::vector<unsigned char> out(snap.position.size() * sizeof(Vec3) * 2);
  std::memcpy(out.data(), snap.position.data(), snap.position.size() * sizeof(Vec3));
  std::memcpy(out.data() + snap.position.size() * sizeof(Vec3), snap.velocity.data(),
              snap.velocity.size() * sizeof(Vec3));
  return out;
}

// Runs 40 gas steps, and 20 then a checkpoint, rewritten by `rewrite`,
// resumed for 20 more: the resumed run must end bitwise like the other.
void expect_resume_continues_bitwise(const std::function<StateBlobs(const StateBlobs&)>& rewrite) {
  ParticleInit init;
  const CfdDemSettings s = small_fluidized(0.05, init);
  CfdDem reference(s, init);
  reference.step(40);
  CfdDem first(s, init);
  first.step(20);
  const StateBlobs state = rewrite(first.save_state());
  CfdDem resumed(s, init);
  resumed.load_state(state);
  resumed.step(20);
  EXPECT_EQ(positions_bytes(resumed), positions_bytes(reference));
  EXPECT_EQ(resumed.gas().face_velocity(1), reference.gas().face_velocity(1));
  EXPECT_EQ(resumed.gas().pressure(), reference.gas().pressure());
  EXPECT_EQ(resumed.time(), reference.time());
}

// The state with dem/start_offset (c = x_0 - v_0 dt) left out and, unless
// `drop_only`, written as the items of checkpoints from before it:
// start_position = c and start_velocity = 0 describe the same c.
StateBlobs without_start_offset(const StateBlobs& state, bool drop_only) {
  StateBlobs out;
  for (const auto& [name, bytes] : state.items) {
    if (name != "dem/start_offset") {
      out.items.emplace_back(name, bytes);
    } else if (!drop_only) {
      out.items.emplace_back("dem/start_position", bytes);
      out.items.emplace_back("dem/start_velocity", std::vector<unsigned char>(bytes.size(), 0));
    }
  }
  return out;
}

}  // namespace

TEST(Restart, ContinuesBitwiseLikeAnUninterruptedRun) {
  expect_resume_continues_bitwise([](const StateBlobs& state) { return state; });
}

// Checkpoints from before the coupling kept c = x_0 - v_0 dt as one array
// held x_0 and v_0 separately; such a checkpoint still resumes the same run,
// and one with neither form is refused, naming the missing item.
TEST(Restart, ACheckpointWithTheOldStartItemsResumesTheSameRun) {
  expect_resume_continues_bitwise([](const StateBlobs& state) {
    StateBlobs old_format = without_start_offset(state, /*drop_only=*/false);
    EXPECT_EQ(old_format.items.size(), state.items.size() + 1) << "the state has no dem/start_offset item";
    return old_format;
  });

  ParticleInit init;
  const CfdDemSettings s = small_fluidized(0.05, init);
  CfdDem first(s, init);
  first.step(5);
  const StateBlobs neither = without_start_offset(first.save_state(), /*drop_only=*/true);
  CfdDem refused(s, init);
  try {
    refused.load_state(neither);
    FAIL() << "a checkpoint without the start items was accepted";
  } catch (const SolverError& e) {
    EXPECT_NE(std::string(e.what()).find("start_position"), std::string::npos) << e.what();
  }
}

namespace {
// The state two runs of one scene must share bit for bit.
void expect_same_state(const CfdDem& a, const CfdDem& b, const std::string& what) {
  EXPECT_EQ(positions_bytes(a), positions_bytes(b)) << what;
  EXPECT_EQ(a.gas().face_velocity(1), b.gas().face_velocity(1)) << what;
  EXPECT_EQ(a.gas().pressure(), b.gas().pressure()) << what;
}
}  // namespace

// Two threads against one: with the shares the threads measure, and with
// lopsided fixed ones. The DEM step, the deposit, its sums, the gather and
// the gas loops cut their ranges by the threads' speeds
// (wetbed/load_balance.hpp): no cut may change a bit.
TEST(GasCoupling, ResultsDoNotDependOnTheThreadCount) {
  ParticleInit init;
  const CfdDemSettings s = small_fluidized(0.05, init);
  omp_set_num_threads(1);
  CfdDem one(s, init);
  one.step(20);
  omp_set_num_threads(2);
  for (const std::vector<double>& shares :
       {std::vector<double>{}, std::vector<double>{0.85, 0.15}, std::vector<double>{0.2, 0.8}}) {
    wetbed::set_fixed_thread_shares(shares);
    CfdDem two(s, init);
    two.step(20);
    expect_same_state(one, two, shares.empty() ? "measured shares" : "thread 0's share " + std::to_string(shares[0]));
  }
  wetbed::set_fixed_thread_shares({});
  omp_set_num_threads(1);
}

// The gas step runs on the whole team or on one thread, whichever the run
// measured faster (solver/src/core/team_size_tuner.hpp), and the choice is made
// again as the bed develops: a two-thread run whose gas step is held on one
// thread, and one whose tuner switches as it measures, end with the bits of
// a one-thread run.
TEST(GasCoupling, TheGasStepsTeamSizeChangesNoResult) {
  ParticleInit init;
  const CfdDemSettings s = small_fluidized(0.05, init);
  omp_set_num_threads(1);
  CfdDem one(s, init);
  one.step(20);
  EXPECT_EQ(one.gas_threads(), 1);
  omp_set_num_threads(2);
  for (const int gas_team : {1, 2, 0}) {
    wetbed::set_fixed_gas_team(gas_team);
    CfdDem two(s, init);
    two.step(20);
    if (gas_team > 0) {
      EXPECT_EQ(two.gas_threads(), gas_team);
    }
    EXPECT_EQ(omp_get_max_threads(), 2) << "the gas step gave its caller back another team size";
    expect_same_state(one, two, "gas team " + std::to_string(gas_team));
  }
  wetbed::set_fixed_gas_team(0);
  omp_set_num_threads(1);
}

// Quiet flight in the coupled bed: quiet particles take the gas step's
// sub-steps with the frozen drag, in registers. Same bits as every particle
// through the pair pass, on one and two threads.
TEST(GasCoupling, QuietFlightChangesNoResult) {
  for (const char* physics : {"dry", "clbv", "lt"})
  for (const int threads : {1, 2}) {
    ParticleInit init;
    CfdDemSettings s = small_fluidized(0.05, init);
    if (std::string(physics) != "dry") {
      s.dem.liquid.wet = true;
      s.dem.liquid.surface_tension = 10.0 * kDp * kDp * 1600.0 * 9.81 / 6.0;  // Bo 10
      s.dem.liquid.Lambda = 0.0061;
      if (std::string(physics) == "lt") s.dem.liquid.model = LiquidModel::Transfer;
    }
    SCOPED_TRACE(std::string(physics) + ", " + std::to_string(threads) + " threads");
    omp_set_num_threads(threads);
    CfdDem plain(s, init), quiet(s, init);
    plain.dem().set_quiet_flight(false);
    plain.step(30);
    quiet.step(30);
    EXPECT_EQ(plain.dem().quiet_particle_steps(), 0);
    EXPECT_GT(static_cast<double>(quiet.dem().quiet_particle_steps()),
              0.5 * 30.0 * plain.substeps() * static_cast<double>(plain.dem().particle_count()));
    expect_same_state(plain, quiet, std::to_string(threads) + " threads");
    const StateBlobs a = plain.dem().save_state(), b = quiet.dem().save_state();
    ASSERT_EQ(a.items.size(), b.items.size());
    for (size_t k = 0; k < a.items.size(); ++k)
      EXPECT_TRUE(a.items[k].second == b.items[k].second) << a.items[k].first << " differs";
  }
  omp_set_num_threads(1);
}

// The coupled kernel with pair lanes against one pair at a time (the pair
// law's bits are checked in depth in test_granular_gas, PairLanes).
TEST(GasCoupling, PairLanesChangeNoResult) {
  for (const char* physics : {"dry", "clbv"})
  for (const int threads : {1, 2}) {
    ParticleInit init;
    CfdDemSettings s = small_fluidized(0.3, init);
    // Moving particles, so that contacts and bridges form within the run.
    Random rng(11);
    for (Vec3& v : init.velocity) v = Vec3{rng.normal(), rng.normal(), rng.normal()} * 0.2;
    if (std::string(physics) != "dry") {
      s.dem.liquid.wet = true;
      s.dem.liquid.surface_tension = 10.0 * kDp * kDp * 1600.0 * 9.81 / 6.0;  // Bo 10
      s.dem.liquid.Lambda = 0.0061;
    }
    SCOPED_TRACE(std::string(physics) + ", " + std::to_string(threads) + " threads");
    omp_set_num_threads(threads);
    CfdDem one(s, init), lanes(s, init);
    one.dem().set_pair_mode(DemEngine::PairMode::OnePairAtATime);
    lanes.dem().set_pair_mode(DemEngine::PairMode::Lanes);
    one.step(30);
    lanes.step(30);
    EXPECT_GT(one.dem().diagnostics().contacts, 10);
    if (std::string(physics) != "dry") {
      EXPECT_GT(one.dem().diagnostics().bridges, 10);
    }
    expect_same_state(one, lanes, std::to_string(threads) + " threads");
    const StateBlobs a = one.dem().save_state(), b = lanes.dem().save_state();
    ASSERT_EQ(a.items.size(), b.items.size());
    for (size_t k = 0; k < a.items.size(); ++k)
      EXPECT_TRUE(a.items[k].second == b.items[k].second) << a.items[k].first << " differs";
  }
  omp_set_num_threads(1);
}

namespace {

Scene small_fluidized_scene(double t_end) {
  auto values = test::small_wet_bed(t_end);
  values["snapshot_every"] = 0.002;
  return make_scene(Preset::Fluidized, values);
}

}  // namespace

TEST(Restart, ACheckpointedRunEndsExactlyLikeAnUninterruptedOne) {
  const Scene scene = small_fluidized_scene(0.005);
  const RunResult reference = run_scene(scene);
  const std::string ckpt = ::testing::TempDir() + "wetbed-restart-" + std::to_string(::getpid()) + ".h5";
  RunOptions first;
  first.checkpoint_path = ckpt;
  first.stop_after_gas_steps = 330;  // not on a sample boundary
  const RunResult stopped = run_scene(scene, first);
  ASSERT_TRUE(stopped.interrupted);
  EXPECT_EQ(stopped.summary.text_or("stop_reason", ""), "interrupted");
  // The header alone: the same scene and version as the whole file, no state.
  const Checkpoint whole = read_checkpoint(ckpt), header = read_checkpoint_header(ckpt);
  EXPECT_EQ(header.scene_toml, whole.scene_toml);
  EXPECT_EQ(header.solver_version, solver_version());
  EXPECT_EQ(whole.solver_version, solver_version());
  EXPECT_TRUE(header.state.items.empty());
  EXPECT_GT(whole.state.items.size(), 10u);
  RunOptions second;
  second.restart_path = ckpt;
  const RunResult resumed = run_scene(scene, second);
  ASSERT_FALSE(resumed.interrupted);
  EXPECT_EQ(resumed.summary.find("resumed_from_build"), nullptr);  // the same build
  EXPECT_EQ(resumed.final_state.position, reference.final_state.position);
  EXPECT_EQ(resumed.final_state.velocity, reference.final_state.velocity);
  EXPECT_EQ(resumed.timeseries.time, reference.timeseries.time);
  EXPECT_EQ(resumed.timeseries.slip, reference.timeseries.slip);
  EXPECT_EQ(resumed.timeseries.bridges, reference.timeseries.bridges);
  EXPECT_GT(reference.timeseries.bridges.back(), 0);  // the wet pair history went through the checkpoint
  // The analysis samples went through it too.
  ASSERT_TRUE(resumed.has_filtered_drag);
  EXPECT_EQ(resumed.filtered_drag.beta, reference.filtered_drag.beta);
  EXPECT_EQ(resumed.filtered_drag.count, reference.filtered_drag.count);
  EXPECT_EQ(resumed.summary.number("agglomerate_mean_size"), reference.summary.number("agglomerate_mean_size"));
  ASSERT_EQ(resumed.snapshots.size(), reference.snapshots.size());
  EXPECT_EQ(resumed.snapshots.front().position, reference.snapshots.front().position);
  std::remove(ckpt.c_str());
}

TEST(Restart, ACheckpointOfAnotherSceneIsRefused) {
  const std::string ckpt = ::testing::TempDir() + "wetbed-restart-other-" + std::to_string(::getpid()) + ".h5";
  RunOptions first;
  first.checkpoint_path = ckpt;
  first.stop_after_gas_steps = 3;
  run_scene(small_fluidized_scene(0.001), first);
  Scene other = small_fluidized_scene(0.001);
  other.values["Bo"] = 10.0;
  RunOptions second;
  second.restart_path = ckpt;
  try {
    run_scene(other, second);
    FAIL() << "expected a SceneError";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("another scene"), std::string::npos) << e.what();
  }
  // A longer t_end is allowed: the run is extended.
  RunOptions third;
  third.restart_path = ckpt;
  EXPECT_NO_THROW(run_scene(small_fluidized_scene(0.0012), third));
  std::remove(ckpt.c_str());
}

namespace {

// Replaces the file's root text attribute `name` (as another build would have written it).
void set_root_text_attribute(const std::string& path, const char* name, const std::string& value) {
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  if (H5Aexists(file, name) > 0) H5Adelete(file, name);
  const hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, value.size());
  const hid_t space = H5Screate(H5S_SCALAR);
  const hid_t attr = H5Acreate2(file, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
  EXPECT_GE(H5Awrite(attr, type, value.data()), 0);
  H5Aclose(attr);
  H5Sclose(space);
  H5Tclose(type);
  H5Fclose(file);
}

}  // namespace

// A checkpoint records the build that wrote it; another build's (or one
// that recorded none) is refused, since a resume is bitwise equal to an
// uninterrupted run only on one build, unless any build is allowed.
TEST(Restart, ACheckpointOfAnotherBuildIsRefusedUnlessAnyBuildIsAllowed) {
  const std::string ckpt = ::testing::TempDir() + "wetbed-restart-build-" + std::to_string(::getpid()) + ".h5";
  RunOptions first;
  first.checkpoint_path = ckpt;
  first.stop_after_gas_steps = 3;
  run_scene(small_fluidized_scene(0.001), first);
  EXPECT_EQ(read_checkpoint_header(ckpt).solver_build, solver_build());
  EXPECT_EQ(solver_build().rfind(solver_version() + "+", 0), 0u) << solver_build();
  const std::string scene_toml = small_fluidized_scene(0.001).to_toml();
  EXPECT_NO_THROW(read_restart_checkpoint(ckpt, scene_toml));
  set_root_text_attribute(ckpt, "solver_build", solver_version() + "+0123456789ab.00000000 cpu avx2");
  try {
    read_restart_checkpoint(ckpt, scene_toml);
    FAIL() << "expected a SolverError";
  } catch (const SolverError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("0123456789ab"), std::string::npos) << what;
    EXPECT_NE(what.find(solver_build()), std::string::npos) << what;
    EXPECT_NE(what.find("--restart-any-build"), std::string::npos) << what;
  }
  RunOptions any;
  any.restart_path = ckpt;
  EXPECT_THROW(run_scene(small_fluidized_scene(0.001), any), SolverError);
  any.restart_any_build = true;
  // Stopped again, by this build: the record of the other build goes on in
  // its checkpoint, and the final result still names it.
  const std::string ckpt2 = ckpt + ".2";
  any.checkpoint_path = ckpt2;
  any.stop_after_gas_steps = 2;
  EXPECT_TRUE(run_scene(small_fluidized_scene(0.001), any).interrupted);
  EXPECT_EQ(read_checkpoint_header(ckpt2).solver_build, solver_build());
  RunOptions last;
  last.restart_path = ckpt2;  // this build's checkpoint: no --restart-any-build needed
  const RunResult resumed = run_scene(small_fluidized_scene(0.001), last);
  EXPECT_FALSE(resumed.interrupted);
  EXPECT_EQ(resumed.summary.text_or("solver_build", ""), solver_build());
  EXPECT_NE(resumed.summary.text_or("resumed_from_build", "").find("0123456789ab"), std::string::npos);
  std::remove(ckpt.c_str());
  std::remove(ckpt2.c_str());
}

// The clamped cells are reported per sample: none in a dilute bed, many in a
// bed at phi 0.29 with phi_max 0.3 (the deposited phi scatters around the mean).
TEST(FluidizedRun, TheTimeSeriesCountsTheCellsClampedToPhiMax) {
  const RunResult dilute = run_scene(small_fluidized_scene(0.0006));
  ASSERT_EQ(dilute.timeseries.phi_clamped_cells.size(), dilute.timeseries.time.size());
  for (int64_t c : dilute.timeseries.phi_clamped_cells) EXPECT_EQ(c, 0);
  EXPECT_EQ(dilute.summary.number("phi_clamped_cells_max"), 0.0);
  Scene dense = small_fluidized_scene(0.0006);
  dense.values["phi"] = 0.29;
  dense.values["phi_max"] = 0.3;
  const RunResult r = run_scene(dense);
  ASSERT_EQ(r.timeseries.phi_clamped_cells.size(), r.timeseries.time.size());
  const int64_t cells = 6 * 24 * 6;
  int64_t most = 0;
  for (int64_t c : r.timeseries.phi_clamped_cells) {
    EXPECT_GE(c, 0);
    EXPECT_LE(c, cells);
    most = std::max(most, c);
  }
  EXPECT_GT(most, 0);
  EXPECT_EQ(r.summary.number("phi_clamped_cells_max"), static_cast<double>(most));
}

// The gas starts at the slip where the drag the particles feel balances
// their buoyant weight: with a coarse-grid correction that is the corrected
// drag (it was the uncorrected law's, 8 % too little at phi 0.05).
TEST(FluidizedRun, TheInitialSlipBalancesTheCorrectedDrag) {
  for (const char* correction : {"none", "dry-filtered"}) {
    SCOPED_TRACE(correction);
    Scene scene = small_fluidized_scene(0.0003);
    scene.values["drag_correction"] = std::string(correction);
    const RunResult r = run_scene(scene);
    const double dp = scene.real("dp"), rho_p = scene.real("rho_p"), g = scene.real("g");
    const GasProperties gp{scene.real("rho_g"), scene.real("mu_g")};
    const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
    const double h = scene.real("cell_size");  // the box is Nx x Ny x Nz cells of this size
    const double box = static_cast<double>(scene.integer("Nx") * scene.integer("Ny") * scene.integer("Nz")) * h * h * h;
    const double phi = r.summary.number("particles") * vp / box;
    const double weight = vp * (rho_p - (phi * rho_p + (1.0 - phi) * gp.rho_g)) * g;
    // The gas of the first sample (t = 0, uniform; the particles' stored
    // half-step velocity is already -g_eff dt_p / 2, so the sampled slip is
    // 1.5e-5 off). The uncorrected start of a corrected scene was 7.5 % off.
    const double slip = r.timeseries.gas_velocity_favre.front().y;
    const double factor = std::string(correction) == "none" ? 1.0 : dry_filtered_drag_correction(phi);
    EXPECT_NEAR(factor * BeetstraDrag::coefficient(phi, slip, dp, gp) * slip / weight, 1.0, 1e-9);
  }
}

// A checkpoint whose state this build cannot load (an item missing, as in
// another build's layout) is an UnusableCheckpoint, which a worker answers by
// starting from t = 0, not a solver error that fails the job.
TEST(Restart, AStateThatDoesNotFitIsAnUnusableCheckpoint) {
  const std::string ckpt = ::testing::TempDir() + "wetbed-restart-layout-" + std::to_string(::getpid()) + ".h5";
  RunOptions first;
  first.checkpoint_path = ckpt;
  first.stop_after_gas_steps = 3;
  const Scene scene = small_fluidized_scene(0.001);
  run_scene(scene, first);
  Checkpoint cp = read_checkpoint(ckpt);
  StateBlobs fewer;
  for (const auto& item : cp.state.items)
    if (item.first.rfind("gas/", 0) != 0) fewer.items.push_back(item);
  ASSERT_LT(fewer.items.size(), cp.state.items.size());
  write_checkpoint(ckpt, cp.scene_toml, fewer);
  RunOptions again;
  again.restart_path = ckpt;
  try {
    run_scene(scene, again);
    FAIL() << "expected an UnusableCheckpoint";
  } catch (const UnusableCheckpoint& e) {
    EXPECT_NE(std::string(e.what()).find("does not fit"), std::string::npos) << e.what();
  }
  std::remove(ckpt.c_str());
}

TEST(FluidizedRun, SummaryAndTimeSeriesAreFiniteAndSensible) {
  const RunResult r = run_scene(small_fluidized_scene(0.006));
  const TimeSeries& ts = r.timeseries;
  ASSERT_EQ(ts.slip.size(), ts.time.size());
  ASSERT_EQ(ts.pressure_iterations.size(), ts.time.size());
  EXPECT_NEAR(r.summary.number("v_t"), 0.5062, 5e-4);
  // Starts at the homogeneous slip (0.3502 / 0.5062 = 0.692), stays finite.
  EXPECT_NEAR(ts.slip_over_vt.front(), 0.3502 / 0.5062, 2e-3);
  for (size_t k = 0; k < ts.size(); ++k) {
    ASSERT_TRUE(std::isfinite(ts.slip_over_vt[k]));
    ASSERT_TRUE(std::isfinite(ts.granular_temperature[k]));
    if (k > 0) {
      EXPECT_GT(ts.pressure_iterations[k], 0);
    }
  }
  EXPECT_GT(r.summary.number("Z_final"), 0.0);  // wet: bridges formed
  EXPECT_EQ(r.summary.text_or("physics_variant", ""), "wet-clbv-mikami-coupled");
}

namespace {

void expect_block_places_match_the_one_point_placer(const GasGrid& g) {
  SCOPED_TRACE("grid " + std::to_string(g.n[0]) + "x" + std::to_string(g.n[1]) + "x" + std::to_string(g.n[2]));
  const TrilinearKernel::Placer placer(g);
  const Vec3 box = g.box();
  std::vector<Vec3> x;
  uint64_t state = 12345;
  const auto uniform = [&] {  // a small LCG: the test needs no library generator
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) * 0x1.0p-53;
  };
  for (int i = 0; i < 1000; ++i) x.push_back({uniform() * box.x, uniform() * box.y, uniform() * box.z});
  // Exactly at cell centres, just below them (s rounds up to an integer),
  // on the box faces, and far outside (more than one periodic shift).
  for (int k = 0; k < 5; ++k) {
    const double c = (k + 0.5) * g.h;
    x.push_back({c, c, c});
    x.push_back({std::nextafter(c, 0.0), std::nextafter(c, 0.0), c});
  }
  // Points a few ulp below the first cell centre, where s - floor(s) is a
  // hair below 1 (or, without a fused s = x / h - 0.5, rounds to 1 and the
  // placer moves the point up onto the centre).
  double below = 0.5 * g.h;
  for (int k = 0; k < 16; ++k) {
    below = std::nextafter(below, 0.0);
    x.push_back({below, below, below});
  }
  // Just past the upper faces: one periodic shift down.
  x.push_back({box.x + 0.1 * g.h, box.y + 0.3 * g.h, box.z + 0.49 * g.h});
  x.push_back({0.0, 0.0, 0.0});
  x.push_back({std::nextafter(box.x, 0.0), std::nextafter(box.y, 0.0), std::nextafter(box.z, 0.0)});
  x.push_back({-2.3 * box.x, 3.7 * box.y, 0.5 * box.z});
  for (int i = 0; i < 70; ++i) x.push_back({uniform() * box.x, uniform() * box.y, uniform() * box.z});
  std::vector<TrilinearKernel::Place> block(x.size());
  TrilinearKernel::place_all(placer, x.data(), static_cast<int64_t>(x.size()), block.data());
  for (size_t i = 0; i < x.size(); ++i) {
    const TrilinearKernel::Place one = placer(x[i]);
    EXPECT_EQ(0, std::memcmp(one.frac, block[i].frac, sizeof one.frac)) << "point " << i;
    EXPECT_EQ(one.lo_cell, block[i].lo_cell) << "point " << i;
    EXPECT_EQ(one.lo_z, block[i].lo_z) << "point " << i;
    EXPECT_EQ(one.wraps, block[i].wraps) << "point " << i;
    for (int d = 0; d < 3; ++d) {
      EXPECT_GE(block[i].frac[d], 0.0);
      EXPECT_LT(block[i].frac[d], 1.0);
    }
  }
  // A point at a cell centre sits on that cell with zero fractions.
  const double c = 2.5 * g.h;
  const TrilinearKernel::Place p = placer({c, c, c});
  EXPECT_EQ(p.lo_cell, g.index(g.n[0] > 2 ? 2 : 0, 2, 2));
  EXPECT_EQ(p.frac[1], 0.0);
}

}  // namespace

TEST(TrilinearKernel, BlockPlacesMatchTheOnePointPlacerBitForBit) {
  GasGrid g;
  g.n[0] = 6;
  g.n[1] = 24;
  g.n[2] = 6;
  g.h = 4.45e-4;
  expect_block_places_match_the_one_point_placer(g);
  g.n[0] = 1;  // a one-cell axis wraps onto itself
  expect_block_places_match_the_one_point_placer(g);
}
