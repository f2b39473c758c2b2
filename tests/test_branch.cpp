// Branching a run (docs/model.md, "Branching a run"): a restart whose scene
// changes numerical settings (dt_p, dt_g, the grid, ...) continues from the
// checkpoint's state and records where it came from; a physical change is
// refused naming the key.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numeric>
#include <map>
#include <numbers>
#include <random>
#include <string>

#include "wetbed/run/branch.hpp"
#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/io/result_file.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "small_scenes.hpp"

using namespace wetbed;

namespace {

constexpr double kDp = 1.45e-4;

Scene bed(double t_end, const std::map<std::string, SceneValue>& changes = {}) {
  auto values = test::small_wet_bed(t_end);
  for (const auto& [k, v] : changes) values[k] = v;
  return make_scene(Preset::Fluidized, values);
}

std::string temp_path(const std::string& name) {
  return ::testing::TempDir() + "wetbed-branch-" + name + "-" + std::to_string(::getpid()) + ".h5";
}

// A checkpoint of the small bed after `gas_steps` gas steps.
std::string checkpoint_after(int64_t gas_steps, const std::string& name, const Scene& scene = bed(0.005)) {
  const std::string path = temp_path(name);
  RunOptions o;
  o.checkpoint_path = path;
  o.stop_after_gas_steps = gas_steps;
  EXPECT_TRUE(run_scene(scene, o).interrupted);
  return path;
}

RunResult restart(const Scene& scene, const std::string& ckpt, const std::string& label = "") {
  RunOptions o;
  o.restart_path = ckpt;
  o.restart_label = label;
  return run_scene(scene, o);
}

std::string refusal(const Scene& scene, const std::string& ckpt) {
  try {
    restart(scene, ckpt);
  } catch (const SceneError& e) {
    return e.what();
  }
  return "(accepted)";
}

std::string text(const RunResult& r, const std::string& key) { return r.summary.text_or(key, "(missing)"); }

std::string read_text_attribute(hid_t obj, const char* name) {
  const hid_t a = H5Aopen(obj, name, H5P_DEFAULT);
  if (a < 0) return "(missing)";
  const hid_t type = H5Aget_type(a);
  std::string s(H5Tget_size(type), '\0');
  H5Aread(a, type, s.data());  // fixed-length UTF-8, as the solver writes it
  H5Tclose(type);
  H5Aclose(a);
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}

double gas_mass(const CfdDem& sim) {
  const std::vector<double>& eps = sim.gas().eps();
  return sim.gas().settings().rho_g * sim.gas().grid().cell_volume() * std::accumulate(eps.begin(), eps.end(), 0.0);
}

}  // namespace

// Each key has one role; the numerical ones are those the issue names, and
// every key of the schema has a role (Physical by default).
TEST(Branch, KeysHaveTheirRoles) {
  for (const char* k : {"dt_p", "dt_g", "drag_correction", "c_wet", "pressure_tol", "Nx", "Ny", "Nz", "cell_size"})
    EXPECT_EQ(branch_role(k), BranchRole::Numerical) << k;
  for (const char* k : {"t_end", "sem_tol", "sem_min_time", "output_every", "filter_cells", "snapshot_every"})
    EXPECT_EQ(branch_role(k), BranchRole::Run) << k;
  for (const char* k : {"Bo", "Lambda", "mu_pp", "kn", "dp", "rho_p", "rho_g", "mu_g", "phi", "Lx", "drag_law",
                        "coupling", "friction", "seed", "neighbor_skin_over_dp", "phi_max", "preset"})
    EXPECT_EQ(branch_role(k), BranchRole::Physical) << k;
  for (const char* k : {"branch_seed", "branch_kick"}) EXPECT_EQ(branch_role(k), BranchRole::Replicate) << k;
}

TEST(Branch, StepsAtSplitsATimeIntoWholeStepsAndAnOrigin) {
  EXPECT_EQ(steps_at(0.0033, 1e-5).first, 330);
  EXPECT_EQ(steps_at(0.0033, 1e-5).second, 0.0);
  const auto [k, origin] = steps_at(0.00331, 2e-5);
  EXPECT_EQ(k, 165);
  EXPECT_NEAR(origin, 1e-5, 1e-15);
  EXPECT_EQ(steps_to(0.005, 0.0, 1e-5), 500);
  EXPECT_EQ(steps_to(0.005, 1e-5, 2e-5), 250);  // the first step at or after t_end: 1e-5 + 250 x 2e-5
}

