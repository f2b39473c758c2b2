#pragma once
#include <stdexcept>
#include <string>

namespace wetbed {

// Bad input: a scene key with a wrong value, an unknown key, a grid that does
// not fit. The message names the key, the value and what is allowed.
class SceneError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The solver hit a state it cannot continue from (NaN/Inf, lost pair history).
// The message names the step, the particle and the quantity.
class SolverError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An allocation failed (std::bad_alloc in the solver): the scene does not fit
// this machine's memory now. The message names the scene's estimate
// (estimate_resources) and the machine's physical and available memory.
// Running the same scene on the same worker again would fail the same way, so
// a worker fails the job for good rather than retrying it.
class OutOfMemory : public SolverError {
 public:
  using SolverError::SolverError;
};

// A restart checkpoint that passed the header checks but whose state cannot
// be loaded (an item missing or of another size: another build's layout).
// Nothing has run yet; starting from t = 0 is safe.
class UnusableCheckpoint : public SolverError {
 public:
  using SolverError::SolverError;
};

// A file could not be written, synced, renamed or read back (disk full, a
// missing folder, an I/O error): not the scene's or the solver's fault, so
// running again later or elsewhere may succeed. The message names the file.
class IoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace wetbed
