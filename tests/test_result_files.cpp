// Checkpoint and result files: what a long run's checkpoint holds survives
// the round trip, and a file that cannot be written is reported as an I/O
// error (retryable), leaving neither a temporary file nor a damaged target.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "wetbed/io/checkpoint.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/io/result_file.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"

namespace fs = std::filesystem;
using namespace wetbed;

namespace {

fs::path temp_dir() {
  const fs::path d = fs::temp_directory_path() /
                     ("wetbed-files-" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) +
                      "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

// A long run's checkpoint has thousands of items (each analysis sample
// adds seven): their names, about 300 kB here, once went into one HDF5
// attribute, which holds at most 64 KiB in the default file format.
TEST(Checkpoint, ThousandsOfItemsSurviveTheRoundTrip) {
  const fs::path dir = temp_dir();
  StateBlobs state;
  for (int k = 0; k < 10000; ++k)
    state.put_value("analysis/filtered_drag/sample_" + std::to_string(k) + "/beta_over_micro", 1.0 * k);
  state.put("empty", std::vector<double>{});
  const std::string toml = "preset = \"fluidized\"\n";
  write_checkpoint((dir / "c.h5").string(), toml, state);
  const Checkpoint back = read_checkpoint((dir / "c.h5").string());
  EXPECT_EQ(back.scene_toml, toml);
  ASSERT_EQ(back.state.items.size(), state.items.size());
  for (size_t i = 0; i < state.items.size(); ++i) {
    EXPECT_EQ(back.state.items[i].first, state.items[i].first);
    EXPECT_EQ(back.state.items[i].second, state.items[i].second);
  }
  fs::remove_all(dir);
}

// A missing folder: an IoError naming the file, no temporary file left.
TEST(ResultFile, AFileThatCannotBeWrittenIsAnIoError) {
  const fs::path dir = temp_dir();
  const fs::path missing = dir / "no-such-folder" / "r.h5";
  StateBlobs state;
  state.put_value("x", 1.0);
  try {
    write_checkpoint(missing.string(), "preset = \"fluidized\"\n", state);
    FAIL() << "wrote into a missing folder";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-folder"), std::string::npos) << e.what();
  }
  RunResult r;
  r.scene = parse_scene("preset = \"binary-collision\"\n", "test");
  EXPECT_THROW(write_result_file(missing.string(), r), IoError);
  // A target that is a folder cannot be replaced: the rename fails, and
  // neither the folder nor a temporary file is left changed or behind.
  const fs::path target = dir / "is-a-folder.h5";
  fs::create_directories(target / "inside");
  EXPECT_THROW(write_checkpoint(target.string(), "preset = \"fluidized\"\n", state), IoError);
  EXPECT_TRUE(fs::is_directory(target / "inside"));
  for (const auto& entry : fs::directory_iterator(dir))
    EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
  fs::remove_all(dir);
}

// read_result_file gives back what write_result_file wrote: every summary
// item with its units and description (numbers, integers and text), every
// time-series column, /final and /filtered_drag, and the scene.
TEST(ResultFile, ReadingGivesBackWhatWasWritten) {
  const fs::path dir = temp_dir();
  const Scene scene = make_scene(Preset::Fluidized, {{"Lx", 2.668e-3}, {"Ly", 1.0672e-2}, {"Lz", 2.668e-3},
                                                     {"Nx", int64_t{6}}, {"Ny", int64_t{24}}, {"Nz", int64_t{6}},
                                                     {"t_end", 4e-4}, {"output_every", int64_t{20}},
                                                     {"filter_cells", std::string("3")}, {"filter_every", 1e-4}});
  const RunResult written = run_scene(scene, RunOptions{});
  ASSERT_TRUE(written.has_filtered_drag);
  ASSERT_GT(written.timeseries.size(), 3u);
  const fs::path path = dir / "r.h5";
  write_result_file(path.string(), written);
  const RunResult read = read_result_file(path.string());

  EXPECT_EQ(read.scene.to_toml(), written.scene.to_toml());
  ASSERT_EQ(read.summary.items.size(), written.summary.items.size());
  for (const SummaryItem& w : written.summary.items) {
    const SummaryItem* r = read.summary.find(w.name);
    ASSERT_NE(r, nullptr) << w.name;
    EXPECT_EQ(r->value, w.value) << w.name;
    EXPECT_EQ(r->units, w.units) << w.name;
    EXPECT_EQ(r->description, w.description) << w.name;
  }
  const TimeSeries &a = written.timeseries, &b = read.timeseries;
  EXPECT_EQ(b.time, a.time);
  EXPECT_EQ(b.slip_over_vt, a.slip_over_vt);
  EXPECT_EQ(b.bridges, a.bridges);
  EXPECT_EQ(b.contacts, a.contacts);
  EXPECT_EQ(b.kinetic_energy, a.kinetic_energy);
  EXPECT_EQ(b.pressure_iterations, a.pressure_iterations);
  EXPECT_EQ(b.phi_clamped_cells, a.phi_clamped_cells);
  ASSERT_EQ(b.momentum.size(), a.momentum.size());
  for (size_t i = 0; i < a.momentum.size(); ++i) EXPECT_EQ(b.momentum[i].y, a.momentum[i].y) << i;
  ASSERT_EQ(b.slip.size(), a.slip.size());
  ASSERT_EQ(read.final_state.position.size(), written.final_state.position.size());
  for (size_t i = 0; i < written.final_state.position.size(); i += 97) {
    EXPECT_EQ(read.final_state.position[i].x, written.final_state.position[i].x) << i;
    EXPECT_EQ(read.final_state.velocity[i].z, written.final_state.velocity[i].z) << i;
    EXPECT_EQ(read.final_state.angular_velocity[i].y, written.final_state.angular_velocity[i].y) << i;
  }
  ASSERT_TRUE(read.has_filtered_drag);
  const FilteredDragTable &f = written.filtered_drag, &g = read.filtered_drag;
  EXPECT_EQ(g.filter_cells, f.filter_cells);
  EXPECT_EQ(g.phi_bins, f.phi_bins);
  EXPECT_EQ(g.beta_over_micro, f.beta_over_micro);
  EXPECT_EQ(g.count, f.count);
  EXPECT_EQ(g.beta_over_micro_particle_mean, f.beta_over_micro_particle_mean);
  EXPECT_EQ(g.snapshots, f.snapshots);

  // Not a result file: refused, naming the path.
  StateBlobs state;
  state.put_value("x", 1.0);
  write_checkpoint((dir / "c.h5").string(), scene.to_toml(), state);
  try {
    read_result_file((dir / "c.h5").string());
    FAIL() << "a checkpoint was read as a result";
  } catch (const SolverError& e) {
    EXPECT_NE(std::string(e.what()).find("c.h5: not a wetbed result file"), std::string::npos) << e.what();
  }
  EXPECT_THROW(read_result_file((dir / "none.h5").string()), SolverError);
  fs::remove_all(dir);
}
