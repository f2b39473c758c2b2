// docs/verification.md, DEM table: the closed periodic granular gas (momentum,
// energy), thread-count reproducibility, liquid conservation of the LT model,
// NaN detection.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <utility>
#include <vector>

#include "wetbed/core/errors.hpp"
#include "wetbed/core/load_balance.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/io/state_blobs.hpp"

using namespace wetbed;

namespace {

// About 500 particles per 0.05 of phi in a 2 x 4 x 2 mm box: collisions every few hundred
// steps per particle, cheap enough for the default suite.
std::map<std::string, SceneValue> small_gas(double phi) {
  return {{"Lx", 0.002}, {"Ly", 0.004}, {"Lz", 0.002}, {"phi", phi}, {"rms_velocity", 0.1}, {"seed", int64_t{3}}};
}

RunResult run_gas(std::map<std::string, SceneValue> v, int threads = 0) {
  RunOptions o;
  o.threads = threads;
  return run_scene(make_scene(Preset::HomogeneousCooling, v), o);
}

}  // namespace

TEST(GranularGas, TotalMomentumConstantDryAndWet) {
  for (bool wet : {false, true}) {
    auto v = small_gas(0.15);
    v["t_end"] = 0.003;
    if (wet) {
      v["Bo"] = 25.0;
      v["Lambda"] = 0.015;
    }
    const RunResult r = run_gas(v);
    const TimeSeries& ts = r.timeseries;
    // Scale: sum m |v| at the start.
    const double m = r.scene.material().mass();
    const double scale = m * 0.1 * std::sqrt(3.0) * static_cast<double>(r.final_state.velocity.size());
    ASSERT_GT(ts.contacts.back() + ts.bridges.back(), 0) << "the test needs collisions";
    for (size_t k = 0; k < ts.size(); ++k) {
      const Vec3 dp = ts.momentum[k] - ts.momentum[0];
      EXPECT_LT(norm(dp) / scale, 1e-12) << "sample " << k << (wet ? " wet" : " dry");
    }
  }
}

// docs/verification.md's granular-gas cooling (phi 0.05, rms 0.1 m/s per
// component, Table 1 contacts, 20 ms) in an eighth of its box: 8019 particles.
// LAMMPS 29 Sep 2021 (pair gran/hooke/history) from this very start keeps
// KE(20 ms)/KE(0) = 0.235421 of the translational energy and 0.377387 of
// translational plus rotational (scripts/bench/lammps-cooling.sh --box
// "0.004 0.016 0.004" --seeds 1). The runs part ways after a few collisions,
// so a run's ratio is one sample: over seeds 1-8 wetbed's differed from
// LAMMPS's by -1.1 to +1.4 % (both ratios). The slider before 2026-12-22
// (spring rescaled to kt |t| = mu |f^n| along t) kept 8.1 to 11.2 % more
// translational energy, 16.5 to 18.7 % more in all.
TEST(GranularGas, FrictionalCoolingMatchesLammpsFromTheSameStart) {
  const RunResult r = run_gas({{"Lx", 0.004}, {"Ly", 0.016}, {"Lz", 0.004}, {"phi", 0.05}, {"rms_velocity", 0.1},
                               {"t_end", 0.02}, {"seed", int64_t{1}}, {"output_every", int64_t{1000}}});
  ASSERT_EQ(r.final_state.velocity.size(), 8019u);
  const TimeSeries& ts = r.timeseries;
  const double translational = ts.kinetic_energy.back() / ts.kinetic_energy.front();
  const double total = (ts.kinetic_energy.back() + ts.rotational_energy.back()) /
                       (ts.kinetic_energy.front() + ts.rotational_energy.front());
  EXPECT_NEAR(translational, 0.235421, 0.03 * 0.235421);
  EXPECT_NEAR(total, 0.377387, 0.03 * 0.377387);
}

TEST(GranularGas, InelasticGasCools) {
  auto v = small_gas(0.15);
  v["t_end"] = 0.005;
  const RunResult r = run_gas(v);
  EXPECT_LT(r.timeseries.kinetic_energy.back(), 0.95 * r.timeseries.kinetic_energy.front());
}