// A physical key that differs is refused, naming the key and both values;
// several are all named; the box must stay the box.
TEST(Branch, APhysicalChangeIsRefusedNamingTheKeyAndBothValues) {
  const std::string ckpt = checkpoint_after(3, "physical");
  std::string msg = refusal(bed(0.005, {{"mu_pp", 0.3}}), ckpt);
  EXPECT_NE(msg.find("'mu_pp' = 0.3 here, 0.5 in the checkpoint"), std::string::npos) << msg;
  EXPECT_NE(msg.find("another scene"), std::string::npos) << msg;
  EXPECT_NE(msg.find(ckpt), std::string::npos) << msg;
  msg = refusal(bed(0.005, {{"Bo", 10.0}, {"rho_g", 1.2}, {"dt_p", 5e-7}}), ckpt);
  EXPECT_NE(msg.find("'Bo' = 10 here, 25 in the checkpoint"), std::string::npos) << msg;
  EXPECT_NE(msg.find("'rho_g' = 1.2 here, 2.28 in the checkpoint"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("'dt_p'"), std::string::npos) << "a numerical key was refused: " << msg;
  msg = refusal(bed(0.005, {{"seed", int64_t{2}}}), ckpt);
  EXPECT_NE(msg.find("'seed' = 2 here, 1 in the checkpoint (the checkpoint's particles were placed with it)"),
            std::string::npos)
      << msg;
  // Fewer cells of the same size: another box.
  msg = refusal(bed(0.005, {{"Nx", int64_t{3}}}), ckpt);
  EXPECT_NE(msg.find("'Lx'"), std::string::npos) << msg;
  std::remove(ckpt.c_str());
}

// A branch that changes only a run key the trajectory does not depend on
// goes the branch's way (step counts rebased, the coupling refreshed) and
// still ends bitwise like the uninterrupted run: the rebasing and refresh
// change no bit when the numerics stay.
TEST(Branch, ABranchThatChangesNoNumericsFollowsTheUninterruptedRunBitwise) {
  const Scene scene = bed(0.005);
  const RunResult reference = run_scene(scene);
  const std::string ckpt = checkpoint_after(330, "same");
  const RunResult branched = restart(bed(0.005, {{"sem_min_time", 0.004}}), ckpt);
  EXPECT_EQ(text(branched, "branched_keys"), "sem_min_time 0 -> 0.004");
  EXPECT_EQ(branched.final_state.position, reference.final_state.position);
  EXPECT_EQ(branched.final_state.velocity, reference.final_state.velocity);
  EXPECT_EQ(branched.timeseries.time, reference.timeseries.time);
  EXPECT_EQ(branched.timeseries.slip, reference.timeseries.slip);
  EXPECT_EQ(branched.timeseries.bridges, reference.timeseries.bridges);
  // A plain restart records no branch and keeps the scene's hash.
  const RunResult plain = restart(scene, ckpt);
  EXPECT_EQ(plain.summary.find("branched_from"), nullptr);
  EXPECT_EQ(text(plain, "scene_hash"), scene_hash(scene.to_toml()));
  EXPECT_EQ(plain.final_state.position, reference.final_state.position);
  std::remove(ckpt.c_str());
}

// checkpoint_at_end leaves the end state: a run to 3 ms continued to 5 ms
// is bitwise the run to 5 ms (without it only a stop writes a checkpoint).
TEST(Branch, AFinishedRunLeavesItsEndStateToContinueFrom) {
  const RunResult reference = run_scene(bed(0.005));
  const std::string ckpt = temp_path("end");
  RunOptions o;
  o.checkpoint_path = ckpt;
  o.checkpoint_at_end = true;
  std::vector<double> written;
  o.checkpoint_written = [&](const std::string&, double t) { written.push_back(t); };
  const RunResult first = run_scene(bed(0.003), o);
  EXPECT_FALSE(first.interrupted);
  ASSERT_EQ(written.size(), 1u);
  EXPECT_NEAR(written[0], 0.003, 1e-9);
  const RunResult continued = restart(bed(0.005), ckpt);
  EXPECT_EQ(continued.final_state.position, reference.final_state.position);
  EXPECT_EQ(continued.final_state.velocity, reference.final_state.velocity);
  EXPECT_EQ(continued.timeseries.slip, reference.timeseries.slip);
  std::remove(ckpt.c_str());
  // Off (the default), a run that is not stopped writes none.
  RunOptions off;
  off.checkpoint_path = temp_path("none");
  run_scene(bed(0.001), off);
  EXPECT_FALSE(std::filesystem::exists(off.checkpoint_path));
}

// dt_p halved at 3.3 ms: the run goes on with twice the sub-steps, its time
// continuous, and records the branch (also in the result file).
TEST(Branch, AChangedParticleStepRunsAndRecordsTheBranch) {
  const std::string ckpt = checkpoint_after(330, "dtp");
  const Scene scene = bed(0.005, {{"dt_p", 5e-7}});
  const RunResult r = restart(scene, ckpt);
  EXPECT_EQ(text(r, "stop_reason"), "t_end");
  EXPECT_DOUBLE_EQ(r.summary.number("t_end_s"), 0.005);
  EXPECT_EQ(r.summary.number("substeps"), 20.0);
  EXPECT_EQ(text(r, "branched_from"), ckpt);
  EXPECT_EQ(text(r, "branched_keys"), "dt_p 1e-06 -> 5e-07");
  EXPECT_DOUBLE_EQ(r.summary.number("branched_from_time_s"), 0.0033);
  const std::string plain_hash = scene_hash(bed(0.005).to_toml());
  EXPECT_EQ(text(r, "branched_from_scene_hash"), plain_hash);
  EXPECT_EQ(text(r, "scene_hash"),
            branched_scene_hash(scene.to_toml(), {plain_hash, r.summary.number("branched_from_time_s")}));
  EXPECT_NE(text(r, "scene_hash"), branched_scene_hash(scene.to_toml(), {plain_hash, 0.0034}));
  EXPECT_NE(text(r, "scene_hash"), scene_hash(scene.to_toml()));
  // The samples go on every 100 particle steps of the new dt_p: every 50 us.
  const std::vector<double>& t = r.timeseries.time;
  ASSERT_GE(t.size(), 3u);
  for (size_t k = 1; k < t.size(); ++k) ASSERT_GT(t[k], t[k - 1]) << k;
  EXPECT_NEAR(t[t.size() - 1] - t[t.size() - 2], 5e-5, 1e-15);
  EXPECT_NEAR(t.back(), 0.005, 1e-15);
  for (double s : r.timeseries.slip_over_vt) ASSERT_TRUE(std::isfinite(s));
  // It is another trajectory than the unbranched run's, close to it.
  const RunResult unbranched = restart(bed(0.005), ckpt);
  EXPECT_NE(r.final_state.position, unbranched.final_state.position);
  EXPECT_NEAR(r.timeseries.slip_over_vt.back(), unbranched.timeseries.slip_over_vt.back(), 0.05);
  // The result file's /summary carries the record.
  const std::string out = temp_path("dtp-result");
  write_result_file(out, r);
  const hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const hid_t g = H5Gopen2(f, "summary", H5P_DEFAULT);
  EXPECT_EQ(read_text_attribute(g, "branched_from"), ckpt);
  EXPECT_EQ(read_text_attribute(g, "branched_keys"), "dt_p 1e-06 -> 5e-07");
  EXPECT_EQ(read_text_attribute(g, "branched_from_scene_hash"), plain_hash);
  EXPECT_EQ(read_text_attribute(g, "branched_from_time_s_units"), "s");
  EXPECT_GT(H5Aexists(g, "branched_from_time_s"), 0);
  H5Gclose(g);
  H5Fclose(f);
  std::remove(out.c_str());
  std::remove(ckpt.c_str());
}

// dt_g doubled at 3.31 ms, an odd number of the old steps: the counts start
// at a time origin of half a new step, and the samples keep the true time.
TEST(Branch, AChangedGasStepKeepsTheTimeWhereTheCheckpointWas) {
  const std::string ckpt = checkpoint_after(331, "dtg");
  const Scene scene = bed(0.005, {{"dt_g", 2e-5}});
  const RunResult r = restart(scene, ckpt, "sweeps/3/jobs/0");
  EXPECT_EQ(text(r, "branched_from"), "sweeps/3/jobs/0");
  EXPECT_EQ(text(r, "branched_keys"), "dt_g 1e-05 -> 2e-05");
  EXPECT_DOUBLE_EQ(r.summary.number("branched_from_time_s"), 0.00331);
  EXPECT_EQ(r.summary.number("substeps"), 20.0);
  const std::vector<double>& t = r.timeseries.time;
  // The checkpoint's samples (every 0.1 ms to 3.3 ms), then every 5 gas
  // steps of 2e-5 from the origin 1e-5: 3.41 ms, ..., and the last at or
  // after t_end.
  const auto first_after = std::upper_bound(t.begin(), t.end(), 0.00331);
  ASSERT_NE(first_after, t.end());
  EXPECT_NEAR(*first_after, 0.00341, 1e-12);
  EXPECT_NEAR(t.back(), 0.00501, 1e-12);
  EXPECT_NEAR(r.summary.number("t_end_s"), 0.00501, 1e-12);
  for (double s : r.timeseries.slip_over_vt) ASSERT_TRUE(std::isfinite(s));
  std::remove(ckpt.c_str());
}

// A branch interrupted and resumed keeps its record and hash; a branch of
// that branch records the first one as earlier.
TEST(Branch, TheRecordGoesThroughCheckpointsAndBranchesOfBranches) {
  const std::string ckpt = checkpoint_after(200, "chain");
  const Scene fine = bed(0.005, {{"dt_p", 5e-7}});
  const RunResult whole = restart(fine, ckpt);
  const std::string ckpt2 = temp_path("chain2");
  RunOptions o;
  o.restart_path = ckpt;
  o.checkpoint_path = ckpt2;
  o.stop_after_gas_steps = 100;
  ASSERT_TRUE(run_scene(fine, o).interrupted);
  const RunResult resumed = restart(fine, ckpt2);
  EXPECT_EQ(text(resumed, "branched_from"), ckpt);
  EXPECT_EQ(text(resumed, "scene_hash"), text(whole, "scene_hash"));
  EXPECT_EQ(resumed.final_state.position, whole.final_state.position);  // a resume of a branch is bitwise
  EXPECT_EQ(resumed.timeseries.time, whole.timeseries.time);
  // The checkpoint of the branch stands at 3 ms in the branched run.
  const BranchPoint at = branch_point(read_checkpoint(ckpt2));
  EXPECT_EQ(at.run_hash, text(whole, "scene_hash"));
  EXPECT_NEAR(at.time_s, 0.003, 1e-15);
  const RunResult again = restart(bed(0.005, {{"dt_p", 5e-7}, {"pressure_tol", 1e-9}}), ckpt2);
  EXPECT_EQ(text(again, "branched_from"), ckpt2);
  EXPECT_EQ(text(again, "branched_keys"), "pressure_tol 1e-08 -> 1e-09");
  EXPECT_EQ(text(again, "branched_from_scene_hash"), text(whole, "scene_hash"));
  EXPECT_NE(text(again, "branched_earlier").find(ckpt + " (scene_hash "), std::string::npos)
      << text(again, "branched_earlier");
  EXPECT_NE(text(again, "branched_earlier").find("dt_p 1e-06 -> 5e-07"), std::string::npos);
  std::remove(ckpt.c_str());
  std::remove(ckpt2.c_str());
}

// A coarser grid for the same box: the gas starts afresh from the
// particles. Its phi is the particles' deposit on the new grid (as a run
// started there from these particles would have it), the gas mass and
// momentum are the checkpoint's, the particles are untouched.
TEST(Branch, AGridChangeReinitialisesTheGasFromTheParticles) {
  const Scene fine_scene = bed(0.005);
  const Scene coarse_scene = bed(0.005, {{"cell_size", 6.14 * kDp}, {"Nx", int64_t{3}}, {"Ny", int64_t{12}},
                                         {"Nz", int64_t{3}}});
  CfdDemSettings fine = fine_scene.cfd_dem_settings();
  fine.initial_gas_velocity = {0.0, 0.35, 0.0};
  const ParticleInit init = initial_state(fine_scene);
  CfdDem before(fine, init);
  before.step(60);
  const StateBlobs state = before.save_state();
  CfdDemSettings coarse = coarse_scene.cfd_dem_settings();
  CfdDem after(coarse, init);
  after.load_particle_state(state, before.gas().favre_velocity());

  // The particles as stored (the snapshot's velocities are synchronised with
  // the drag of the new gas, so they differ by its half-step kick).
  const ParticleSnapshot p = before.dem().snapshot(), q = after.dem().snapshot();
  EXPECT_EQ(p.position, q.position);
  const StateBlobs dem_before = before.dem().save_state(), dem_after = after.dem().save_state();
  for (const char* item : {"x", "v", "w", "spring", "bridge", "partner"})
    EXPECT_TRUE(dem_before.bytes(item) == dem_after.bytes(item)) << item;
  EXPECT_EQ(after.gas_steps(), before.gas_steps());
  EXPECT_EQ(after.gas().grid().cells(), 3 * 12 * 3);
  // phi: the particles' volume, all of it, and as a fresh start there.
  const double vp = coarse.dem.material.volume();
  const double n = static_cast<double>(p.position.size());
  double phi_sum = 0.0;
  for (const GasCellState& c : after.gas().cell_state()) phi_sum += c.phi;
  EXPECT_NEAR(phi_sum * after.gas().grid().cell_volume(), n * vp, 1e-12 * n * vp);
  ParticleInit now{p.position, p.velocity, p.angular_velocity};
  CfdDem fresh(coarse, now);
  ASSERT_EQ(fresh.gas().cell_state().size(), after.gas().cell_state().size());
  for (size_t c = 0; c < fresh.gas().cell_state().size(); ++c)
    ASSERT_NEAR(after.gas().cell_state()[c].phi, fresh.gas().cell_state()[c].phi, 1e-14) << c;
  // Gas mass and momentum of the checkpoint (no cell reaches phi_max here).
  EXPECT_NEAR(gas_mass(after), gas_mass(before), 1e-12 * gas_mass(before));
  const Vec3 m0 = before.gas().momentum(), m1 = after.gas().momentum();
  for (int d = 0; d < 3; ++d) EXPECT_NEAR(m1[d], m0[d], 1e-12 * norm(m0)) << d;
  for (double u : after.gas().face_velocity(1)) ASSERT_EQ(u, before.gas().favre_velocity().y);
  for (double x : after.gas().pressure()) ASSERT_EQ(x, 0.0);
  after.step(10);
  EXPECT_TRUE(std::isfinite(after.diagnostics().slip.y));
}

// The same through run_scene: the result has the new grid and the filtered
// drag of the samples after the branch only.
TEST(Branch, AGridChangeBranchRunsOnTheNewGrid) {
  const std::string ckpt = checkpoint_after(250, "grid");
  const Scene coarse = bed(0.005, {{"cell_size", 6.14 * kDp}, {"Nx", int64_t{3}}, {"Ny", int64_t{12}},
                                   {"Nz", int64_t{3}}});
  const RunResult r = restart(coarse, ckpt);
  EXPECT_EQ(r.summary.number("gas_cells"), 3.0 * 12 * 3);
  const std::string keys = text(r, "branched_keys");
  for (const char* k : {"Nx 6 -> 3", "Ny 24 -> 12", "Nz 6 -> 3", "cell_size", "filter_cells \"3 5\" -> \"3\""})
    EXPECT_NE(keys.find(k), std::string::npos) << k << " not in " << keys;
  EXPECT_EQ(keys.find("Lx"), std::string::npos) << keys;
  // Filtered-drag samples every 1 ms: those at 3, 4 and 5 ms.
  ASSERT_TRUE(r.has_filtered_drag);
  EXPECT_LE(r.summary.number("filtered_drag_snapshots"), 3.0);
  for (double s : r.timeseries.slip_over_vt) ASSERT_TRUE(std::isfinite(s));
  // The slip is continuous through the branch: the gas kept its mean velocity.
  const auto& t = r.timeseries.time;
  const size_t k = static_cast<size_t>(std::upper_bound(t.begin(), t.end(), 0.0025) - t.begin());
  ASSERT_LT(k, t.size());
  EXPECT_NEAR(r.timeseries.gas_velocity_favre[k].y, r.timeseries.gas_velocity_favre[k - 1].y, 0.02);
  std::remove(ckpt.c_str());
}

// DEM-only scenes branch too (dt_p only: they have no gas); a physical
// change is refused there as well.
TEST(Branch, ADemOnlyRunBranchesToAnotherStep) {
  const auto cooling = [](double dt) {
    return make_scene(Preset::HomogeneousCooling, {{"Lx", 0.002}, {"Ly", 0.002}, {"Lz", 0.002}, {"phi", 0.1},
                                                    {"t_end", 0.0006}, {"output_every", int64_t{50}}, {"dt_p", dt}});
  };
  const std::string ckpt = temp_path("dem");
  RunOptions o;
  o.checkpoint_path = ckpt;
  o.stop_after_steps = 300;
  ASSERT_TRUE(run_scene(cooling(1e-6), o).interrupted);
  const RunResult r = restart(cooling(5e-7), ckpt);
  EXPECT_EQ(text(r, "branched_keys"), "dt_p 1e-06 -> 5e-07");
  EXPECT_DOUBLE_EQ(r.summary.number("branched_from_time_s"), 0.0003);
  EXPECT_NEAR(r.summary.number("t_end_s"), 0.0006, 1e-15);
  EXPECT_EQ(r.summary.number("steps"), 1200.0);
  const auto& t = r.timeseries.time;
  EXPECT_NEAR(t[t.size() - 1] - t[t.size() - 2], 2.5e-5, 1e-15);
  Scene other = cooling(1e-6);
  other.values["kn"] = 3.0;
  const std::string msg = refusal(other, ckpt);
  EXPECT_NE(msg.find("'kn' = 3 here, 2.05 in the checkpoint"), std::string::npos) << msg;
  std::remove(ckpt.c_str());
}

namespace {

// Gas plus particle momentum over `steps` gas steps from now: the largest
// drift from the start and the momentum scale.
std::pair<double, double> mixture_drift(CfdDem& sim, int steps) {
  const auto total = [&] {
    const CoupledDiagnostics d = sim.diagnostics();
    return d.gas_momentum + d.particle_momentum;
  };
  const Vec3 p0 = total();
  const double n = static_cast<double>(sim.dem().particle_count());
  const double mass = sim.dem().particle_count() > 0 ? 1600.0 * std::numbers::pi / 6.0 * kDp * kDp * kDp : 0.0;
  double drift = 0.0, scale = 0.0;
  for (int k = 0; k < steps; ++k) {
    sim.step(1);
    const CoupledDiagnostics d = sim.diagnostics();
    scale = std::max(scale, n * mass * norm(d.particle_mean) + norm(d.gas_momentum));
    drift = std::max(drift, norm(total() - p0));
  }
  return {drift, scale};
}

}  // namespace

// The coupling after a branch: the sub-step mean velocity the gas is given
// comes from the start offsets, which must be those of the new dt_p
// (refresh_coupling), or the gas and the particles exchange unequal drag and
// the mixture momentum drifts. Held to round-off as in an unbranched run;
// also after a grid change, whose fresh gas keeps the momentum.
TEST(Branch, TheMixtureMomentumIsConservedAfterABranch) {
  const Scene scene = bed(0.005, {{"Bo", 0.0}, {"Lambda", 0.0}});
  CfdDemSettings s = scene.cfd_dem_settings();  // gas at rest: out of balance, particles fall
  const ParticleInit init = initial_state(scene);
  CfdDem first(s, init);
  first.step(20);
  StateBlobs state = first.save_state();
  const Vec3 p_before = first.diagnostics().gas_momentum + first.diagnostics().particle_momentum;

  CfdDemSettings fine = s;
  fine.dem.dt = 5e-7;
  CfdDem branched(fine, init);
  state.set_value<int64_t>("dem/steps", 20 * branched.substeps());
  branched.load_state(state);
  branched.refresh_coupling();
  const auto [drift, scale] = mixture_drift(branched, 30);
  EXPECT_GT(norm(branched.diagnostics().particle_mean), 1e-4);
  EXPECT_LT(drift, 1e-13 * scale) << "drift " << drift << " scale " << scale;

  Scene coarse_scene = bed(0.005, {{"Bo", 0.0}, {"Lambda", 0.0}, {"cell_size", 6.14 * kDp}, {"Nx", int64_t{3}},
                                   {"Ny", int64_t{12}}, {"Nz", int64_t{3}}});
  CfdDem coarse(coarse_scene.cfd_dem_settings(), init);
  coarse.load_particle_state(first.save_state(), first.gas().favre_velocity());
  const Vec3 p_after = coarse.diagnostics().gas_momentum + coarse.diagnostics().particle_momentum;
  EXPECT_LT(norm(p_after - p_before), 1e-13 * norm(p_before));
  const auto [drift2, scale2] = mixture_drift(coarse, 30);
  EXPECT_LT(drift2, 1e-13 * scale2) << "drift " << drift2 << " scale " << scale2;
}

// ---- Replicates of a branch (docs/model.md, "Replicates of a branch") ----

namespace {

Vec3 total(const std::vector<Vec3>& v) {
  Vec3 s{};
  for (const Vec3& x : v) s += x;
  return s;
}

}  // namespace

// The kick on the developed small bed's own particles (2,386 of them):
// momentum unchanged to round-off, rms within 3 % of the one asked for, the
// same kick per particle id whatever the storage order.
TEST(BranchKick, KeepsTheMomentumAndHasTheRmsAskedFor) {
  const std::string ckpt = checkpoint_after(330, "kick-unit");
  const Checkpoint cp = read_checkpoint(ckpt);
  std::vector<Vec3> v0;
  std::vector<int32_t> id;
  cp.state.get("dem/v", v0);
  cp.state.get("dem/id", id);
  ASSERT_GT(v0.size(), 2000u);
  const double v_t = bed(0.005).terminal_velocity();
  const double rms = 1e-3 * v_t;
  std::vector<Vec3> v = v0;
  const double given = apply_branch_kick(v, id, 12345, rms);
  const Vec3 before = total(v0), after = total(v);
  double scale = 0.0, square = 0.0;
  for (size_t i = 0; i < v.size(); ++i) {
    scale += norm(v0[i]);
    const Vec3 dv = v[i] - v0[i];
    square += dot(dv, dv);
  }
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(after[k], before[k], 1e-13 * scale) << k;
  const double measured = std::sqrt(square / (3.0 * static_cast<double>(v.size())));
  EXPECT_NEAR(measured, rms, 0.03 * rms);
  EXPECT_NEAR(given, measured, 1e-6 * measured);
  // Another storage order of the same particles: the same kick by id.
  std::vector<size_t> order(v0.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::shuffle(order.begin(), order.end(), std::mt19937(7));
  std::vector<Vec3> w(v0.size());
  std::vector<int32_t> wid(v0.size());
  for (size_t k = 0; k < order.size(); ++k) {
    w[k] = v0[order[k]];
    wid[k] = id[order[k]];
  }
  apply_branch_kick(w, wid, 12345, rms);
  for (size_t k = 0; k < order.size(); ++k) ASSERT_EQ(w[k], v[order[k]]) << k;
  // Another seed, another kick.
  std::vector<Vec3> u = v0;
  apply_branch_kick(u, id, 12346, rms);
  EXPECT_NE(u, v);
  std::remove(ckpt.c_str());
}

// branch_seed 0 changes nothing: a branch that sets only branch_kick (and
// branch_seed 0) ends bitwise like the uninterrupted run, and records no kick.
TEST(BranchKick, BranchSeedZeroIsBitwiseAPlainBranch) {
  const RunResult reference = run_scene(bed(0.004));
  const std::string ckpt = checkpoint_after(330, "kick-zero", bed(0.004));
  const RunResult r = restart(bed(0.004, {{"branch_seed", int64_t{0}}, {"branch_kick", 1e-3}}), ckpt);
  EXPECT_EQ(text(r, "branched_keys"), "branch_kick 1e-06 -> 0.001");
  EXPECT_EQ(r.summary.find("branch_seed"), nullptr);
  EXPECT_EQ(r.final_state.position, reference.final_state.position);
  EXPECT_EQ(r.final_state.velocity, reference.final_state.velocity);
  EXPECT_EQ(r.timeseries.slip, reference.timeseries.slip);
  std::remove(ckpt.c_str());
}

// Replicates: the same branch_seed twice is bitwise the same run, another
// differs (and only after the branch point); the summary records the kick.
TEST(BranchKick, BranchSeedsGiveReplicates) {
  const std::string ckpt = checkpoint_after(330, "kick-seeds", bed(0.004));
  const RunResult plain = restart(bed(0.004, {{"sem_min_time", 0.001}}), ckpt);
  const RunResult a = restart(bed(0.004, {{"branch_seed", int64_t{1}}}), ckpt, "sweeps/3/jobs/0");
  const RunResult a2 = restart(bed(0.004, {{"branch_seed", int64_t{1}}}), ckpt);
  const RunResult b = restart(bed(0.004, {{"branch_seed", int64_t{2}}}), ckpt);
  EXPECT_EQ(a.final_state.position, a2.final_state.position);
  EXPECT_EQ(a.final_state.velocity, a2.final_state.velocity);
  EXPECT_EQ(a.timeseries.slip, a2.timeseries.slip);
  EXPECT_NE(a.final_state.position, b.final_state.position);
  EXPECT_NE(a.final_state.position, plain.final_state.position);
  EXPECT_NE(a.timeseries.slip.back(), b.timeseries.slip.back());
  // The samples up to the branch point are the checkpoint's.
  const size_t at = static_cast<size_t>(std::upper_bound(a.timeseries.time.begin(), a.timeseries.time.end(), 0.0033) -
                                        a.timeseries.time.begin());
  ASSERT_GT(at, 3u);
  for (size_t k = 0; k < at; ++k) ASSERT_EQ(a.timeseries.slip[k], b.timeseries.slip[k]) << k;
  EXPECT_EQ(a.summary.number("branch_seed"), 1.0);
  EXPECT_EQ(a.summary.number("branch_kick"), 1e-6);
  EXPECT_DOUBLE_EQ(a.summary.number("branch_kick_time_s"), 0.0033);
  const double v_t = bed(0.004).terminal_velocity();
  EXPECT_NEAR(a.summary.number("branch_kick_rms"), 1e-6 * v_t, 0.03e-6 * v_t);
  EXPECT_EQ(text(a, "branched_keys"), "branch_seed 0 -> 1");
  EXPECT_NE(text(a, "scene_hash"), text(b, "scene_hash"));
  std::remove(ckpt.c_str());
}

// A kicked branch that is interrupted and resumed from its own checkpoint
// (a worker lost, the job requeued) is not kicked again: it ends bitwise like
// the uninterrupted branch and keeps the record. So does a branch of it that
// changes a numerical key but not the kick.
TEST(BranchKick, AResumedBranchIsNotKickedAgain) {
  const std::string ckpt = checkpoint_after(330, "kick-resume", bed(0.004));
  const Scene replica = bed(0.004, {{"branch_seed", int64_t{5}}, {"branch_kick", 1e-4}});
  const RunResult whole = restart(replica, ckpt, "sweeps/3/jobs/0");
  const std::string ckpt2 = temp_path("kick-resume2");
  RunOptions o;
  o.restart_path = ckpt;
  o.restart_label = "sweeps/3/jobs/0";
  o.checkpoint_path = ckpt2;
  o.stop_after_gas_steps = 30;
  ASSERT_TRUE(run_scene(replica, o).interrupted);
  const RunResult resumed = restart(replica, ckpt2);
  EXPECT_EQ(resumed.final_state.position, whole.final_state.position);
  EXPECT_EQ(resumed.final_state.velocity, whole.final_state.velocity);
  EXPECT_EQ(resumed.timeseries.slip, whole.timeseries.slip);
  EXPECT_EQ(text(resumed, "scene_hash"), text(whole, "scene_hash"));
  EXPECT_EQ(resumed.summary.number("branch_seed"), 5.0);
  EXPECT_EQ(resumed.summary.number("branch_kick_rms"), whole.summary.number("branch_kick_rms"));
  EXPECT_DOUBLE_EQ(resumed.summary.number("branch_kick_time_s"), 0.0033);
  // A branch of the kicked branch that keeps branch_seed and branch_kick:
  // the record goes on, no second kick (its kick time stays 3.3 ms).
  const RunResult later = restart(bed(0.004, {{"branch_seed", int64_t{5}}, {"branch_kick", 1e-4}, {"sem_min_time", 0.001}}), ckpt2);
  EXPECT_EQ(text(later, "branched_keys"), "sem_min_time 0 -> 0.001");
  EXPECT_EQ(later.final_state.position, whole.final_state.position);
  EXPECT_DOUBLE_EQ(later.summary.number("branch_kick_time_s"), 0.0033);
  std::remove(ckpt.c_str());
  std::remove(ckpt2.c_str());
}

// branch_seed without a checkpoint is refused, naming the key and value.
TEST(BranchKick, BranchSeedWithoutACheckpointIsRefused) {
  try {
    run_scene(bed(0.004, {{"branch_seed", int64_t{5}}}));
    FAIL() << "accepted";
  } catch (const SceneError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("scene key 'branch_seed' = 5 needs a checkpoint to branch from"), std::string::npos) << msg;
    EXPECT_NE(msg.find("--restart"), std::string::npos) << msg;
  }
  // Out of its range, named with the range.
  try {
    bed(0.004, {{"branch_kick", 0.02}});
    FAIL() << "accepted";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("'branch_kick' = 0.02 is out of range: allowed 0 < branch_kick <= 0.01"),
              std::string::npos)
        << e.what();
  }
}
