// Scene files: bad input is refused with a message naming the key, the
// value and the allowed range; the canonical text round-trips.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>

#include "wetbed/core/errors.hpp"
#include "wetbed/core/message_text.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/scene/toml_limits.hpp"

using namespace wetbed;

namespace {
std::string error_of(const std::string& toml) {
  try {
    parse_scene(toml, "s.toml");
  } catch (const SceneError& e) {
    return e.what();
  }
  return "";
}
void expect_contains(const std::string& msg, std::initializer_list<const char*> parts) {
  ASSERT_FALSE(msg.empty()) << "expected a SceneError";
  for (const char* p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
}
}  // namespace

TEST(SceneFile, DefaultsAreTable1) {
  const Scene s = parse_scene("preset = \"homogeneous-cooling\"\n");
  EXPECT_DOUBLE_EQ(s.real("dp"), 1.45e-4);
  EXPECT_DOUBLE_EQ(s.real("kn"), 2.05);
  EXPECT_DOUBLE_EQ(s.real("gamma_n"), 3.43e-6);
  EXPECT_DOUBLE_EQ(s.real("kt"), 0.586);
  EXPECT_DOUBLE_EQ(s.real("mu_pp"), 0.5);
  EXPECT_DOUBLE_EQ(s.real("dt_p"), 1e-6);
  EXPECT_DOUBLE_EQ(s.real("Ly"), 0.032);
  EXPECT_FALSE(s.wet());
  EXPECT_FALSE(s.flag("gravity"));
}

TEST(SceneFile, BondNumberSetsSurfaceTension) {
  const Scene s = parse_scene("preset = \"binary-collision\"\nBo = 25\nLambda = 0.0015\n");
  EXPECT_TRUE(s.wet());
  EXPECT_NEAR(s.surface_tension(), 1.375e-3, 1e-6);
}

TEST(SceneFile, UnknownKeyIsNamedWithLine) {
  expect_contains(error_of("preset = \"binary-collision\"\n\nnormal_sped = 0.1\n"),
                  {"s.toml:3", "unknown scene key 'normal_sped'", "normal_speed"});
}

TEST(SceneFile, OutOfRangeNamesKeyValueAndRange) {
  expect_contains(error_of("preset = \"binary-collision\"\nmu_pp = -1\n"),
                  {"s.toml:2", "'mu_pp'", "-1", "0 <= mu_pp <= 10"});
  expect_contains(error_of("preset = \"homogeneous-cooling\"\nphi = 0.7\n"), {"'phi'", "0.7", "0 < phi <= 0.6"});
  expect_contains(error_of("preset = \"homogeneous-cooling\"\ndt_p = 0\n"), {"'dt_p'", "0 < dt_p"});
  // The value as given, not rounded to six digits (which would show 0.6).
  expect_contains(error_of("preset = \"homogeneous-cooling\"\nphi = 0.6000001\n"),
                  {"'phi' = 0.6000001 is out of range"});
}

TEST(SceneFile, WrongTypeIsRefused) {
  expect_contains(error_of("preset = \"binary-collision\"\nkn = \"stiff\"\n"), {"'kn'", "wrong type", "a number"});
  expect_contains(error_of("preset = \"binary-collision\"\nseed = 1.5\n"), {"'seed'", "an integer"});
  expect_contains(error_of("preset = \"binary-collision\"\nspin_a = [1, 2]\n"), {"'spin_a'", "three numbers"});
}

TEST(SceneFile, ChoicesAreListed) {
  expect_contains(error_of("preset = \"binary-collision\"\nliquid_model = \"foam\"\n"),
                  {"'liquid_model'", "foam", "\"clbv\"", "\"lt\""});
  expect_contains(error_of("preset = \"bubbling\"\n"), {"'preset'", "bubbling", "binary-collision"});
}

TEST(SceneFile, KeyOfAnotherPresetIsRefused) {
  expect_contains(error_of("preset = \"binary-collision\"\nphi = 0.1\n"),
                  {"'phi'", "does not apply to preset binary-collision"});
}

TEST(SceneFile, MissingPresetAndSyntaxErrors) {
  expect_contains(error_of("phi = 0.1\n"), {"'preset' is missing"});
  expect_contains(error_of("preset = \"binary-collision\"\nkn = = 2\n"), {"s.toml:2", "TOML syntax error"});
}

TEST(SceneFile, WetNeedsLiquid) {
  expect_contains(error_of("preset = \"binary-collision\"\nBo = 10\n"), {"'Lambda'", "Bo = 10"});
}

TEST(SceneFile, CanonicalTextRoundTrips) {
  const Scene a = parse_scene("preset = \"binary-collision\"\nBo = 10\nLambda = 0.0061\nspin_a = [0, 0, 3.5]\n");
  const std::string text = a.to_toml();
  const Scene b = parse_scene(text);
  EXPECT_EQ(text, b.to_toml());
  EXPECT_EQ(a.values, b.values);
  EXPECT_NE(text.find("Bo = 10.0\n"), std::string::npos) << text;
  EXPECT_NE(text.find("Lambda = 0.0061000000000000004\n"), std::string::npos) << text;
}

TEST(SceneFile, TooSmallBoxForTheCutoffIsRefused) {
  const Scene s = make_scene(Preset::BinaryCollision, {{"Lx", 2e-4}});
  try {
    make_dem_engine(s.dem_settings(), ParticleInit{{Vec3{1e-4, 1e-3, 1e-3}}, {Vec3{}}, {}});
    FAIL();
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("box length Lx"), std::string::npos) << e.what();
  }
}