TEST(GranularGas, ElasticFrictionlessGasConservesEnergy) {
  auto v = small_gas(0.2);
  v["gamma_n"] = 0.0;
  v["friction"] = false;
  v["t_end"] = 0.08;  // 8e4 steps, 801 samples; about 2e5 collisions among the 2005 particles
  const RunResult r = run_gas(v);
  const TimeSeries& ts = r.timeseries;
  // The frictionless kernel ran (spins are then not integrated at all, so a
  // check of the rotational energy could not fail; this one can, if the
  // scene's friction = false were not honoured).
  EXPECT_EQ(r.summary.text_or("physics_variant", ""), "dry-frictionless");
  ASSERT_GT(ts.contacts.back(), 100) << "the test needs collisions";
  const auto total = [&](size_t k) { return ts.kinetic_energy[k] + ts.rotational_energy[k] + ts.elastic_energy[k]; };
  const double e0 = total(0);
  const double n = static_cast<double>(ts.size());
  double max_dev = 0.0, st = 0.0, sd = 0.0, stt = 0.0, stde = 0.0;
  for (size_t k = 0; k < ts.size(); ++k) {
    const double d = (total(k) - e0) / e0, t = ts.time[k];
    max_dev = std::max(max_dev, std::abs(d));
    st += t;
    sd += d;
    stt += t * t;
    stde += t * d;
  }
  // Least-squares slope of the relative energy error, times the run length.
  const double drift = (n * stde - st * sd) / (n * stt - st * st) * (ts.time.back() - ts.time.front());
  std::printf("elastic gas over %.3g s: max |E - E0| / E0 %.3e, fitted drift %.3e\n", ts.time.back(), max_dev, drift);
  // Leapfrog (symplectic): each collision leaves an energy error of either
  // sign, so E(t) is a random walk plus a bounded in-contact oscillation
  // (residual about the fit about 8e-6), with no systematic drift. Measured
  // on seeds 3 to 7: max deviation 2.5e-5 to 5.6e-5 (4.7e-5 here), fitted
  // drift -3.3e-5 to +3.9e-5 (-3.3e-5 here). A systematic error per
  // collision of 1e-3 of its pair's energy would give a drift of order 0.2.
  EXPECT_LT(max_dev, 2e-4);
  EXPECT_LT(std::abs(drift), 1e-4);
}

TEST(Threads, ResultsIdenticalForOneAndTwoThreads) {
  for (const char* physics : {"dry", "clbv", "lt"}) {
    auto v = small_gas(0.15);
    v["t_end"] = 0.001;
    if (std::string(physics) != "dry") {
      v["Bo"] = 25.0;
      v["Lambda"] = 0.015;
      v["liquid_model"] = std::string(physics);
    }
    const RunResult one = run_gas(v, 1);
    // The step's particle ranges follow measured thread speeds
    // (wetbed/load_balance.hpp): even and lopsided cuts must agree too.
    for (double share0 : {-1.0, 0.9}) {
      if (share0 > 0) wetbed::set_fixed_thread_shares({share0, 1.0 - share0});
      const RunResult two = run_gas(v, 2);
      wetbed::set_fixed_thread_shares({});
      const auto same = [](const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
        return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec3)) == 0;
      };
      const std::string what = std::string(physics) + (share0 > 0 ? ", thread 0's share 0.9" : ", measured shares");
      EXPECT_TRUE(same(one.final_state.position, two.final_state.position)) << what;
      EXPECT_TRUE(same(one.final_state.velocity, two.final_state.velocity)) << what;
      EXPECT_TRUE(same(one.final_state.angular_velocity, two.final_state.angular_velocity)) << what;
      EXPECT_EQ(one.timeseries.kinetic_energy, two.timeseries.kinetic_energy) << what;
      EXPECT_EQ(one.timeseries.bridges, two.timeseries.bridges) << what;
    }
  }
  omp_set_num_threads(2);
}

TEST(LiquidTransfer, TotalLiquidConservedOverALongRun) {
  auto v = small_gas(0.2);
  v["Bo"] = 25.0;
  v["Lambda"] = 0.015;
  v["liquid_model"] = std::string("lt");
  v["rms_velocity"] = 0.3;  // fast enough that bridges keep forming and breaking
  v["t_end"] = 0.01;
  const RunResult r = run_gas(v);
  const TimeSeries& ts = r.timeseries;
  const double total0 = ts.liquid_total[0];
  const double vp = r.scene.material().volume();
  EXPECT_NEAR(total0, 0.015 * vp * static_cast<double>(r.final_state.position.size()), 1e-9 * total0);
  for (size_t k = 0; k < ts.size(); ++k) ASSERT_NEAR(ts.liquid_total[k], total0, 1e-12 * total0) << "sample " << k;
  // Liquid has moved: free liquid is no longer uniform.
  double lo = 1e300, hi = 0;
  for (double f : r.final_state.free_liquid) {
    lo = std::min(lo, f);
    hi = std::max(hi, f);
    ASSERT_GE(f, 0.0);
  }
  EXPECT_GT(hi - lo, 1e-3 * 0.015 * vp);
  EXPECT_GT(*std::max_element(ts.bridges.begin(), ts.bridges.end()), 0);
}

