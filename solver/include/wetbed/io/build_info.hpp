#pragma once
// Which solver made a result or a checkpoint. Result files, checkpoints,
// scene hashes and the service's workers all record these; a restart is
// refused across versions, and is bitwise equal to an uninterrupted run only
// on one build (docs/gas-model.md, "Checkpoints").
#include <string>

namespace wetbed {

// The version number (the project's, CMakeLists.txt): equal versions run the
// same physics, so it is part of scene_hash.
std::string solver_version();

// The build that made these bits: "VERSION+COMMIT.CONFIG cpu ISA", COMMIT the
// source commit ("-dirty" with uncommitted changes), CONFIG a hash of the
// compiler, its flags and (with -march=native) the building CPU, ISA the
// vector level of the CPU running it (FFTW picks its kernels by it). A
// resumed run is bitwise equal to an uninterrupted one only on one build.
std::string solver_build();

}  // namespace wetbed