TEST(SceneFile, FluidizedDefaultsAreTable1) {
  const Scene s = parse_scene("preset = \"fluidized\"\n");
  EXPECT_EQ(s.integer("Nx"), 18);
  EXPECT_EQ(s.integer("Ny"), 72);
  EXPECT_EQ(s.integer("Nz"), 18);
  EXPECT_DOUBLE_EQ(s.real("rho_g"), 2.28);
  EXPECT_DOUBLE_EQ(s.real("mu_g"), 2.5e-5);
  EXPECT_DOUBLE_EQ(s.real("dt_g"), 1e-5);
  EXPECT_DOUBLE_EQ(s.real("phi"), 0.05);
  const CfdDemSettings c = s.cfd_dem_settings();
  EXPECT_NEAR(c.gas.grid.h / s.real("dp"), 3.065, 1e-3);
  EXPECT_NEAR(s.terminal_velocity(), 0.506, 5e-4);
  EXPECT_DOUBLE_EQ(c.gravity.y, -9.81);
}

TEST(SceneFile, BoxGivenInCells) {
  const Scene s = parse_scene("preset = \"fluidized\"\ncell_size = 4e-4\nNx = 5\nNy = 20\nNz = 5\n");
  EXPECT_DOUBLE_EQ(s.real("Lx"), 2e-3);
  EXPECT_DOUBLE_EQ(s.real("Ly"), 8e-3);
  expect_contains(error_of("preset = \"fluidized\"\ncell_size = 4e-4\nLx = 0.002\n"),
                  {"Lx", "cell_size", "not both"});
  // A box that misses the cells by a little shows both values in full.
  expect_contains(error_of("preset = \"fluidized\"\ncell_size = 4e-4\nNx = 5\nNy = 20\nNz = 5\nLx = 0.0020000001\n"),
                  {"'Lx' = 0.0020000001 m", "= 0.002 m", "not both"});
}