// Both directed entries of a pair hold its history, bitwise equal
// (dem_system.hpp), and a checkpoint carries both, so that any build that
// reads the file finds each pair's history where it looks. Checked on a wet
// gas dense enough for contacts, bridges and sliding springs.
TEST(Checkpoint, BothEntriesOfAPairCarryItsHistory) {
  for (const char* model : {"clbv", "lt"}) {
    auto v = small_gas(0.2);
    v["Bo"] = 25.0;
    v["Lambda"] = 0.015;
    v["liquid_model"] = std::string(model);
    const Scene sc = make_scene(Preset::HomogeneousCooling, v);
    auto e = make_dem_engine(sc.dem_settings(), initial_state(sc));
    e->step(400);
    const StateBlobs b = e->save_state();
    std::vector<int64_t> offset;
    std::vector<int32_t> partner;
    std::vector<uint8_t> flags;
    std::vector<Vec3> spring;
    b.get("offset", offset);
    b.get("partner", partner);
    b.get("flags", flags);
    b.get("spring", spring);
    ASSERT_EQ(flags.size(), partner.size());
    ASSERT_EQ(spring.size(), partner.size());
    int64_t active = 0, sliding = 0;
    for (size_t i = 0; i + 1 < offset.size(); ++i) {
      for (int64_t e1 = offset[i]; e1 < offset[i + 1]; ++e1) {
        const auto j = static_cast<size_t>(partner[static_cast<size_t>(e1)]);
        int64_t e2 = -1;
        for (int64_t m = offset[j]; m < offset[j + 1]; ++m)
          if (partner[static_cast<size_t>(m)] == static_cast<int32_t>(i)) e2 = m;
        ASSERT_GE(e2, 0) << "pair " << i << "-" << j << " listed by one side only (" << model << ")";
        EXPECT_EQ(flags[static_cast<size_t>(e1)], flags[static_cast<size_t>(e2)]) << model;
        EXPECT_EQ(0, std::memcmp(&spring[static_cast<size_t>(e1)], &spring[static_cast<size_t>(e2)], sizeof(Vec3)))
            << model;
        active += flags[static_cast<size_t>(e1)] != 0;
        sliding += norm2(spring[static_cast<size_t>(e1)]) > 0.0;
      }
    }
    EXPECT_GT(active, 0) << "the test needs contacts or bridges (" << model << ")";
    EXPECT_GT(sliding, 0) << "the test needs tangential springs (" << model << ")";
  }
}

// interacting_pairs (the benches' pairs_per_particle) counts each pair that
// touches or holds a bridge once: dry, the contacts; with constant-volume
// bridges, which form at the first touch, the bridges; with liquid transfer
// between the larger count and the sum.
TEST(Diagnostics, InteractingPairsCountEachTouchingOrBridgedPairOnce) {
  for (const char* physics : {"dry", "clbv", "lt"}) {
    auto v = small_gas(0.2);
    if (std::string(physics) != "dry") {
      v["Bo"] = 25.0;
      v["Lambda"] = 0.015;
      v["liquid_model"] = std::string(physics);
    }
    const Scene sc = make_scene(Preset::HomogeneousCooling, v);
    auto e = make_dem_engine(sc.dem_settings(), initial_state(sc));
    e->step(400);
    const DemDiagnostics d = e->diagnostics();
    ASSERT_GT(d.contacts, 0) << physics;
    if (std::string(physics) == "dry") {
      EXPECT_EQ(d.interacting_pairs, d.contacts);
    } else if (std::string(physics) == "clbv") {
      EXPECT_GT(d.bridges, d.contacts) << "bridges outlive their contacts";
      EXPECT_EQ(d.interacting_pairs, d.bridges);
    } else {
      EXPECT_GE(d.interacting_pairs, std::max(d.contacts, d.bridges));
      EXPECT_LE(d.interacting_pairs, d.contacts + d.bridges);
    }
  }
}

