#pragma once
// One scratch folder per test process (ctest runs each test in a process of
// its own), removed when the process ends with every test passed and kept
// for a look when one failed. Tests that wrote /tmp/PREFIX-PID folders and
// never removed them had left hundreds behind.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>
#include <system_error>

namespace wetbed_test {

inline std::filesystem::path scratch_root(const std::string& prefix) {
  struct Root {
    std::filesystem::path path;
    ~Root() {
      if (!::testing::UnitTest::GetInstance()->Passed()) return;
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  };
  static Root root{std::filesystem::temp_directory_path() / (prefix + "-" + std::to_string(::getpid()))};
  return root.path;
}

}  // namespace wetbed_test
