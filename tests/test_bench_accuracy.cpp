// wetbed-bench accuracy --quick: the speed-against-error report's contract
// (files, one CSV row per ladder setting with finite numbers, the reference
// row at error 0, errors relative to it, the ladder's settings as specified,
// the "model only what a scene needs" tables) and its refusals; and
// wetbed-bench fft-wisdom's output file. Runs the real binary into a
// temporary directory; no timing is checked.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "../bench/bench_common.hpp"
#include "scratch_dir.hpp"

namespace fs = std::filesystem;

namespace {

fs::path temp_dir(const std::string& name) {
  fs::path d = wetbed_test::scratch_root("wetbed-accuracy") / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// Runs a shell command, stdout and stderr into `log`; returns the exit status.
int run(const std::string& cmd, const fs::path& log) {
  const int rc = std::system((cmd + " > '" + log.string() + "' 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

std::vector<std::string> split(const std::string& line, char sep) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string f;
  while (std::getline(ss, f, sep)) out.push_back(f);
  return out;
}

using CsvRow = std::map<std::string, std::string>;

std::vector<CsvRow> read_csv(const fs::path& p, std::vector<std::string>& header) {
  std::ifstream in(p);
  std::string line;
  std::getline(in, line);
  header = split(line, ',');
  std::vector<CsvRow> rows;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const auto f = split(line, ',');
    EXPECT_EQ(f.size(), header.size()) << line;
    CsvRow r;
    for (size_t k = 0; k < f.size() && k < header.size(); ++k) r[header[k]] = f[k];
    rows.push_back(r);
  }
  return rows;
}

double num(const CsvRow& r, const std::string& key) {
  const auto it = r.find(key);
  if (it == r.end()) {
    ADD_FAILURE() << "no column " << key;
    return NAN;
  }
  char* end = nullptr;
  const double v = std::strtod(it->second.c_str(), &end);
  if (end == it->second.c_str() || *end != 0) {
    ADD_FAILURE() << key << " = '" << it->second << "' is not a number";
    return NAN;
  }
  return v;
}

const std::set<std::string> kText = {"scene", "axis", "setting", "drag_correction"};

}  // namespace

TEST(BenchAccuracy, QuickLadderWritesTheReport) {
  const fs::path out = temp_dir("quick");
  const fs::path log = out.parent_path() / "quick.log";
  ASSERT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --threads 1 --out '" + out.string() + "'", log), 0)
      << slurp(log);

  // The three files, the plot a real PNG; nothing else left behind.
  for (const char* f : {"speed-vs-error.md", "speed-vs-error.csv", "speed-vs-error.png"})
    ASSERT_TRUE(fs::exists(out / f)) << f << "\n" << slurp(log);
  const std::string png = slurp(out / "speed-vs-error.png");
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  size_t files = 0;
  for (const auto& e : fs::directory_iterator(out)) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 3u) << "temporary files (partial CSV, gnuplot script) must be removed";

  std::vector<std::string> header;
  const std::vector<CsvRow> rows = read_csv(out / "speed-vs-error.csv", header);
  // One row per ladder setting: per scene the reference, 4 more grids, 2 more
  // particle time steps, 2 more sub-step counts, the corrected coarse grid
  // (H_dry; and H_wet when wet) and 4 sem_tol values.
  ASSERT_EQ(rows.size(), 14u + 15u) << slurp(out / "speed-vs-error.csv");
  std::map<std::string, std::map<std::string, int>> per_axis;
  std::set<std::string> keys;
  std::map<std::string, const CsvRow*> ref;
  for (const CsvRow& r : rows) {
    ++per_axis[r.at("scene")][r.at("axis")];
    EXPECT_TRUE(keys.insert(r.at("scene") + "/" + r.at("setting")).second) << "duplicate " << r.at("setting");
    for (const auto& h : header) {
      // Empty exactly when the row has no standard error (fewer than two
      // replicates and no steady run): its SE, spread, sigma, t and dof.
      if (h == "slip_over_vt_sem" || h == "slip_over_vt_std" || h == "error_sigma" || h == "t_factor" || h == "dof") {
        if (r.at(h).empty()) {
          const bool spread = h == "slip_over_vt_std" || h == "t_factor" || h == "dof";
          EXPECT_TRUE(r.at("steady") == "0" || (spread && r.at("one_run") == "1")) << r.at("setting") << ": " << h;
          continue;
        }
      }
      if (!kText.count(h)) {
        EXPECT_TRUE(std::isfinite(num(r, h))) << r.at("setting") << ": " << h;
      }
    }
    if (r.at("axis") == "reference") ref[r.at("scene")] = &r;
  }
  for (const std::string scene : {"dry", "wet"}) {
    auto& a = per_axis[scene];
    EXPECT_EQ(a["reference"], 1) << scene;
    EXPECT_EQ(a["grid"], 4) << scene;
    EXPECT_EQ(a["dt_p"], 2) << scene;
    EXPECT_EQ(a["substeps"], 2) << scene;
    EXPECT_EQ(a["correction"], scene == "dry" ? 1 : 2) << scene;
    EXPECT_EQ(a["sem_tol"], 4) << scene;
    ASSERT_TRUE(ref.count(scene));
  }

  std::set<long> grid_cells;
  for (const CsvRow& r : rows) {
    const CsvRow& R = *ref.at(r.at("scene"));
    const std::string axis = r.at("axis");
    if (axis == "reference") {
      // The finest setting of every ladder, the zero of the error.
      EXPECT_EQ(num(r, "error"), 0.0);
      EXPECT_EQ(num(r, "speedup"), 1.0);
      EXPECT_NEAR(num(r, "cell_over_dp"), 9.2 / 4.5, 1e-3);
      EXPECT_NEAR(num(r, "dt_p_over_tc"), 0.01, 1e-9);
      EXPECT_EQ(num(r, "substeps"), 5.0);
      EXPECT_EQ(r.at("drag_correction"), "none");
    }
    if (axis != "sem_tol") {
      // Every row, the reference too, runs the same span from the common
      // branch point, 2 replicates (--quick's default), each a window mean.
      EXPECT_EQ(num(r, "t_simulated_s"), num(R, "t_simulated_s")) << r.at("setting");
      EXPECT_EQ(num(r, "replicates"), 2.0) << r.at("setting");
      EXPECT_EQ(num(r, "one_run"), 0.0) << r.at("setting");
      EXPECT_EQ(num(r, "steady"), 1.0) << r.at("setting");
      // The window starts at the branch point plus the settle (0.002 + 0.0005 s).
      EXPECT_NEAR(num(r, "steady_start_s"), 0.0025, 1e-12) << r.at("setting");
      // The SE is the spread of the replicates over sqrt(2).
      EXPECT_NEAR(num(r, "slip_over_vt_sem"), num(r, "slip_over_vt_std") / std::sqrt(2.0),
                  1e-5 * num(r, "slip_over_vt_std") + 1e-12)
          << r.at("setting");
    }
    // Error and its sigma are relative to the reference of the same scene
    // (the reference's own sigma is 0; a row without a SEM has none).
    EXPECT_NEAR(num(r, "error"), num(r, "slip_over_vt_mean") - num(R, "slip_over_vt_mean"), 2e-5) << r.at("setting");
    if (axis == "reference") {
      EXPECT_EQ(num(r, "error_sigma"), 0.0);
    } else if (r.at("steady") == "1" && R.at("steady") == "1") {
      EXPECT_NEAR(num(r, "error_sigma"), std::hypot(num(r, "slip_over_vt_sem"), num(R, "slip_over_vt_sem")),
                  1e-5 * num(r, "error_sigma") + 1e-12)
          << r.at("setting");
    }
    // One run (a sem_tol cut inside the shared spin-up) has no verdict.
    if (r.at("one_run") == "1") {
      EXPECT_EQ(num(r, "within_ref_sem"), -1.0) << r.at("setting");
    }
    // The verdict: 1 within, 0 outside beyond noise, -1 undecided.
    const double within = num(r, "within_ref_sem");
    EXPECT_TRUE(within == 1.0 || within == 0.0 || within == -1.0) << within;
    if (axis != "reference" && within == 1.0) {
      EXPECT_LE(std::abs(num(r, "error")), num(R, "slip_over_vt_sem") * (1 + 1e-5)) << r.at("setting");
      EXPECT_LE(num(r, "slip_over_vt_sem"), num(R, "slip_over_vt_sem") * (1 + 1e-5)) << r.at("setting");
    }
    if (axis != "reference" && r.at("steady") == "0") {
      EXPECT_EQ(within, -1.0) << r.at("setting");
    }
    EXPECT_GT(num(r, "wall_s"), 0.0) << r.at("setting");
    EXPECT_GT(num(r, "particle_steps"), 0.0) << r.at("setting");
    EXPECT_EQ(num(r, "particles"), num(R, "particles"));
    // Every row changes one setting of the reference.
    const bool same_grid = num(r, "Nx") == num(R, "Nx");
    const bool same_dt = std::abs(num(r, "dt_p_over_tc") - 0.01) < 1e-9;
    const bool same_sub = num(r, "substeps") == 5.0;
    const bool same_drag = r.at("drag_correction") == "none";
    if (axis == "grid") {
      EXPECT_TRUE(same_dt && same_sub && same_drag) << r.at("setting");
      grid_cells.insert(std::lround(num(r, "Nx")));
      EXPECT_NEAR(num(r, "Ny"), 4 * num(r, "Nx"), 0.5);
    } else if (axis == "dt_p") {
      EXPECT_TRUE(same_grid && same_sub && same_drag) << r.at("setting");
      const double f = num(r, "dt_p_over_tc");
      EXPECT_TRUE(std::abs(f - 0.02) < 1e-9 || std::abs(f - 0.04) < 1e-9) << f;
    } else if (axis == "substeps") {
      EXPECT_TRUE(same_grid && same_dt && same_drag) << r.at("setting");
      EXPECT_TRUE(num(r, "substeps") == 10.0 || num(r, "substeps") == 20.0);
    } else if (axis == "correction") {
      EXPECT_TRUE(same_dt && same_sub) << r.at("setting");
      EXPECT_NEAR(num(r, "cell_over_dp"), 9.2, 1e-3);
      EXPECT_TRUE(r.at("drag_correction") == "dry-filtered" ||
                  (r.at("scene") == "wet" && r.at("drag_correction") == "wet-filtered"))
          << r.at("drag_correction");
    } else if (axis == "sem_tol") {
      EXPECT_TRUE(same_grid && same_dt && same_sub && same_drag) << r.at("setting");
      // Cut times are from t = 0 (spin-up 0.002 s, then the 0.002 s branch);
      // a tolerance not met in a replicate runs to its end, the first gas
      // step (dt_g = 5 t_c/100 = 3.9e-6 s) at or after it.
      EXPECT_LE(num(r, "t_simulated_s"), 0.004 + 4e-6) << r.at("setting");
      if (num(r, "reached") == 1.0) {
        EXPECT_GE(num(r, "t_simulated_s"), num(r, "sem_min_time_s") - 1e-12);
        if (num(r, "one_run") == 1.0) {
          EXPECT_LT(num(r, "slip_over_vt_sem"), num(r, "sem_tol"));
        }
      }
      // Wet cuts wait for sem_min_time (here min(0.5 s, the runs' end)); dry ones do not.
      EXPECT_EQ(num(r, "sem_min_time_s") > 0.0, r.at("scene") == "wet") << r.at("setting");
    }
  }
  // The grid ladder of the 18.4 dp box: 6, 4, 3, 2 cells across (3.07 .. 9.2 dp).
  EXPECT_EQ(grid_cells, (std::set<long>{2, 3, 4, 6}));

  const std::string md = slurp(out / "speed-vs-error.md");
  for (const char* s : {"# Speed against error", "## Dry scene", "## Wet scene", "## Model only what a scene needs",
                        "accuracy --quick", "Machine:", "OpenMP thread", "dry: the reference's spin-up from rest to 0.002 s",
                        "wet: the reference's spin-up from rest to 0.002 s", "2 replicate(s) of every setting",
                        "box 18.4 x 73.6", "speed-vs-error.png", "## How to regenerate", "wet LT", "wet CLBV",
                        "rows decided (within or outside)", "| # | axis |"})
    EXPECT_NE(md.find(s), std::string::npos) << "missing: " << s;
  // DEM-only presets build no grid; the gas preset does.
  EXPECT_NE(md.find("| binary-collision | 2 | 0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| homogeneous-cooling | 2379 | 0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| fluidized | 2379 | 864 |"), std::string::npos) << md;  // 6 x 24 x 6 cells of 3.07 dp
  // Filtering off takes no samples.
  EXPECT_NE(md.find("| off (filter_cells empty) | 0 |"), std::string::npos) << md;
}

// The report's lists say what a setting costs against the reference in
// words; a setting dearer than the reference must not read "0.72x cheaper".
TEST(BenchAccuracy, RelativeCostSaysCheaperOrDearer) {
  EXPECT_EQ(wetbed_bench::relative_cost(1.46), "1.46x cheaper");
  EXPECT_EQ(wetbed_bench::relative_cost(1.0), "1.00x cheaper");
  EXPECT_EQ(wetbed_bench::relative_cost(0.72), "1.39x dearer");
  EXPECT_EQ(wetbed_bench::relative_cost(0.5), "2.00x dearer");
}

TEST(BenchAccuracy, RefusesWithoutGnuplotBeforeRunning) {
  const fs::path out = temp_dir("nognuplot");
  const fs::path log = out.parent_path() / "nognuplot.log";
  // No gnuplot on PATH: refused at once (not after the ladder), no report written.
  EXPECT_EQ(run("PATH=/nonexistent " + std::string(WETBED_BENCH) + " accuracy --quick --out '" + out.string() + "'",
                log),
            2);
  EXPECT_NE(slurp(log).find("gnuplot not found"), std::string::npos) << slurp(log);
  EXPECT_FALSE(fs::exists(out / "speed-vs-error.md"));
  EXPECT_EQ(slurp(log).find("[accuracy 1/"), std::string::npos) << "ran before refusing";
}

TEST(BenchAccuracy, RefusesBadOptionsAndDemOnlyScenes) {
  const fs::path out = temp_dir("bad");
  const fs::path log = out.parent_path() / "bad.log";
  EXPECT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --box huge --out '" + out.string() + "'", log), 2);
  EXPECT_NE(slurp(log).find("--box expects small, medium or study"), std::string::npos) << slurp(log);
  const fs::path scene = out / "dem.toml";
  std::ofstream(scene) << "preset = \"homogeneous-cooling\"\n";
  EXPECT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --scene '" + scene.string() + "' --out '" +
                    out.string() + "'",
                log),
            2);
  EXPECT_NE(slurp(log).find("needs a gas preset"), std::string::npos) << slurp(log);
}