// Quiet flight (docs/dem-model.md): particles out of reach of every pair
// force take a window's steps without the pair pass. It must change no bit
// of the state (positions, velocities, spins, histories, liquid, drift
// bound), for every physics and thread count, also when the steps are asked
// for in pieces that cut the windows short, and it must actually fly most
// particles of a dilute gas (else this test would compare a run with itself).
TEST(QuietFlight, ChangesNoBitOfTheState) {
  for (const char* physics : {"dry", "frictionless", "clbv", "lt"}) {
    auto v = small_gas(0.05);
    v["rms_velocity"] = 0.1;
    if (std::string(physics) == "frictionless") v["friction"] = false;
    if (std::string(physics) == "clbv" || std::string(physics) == "lt") {
      v["Bo"] = 25.0;
      v["Lambda"] = 0.015;
      v["liquid_model"] = std::string(physics);
    }
    const Scene sc = make_scene(Preset::HomogeneousCooling, v);
    for (const int threads : {1, 2}) {
      omp_set_num_threads(threads);
      auto plain = make_dem_engine(sc.dem_settings(), initial_state(sc));
      auto quiet = make_dem_engine(sc.dem_settings(), initial_state(sc));
      plain->set_quiet_flight(false);
      for (const int64_t piece : {1, 7, 10, 23, 59, 400}) {
        plain->step(piece);
        quiet->step(piece);
      }
      const std::string what = std::string(physics) + ", " + std::to_string(threads) + " threads";
      EXPECT_EQ(plain->quiet_particle_steps(), 0) << what;
      const double steps = 500.0 * static_cast<double>(quiet->particle_count());
      EXPECT_GT(static_cast<double>(quiet->quiet_particle_steps()), 0.5 * steps) << what;
      EXPECT_GT(plain->neighbor_rebuilds(), 5) << what << ": the windows must meet rebuilds";
      EXPECT_GT(plain->diagnostics().contacts + plain->diagnostics().bridges, 0) << what;
      const StateBlobs a = plain->save_state(), b = quiet->save_state();
      ASSERT_EQ(a.items.size(), b.items.size());
      for (size_t k = 0; k < a.items.size(); ++k)
        EXPECT_TRUE(a.items[k].second == b.items[k].second) << what << ": " << a.items[k].first << " differs";
    }
  }
  omp_set_num_threads(2);
}

// Pair lanes (solver/src/dem/pair_lanes.hpp) evaluate the pair law over lanes
// of pairs with selects for its branches; every bit must be that of one pair
// at a time, in the pair pass and in the forces output reads. A dense, fast
// gas makes every branch happen: touching and apart, sticking and sliding,
// bridges forming, stretching (h > 0, the law's exp) and rupturing.
TEST(PairLanes, ChangeNoBitOfTheState) {
  for (const char* physics : {"dry", "frictionless", "mikami", "willett"}) {
    auto v = small_gas(0.3);
    v["rms_velocity"] = 0.3;
    if (std::string(physics) == "frictionless") v["friction"] = false;
    const bool wet = std::string(physics) == "mikami" || std::string(physics) == "willett";
    if (wet) {
      v["Bo"] = 5.0;
      v["Lambda"] = 0.01;
      v["bridge_law"] = std::string(physics);
    }
    const Scene sc = make_scene(Preset::HomogeneousCooling, v);
    for (const int threads : {1, 2}) {
      const std::string what = std::string(physics) + ", " + std::to_string(threads) + " threads";
      omp_set_num_threads(threads);
      auto one = make_dem_engine(sc.dem_settings(), initial_state(sc));
      auto lanes = make_dem_engine(sc.dem_settings(), initial_state(sc));
      one->set_pair_mode(DemEngine::PairMode::OnePairAtATime);
      lanes->set_pair_mode(DemEngine::PairMode::Lanes);
      one->set_quiet_flight(false);
      lanes->set_quiet_flight(false);
      int64_t ruptured = 0;
      std::vector<std::pair<int64_t, int64_t>> before;
      for (int piece = 0; piece < 12; ++piece) {
        one->step(50);
        lanes->step(50);
        const DemDiagnostics a = one->diagnostics(), b = lanes->diagnostics();
        EXPECT_EQ(a.kinetic_energy, b.kinetic_energy) << what;
        EXPECT_EQ(a.elastic_energy, b.elastic_energy) << what;
        EXPECT_EQ(a.contacts, b.contacts) << what;
        EXPECT_EQ(a.bridges, b.bridges) << what;
        std::vector<std::pair<int64_t, int64_t>> now;
        for (const BridgePair& p : lanes->bridge_list()) now.emplace_back(p.a, p.b);
        std::sort(now.begin(), now.end());
        for (const auto& p : before) ruptured += !std::binary_search(now.begin(), now.end(), p);
        before = now;
      }
      EXPECT_GT(one->diagnostics().contacts, 10) << what;
      if (wet) {
        EXPECT_GT(one->diagnostics().bridges, 10) << what;
        EXPECT_GT(ruptured, 0) << what << ": the scene must rupture bridges";
      }
      const ParticleSnapshot sa = one->snapshot(), sb = lanes->snapshot();
      // Synchronised velocities take the output's force evaluation.
      EXPECT_TRUE(sa.velocity == sb.velocity) << what << ": output velocities differ";
      EXPECT_TRUE(sa.angular_velocity == sb.angular_velocity) << what << ": output spins differ";
      const StateBlobs a = one->save_state(), b = lanes->save_state();
      ASSERT_EQ(a.items.size(), b.items.size());
      for (size_t k = 0; k < a.items.size(); ++k)
        EXPECT_TRUE(a.items[k].second == b.items[k].second) << what << ": " << a.items[k].first << " differs";
    }
  }
  omp_set_num_threads(2);
}