TEST(SceneFile, GridThatDoesNotTileTheBoxIsRefused) {
  expect_contains(error_of("preset = \"fluidized\"\nNy = 70\n"), {"cubic", "Ly / Ny", "0.032 / 70", "Lx / Nx"});
  expect_contains(error_of("preset = \"fluidized\"\nNx = 72\nNy = 288\nNz = 72\n"),
                  {"smaller than the particle diameter", "Nx <= 55"});
  expect_contains(error_of("preset = \"fluidized\"\ndt_g = 1.5e-6\n"), {"dt_g", "whole multiple", "dt_p"});
  expect_contains(error_of("preset = \"fluidized\"\noutput_every = 15\n"), {"output_every", "gas steps"});
  expect_contains(error_of("preset = \"fluidized\"\ng = 0\n"), {"'g'", "need gravity"});
  expect_contains(error_of("preset = \"fluidized\"\ndrag_law = \"ergun\"\n"), {"drag_law", "beetstra", "wen-yu"});
}

TEST(SceneFile, GasKeysDoNotApplyToDemPresets) {
  expect_contains(error_of("preset = \"homogeneous-cooling\"\nNx = 4\n"),
                  {"'Nx'", "does not apply to preset homogeneous-cooling"});
  expect_contains(error_of("preset = \"fluidized\"\ngravity = true\n"), {"'gravity'", "does not apply"});
}

TEST(SceneFile, DrySystemWithWetFilteredDrag) {
  const Scene s = parse_scene(
      "preset = \"fluidized\"\nBo = 25\nLambda = 0.0015\ndrag_correction = \"wet-filtered\"\nc_wet = 0.8\n"
      "bridges = false\n");
  EXPECT_FALSE(s.wet());  // no bridge code compiled in
  EXPECT_FALSE(s.dem_settings().liquid.wet);
  EXPECT_DOUBLE_EQ(s.cfd_dem_settings().drag_correction, 0.8);
  EXPECT_DOUBLE_EQ(parse_scene("preset = \"fluidized\"\ndrag_correction = \"dry-filtered\"\n").cfd_dem_settings().drag_correction,
                   1.0);
  EXPECT_DOUBLE_EQ(parse_scene("preset = \"fluidized\"\n").cfd_dem_settings().drag_correction, 0.0);
  expect_contains(error_of("preset = \"fluidized\"\nfilter_cells = \"3 4\"\n"), {"filter_cells", "odd"});
  expect_contains(error_of("preset = \"fluidized\"\nfilter_cells = \"3 x\"\n"), {"filter_cells", "'x'"});
}

TEST(SceneFile, CanonicalTextOfAGasSceneParsesBackToTheSameScene) {
  // The canonical text carries both the box and cell_size; it must round-trip.
  const Scene s = parse_scene("preset = \"fluidized\"\ncell_size = 4.4515e-4\nNx = 4\nNy = 16\nNz = 4\nBo = 5\n"
                              "Lambda = 0.0061\n");
  const Scene back = parse_scene(s.to_toml(), "canonical");
  EXPECT_EQ(back.to_toml(), s.to_toml());
  EXPECT_EQ(parse_scene(parse_scene("preset = \"fluidized\"\n").to_toml()).to_toml(),
            parse_scene("preset = \"fluidized\"\n").to_toml());
}

// A dense granular gas starts from a lattice, as the fluidized bed does:
// random insertion alone jams near phi 0.3, and the key allows 0.6.
TEST(InitialState, DenseGranularGasesArePlacedWithoutOverlap) {
  const Scene sc = parse_scene("preset = \"homogeneous-cooling\"\nLx = 0.002\nLy = 0.002\nLz = 0.002\nphi = 0.5\n");
  const ParticleInit init = initial_state(sc);
  const double dp = sc.real("dp");
  const double volume = std::pow(0.002, 3), vp = std::numbers::pi / 6.0 * dp * dp * dp;
  ASSERT_NEAR(static_cast<double>(init.position.size()) * vp / volume, 0.5, 0.01);
  double closest2 = 1e300;
  for (size_t i = 0; i < init.position.size(); ++i)
    for (size_t j = i + 1; j < init.position.size(); ++j) {
      Vec3 d = init.position[i] - init.position[j];
      for (int k = 0; k < 3; ++k) d[k] -= 0.002 * std::nearbyint(d[k] / 0.002);
      closest2 = std::min(closest2, norm2(d));
    }
  EXPECT_GE(std::sqrt(closest2), dp) << "overlapping start";
}

