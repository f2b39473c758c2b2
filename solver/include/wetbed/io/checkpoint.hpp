#pragma once
// Checkpoint files (HDF5): the whole state of a coupled run (particles, pair
// history, gas fields, time series so far, counters) as byte images, with the
// scene it belongs to. Written atomically (temporary name, fsync, rename).
#include <string>

#include "wetbed/io/state_blobs.hpp"

namespace wetbed {

struct Checkpoint {
  std::string scene_toml;      // canonical scene text of the run
  std::string solver_version;  // of the writer; a restart needs the same
  std::string solver_build;    // of the writer ("" if not recorded); a bitwise restart needs the same
  StateBlobs state;
};

void write_checkpoint(const std::string& path, const std::string& scene_toml, const StateBlobs& state);
// Throws SolverError naming the file when it is missing or not a checkpoint.
Checkpoint read_checkpoint(const std::string& path);
// The scene and solver version only (state left empty): what a worker checks
// before it hands a downloaded checkpoint to the solver, without reading the
// state arrays twice.
Checkpoint read_checkpoint_header(const std::string& path);

}  // namespace wetbed
