// Sweep files: parsing, expansion order, spaced values, replicate seeds, the
// job limit, and errors that name the line, the key and (for a refused
// scene) the point and the solver's message.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>

#include "sweep.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/sha256.hpp"
#include "wetbed/scene/toml_limits.hpp"

using namespace wetbed;

namespace {

const char* kExample = R"(name = "bond-scan"
max_attempts = 3
priority = 0
[scene]
preset = "fluidized"
phi = 0.05
Lambda = 0.0015
[sweep]
mode = "cartesian"
Bo = [0, 5, 10, 25]
replicates = 1
)";

// A fluidized sweep with the given [sweep] body (line 6 is its first line).
std::string fluidized(const std::string& sweep_body, const std::string& scene_extra = "") {
  return "name = \"t\"\n[scene]\npreset = \"fluidized\"\nLambda = 0.0015\n" + scene_extra + "[sweep]\n" + sweep_body;
}

std::vector<SweepJob> expand(const std::string& toml, int64_t max_jobs = 10000) {
  return expand_sweep(parse_sweep(toml, "s.toml"), max_jobs);
}

// The message of the SweepError that parsing or expanding throws ("" if none).
std::string error_of(const std::string& toml) {
  try {
    expand(toml);
  } catch (const SweepError& e) {
    return e.what();
  }
  return "";
}

void expect_contains(const std::string& msg, std::initializer_list<const char*> parts) {
  ASSERT_FALSE(msg.empty()) << "expected a SweepError";
  for (const char* p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
}

std::vector<double> reals(const std::vector<SweepJob>& jobs, const std::string& key) {
  std::vector<double> out;
  for (const auto& j : jobs) out.push_back(j.scene.real(key));
  return out;
}

}  // namespace

TEST(SweepFile, ExampleExpandsToFourBondNumbersInOrder) {
  const SweepSpec spec = parse_sweep(kExample, "sweep.toml");
  EXPECT_EQ(spec.name, "bond-scan");
  EXPECT_EQ(spec.max_attempts, 3);
  EXPECT_EQ(spec.priority, 0);
  EXPECT_EQ(spec.preset, Preset::Fluidized);
  EXPECT_EQ(spec.base.size(), 2u);
  EXPECT_EQ(sweep_job_count(spec), 4);
  const auto jobs = expand_sweep(spec);
  ASSERT_EQ(jobs.size(), 4u);
  EXPECT_EQ(reals(jobs, "Bo"), (std::vector<double>{0, 5, 10, 25}));
  std::set<std::string> hashes;
  for (size_t i = 0; i < jobs.size(); ++i) {
    const SweepJob& j = jobs[i];
    EXPECT_EQ(j.index, static_cast<int64_t>(i));
    EXPECT_EQ(j.replicate, 0);
    EXPECT_EQ(j.scene.preset, Preset::Fluidized);
    EXPECT_EQ(j.scene.real("phi"), 0.05);
    EXPECT_EQ(j.scene.real("Lambda"), 0.0015);
    EXPECT_EQ(j.scene.integer("Nx"), 18);  // a default filled in
    ASSERT_EQ(j.point.size(), 1u);
    EXPECT_EQ(std::get<double>(j.point.at("Bo")), j.scene.real("Bo"));
    EXPECT_EQ(j.scene_toml, j.scene.to_toml());
    EXPECT_EQ(j.scene_hash.size(), 64u);
    hashes.insert(j.scene_hash);
  }
  EXPECT_EQ(hashes.size(), 4u);
}

TEST(SweepFile, SameFileGivesSameHashes) {
  const auto a = expand(kExample), b = expand(kExample);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].scene_toml, b[i].scene_toml);
    EXPECT_EQ(a[i].scene_hash, b[i].scene_hash);
  }
}

TEST(SweepFile, JobSceneTextParsesBackToTheSameScene) {
  for (const SweepJob& j : expand(kExample)) {
    const Scene back = parse_scene(j.scene_toml, "job.toml");
    EXPECT_EQ(back.preset, j.scene.preset);
    EXPECT_EQ(back.values, j.scene.values);
  }
}

TEST(SweepFile, HashIsTheSolverVersionedSceneHash) {
  const auto jobs = expand(kExample);
  EXPECT_EQ(jobs[1].scene_hash,
            sha256_hex(jobs[1].scene_toml + "solver_version = \"" + solver_version() + "\"\n"));
}

// The hash the server stores must be the one a worker's result file carries.
TEST(SweepFile, HashMatchesTheSummaryOfARealRun) {
  const auto jobs = expand("name = \"t\"\n[scene]\npreset = \"sedimentation\"\nt_end = 5e-5\noutput_every = 10\n");
  ASSERT_EQ(jobs.size(), 1u);
  RunOptions opt;
  opt.threads = 1;
  const RunResult r = run_scene(jobs[0].scene, opt);
  EXPECT_EQ(r.summary.text_or("scene_hash", ""), jobs[0].scene_hash);
}

