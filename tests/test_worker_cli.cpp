// wetbed-worker run: the result file's contract (groups, datasets, shapes,
// summary attributes, units) and exit codes. Runs the real binary.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <hdf5.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "scratch_dir.hpp"

namespace fs = std::filesystem;

namespace {

fs::path temp_dir() {
  fs::path d = wetbed_test::scratch_root("wetbed-cli");
  fs::create_directories(d);
  return d;
}

int run(const std::string& cmd) {
  const int rc = std::system((cmd + " > /dev/null 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string run_capture(const std::string& cmd) {
  const fs::path out = temp_dir() / "stderr.txt";
  std::system((cmd + " > " + out.string() + " 2>&1").c_str());
  std::ifstream in(out);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

std::vector<hsize_t> dims_of(hid_t file, const char* path) {
  hid_t ds = H5Dopen2(file, path, H5P_DEFAULT);
  if (ds < 0) return {};
  hid_t sp = H5Dget_space(ds);
  std::vector<hsize_t> d(static_cast<size_t>(H5Sget_simple_extent_ndims(sp)));
  H5Sget_simple_extent_dims(sp, d.data(), nullptr);
  H5Sclose(sp);
  H5Dclose(ds);
  return d;
}

bool has_attr(hid_t file, const char* obj, const char* name) { return H5Aexists_by_name(file, obj, name, H5P_DEFAULT) > 0; }

double read_attr_double(hid_t file, const char* obj, const char* name) {
  double v = NAN;
  hid_t a = H5Aopen_by_name(file, obj, name, H5P_DEFAULT, H5P_DEFAULT);
  H5Aread(a, H5T_NATIVE_DOUBLE, &v);
  H5Aclose(a);
  return v;
}

}  // namespace

TEST(WorkerCli, BinaryCollisionResultFileContract) {
  const fs::path dir = temp_dir();
  write(dir / "pair.toml", "preset = \"binary-collision\"\nnormal_speed = 0.1\ntangential_speed = 0.05\n");
  const fs::path out = dir / "pair.h5";
  ASSERT_EQ(run(std::string(WETBED_WORKER) + " run " + (dir / "pair.toml").string() + " --out " + out.string() +
                " --threads 2"),
            0);
  hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const auto n = dims_of(f, "/timeseries/time");
  ASSERT_EQ(n.size(), 1u);
  ASSERT_GT(n[0], 10u);
  for (const char* ds : {"/timeseries/kinetic_energy", "/timeseries/rotational_energy", "/timeseries/contacts",
                         "/timeseries/bridges"})
    EXPECT_EQ(dims_of(f, ds), n) << ds;
  EXPECT_EQ(dims_of(f, "/timeseries/momentum"), (std::vector<hsize_t>{n[0], 3}));
  EXPECT_EQ(dims_of(f, "/final/velocity"), (std::vector<hsize_t>{2, 3}));
  EXPECT_EQ(dims_of(f, "/final/angular_velocity"), (std::vector<hsize_t>{2, 3}));
  for (const char* ds : {"/timeseries/time", "/timeseries/kinetic_energy", "/final/velocity"}) {
    EXPECT_TRUE(has_attr(f, ds, "units")) << ds;
    EXPECT_TRUE(has_attr(f, ds, "description")) << ds;
  }
  // scene_hash and solver_build too: DEM-only results had no scene_hash.
  for (const char* a : {"restitution", "contact_time_s", "captured", "restitution_units", "scene_toml",
                        "solver_version", "solver_build", "scene_hash", "wall_seconds", "particle_steps"})
    EXPECT_TRUE(has_attr(f, "/summary", a)) << a;
  EXPECT_TRUE(has_attr(f, "/", "solver_build"));
  EXPECT_NEAR(read_attr_double(f, "/summary", "restitution"), 0.9, 0.01);
  EXPECT_NEAR(read_attr_double(f, "/summary", "contact_time_s"), 7.85e-5, 2e-6);
  H5Fclose(f);
  EXPECT_FALSE(fs::exists(out.string() + ".tmp." + std::to_string(::getpid())));
}

TEST(WorkerCli, BadSceneExitsThreeWithTheKeyNamed) {
  const fs::path dir = temp_dir();
  write(dir / "bad.toml", "preset = \"binary-collision\"\nmu_pp = 20\n");
  const std::string cmd = std::string(WETBED_WORKER) + " run " + (dir / "bad.toml").string() + " --out " +
                          (dir / "bad.h5").string();
  EXPECT_EQ(run(cmd), 3);
  const std::string msg = run_capture(cmd);
  EXPECT_NE(msg.find("mu_pp"), std::string::npos) << msg;
  EXPECT_NE(msg.find("bad.toml:2"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(dir / "bad.h5"));
}

// toml++ recursed through the 50,000 parts and the worker died of SIGSEGV.
TEST(WorkerCli, AKeyOfFiftyThousandDottedPartsExitsThreeNamingTheLineAndTheLimit) {
  const fs::path dir = temp_dir();
  std::string key = "z";
  for (int i = 1; i < 50000; ++i) key += ".z";
  write(dir / "deep.toml", "preset = \"binary-collision\"\n" + key + " = 1\n");
  const std::string cmd = std::string(WETBED_WORKER) + " run " + (dir / "deep.toml").string() + " --out " +
                          (dir / "deep.h5").string();
  EXPECT_EQ(run(cmd), 3);
  const std::string msg = run_capture(cmd);
  EXPECT_NE(msg.find("deep.toml:2: key has 50000 dotted parts, the limit is 16"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(dir / "deep.h5"));
}

TEST(WorkerCli, TooLargeTimeStepExitsThreeWithTheLimit) {
  const fs::path dir = temp_dir();
  write(dir / "stiff.toml", "preset = \"binary-collision\"\nkn = 205\n");
  const std::string msg = run_capture(std::string(WETBED_WORKER) + " run " + (dir / "stiff.toml").string() +
                                      " --out " + (dir / "stiff.h5").string());
  EXPECT_NE(msg.find("t_c / 10 = 7.841e-07"), std::string::npos) << msg;
}

// A run the solver cannot continue stops at once with exit 4, naming the
// step, and writes no result: dt_p of 0.7 t_c (allowed on purpose) lets pairs
// pass through each other within a few steps.
TEST(WorkerCli, ASolverErrorExitsFourNamingTheStepAndWritesNoResult) {
  const fs::path dir = temp_dir();
  write(dir / "blow.toml",
        "preset = \"homogeneous-cooling\"\nphi = 0.3\nLx = 0.003\nLy = 0.003\nLz = 0.003\ndt_p = 5.5e-5\n"
        "allow_large_dt = true\nt_end = 0.2\n");
  const std::string cmd = std::string(WETBED_WORKER) + " run " + (dir / "blow.toml").string() + " --out " +
                          (dir / "blow.h5").string() + " --quiet";
  EXPECT_EQ(run(cmd), 4);
  const std::string msg = run_capture(cmd);
  EXPECT_NE(msg.find("solver error"), std::string::npos) << msg;
  EXPECT_NE(msg.find("step "), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(dir / "blow.h5"));
}

TEST(WorkerCli, UsageErrorsExitTwo) {
  EXPECT_EQ(run(std::string(WETBED_WORKER)), 2);
  EXPECT_EQ(run(std::string(WETBED_WORKER) + " run"), 2);
  EXPECT_EQ(run(std::string(WETBED_WORKER) + " run x.toml"), 2);
  EXPECT_EQ(run(std::string(WETBED_WORKER) + " --help"), 0);
  EXPECT_EQ(run(std::string(WETBED_WORKER) + " keys"), 0);
}

namespace {

// The bench's one line of output as JSON (null when it is not one object).
nlohmann::json bench_line(const std::string& out) {
  nlohmann::json j = nlohmann::json::parse(out, nullptr, false);
  return j.is_object() ? j : nlohmann::json();
}

// "dem_thread_shares": [a, b] for a two-thread bench: two fractions in
// (0, 1) that add up to 1.
void expect_two_thread_shares(const nlohmann::json& line) {
  ASSERT_TRUE(line.contains("dem_thread_shares") && line["dem_thread_shares"].size() == 2) << line;
  const double a = line["dem_thread_shares"][0], b = line["dem_thread_shares"][1];
  EXPECT_GT(a, 0.0);
  EXPECT_GT(b, 0.0);
  EXPECT_NEAR(a + b, 1.0, 1e-12) << line;
}

}  // namespace

// Counts that are not whole numbers in range, and scenes without particles
// (whose per-particle figures would print as nan, not JSON), are refused
// with exit 2 naming the flag and the value.
TEST(BenchCli, BadCountsAndEmptyScenesAreRefused) {
  const std::string bench = std::string(WETBED_BENCH);
  for (const char* bad : {"--steps nan", "--steps 2.5", "--steps 0", "--steps -3", "--threads -1", "--threads 0.5",
                          "--warmup -1"}) {
    EXPECT_EQ(run(bench + " dem " + bad), 2) << bad;
    const std::string msg = run_capture(bench + " dem " + bad);
    const std::string flag = std::string(bad).substr(0, std::string(bad).find(' '));
    EXPECT_NE(msg.find(flag + " expects a whole number"), std::string::npos) << msg;
  }
  EXPECT_EQ(run(bench + " dem --phi 1e-9 --steps 5"), 2);
  EXPECT_NE(run_capture(bench + " dem --phi 1e-9 --steps 5").find("no particle"), std::string::npos);
}

TEST(BenchCli, DemPrintsOneJsonLine) {
  const std::string out = run_capture(std::string(WETBED_BENCH) + " dem --phi 0.05 --steps 20 --warmup 5 --threads 2");
  const nlohmann::json line = bench_line(out);
  ASSERT_TRUE(line.is_object()) << out;
  EXPECT_EQ(line.value("particles", 0), 64150) << out;
  EXPECT_EQ(line.value("steps", 0), 20) << out;
  for (const char* k : {"wall_s", "particle_steps_per_s", "contacts_per_particle", "bridges_per_particle",
                        "pairs_per_particle", "thread_ns_per_particle_step", "quiet_share"})
    EXPECT_TRUE(line.contains(k) && line[k].is_number()) << k << " in " << out;
  EXPECT_GT(line.value("quiet_share", 0.0), 0.5) << "a gas at phi 0.05 flies mostly quiet: " << out;
  expect_two_thread_shares(line);
}

namespace {

const char* kSmallFluidized =
    "preset = \"fluidized\"\ncell_size = 4.4515e-4\nNx = 6\nNy = 24\nNz = 6\nphi = 0.05\nt_end = 0.002\n"
    "output_every = 100\n";

std::vector<double> read_doubles(hid_t file, const char* path) {
  const auto d = dims_of(file, path);
  size_t n = 1;
  for (hsize_t x : d) n *= static_cast<size_t>(x);
  std::vector<double> v(n);
  hid_t ds = H5Dopen2(file, path, H5P_DEFAULT);
  H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Dclose(ds);
  return v;
}

}  // namespace

TEST(WorkerCli, FluidizedResultFileContract) {
  const fs::path dir = temp_dir();
  write(dir / "fl.toml", kSmallFluidized);
  const fs::path out = dir / "fl.h5";
  ASSERT_EQ(run(std::string(WETBED_WORKER) + " run " + (dir / "fl.toml").string() + " --out " + out.string()), 0);
  hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const auto n = dims_of(f, "/timeseries/time");
  ASSERT_EQ(n, (std::vector<hsize_t>{21}));  // t = 0 and every 0.1 ms to 2 ms
  for (const char* ds : {"/timeseries/slip_over_vt", "/timeseries/granular_temperature", "/timeseries/Z",
                         "/timeseries/max_overlap_over_dp", "/timeseries/pressure_iterations",
                         "/timeseries/pressure_residual", "/timeseries/continuity_residual"}) {
    EXPECT_EQ(dims_of(f, ds), n) << ds;
    EXPECT_TRUE(has_attr(f, ds, "units")) << ds;
    EXPECT_TRUE(has_attr(f, ds, "description")) << ds;
  }
  for (const char* ds : {"/timeseries/slip", "/timeseries/gas_velocity_favre", "/timeseries/particle_velocity_mean"})
    EXPECT_EQ(dims_of(f, ds), (std::vector<hsize_t>{n[0], 3})) << ds;
  for (const char* a : {"v_t", "v_t_units", "v_t_description", "slip_over_vt_final", "scene_toml", "seconds_gas"})
    EXPECT_TRUE(has_attr(f, "/summary", a)) << a;
  EXPECT_NEAR(read_attr_double(f, "/summary", "v_t"), 0.5062, 5e-4);
  // The gas and coupling time by phase: every part timed, the parts adding up
  // to the totals (the gas step's parts are laps inside the step that the
  // total times from outside, so they fall short of it by the call alone).
  const auto summary = [&](const char* key) { return read_attr_double(f, "/summary", key); };
  double gas_parts = 0.0, coupling_parts = 0.0;
  for (const char* a : {"seconds_gas_explicit", "seconds_gas_predictor", "seconds_gas_pressure",
                        "seconds_gas_projection"}) {
    EXPECT_GT(summary(a), 0.0) << a;
    gas_parts += summary(a);
  }
  for (const char* a : {"seconds_deposit", "seconds_deposit_sums", "seconds_gather"}) {
    EXPECT_GT(summary(a), 0.0) << a;
    coupling_parts += summary(a);
  }
  EXPECT_LE(gas_parts, summary("seconds_gas"));
  EXPECT_GT(gas_parts, 0.9 * summary("seconds_gas"));
  EXPECT_NEAR(coupling_parts, summary("seconds_coupling"), 1e-12 * coupling_parts);
  // slip = gas Favre mean - particle mean, component by component.
  const auto slip = read_doubles(f, "/timeseries/slip");
  const auto gas = read_doubles(f, "/timeseries/gas_velocity_favre");
  const auto part = read_doubles(f, "/timeseries/particle_velocity_mean");
  for (size_t k = 0; k < slip.size(); ++k) EXPECT_NEAR(slip[k], gas[k] - part[k], 1e-12);
  H5Fclose(f);
}

TEST(WorkerCli, InterruptedRunResumesFromItsCheckpointToTheSameResult) {
  const fs::path dir = temp_dir();
  write(dir / "fl.toml", kSmallFluidized);
  const std::string worker = std::string(WETBED_WORKER) + " run " + (dir / "fl.toml").string() + " --threads 2";
  ASSERT_EQ(run(worker + " --out " + (dir / "ref.h5").string()), 0);
  const fs::path ckpt = dir / "fl.ckpt";
  // Stopped as by SIGTERM after 77 gas steps: exit 6, a checkpoint, no result.
  EXPECT_EQ(run(worker + " --out " + (dir / "res.h5").string() + " --checkpoint " + ckpt.string() +
                " --stop-after-gas-steps 77"),
            6);
  EXPECT_TRUE(fs::exists(ckpt));
  EXPECT_FALSE(fs::exists(dir / "res.h5"));
  ASSERT_EQ(run(worker + " --out " + (dir / "res.h5").string() + " --restart " + ckpt.string()), 0);
  hid_t a = H5Fopen((dir / "ref.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  hid_t b = H5Fopen((dir / "res.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  for (const char* ds : {"/final/position", "/final/velocity", "/timeseries/slip", "/timeseries/time"})
    EXPECT_EQ(read_doubles(a, ds), read_doubles(b, ds)) << ds;
  H5Fclose(a);
  H5Fclose(b);
  // A restart file that is not a checkpoint is refused with its name.
  const std::string msg = run_capture(worker + " --out " + (dir / "x.h5").string() + " --restart " +
                                      (dir / "fl.toml").string());
  EXPECT_NE(msg.find("fl.toml"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(dir / "x.h5"));
}

// DEM-only scenes checkpoint too: a wet (LT) granular gas stopped after 300
// particle steps and restarted ends bitwise like an uninterrupted run (the
// pair history and the bridges' liquid go through the checkpoint).
TEST(WorkerCli, InterruptedDemRunResumesFromItsCheckpointToTheSameResult) {
  const fs::path dir = temp_dir();
  write(dir / "hc.toml",
        "preset = \"homogeneous-cooling\"\nLx = 0.002\nLy = 0.002\nLz = 0.002\nphi = 0.2\nBo = 10\n"
        "Lambda = 0.0061\nliquid_model = \"lt\"\nt_end = 0.0008\noutput_every = 50\n");
  const std::string worker = std::string(WETBED_WORKER) + " run " + (dir / "hc.toml").string() + " --threads 2";
  ASSERT_EQ(run(worker + " --out " + (dir / "hc-ref.h5").string()), 0);
  const fs::path ckpt = dir / "hc.ckpt";
  EXPECT_EQ(run(worker + " --out " + (dir / "hc-res.h5").string() + " --checkpoint " + ckpt.string() +
                " --stop-after-steps 300"),
            6);
  ASSERT_TRUE(fs::exists(ckpt));
  EXPECT_FALSE(fs::exists(dir / "hc-res.h5"));
  ASSERT_EQ(run(worker + " --out " + (dir / "hc-res.h5").string() + " --restart " + ckpt.string()), 0);
  hid_t a = H5Fopen((dir / "hc-ref.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  hid_t b = H5Fopen((dir / "hc-res.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  for (const char* ds : {"/final/position", "/final/velocity", "/final/angular_velocity", "/timeseries/time",
                         "/timeseries/kinetic_energy", "/timeseries/liquid_total"})
    EXPECT_EQ(read_doubles(a, ds), read_doubles(b, ds)) << ds;
  EXPECT_GT(read_doubles(a, "/timeseries/time").size(), 10u);
  H5Fclose(a);
  H5Fclose(b);
  // Another scene's checkpoint is refused, and binary-collision has none.
  write(dir / "hc-other.toml", "preset = \"homogeneous-cooling\"\nLx = 0.002\nLy = 0.002\nLz = 0.002\nphi = 0.1\n");
  const std::string other = run_capture(std::string(WETBED_WORKER) + " run " + (dir / "hc-other.toml").string() +
                                        " --out " + (dir / "hc-o.h5").string() + " --restart " + ckpt.string());
  EXPECT_NE(other.find("belongs to another scene"), std::string::npos) << other;
  write(dir / "hc-pair.toml", "preset = \"binary-collision\"\nnormal_speed = 0.1\n");
  EXPECT_EQ(run(std::string(WETBED_WORKER) + " run " + (dir / "hc-pair.toml").string() + " --out " +
                (dir / "hc-p.h5").string() + " --checkpoint " + ckpt.string()),
            2);
}

namespace {
std::string read_attr_text(hid_t file, const char* obj, const char* name) {
  hid_t a = H5Aopen_by_name(file, obj, name, H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) return "(missing)";
  hid_t type = H5Aget_type(a);
  std::string s(H5Tget_size(type), '\0');
  H5Aread(a, type, s.data());
  H5Tclose(type);
  H5Aclose(a);
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}
}  // namespace

// Branching a run from the command line: a restart whose scene changes dt_p
// runs and records the checkpoint in the result's /summary; one that
// changes a physical key exits 3 naming it with both values.
TEST(WorkerCli, ARestartWithANewParticleStepBranchesAndAPhysicalChangeIsRefused) {
  const fs::path dir = temp_dir();
  write(dir / "br.toml", kSmallFluidized);
  const fs::path ckpt = dir / "br.ckpt";
  const std::string worker = std::string(WETBED_WORKER) + " run ";
  EXPECT_EQ(run(worker + (dir / "br.toml").string() + " --out " + (dir / "br0.h5").string() + " --checkpoint " +
                ckpt.string() + " --stop-after-gas-steps 80"),
            6);
  ASSERT_TRUE(fs::exists(ckpt));
  write(dir / "br-fine.toml", std::string(kSmallFluidized) + "dt_p = 5e-7\npressure_tol = 1e-9\n");
  const fs::path out = dir / "br-fine.h5";
  ASSERT_EQ(run(worker + (dir / "br-fine.toml").string() + " --out " + out.string() + " --restart " + ckpt.string()),
            0);
  hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  EXPECT_EQ(read_attr_text(f, "/summary", "branched_from"), ckpt.string());
  EXPECT_EQ(read_attr_text(f, "/summary", "branched_keys"), "dt_p 1e-06 -> 5e-07, pressure_tol 1e-08 -> 1e-09");
  EXPECT_NEAR(read_attr_double(f, "/summary", "branched_from_time_s"), 0.0008, 1e-15);
  EXPECT_EQ(read_attr_text(f, "/summary", "branched_from_scene_hash").size(), 64u);
  EXPECT_NEAR(read_attr_double(f, "/summary", "t_end_s"), 0.002, 1e-15);
  EXPECT_EQ(read_attr_double(f, "/summary", "substeps"), 20.0);
  H5Fclose(f);
  write(dir / "br-wet.toml", std::string(kSmallFluidized) + "Bo = 10\nLambda = 0.0061\n");
  const std::string msg = run_capture("{ " + worker + (dir / "br-wet.toml").string() + " --out " +
                                      (dir / "br-wet.h5").string() + " --restart " + ckpt.string() +
                                      "; echo exit $?; }");
  EXPECT_NE(msg.find("'Bo' = 10 here, 0 in the checkpoint"), std::string::npos) << msg;
  EXPECT_NE(msg.find("'Lambda' = 0.0061 here, 0 in the checkpoint"), std::string::npos) << msg;
  EXPECT_NE(msg.find("exit 3"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(dir / "br-wet.h5"));
}

TEST(BenchCli, FluidizedPrintsOneJsonLineWithTheTimeSplit) {
  const std::string out = run_capture(std::string(WETBED_BENCH) +
                                      " fluidized --phi 0.05 --steps 20 --warmup 10 --threads 2 --no-dem-only");
  const nlohmann::json line = bench_line(out);
  ASSERT_TRUE(line.is_object()) << out;
  EXPECT_EQ(line.value("particles", 0), 64150) << out;
  EXPECT_EQ(line.value("cells", 0), 23328) << out;
  for (const char* k : {"fraction_gas", "fraction_coupling", "fraction_dem", "particle_steps_per_s", "quiet_share"})
    EXPECT_TRUE(line.contains(k) && line[k].is_number()) << k << " in " << out;
  expect_two_thread_shares(line);
  // The phases of the gas step and of the coupling, each timed: they add up
  // to the fractions' seconds (to the 4 decimals printed, and the gas step's
  // call around its laps).
  const auto number = [&](const std::string& key) {
    for (const char* group : {"gas_phases_s", "coupling_phases_s"})
      if (line[group].contains(key)) return line[group][key].get<double>();
    EXPECT_TRUE(line.contains(key)) << key << " in " << out;
    return line.value(key, -1.0);
  };
  const double wall = number("wall_s");
  double gas = 0.0, coupling = 0.0;
  for (const char* k : {"explicit_terms", "predictor", "pressure", "projection"}) {
    EXPECT_GE(number(k), 0.0) << k;
    gas += number(k);
  }
  for (const char* k : {"deposit", "deposit_sums", "gather"}) {
    EXPECT_GE(number(k), 0.0) << k;
    coupling += number(k);
  }
  EXPECT_TRUE(line["gas_phases_s"].is_object()) << out;
  EXPECT_TRUE(line["coupling_phases_s"].is_object()) << out;
  EXPECT_NEAR(gas, number("fraction_gas") * wall, 0.1 * number("fraction_gas") * wall + 5e-4) << out;
  EXPECT_NEAR(coupling, number("fraction_coupling") * wall, 1e-4 * wall + 5e-4) << out;
}

// --from times a developed bed: the scene and state of a worker checkpoint
// (here a small grid stopped after 20 gas steps), not the default scene
// from rest. The scene flags are refused with it.
TEST(BenchCli, FluidizedFromACheckpointTimesThatSceneFromItsState) {
  const fs::path dir = temp_dir();
  write(dir / "fl.toml", kSmallFluidized);
  const fs::path ckpt = dir / "fl.ckpt";
  ASSERT_EQ(run(std::string(WETBED_WORKER) + " run " + (dir / "fl.toml").string() + " --threads 1 --out " +
                (dir / "x.h5").string() + " --checkpoint " + ckpt.string() + " --stop-after-gas-steps 20"),
            6);
  const std::string bench = std::string(WETBED_BENCH) + " fluidized --from " + ckpt.string();
  const std::string out = run_capture(bench + " --steps 20 --warmup 10 --threads 1 --no-dem-only");
  const nlohmann::json line = bench_line(out);
  ASSERT_TRUE(line.is_object()) << out;
  EXPECT_EQ(line.value("cells", 0), 864) << out;
  EXPECT_NE(line.value("particles", 0), 64150) << out;
  EXPECT_EQ(line.value("from", std::string()), ckpt.string()) << out;
  // 20 gas steps in the checkpoint, then the warm-up's one (10 particle steps).
  EXPECT_NEAR(line.value("t_start_s", -1.0), 21 * 1e-5, 1e-12) << out;
  const std::string refused = run_capture(bench + " --phi 0.1 --steps 20");
  EXPECT_NE(refused.find("--from takes the scene from the checkpoint"), std::string::npos) << refused;
  const std::string not_a_checkpoint =
      run_capture(std::string(WETBED_BENCH) + " fluidized --from " + (dir / "fl.toml").string());
  EXPECT_NE(not_a_checkpoint.find("fl.toml"), std::string::npos) << not_a_checkpoint;
  // A DEM-only scene's checkpoint is refused by name of the reason.
  write(dir / "hc.toml", "preset = \"homogeneous-cooling\"\nLx = 0.002\nLy = 0.002\nLz = 0.002\nphi = 0.1\n");
  const fs::path hc_ckpt = dir / "hc.ckpt";
  ASSERT_EQ(run(std::string(WETBED_WORKER) + " run " + (dir / "hc.toml").string() + " --threads 1 --out " +
                (dir / "hc.h5").string() + " --checkpoint " + hc_ckpt.string() + " --stop-after-steps 10"),
            6);
  const std::string dem_only = run_capture(std::string(WETBED_BENCH) + " fluidized --from " + hc_ckpt.string());
  EXPECT_NE(dem_only.find("not of a fluidized scene"), std::string::npos) << dem_only;
}

TEST(WorkerCli, AnalysisContractFilteredDragSnapshotsAndXdmf) {
  const fs::path dir = temp_dir();
  write(dir / "wet.toml",
        "preset = \"fluidized\"\ncell_size = 4.4515e-4\nNx = 6\nNy = 24\nNz = 6\nphi = 0.05\nBo = 25\n"
        "Lambda = 0.0015\nt_end = 0.004\noutput_every = 100\nfilter_every = 0.001\nsnapshot_every = 0.002\n");
  const fs::path out = dir / "wet.h5";
  ASSERT_EQ(run(std::string(WETBED_WORKER) + " run " + (dir / "wet.toml").string() + " --out " + out.string()), 0);
  hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  for (const char* a : {"slip_over_vt_mean", "slip_over_vt_std", "slip_over_vt_sem", "steady_start_s", "t_end_s",
                        "stop_reason", "Z_mean", "Z_std", "agglomerate_mean_size", "agglomerate_weighted_size",
                        "domain_limited", "v_t", "wall_seconds", "particle_steps", "solver_version", "scene_toml",
                        "scene_hash", "solver_build", "largest_spans_width", "phi_clamped_cells_max"}) {
    EXPECT_TRUE(has_attr(f, "/summary", a)) << a;
    EXPECT_TRUE(has_attr(f, "/summary", (std::string(a) + "_units").c_str())) << a;
    EXPECT_TRUE(has_attr(f, "/summary", (std::string(a) + "_description").c_str())) << a;
  }
  // The default filters that fit a 6-cell grid: 3 and 5.
  EXPECT_EQ(dims_of(f, "/filtered_drag/filter_cells"), (std::vector<hsize_t>{2}));
  const auto edges = dims_of(f, "/filtered_drag/phi_bins");
  ASSERT_EQ(edges.size(), 1u);
  for (const char* ds : {"/filtered_drag/beta", "/filtered_drag/beta_over_micro", "/filtered_drag/count"}) {
    EXPECT_EQ(dims_of(f, ds), (std::vector<hsize_t>{2, edges[0] - 1})) << ds;
    EXPECT_TRUE(has_attr(f, ds, "units")) << ds;
    EXPECT_TRUE(has_attr(f, ds, "description")) << ds;
  }
  EXPECT_EQ(dims_of(f, "/filtered_drag/beta_over_micro_inf"), (std::vector<hsize_t>{edges[0] - 1}));
  for (const char* ds : {"/snapshots/0000/position", "/snapshots/0001/position", "/snapshots/0001/bridge_count",
                         "/snapshots/0001/bridge_a", "/snapshots/0001/phi", "/snapshots/0001/gas_velocity",
                         "/snapshots/0001/pressure"})
    EXPECT_FALSE(dims_of(f, ds).empty()) << ds;
  EXPECT_EQ(dims_of(f, "/snapshots/0000/phi"), (std::vector<hsize_t>{6, 24, 6}));
  H5Fclose(f);
  std::ifstream xmf(dir / "wet.xmf");
  const std::string text((std::istreambuf_iterator<char>(xmf)), {});
  EXPECT_NE(text.find("<Xdmf"), std::string::npos);
  EXPECT_NE(text.find("wet.h5:/snapshots/0001/position"), std::string::npos);
  EXPECT_NE(text.find("3DCoRectMesh"), std::string::npos);
}

// Issue 25: an allocation that fails in the solver is a solver error (exit 4)
// naming what ran out, not an I/O error to try again. A 1024^3 grid with a
// few hundred particles passes the scene checks; under a 1 GiB address-space
// limit its first large array cannot be had.
TEST(WorkerCli, AnAllocationThatFailsIsASolverErrorNamingTheEstimateAndTheMemory) {
  const fs::path dir = temp_dir();
  write(dir / "huge.toml",
        "preset = \"fluidized\"\nNx = 1024\nNy = 1024\nNz = 1024\ncell_size = 0.00015\nphi = 1e-7\nt_end = 0.001\n");
  const std::string cmd = "ulimit -v 1048576; " + std::string(WETBED_WORKER) + " run " + (dir / "huge.toml").string() +
                          " --out " + (dir / "huge.h5").string() + " --threads 1";
  EXPECT_EQ(run(cmd), 4);
  const std::string err = run_capture(cmd);
  for (const char* part : {"solver error: out of memory (an allocation failed): the scene needs 227 particles, "
                           "1,073,741,824 cells, about ",
                           "by the solver's estimate; this machine has ", "of physical memory",
                           "this process may use at most 1.00 GiB of address space (ulimit -v)"})
    EXPECT_NE(err.find(part), std::string::npos) << "'" << part << "' not in: " << err;
  EXPECT_FALSE(fs::exists(dir / "huge.h5"));
}