// ---- limits on TOML text (issue 25) ----------------------------------------------

namespace {

std::string repeated(const std::string& piece, int n, const std::string& sep = "") {
  std::string out;
  for (int i = 0; i < n; ++i) out += (i ? sep : "") + piece;
  return out;
}

// The breach's "line N: what", or "" when the text is within the limits.
std::string breach_of(const std::string& toml) {
  const auto b = find_toml_limit_breach(toml);
  return b ? "line " + std::to_string(b->line) + ": " + b->what : "";
}

}  // namespace

// toml++ recursed through these and crashed the process (SIGSEGV).
TEST(TomlLimits, AKeyOfFiftyThousandDottedPartsIsRefusedBeforeParsing) {
  const std::string key = repeated("z", 50000, ".");
  EXPECT_EQ(error_of("preset = \"binary-collision\"\n\n" + key + " = 1\n"),
            "s.toml:3: key has 50000 dotted parts, the limit is 16");
}

TEST(TomlLimits, ATableHeaderOfFiftyThousandPartsIsRefusedBeforeParsing) {
  EXPECT_EQ(error_of("preset = \"binary-collision\"\n[" + repeated("t", 50000, ".") + "]\n"),
            "s.toml:2: table header has 50000 dotted parts, the limit is 16");
  EXPECT_EQ(breach_of("[[" + repeated("t", 17, ".") + "]]\n"), "line 1: table header has 17 dotted parts, the limit is 16");
}

TEST(TomlLimits, DeeplyNestedArraysAndInlineTablesAreRefusedBeforeParsing) {
  EXPECT_EQ(error_of("preset = \"binary-collision\"\na = " + repeated("[", 50000) + repeated("]", 50000) + "\n"),
            "s.toml:2: value nests arrays and inline tables 50000 deep, the limit is 16");
  // Unclosed, as an attacker would send it.
  EXPECT_EQ(breach_of("a = " + repeated("[", 50000)), "line 1: value nests arrays and inline tables 50000 deep, the limit is 16");
  EXPECT_EQ(breach_of("a = " + repeated("{x=", 20) + "1" + repeated("}", 20) + "\n"),
            "line 1: value nests arrays and inline tables 20 deep, the limit is 16");
  // Dotted keys inside inline tables count too.
  EXPECT_EQ(breach_of("a = { " + repeated("k", 17, ".") + " = 1 }\n"), "line 1: key has 17 dotted parts, the limit is 16");
  EXPECT_EQ(breach_of("a = [{ x = 1 }, { " + repeated("k", 17, ".") + " = 1 }]\n"),
            "line 1: key has 17 dotted parts, the limit is 16");
}

TEST(TomlLimits, AKeyLongerThanTheLimitIsRefused) {
  EXPECT_EQ(breach_of("ok = 1\n" + std::string(257, 'k') + " = 1\n"), "line 2: key is 257 bytes long, the limit is 256");
  EXPECT_EQ(breach_of("\"" + std::string(300, 'k') + "\" = 1\n"), "line 1: key is 302 bytes long, the limit is 256");
}

TEST(TomlLimits, TextAtTheLimitsPasses) {
  EXPECT_EQ(breach_of(repeated("k", 16, ".") + " = 1\n[" + repeated("t", 16, ".") + "]\n"), "");
  EXPECT_EQ(breach_of("a = " + repeated("[", 16) + repeated("]", 16) + "\nb = " + repeated("[", 16) + repeated("]", 16)),
            "");
  EXPECT_EQ(breach_of(std::string(256, 'k') + " = 1\n"), "");
  // Spaces around the dots and the '=' are no part of the key's length.
  EXPECT_EQ(breach_of(std::string(256, 'k') + "   =   1\n"), "");
}

