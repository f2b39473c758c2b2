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