TEST(SweepFile, NoSweepTableIsTheBaseScene) {
  const auto jobs = expand("name = \"t\"\n[scene]\npreset = \"homogeneous-cooling\"\nphi = 0.1\n");
  ASSERT_EQ(jobs.size(), 1u);
  EXPECT_TRUE(jobs[0].point.empty());
  EXPECT_EQ(jobs[0].scene.real("phi"), 0.1);
  EXPECT_EQ(jobs[0].scene.integer("seed"), 1);
  const SweepSpec spec = parse_sweep("name = \"t\"\n[scene]\npreset = \"fluidized\"\n");
  EXPECT_EQ(spec.max_attempts, 3);  // defaults
  EXPECT_EQ(spec.priority, 0);
  EXPECT_EQ(spec.replicates, 1);
}

TEST(SweepFile, CartesianNestsAxesInFileOrder) {
  // 'phi' sorts after 'drag_correction' but is written first: it is outermost.
  const auto jobs = expand(fluidized("phi = [0.05, 0.1]\ndrag_correction = [\"none\", \"dry-filtered\", \"wet-filtered\"]\n"));
  ASSERT_EQ(jobs.size(), 6u);
  const std::vector<std::pair<double, std::string>> want = {{0.05, "none"}, {0.05, "dry-filtered"},
                                                            {0.05, "wet-filtered"}, {0.1, "none"},
                                                            {0.1, "dry-filtered"}, {0.1, "wet-filtered"}};
  for (size_t i = 0; i < want.size(); ++i) {
    EXPECT_EQ(jobs[i].scene.real("phi"), want[i].first) << i;
    EXPECT_EQ(jobs[i].scene.text("drag_correction"), want[i].second) << i;
    EXPECT_EQ(jobs[i].point.size(), 2u);
  }
}

TEST(SweepFile, ZipTakesAxesElementWise) {
  const auto jobs = expand(fluidized("mode = \"zip\"\nphi = [0.05, 0.1, 0.2]\nBo = [0, 5, 10]\nbridges = [true, false, true]\n"));
  ASSERT_EQ(jobs.size(), 3u);
  EXPECT_EQ(reals(jobs, "phi"), (std::vector<double>{0.05, 0.1, 0.2}));
  EXPECT_EQ(reals(jobs, "Bo"), (std::vector<double>{0, 5, 10}));
  EXPECT_FALSE(jobs[1].scene.flag("bridges"));
  EXPECT_TRUE(jobs[2].scene.flag("bridges"));
}

TEST(SweepFile, ListGivesOnePointPerTable) {
  const auto jobs = expand(fluidized(
      "mode = \"list\"\n[[sweep.points]]\nBo = 5\ndrag_law = \"wen-yu\"\n[[sweep.points]]\ndrag_law = \"beetstra\"\nBo = 25\n"
      "[[sweep.points]]\nBo = 0\ndrag_law = \"wen-yu\"\n"));
  ASSERT_EQ(jobs.size(), 3u);
  EXPECT_EQ(reals(jobs, "Bo"), (std::vector<double>{5, 25, 0}));
  EXPECT_EQ(jobs[0].scene.text("drag_law"), "wen-yu");
  EXPECT_EQ(jobs[1].scene.text("drag_law"), "beetstra");
  EXPECT_EQ(jobs[2].scene.text("drag_law"), "wen-yu");
  EXPECT_EQ(jobs[1].point.size(), 2u);
}

TEST(SweepFile, LinspaceAndLogspaceAreExact) {
  const SweepSpec spec = parse_sweep(fluidized("Bo = { linspace = [0, 1, 5] }\nLambda = { logspace = [-3, -1, 3] }\n"));
  ASSERT_EQ(spec.axes.size(), 2u);
  std::vector<double> bo, lambda;
  for (const auto& v : spec.axes[0].values) bo.push_back(std::get<double>(v));
  for (const auto& v : spec.axes[1].values) lambda.push_back(std::get<double>(v));
  EXPECT_EQ(bo, (std::vector<double>{0, 0.25, 0.5, 0.75, 1}));
  EXPECT_EQ(lambda, (std::vector<double>{1e-3, 1e-2, 1e-1}));
  const auto jobs = expand_sweep(spec);
  ASSERT_EQ(jobs.size(), 15u);
  EXPECT_EQ(jobs[14].scene.real("Bo"), 1.0);
  EXPECT_EQ(jobs[14].scene.real("Lambda"), 0.1);
  // n = 1 is the start point; a linspace may feed an integer key.
  const auto one = expand(fluidized("phi = { linspace = [0.2, 0.4, 1] }\n"));
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].scene.real("phi"), 0.2);
  const auto ints = expand(fluidized("output_every = { linspace = [1000, 3000, 3] }\n"));
  ASSERT_EQ(ints.size(), 3u);
  EXPECT_EQ(ints[2].scene.integer("output_every"), 3000);
}

