# SHA-256 (scene_hash, checkpoint and result checksums) is wetbed_sha256,
# in common/CMakeLists.txt.
add_library(wetbed_solver STATIC
  src/analysis/agglomerates.cpp
  src/analysis/averaging_window.cpp
  src/analysis/filtered_drag.cpp
  src/analysis/steady_state.cpp
  src/core/balanced_split.cpp
  src/core/message_text.cpp
  src/coupling/cfd_dem.cpp
  src/dem/dem_engine.cpp
  src/gas/gas_solver.cpp
  src/gas/pressure_cg.cpp
  src/gas/pressure_preconditioner_fft.cpp
  src/gas/pressure_solver.cpp
  src/io/build_info.cpp
  src/io/checkpoint.cpp
  src/io/result_file.cpp
  src/run/branch.cpp
  src/run/coupled_summary.cpp
  src/run/run.cpp
  src/run/run_common.cpp
  src/run/run_coupled.cpp
  src/scene/presets.cpp
  src/scene/scene.cpp
  src/scene/toml_limits.cpp
)
target_include_directories(wetbed_solver PUBLIC include PRIVATE src ${CMAKE_BINARY_DIR}/generated)
add_dependencies(wetbed_solver wetbed_build_id)
target_link_libraries(wetbed_solver PUBLIC OpenMP::OpenMP_CXX wetbed_sha256 PRIVATE tomlplusplus::tomlplusplus PkgConfig::HDF5 PkgConfig::FFTW Eigen3::Eigen)
# GCC 12 reports false 'maybe-uninitialized' warnings inside its own AVX-512
# intrinsics when Eigen is inlined with -march=native. Every gas source gets
# the same options, so that they compile as gas_solver.cpp did before it was
# split; FMA contraction stays GCC's default there (the gas results are
# those with it), the hot loop bodies being headers inlined into their caller.
set_source_files_properties(src/gas/gas_solver.cpp src/gas/pressure_cg.cpp src/gas/pressure_preconditioner_fft.cpp
                            src/gas/pressure_solver.cpp PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized")
# The DEM kernels without FMA contraction: with contraction on, which a * b + c
# become one fused operation depends on GCC's inlining, and that depends on
# everything else in the translation unit. Adding the quiet-flight functions
# (docs/dem-model.md) changed the liquid-transfer pair kernel's rounding
# although its source did not change. Without contraction every operation
# rounds as written, so a refactor keeps every bit (docs/performance.md,
# fourteenth pass).
set_source_files_properties(src/dem/dem_engine.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
# The drag-law pass of the coupling (cfd_dem.cpp) vectorizes only when the
# compiler may evaluate both sides of the law's Re -> 0 select: FP traps are
# never enabled here, so this changes no value (issue 3, docs/performance.md).
set_source_files_properties(src/coupling/cfd_dem.cpp PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