// --jobs runs ladder rows at once, one thread each: every physics column of
// the CSV is the same as with the rows one after the other (each run is
// deterministic); only the timing columns may differ.
TEST(BenchAccuracy, JobsChangeNoResult) {
  const fs::path serial = temp_dir("serial"), parallel = temp_dir("parallel");
  const fs::path log = serial.parent_path() / "jobs.log";
  ASSERT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --threads 1 --out '" + serial.string() + "'", log), 0)
      << slurp(log);
  ASSERT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --threads 1 --jobs 3 --out '" + parallel.string() + "'",
                log),
            0)
      << slurp(log);
  EXPECT_NE(slurp(parallel / "speed-vs-error.md").find("3 runs at a time (--jobs)"), std::string::npos);
  std::vector<std::string> h1, h2;
  const auto a = read_csv(serial / "speed-vs-error.csv", h1);
  const auto b = read_csv(parallel / "speed-vs-error.csv", h2);
  ASSERT_EQ(h1, h2);
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GT(a.size(), 20u);
  const std::set<std::string> timing = {"wall_s", "cpu_s", "cost_s", "speedup"};
  size_t compared = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (const auto& key : h1) {
      if (timing.count(key)) continue;
      EXPECT_EQ(a[i].at(key), b[i].at(key)) << "row " << i << " (" << a[i].at("setting") << "), column " << key;
      ++compared;
    }
  EXPECT_GT(compared, a.size() * 15);
}