TEST(SweepReplicates, SeedsAreDistinctDeterministicAndKeepTheBase) {
  const std::string text = fluidized("Bo = [0, 5]\nreplicates = 4\n", "seed = 7\n");
  const auto jobs = expand(text);
  ASSERT_EQ(jobs.size(), 8u);
  std::set<int64_t> seeds;
  for (size_t i = 0; i < jobs.size(); ++i) {
    const SweepJob& j = jobs[i];
    EXPECT_EQ(j.index, static_cast<int64_t>(i));
    EXPECT_EQ(j.replicate, static_cast<int64_t>(i % 4));
    EXPECT_EQ(j.scene.real("Bo"), i < 4 ? 0.0 : 5.0);  // replicates of a point are adjacent
    const int64_t seed = j.scene.integer("seed");
    EXPECT_EQ(std::get<int64_t>(j.point.at("seed")), seed);
    EXPECT_EQ(seed, replicate_seed(7, j.replicate));
    EXPECT_GT(seed, 0);
    EXPECT_LT(seed, int64_t{9'200'000'000'000'000'000});
    if (j.replicate == 0) {
      EXPECT_EQ(seed, 7);
    }
    seeds.insert(seed);
  }
  EXPECT_EQ(seeds.size(), 4u);  // both points share their replicate seeds
  const auto again = expand(text);
  for (size_t i = 0; i < jobs.size(); ++i) EXPECT_EQ(again[i].scene_hash, jobs[i].scene_hash);
  // Pinned (checked against an independent splitmix64): a changed rule would
  // silently give every stored sweep's replicates other seeds.
  EXPECT_EQ(replicate_seed(1, 1), int64_t{1705525725756348112});
  EXPECT_EQ(replicate_seed(1, 2), int64_t{2092789425003139054});
  EXPECT_EQ(replicate_seed(7, 1), int64_t{2209396526365357624});
}

TEST(SweepReplicates, DefaultBaseSeedIsOne) {
  const auto jobs = expand(fluidized("replicates = 3\n"));
  ASSERT_EQ(jobs.size(), 3u);
  EXPECT_EQ(jobs[0].scene.integer("seed"), 1);
  EXPECT_EQ(jobs[1].scene.integer("seed"), replicate_seed(1, 1));
  EXPECT_EQ(jobs[2].scene.integer("seed"), replicate_seed(1, 2));
  EXPECT_NE(jobs[1].scene_hash, jobs[0].scene_hash);
}

TEST(SweepReplicates, SeedAxisSeedsEachPointsReplicates) {
  const auto jobs = expand(fluidized("seed = [10, 20]\nreplicates = 2\n"));
  ASSERT_EQ(jobs.size(), 4u);
  EXPECT_EQ(jobs[0].scene.integer("seed"), 10);
  EXPECT_EQ(jobs[1].scene.integer("seed"), replicate_seed(10, 1));
  EXPECT_EQ(jobs[2].scene.integer("seed"), 20);
  EXPECT_EQ(jobs[3].scene.integer("seed"), replicate_seed(20, 1));
  EXPECT_NE(jobs[1].scene.integer("seed"), jobs[3].scene.integer("seed"));
}

TEST(SweepErrors, TomlSyntax) {
  expect_contains(error_of("name = \"t\"\n[scene\npreset = \"fluidized\"\n"), {"s.toml:2", "TOML syntax error"});
}