TEST(NaN, PoisonedVelocityStopsNamingParticleAndStep) {
  const Scene sc = make_scene(Preset::HomogeneousCooling, small_gas(0.05));
  auto e = make_dem_engine(sc.dem_settings(), initial_state(sc));
  e->step(10);
  e->set_velocity(42, Vec3{NAN, 0.0, 0.0});
  try {
    e->step(5);
    FAIL() << "NaN velocity must stop the run";
  } catch (const SolverError& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("particle 42"), std::string::npos) << msg;
    EXPECT_NE(msg.find("step 11"), std::string::npos) << msg;
    EXPECT_NE(msg.find("velocity"), std::string::npos) << msg;
  }
}

TEST(InitialState, RandomPositionsDoNotOverlapAndCountMatchesPhi) {
  Random rng(5);
  const Vec3 box{0.002, 0.004, 0.002};
  const double dp = 1.45e-4;
  const int64_t n = particle_count_for(0.2, box, dp);
  EXPECT_EQ(n, 2005);
  const auto pos = random_positions(n, box, dp, rng);
  for (size_t i = 0; i < pos.size(); ++i)
    for (size_t j = i + 1; j < pos.size(); ++j) {
      Vec3 d = pos[j] - pos[i];
      for (int k = 0; k < 3; ++k) d[k] -= box[k] * std::nearbyint(d[k] / box[k]);
      ASSERT_GE(norm(d), dp);
    }
  EXPECT_EQ(particle_count_for(0.05, {0.008, 0.032, 0.008}, dp), 64150);
}

TEST(InitialState, OverlapsAndParticlesOnPeriodicFacesAreHandled) {
  DemSettings s;
  s.box = {0.002, 0.002, 0.002};
  const double dp = s.material.dp;
  ParticleInit init;
  // Exactly on the faces, overlapping by 10 % across the face.
  init.position = {Vec3{0.0, 0.001, 0.001}, Vec3{0.002 - 0.9 * dp, 0.001, 0.001}, Vec3{0.001, 0.002, 0.0}};
  init.velocity = {Vec3{}, Vec3{}, Vec3{}};
  auto e = make_dem_engine(s, init);
  EXPECT_EQ(e->diagnostics().contacts, 1);
  e->step(2000);
  const auto d = e->diagnostics();
  EXPECT_EQ(d.contacts, 0);  // pushed apart
  EXPECT_TRUE(std::isfinite(d.kinetic_energy));
  EXPECT_LT(norm(d.momentum), 1e-20);
  for (int id = 0; id < 3; ++id) {
    const Vec3 p = e->position_of(id);
    EXPECT_TRUE(p.x >= 0 && p.x < 0.002 && p.y >= 0 && p.y < 0.002 && p.z >= 0 && p.z < 0.002);
  }
}