TEST(BenchAccuracy, RefusesBadJobs) {
  const fs::path out = temp_dir("badjobs");
  const fs::path log = out.parent_path() / "badjobs.log";
  EXPECT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --jobs 0 --out '" + out.string() + "'", log), 2);
  EXPECT_NE(slurp(log).find("--jobs expects a whole number in 1..64, got '0'"), std::string::npos) << slurp(log);
  EXPECT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --jobs 2.9 --out '" + out.string() + "'", log), 2);
  EXPECT_NE(slurp(log).find("got '2.9'"), std::string::npos) << slurp(log);
  EXPECT_EQ(run(std::string(WETBED_BENCH) + " accuracy --quick --jobs 2 --threads 2 --out '" + out.string() + "'", log),
            2);
  EXPECT_NE(slurp(log).find("needs --threads 1"), std::string::npos) << slurp(log);
  EXPECT_EQ(slurp(log).find("[accuracy 1/"), std::string::npos) << "ran before refusing";
}

// wetbed-bench fft-wisdom prints solver/src/gas/pressure_fft_wisdom.inc: a C++
// file that defines kPressureFftWisdom as FFTW wisdom text. The printed file
// must compile and hold wisdom; bad grids are refused naming the value.
TEST(BenchFftWisdom, PrintsACompilableWisdomFileAndRefusesBadGrids) {
  const fs::path out = temp_dir("fft-wisdom");
  const fs::path inc = out / "pressure_fft_wisdom.inc", log = out / "log.txt";
  ASSERT_EQ(run(std::string(WETBED_BENCH) + " fft-wisdom --grid 4x8x4 > '" + inc.string() + "' 2>'" +
                    log.string() + "'; exit $?",
                out / "outer.log"),
            0)
      << slurp(log);
  const std::string text = slurp(inc);
  EXPECT_NE(text.find("--grid 4x8x4"), std::string::npos) << text.substr(0, 300);
  EXPECT_NE(text.find("kPressureFftWisdom = R\"wisdom((fftw-3"), std::string::npos) << text.substr(0, 300);
  const fs::path main_cpp = out / "main.cpp";
  std::ofstream(main_cpp) << "#include \"" << inc.string() << "\"\n"
                          << "int main() { return kPressureFftWisdom[0] == '(' ? 0 : 1; }\n";
  ASSERT_EQ(run("c++ -std=c++20 -o '" + (out / "probe").string() + "' '" + main_cpp.string() + "'", log), 0)
      << slurp(log);
  EXPECT_EQ(run("'" + (out / "probe").string() + "'", log), 0);

  for (const std::string bad : {"4x8", "0x8x4", "4x8x5000", "4y8x4"}) {
    EXPECT_EQ(run(std::string(WETBED_BENCH) + " fft-wisdom --grid " + bad, log), 2) << bad;
    EXPECT_NE(slurp(log).find("--grid '" + bad + "' is not NXxNYxNZ with each 1 to 4096"), std::string::npos)
        << slurp(log);
  }
  EXPECT_EQ(run(std::string(WETBED_BENCH) + " fft-wisdom --grids 4x8x4", log), 2);
  EXPECT_NE(slurp(log).find("unknown option '--grids'"), std::string::npos) << slurp(log);
}