TEST(SweepErrors, UnknownTopLevelKey) {
  expect_contains(error_of("name = \"t\"\nseeds = 3\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "unknown top-level key 'seeds'", "max_attempts"});
}

TEST(SweepErrors, MissingNameOrScene) {
  expect_contains(error_of("[scene]\npreset = \"fluidized\"\n"), {"'name' is missing"});
  expect_contains(error_of("name = \"t\"\n"), {"[scene] is missing"});
  expect_contains(error_of("name = \"\"\n[scene]\npreset = \"fluidized\"\n"), {"s.toml:1", "'name' is empty"});
}

TEST(SweepErrors, UnknownSceneKeyInSceneAndAsAxis) {
  expect_contains(error_of(fluidized("", "phii = 0.1\n")),
                  {"s.toml:5", "unknown scene key 'phii' in [scene]", "preset fluidized accepts:", "Bo, Lambda, theta"});
  expect_contains(error_of(fluidized("Boo = [1, 2]\n")),
                  {"s.toml:6", "unknown scene key 'Boo' as a sweep axis", "accepts:"});
}

TEST(SweepErrors, KeyThatDoesNotApplyToThePreset) {
  expect_contains(error_of(fluidized("normal_speed = [0.1, 0.2]\n")),
                  {"s.toml:6", "'normal_speed'", "does not apply to preset fluidized", "it accepts:"});
  expect_contains(error_of(fluidized("", "rms_velocity = 0.1\n")), {"s.toml:5", "'rms_velocity'", "does not apply"});
  expect_contains(error_of(fluidized("preset = [\"fluidized\", \"sedimentation\"]\n")),
                  {"s.toml:6", "sweep axis 'preset' is not allowed"});
}

TEST(SweepErrors, OutOfRangeAxisValueNamesPointAndRange) {
  expect_contains(error_of(fluidized("Bo = [0, 5, -1]\n")),
                  {"s.toml:6", "sweep point 2 (Bo = -1)", "scene key 'Bo' = -1 is out of range", "0 <= Bo <="});
  expect_contains(error_of(fluidized("phi = [0.05, 0.1]\nLambda = [0.001, 0.7]\n")),
                  {"s.toml:7", "sweep point 1 (phi = 0.05, Lambda = 0.7)", "0 <= Lambda <= 0.5"});
  // A cross-key rule of the solver, for one point only.
  expect_contains(error_of("name = \"t\"\n[scene]\npreset = \"fluidized\"\n[sweep]\nBo = [0, 5]\n"),
                  {"s.toml:4", "sweep point 1 (Bo = 5)", "'Lambda' = 0", "wet scene needs liquid"});
  // The worker's time-step check too: it would refuse the job at run time.
  // The message names dt_p, no given key, so the [sweep] table is blamed.
  expect_contains(error_of(fluidized("kn = [2.05, 2050]\n")),
                  {"s.toml:5", "sweep point 1 (kn = 2050)", "stability limit"});
}

TEST(SweepErrors, WrongTypeOfSceneValueNamesItsLine) {
  expect_contains(error_of(fluidized("", "phi = \"high\"\n")), {"s.toml:5", "base scene", "'phi'", "wrong type"});
  expect_contains(error_of(fluidized("Nx = [18, 18.5]\n")), {"s.toml:6", "sweep point 1", "'Nx'", "an integer"});
  expect_contains(error_of(fluidized("Bo = [0, { a = 1 }]\n")), {"s.toml:6", "sweep axis 'Bo' value 1", "unsupported"});
}

TEST(SweepErrors, EmptyAxis) { expect_contains(error_of(fluidized("Bo = []\n")), {"s.toml:6: sweep axis 'Bo' is empty"}); }

TEST(SweepErrors, ScalarAxis) {
  expect_contains(error_of(fluidized("Bo = 5\n")), {"s.toml:6", "sweep axis 'Bo'", "belongs in [scene]"});
}

TEST(SweepErrors, ZipLengthMismatchNamesBothAxes) {
  expect_contains(error_of(fluidized("mode = \"zip\"\nBo = [0, 5, 10, 25]\nphi = [0.05, 0.1, 0.2]\n")),
                  {"s.toml:8", "zip axes must have equal lengths", "'Bo' has 4 values", "'phi' has 3"});
}

TEST(SweepErrors, BadSpacedValues) {
  expect_contains(error_of(fluidized("Bo = { linspace = [0, 1, 0] }\n")),
                  {"s.toml:6", "sweep axis 'Bo'", "linspace n = 0 is out of range", "1 <= n"});
  expect_contains(error_of(fluidized("Bo = { linspace = [0, \"one\", 3] }\n")),
                  {"s.toml:6", "linspace = [a, b, n] needs numbers"});
  expect_contains(error_of(fluidized("Bo = { linspace = [0, 1, 2.5] }\n")), {"s.toml:6", "an integer n"});
  expect_contains(error_of(fluidized("Bo = { logspace = [0, 1] }\n")), {"s.toml:6", "logspace = [a, b, n]"});
  expect_contains(error_of(fluidized("Bo = { range = [0, 1, 2] }\n")), {"s.toml:6", "{ linspace = [a, b, n] }"});
}

// The spaced values are made while parsing: more than kSpaceCountMax of them
// in all is refused there, however few jobs the file would give.
TEST(SweepErrors, SpacedValuesHaveABudgetOverTheWholeFile) {
  const SweepSpec one = parse_sweep(fluidized("Bo = { linspace = [0, 1, 100000] }\n"), "s.toml");
  EXPECT_EQ(one.axes[0].values.size(), 100000u);
  try {
    parse_sweep(fluidized("Bo = { linspace = [0, 1, 60000] }\nphi = { linspace = [0.1, 0.2, 40001] }\n"), "s.toml");
    ADD_FAILURE() << "expected a SweepError";
  } catch (const SweepError& e) {
    expect_contains(e.what(), {"s.toml:7", "sweep axis 'phi'", "n = 40001", "to 100001", "at most 100000"});
  }
}

// a + (b - a) t overflows for a and b of opposite signs near the largest
// double; the points stay finite (and are refused later for their value,
// not as nan).
TEST(SweepFile, LinspaceOverTheWholeDoubleRangeStaysFinite) {
  const SweepSpec spec = parse_sweep(fluidized("Bo = { linspace = [-1e308, 1e308, 3] }\n"), "s.toml");
  ASSERT_EQ(spec.axes[0].values.size(), 3u);
  EXPECT_EQ(std::get<double>(spec.axes[0].values[0]), -1e308);
  EXPECT_EQ(std::get<double>(spec.axes[0].values[1]), 0.0);
  EXPECT_EQ(std::get<double>(spec.axes[0].values[2]), 1e308);
  const std::string msg = error_of(fluidized("Bo = { linspace = [-1e308, 1e308, 3] }\n"));
  EXPECT_EQ(msg.find("nan"), std::string::npos) << msg;
}

TEST(SweepErrors, MissingOrBadPreset) {
  expect_contains(error_of("name = \"t\"\n[scene]\nphi = 0.1\n"),
                  {"s.toml:2", "[scene] key 'preset' is missing", "\"fluidized\""});
  expect_contains(error_of("name = \"t\"\n[scene]\npreset = \"fluidised\"\n"),
                  {"s.toml:3", "'preset' = \"fluidised\" is not allowed", "\"fluidized\""});
}

TEST(SweepErrors, SweepFieldsTypesAndRanges) {
  expect_contains(error_of("name = \"t\"\nmax_attempts = \"3\"\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'max_attempts'", "wrong type", "an integer"});
  expect_contains(error_of("name = \"t\"\nmax_attempts = 0\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'max_attempts' = 0 is out of range", "1 <= max_attempts <= 100"});
  expect_contains(error_of("name = \"t\"\npriority = 5000\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "-1000 <= priority <= 1000"});
  expect_contains(error_of(fluidized("replicates = 0\n")), {"s.toml:6", "1 <= replicates <= 1000"});
  expect_contains(error_of(fluidized("mode = \"product\"\n")), {"s.toml:6", "'sweep.mode' = \"product\""});
  expect_contains(error_of("name = 5\n[scene]\npreset = \"fluidized\"\n"), {"s.toml:1", "'name'", "a string"});
}

TEST(SweepFile, CheckpointEveryIsMinutesWithADefault) {
  EXPECT_DOUBLE_EQ(parse_sweep(fluidized("")).checkpoint_every_min, kCheckpointEveryDefaultMin);
  EXPECT_DOUBLE_EQ(parse_sweep("name = \"t\"\ncheckpoint_every = 0.5\n[scene]\npreset = \"fluidized\"\n")
                       .checkpoint_every_min,
                   0.5);
  EXPECT_DOUBLE_EQ(parse_sweep("name = \"t\"\ncheckpoint_every = 30\n[scene]\npreset = \"fluidized\"\n")
                       .checkpoint_every_min,
                   30.0);  // an integer is a number of minutes too
  EXPECT_DOUBLE_EQ(parse_sweep("name = \"t\"\ncheckpoint_every = 0\n[scene]\npreset = \"fluidized\"\n")
                       .checkpoint_every_min,
                   0.0);  // none
}

TEST(SweepErrors, CheckpointEveryTypeAndRange) {
  expect_contains(error_of("name = \"t\"\ncheckpoint_every = 0.001\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'checkpoint_every' = 0.001", "is out of range", "0 (no checkpoints)",
                   "0.01 <= checkpoint_every <= 10080", "minutes"});
  expect_contains(error_of("name = \"t\"\ncheckpoint_every = -1\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "out of range"});
  expect_contains(error_of("name = \"t\"\ncheckpoint_every = \"10m\"\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'checkpoint_every'", "wrong type", "minutes"});
  expect_contains(error_of("name = \"t\"\ncheckpoint_every = true\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "wrong type"});
  // An integer no double holds exactly is a number out of range, not a wrong type.
  const std::string big = error_of("name = \"t\"\ncheckpoint_every = 9007199254740993\n[scene]\npreset = \"fluidized\"\n");
  expect_contains(big, {"s.toml:2", "out of range"});
  EXPECT_EQ(big.find("wrong type"), std::string::npos) << big;
}

// Issue 25: reuse = true | false at the top level; on unless the file says false.
TEST(SweepFile, ReuseIsOnUnlessTheFileSaysFalse) {
  EXPECT_TRUE(parse_sweep(fluidized("")).reuse);
  EXPECT_FALSE(parse_sweep("name = \"t\"\nreuse = false\n[scene]\npreset = \"fluidized\"\n").reuse);
  EXPECT_TRUE(parse_sweep("name = \"t\"\nreuse = true\n[scene]\npreset = \"fluidized\"\n").reuse);
  expect_contains(error_of("name = \"t\"\nreuse = \"no\"\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'reuse' = \"no\"", "wrong type", "true or false"});
  expect_contains(error_of("name = \"t\"\nreuse = 0\n[scene]\npreset = \"fluidized\"\n"), {"s.toml:2", "'reuse'"});
  // The scene, and so every job's hash, does not depend on it.
  const auto on = expand_sweep(parse_sweep(fluidized("")));
  const auto off = expand_sweep(parse_sweep("reuse = false\n" + fluidized("")));
  ASSERT_EQ(on.size(), off.size());
  for (size_t i = 0; i < on.size(); ++i) EXPECT_EQ(on[i].scene_hash, off[i].scene_hash);
}

TEST(SweepErrors, ListModeRules) {
  expect_contains(error_of(fluidized("mode = \"list\"\nBo = [0, 5]\n[[sweep.points]]\nphi = 0.1\n")),
                  {"s.toml:7", "sweep axis 'Bo' is not allowed with mode = \"list\""});
  expect_contains(error_of(fluidized("mode = \"list\"\n[[sweep.points]]\nBo = 5\n[[sweep.points]]\nphi = 0.1\n")),
                  {"s.toml:9", "sweep point 1", "gives phi but point 0 gives Bo"});
  expect_contains(error_of(fluidized("[[sweep.points]]\nBo = 5\n")), {"s.toml:6", "needs mode = \"list\""});
  expect_contains(error_of(fluidized("mode = \"list\"\n")), {"needs [[sweep.points]]"});
  expect_contains(error_of(fluidized("mode = \"list\"\n[[sweep.points]]\nBo = 5\n[[sweep.points]]\nBo = -5\n")),
                  {"s.toml:9", "sweep point 1 (Bo = -5)", "out of range"});
}

TEST(SweepErrors, HandBuiltSpecIsCheckedToo) {
  SweepSpec spec;
  spec.name = "x";
  spec.mode = "zip";
  spec.axes = {{"Bo", {0.0, 5.0}}, {"Lambda", {0.001}}};
  EXPECT_THROW(sweep_job_count(spec), SweepError);
  spec.axes = {{"normal_speed", {0.1}}};
  EXPECT_THROW(expand_sweep(spec), SweepError);
  spec.axes = {{"phi", {0.1}}, {"phi", {0.2}}};
  EXPECT_THROW(expand_sweep(spec), SweepError);
  spec.axes = {{"phi", {0.1, 0.2}}};
  EXPECT_EQ(expand_sweep(spec).size(), 2u);
}

TEST(SweepLimit, HugeCartesianIsRefusedBeforeExpanding) {
  const std::string text = fluidized("Bo = { linspace = [0, 25, 1000] }\nphi = { linspace = [0.01, 0.3, 1000] }\n");
  const auto t0 = std::chrono::steady_clock::now();
  const SweepSpec spec = parse_sweep(text, "s.toml");
  EXPECT_EQ(sweep_job_count(spec), 1000000);
  try {
    expand_sweep(spec, 10000);
    ADD_FAILURE() << "expected SweepTooLarge";
  } catch (const SweepTooLarge& e) {
    expect_contains(e.what(), {"s.toml:5", "1000000 jobs", "1000 x 1000", "limit of 10000"});
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(s, 0.5);
  // The limit is inclusive, and replicates count.
  EXPECT_EQ(expand(fluidized("Bo = [0, 5]\nreplicates = 2\n"), 4).size(), 4u);
  EXPECT_THROW(expand(fluidized("Bo = [0, 5]\nreplicates = 2\n"), 3), SweepTooLarge);
}

TEST(SweepLimit, CountSaturatesInsteadOfOverflowing) {
  std::string body;
  // 20000^5 = 3.2e21 > 9.2e18, within the file's budget of 100000 spaced values.
  for (const char* k : {"Bo", "phi", "mu_pp", "kt", "theta"})
    body += std::string(k) + " = { linspace = [0.1, 0.2, 20000] }\n";
  const SweepSpec spec = parse_sweep(fluidized(body));
  EXPECT_EQ(sweep_job_count(spec), std::numeric_limits<int64_t>::max());
  EXPECT_THROW(expand_sweep(spec), SweepTooLarge);
}

TEST(SweepExamples, BundledSweepFilesExpandAndValidate) {
  const auto demo = wetbed::expand_sweep(wetbed::load_sweep_file(std::string(WETBED_EXAMPLES) + "/demo-sweep.toml"));
  ASSERT_EQ(demo.size(), 3u);
  EXPECT_DOUBLE_EQ(demo[2].scene.real("Bo"), 25.0);
  const auto study = wetbed::expand_sweep(wetbed::load_sweep_file(std::string(WETBED_EXAMPLES) + "/study-sweep.toml"));
  ASSERT_EQ(study.size(), 25u);
  int coarse = 0, bridges_off = 0;
  for (const auto& j : study) {
    coarse += j.scene.integer("Nx") == 6;
    bridges_off += !j.scene.flag("bridges");
    EXPECT_DOUBLE_EQ(j.scene.real("Lx"), 0.008);  // the full study box on both grids
  }
  EXPECT_EQ(coarse, 20);
  EXPECT_EQ(bridges_off, 5);
}

// ---- limits on the text (issue 25) --------------------------------------------------

// toml++ recursed through these and crashed the server (SIGSEGV), validate_only too.
TEST(SweepLimit, DeepKeysHeadersAndValuesAreRefusedNamingTheLineAndTheLimit) {
  std::string key = "z", header = "t", nest;
  for (int i = 1; i < 50000; ++i) key += ".z", header += ".t";
  for (int i = 0; i < 50000; ++i) nest += "{x=";
  expect_contains(error_of("name = \"t\"\n[scene]\n" + key + " = 1\n"),
                  {"s.toml:3: key has 50000 dotted parts, the limit is 16"});
  expect_contains(error_of("name = \"t\"\n[" + header + "]\n"),
                  {"s.toml:2: table header has 50000 dotted parts, the limit is 16"});
  expect_contains(error_of(fluidized("Bo = " + nest + "1\n")),
                  {"s.toml:6: value nests arrays and inline tables 50000 deep, the limit is 16"});
}

TEST(SweepLimit, EveryExampleFileIsWithinTheTextLimits) {
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(WETBED_EXAMPLES)) {
    if (e.path().extension() != ".toml") continue;
    std::ifstream in(e.path());
    const std::string text((std::istreambuf_iterator<char>(in)), {});
    const auto breach = find_toml_limit_breach(text);
    EXPECT_FALSE(breach) << e.path() << ":" << breach->line << ": " << breach->what;
    ++files;
  }
  EXPECT_GE(files, 3);
}

TEST(SweepErrors, MessagesQuoteAtMostAFewHundredBytesOfAValue) {
  const std::string huge(100000, 'x');
  const std::string preset = error_of("name = \"t\"\n[scene]\npreset = \"" + huge + "\"\n");
  expect_contains(preset, {"s.toml:3", "preset", "(100000 bytes)"});
  EXPECT_LT(preset.size(), 1000u);
  std::string values = "[";
  for (int i = 0; i < 20000; ++i) values += (i ? ", " : "") + std::to_string(i);
  const std::string axis = error_of(fluidized("Bo = { linspace = " + values + "] }\n"));
  expect_contains(axis, {"s.toml:6", "'Bo'", "linspace"});
  EXPECT_LT(axis.size(), 1000u);
  const std::string text = error_of(fluidized("Bo = \"" + huge + "\"\n"));
  expect_contains(text, {"s.toml:6", "'Bo'", "(100002 bytes)"});
  EXPECT_LT(text.size(), 1000u);
}

// start_from (issue 24): a stored job whose checkpoint every job branches
// from. The file names it in the API's form; the server checks the rest.
TEST(SweepFile, StartFromNamesAStoredJob) {
  EXPECT_EQ(parse_sweep(fluidized("")).start_from, "");
  const SweepSpec spec =
      parse_sweep("name = \"t\"\nstart_from = \"sweeps/3/jobs/0\"\n[scene]\npreset = \"fluidized\"\n");
  EXPECT_EQ(spec.start_from, "sweeps/3/jobs/0");
  int64_t sweep = -1, job = -1;
  ASSERT_TRUE(parse_start_from("sweeps/12/jobs/305", &sweep, &job));
  EXPECT_EQ(sweep, 12);
  EXPECT_EQ(job, 305);
  for (const char* bad : {"", "sweeps/3", "sweeps/3/jobs/", "sweeps/0/jobs/1", "sweeps/-1/jobs/0", "sweeps/3/jobs/-1",
                          "sweeps/03/jobs/1", "sweeps/3/jobs/1/", "jobs/3", "sweeps/3/jobs/1x", "sweeps/3/jobs/+1"})
    EXPECT_FALSE(parse_start_from(bad, &sweep, &job)) << bad;
}

TEST(SweepErrors, StartFromFormTypeAndReplicates) {
  expect_contains(error_of("name = \"t\"\nstart_from = \"sweep 3, job 0\"\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'start_from' = \"sweep 3, job 0\" is not a stored job", "sweeps/{sweep}/jobs/{job}"});
  expect_contains(error_of("name = \"t\"\nstart_from = 3\n[scene]\npreset = \"fluidized\"\n"),
                  {"s.toml:2", "'start_from' = 3 has the wrong type"});
  // Replicates of a branch differ by branch_seed, a key of fluidized scenes only.
  expect_contains(error_of("name = \"t\"\nstart_from = \"sweeps/1/jobs/0\"\n[scene]\npreset = \"homogeneous-cooling\"\n"
                           "[sweep]\nreplicates = 4\n"),
                  {"s.toml:6", "'replicates' = 4 with start_from", "branch_seed", "homogeneous-cooling"});
  expect_contains(error_of("name = \"t\"\nstart = \"sweeps/1/jobs/0\"\n[scene]\npreset = \"fluidized\"\n"),
                  {"unknown top-level key 'start'", "start_from"});
}

// Replicates of a branch (start_from): one checkpoint, one seed, and a
// distinct branch_seed each, derived as replicate seeds are (replicate 0
// keeps the point's own, 0 by default: the plain branch); the point shows
// branch_seed, not seed.
TEST(SweepFile, ReplicatesOfABranchGetDistinctBranchSeedsAndOneSeed) {
  const std::string head =
      "name = \"t\"\nstart_from = \"sweeps/1/jobs/0\"\n[scene]\npreset = \"fluidized\"\nLambda = 0.0015\nseed = 7\n";
  const auto jobs = expand(head + "[sweep]\nBo = [0, 5]\nreplicates = 4\n");
  ASSERT_EQ(jobs.size(), 8u);
  std::set<int64_t> branch_seeds;
  for (size_t i = 0; i < jobs.size(); ++i) {
    const SweepJob& j = jobs[i];
    EXPECT_EQ(j.replicate, static_cast<int64_t>(i % 4));
    EXPECT_EQ(j.scene.integer("seed"), 7) << i;
    EXPECT_EQ(j.scene.integer("branch_seed"), replicate_seed(0, j.replicate)) << i;
    EXPECT_EQ(j.point.count("seed"), 0u);
    ASSERT_EQ(j.point.count("branch_seed"), 1u);
    EXPECT_EQ(std::get<int64_t>(j.point.at("branch_seed")), j.scene.integer("branch_seed"));
    if (i < 4) branch_seeds.insert(j.scene.integer("branch_seed"));
  }
  EXPECT_EQ(branch_seeds.size(), 4u);
  EXPECT_EQ(jobs[0].scene.integer("branch_seed"), 0);
  for (size_t i = 1; i < 4; ++i) EXPECT_NE(jobs[i].scene.integer("branch_seed"), 0);
  // Distinct jobs: no two replicates share a scene (and so a scene_hash).
  std::set<std::string> hashes;
  for (const auto& j : jobs) hashes.insert(j.scene_hash);
  EXPECT_EQ(hashes.size(), jobs.size());
  // A branch_seed given is replicate 0's, the others derive from it.
  const auto given = expand(head + "branch_seed = 11\n[sweep]\nreplicates = 3\n");
  ASSERT_EQ(given.size(), 3u);
  EXPECT_EQ(given[0].scene.integer("branch_seed"), 11);
  EXPECT_EQ(given[2].scene.integer("branch_seed"), replicate_seed(11, 2));
  // Without start_from, replicates still differ by seed alone.
  for (const auto& j : expand(fluidized("replicates = 2\n"))) {
    EXPECT_EQ(j.scene.integer("branch_seed"), 0);
    EXPECT_EQ(j.point.count("branch_seed"), 0u);
  }
}

// branch_seed without start_from would mean nothing: refused, naming the
// line, the key and its value; its range is the seed's.
TEST(SweepErrors, BranchSeedNeedsStartFrom) {
  expect_contains(error_of(fluidized("", "branch_seed = 3\n")),
                  {"s.toml:5", "'branch_seed' = 3 needs a checkpoint to branch from", "start_from"});
  expect_contains(error_of(fluidized("branch_seed = [0, 4]\n")), {"s.toml:6", "'branch_seed' = 4 needs a checkpoint"});
  expect_contains(error_of(fluidized("", "branch_seed = -1\n")), {"'branch_seed' = -1 is out of range", "0 <= branch_seed"});
  expect_contains(error_of(fluidized("", "branch_kick = 0.5\n")), {"'branch_kick' = 0.5 is out of range", "0 < branch_kick <= 0.01"});
}