TEST(TomlLimits, StringsAndCommentsAreNotKeysOrNesting) {
  const std::string deep = repeated("[", 40) + repeated("a.", 40);
  EXPECT_EQ(breach_of("a = \"" + deep + "\"\n"), "");
  EXPECT_EQ(breach_of("a = '" + deep + "'\n"), "");
  EXPECT_EQ(breach_of("a = \"\"\"\n" + deep + "\n\"quoted\" \"\"\n" + deep + "\"\"\"\n"), "");
  EXPECT_EQ(breach_of("a = '''\n" + deep + "\n'''\n"), "");
  EXPECT_EQ(breach_of("# " + deep + "\na = 1 # " + deep + "\n"), "");
  EXPECT_EQ(breach_of("a = \"esc \\\" " + deep + "\"\n"), "");
  EXPECT_EQ(breach_of("a = [ # " + deep + "\n 1, 2 ]\n"), "");
  // Quoted key parts may hold dots.
  EXPECT_EQ(breach_of("\"" + repeated("a", 40, ".") + "\" = 1\n['" + repeated("b", 40, ".") + "']\n"), "");
  // A multi-line string counts its lines: the breach is on line 5.
  EXPECT_EQ(breach_of("a = \"\"\"\n\n\n\"\"\"\n" + repeated("k", 17, ".") + " = 1\n"),
            "line 5: key has 17 dotted parts, the limit is 16");
}

TEST(TomlLimits, ArraysOverSeveralLinesKeepTheirDepth) {
  // A '[' on a line of its own inside an array is a nested array, not a header.
  EXPECT_EQ(breach_of("a = [\n" + repeated("[\n", 16) + repeated("]\n", 17)), "line 17: value nests arrays and inline tables 17 deep, the limit is 16");
  EXPECT_EQ(breach_of("a = [\n  [1, 2],\n  [3, 4],\n]\n[t]\nb = 1\n"), "");
}

TEST(TomlLimits, TheLocalRunnerRefusesTheSameWay) {
  // load_scene_file is what `wetbed-worker run` reads a scene with.
  const std::string path = ::testing::TempDir() + "/wetbed-deep-key.toml";
  {
    std::ofstream out(path);
    out << "preset = \"binary-collision\"\n" << repeated("z", 50000, ".") << " = 1\n";
  }
  try {
    load_scene_file(path);
    ADD_FAILURE() << "expected a SceneError";
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()), path + ":2: key has 50000 dotted parts, the limit is 16");
  }
  std::remove(path.c_str());
}

TEST(SceneFile, MessagesQuoteAtMostAFewHundredBytesOfAValue) {
  const std::string huge(100000, 'x');
  const std::string msg = error_of("preset = \"fluidized\"\ndrag_law = \"" + huge + "\"\n");
  expect_contains(msg, {"s.toml:2", "drag_law", "(100000 bytes)", "beetstra"});
  EXPECT_LT(msg.size(), 1000u);
  const std::string preset = error_of("preset = \"" + huge + "\"\n");
  expect_contains(preset, {"preset", "(100000 bytes)"});
  EXPECT_LT(preset.size(), 1000u);
  const std::string cells = error_of("preset = \"fluidized\"\nfilter_cells = \"" + repeated("3", 50000, " ") + " x\"\n");
  expect_contains(cells, {"filter_cells", "'x'"});
  EXPECT_LT(cells.size(), 1000u);
}

TEST(MessageText, CutsAtAUtf8BoundaryAndSaysHowLongTheWholeWas) {
  EXPECT_EQ(cut_for_message("short"), "short");
  EXPECT_EQ(cut_for_message(std::string(10, 'a'), 4), "aaaa... (10 bytes)");
  // "\u00e9" is two bytes; a cut between them moves before it.
  EXPECT_EQ(cut_for_message("abc\u00e9def", 4), "abc... (8 bytes)");
}

// Issue 25: scenes that cannot fit. The two of the report passed every check
// and then died of std::bad_alloc in the worker.
TEST(SceneResources, MoreParticlesThanTheSolverIndexesAreRefusedNamingPhiCountAndLimit) {
  const std::string msg = error_of("preset = \"fluidized\"\nLx = 1.0\nLy = 1.0\nLz = 1.0\nNx = 256\nNy = 256\nNz = 256\nphi = 0.5\n");
  expect_contains(msg, {"'phi' = 0.5", "1 x 1 x 1 m", "3.132e+11 particles", "at most 2147483647"});
  // The same for the DEM-only preset with phi.
  expect_contains(error_of("preset = \"homogeneous-cooling\"\nLx = 1.0\nLy = 1.0\nLz = 1.0\nphi = 0.5\n"),
                  {"'phi' = 0.5", "particles", "2147483647"});
}

TEST(SceneResources, MoreCellsThanTheSolverIndexesAreRefusedNamingTheGridAndLimit) {
  const std::string msg =
      error_of("preset = \"fluidized\"\nLx = 1.0\nLy = 1.0\nLz = 1.0\nNx = 4096\nNy = 4096\nNz = 4096\nphi = 1e-6\n");
  expect_contains(msg, {"'Nx' x 'Ny' x 'Nz' = 4096 x 4096 x 4096", "6.872e+10 fluid cells", "at most 2147483647"});
}

TEST(SceneResources, EstimateCountsParticlesCellsAndBytes) {
  const Scene study = parse_scene("preset = \"fluidized\"\n");
  const ResourceEstimate e = estimate_resources(study);
  EXPECT_EQ(e.particles, particle_count_for(0.05, {0.008, 0.032, 0.008}, 1.45e-4));
  EXPECT_EQ(e.particles, static_cast<int64_t>(initial_state(study).position.size()));
  EXPECT_EQ(e.cells, 18 * 72 * 18);
  // Measured peak RSS of a run of this scene on two threads: 78 MiB; the
  // estimate is an upper bound (the neighbour list at 16 entries per particle).
  EXPECT_GT(e.bytes, int64_t{78} << 20);
  EXPECT_LT(e.bytes, int64_t{400} << 20);
  EXPECT_NE(describe(e).find("64,150 particles, 23,328 cells, about "), std::string::npos) << describe(e);

  // Bytes grow with the particles and with the cells.
  const ResourceEstimate denser = estimate_resources(parse_scene("preset = \"fluidized\"\nphi = 0.2\n"));
  EXPECT_GT(denser.bytes, e.bytes);
  const ResourceEstimate finer =
      estimate_resources(parse_scene("preset = \"fluidized\"\nNx = 36\nNy = 144\nNz = 36\nphi = 0.05\n"));
  EXPECT_EQ(finer.cells, 8 * e.cells);
  EXPECT_GT(finer.bytes, e.bytes);
  // Snapshots are kept to the end of the run.
  const ResourceEstimate snaps =
      estimate_resources(parse_scene("preset = \"fluidized\"\nsnapshot_every = 0.001\nt_end = 1.0\n"));
  EXPECT_GT(snaps.bytes, e.bytes + 1000 * e.particles * 100);
  // DEM-only presets have no cells.
  const ResourceEstimate pair = estimate_resources(parse_scene("preset = \"binary-collision\"\n"));
  EXPECT_EQ(pair.particles, 2);
  EXPECT_EQ(pair.cells, 0);
  EXPECT_LT(pair.bytes, int64_t{64} << 20);
  EXPECT_EQ(describe(pair).find("cells"), std::string::npos);
}

TEST(SceneResources, FormatBytesUsesBinaryUnits) {
  EXPECT_EQ(format_bytes(512), "512 bytes");
  EXPECT_EQ(format_bytes(int64_t{3} << 20), "3.00 MiB");
  EXPECT_EQ(format_bytes(int64_t{1536} << 20), "1.50 GiB");
  EXPECT_EQ(format_bytes(int64_t{200} << 30), "200 GiB");
  EXPECT_GT(physical_memory_bytes(), 0);
}
