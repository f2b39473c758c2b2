cmake_minimum_required(VERSION 3.20)
project(wetbed VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# -O3 without -ffast-math: the NaN/Inf checks and bitwise thread-count
# reproducibility rely on IEEE semantics.
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
add_compile_options(-Wall -Wextra)
# No errno from libm: sqrt becomes one instruction without a branch, so the
# drag loop vectorizes (IEEE results are the same; errno is never read).
add_compile_options(-fno-math-errno)
# The solver is built where it runs (scripts/setup.sh), so tune for this CPU by
# default: AVX2/AVX-512 roughly doubles the DEM loop's speed. Thread-count
# reproducibility does not depend on it (every thread runs the same code).
option(WETBED_NATIVE "Compile with -march=native" ON)
if(WETBED_NATIVE)
  add_compile_options(-march=native)
endif()
# GCC 12 reports false -Wrestrict warnings inside libstdc++ string code (GCC bug 105329).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_compile_options(-Wno-restrict)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

find_package(OpenMP REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HDF5 REQUIRED IMPORTED_TARGET hdf5-serial)
find_package(Eigen3 REQUIRED NO_MODULE)
pkg_check_modules(FFTW REQUIRED IMPORTED_TARGET fftw3 fftw3f)
find_package(GTest REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)

add_compile_definitions(WETBED_VERSION="${PROJECT_VERSION}")

# The build's identity (solver_build()): the commit, and a hash of what else
# decides the machine code: compiler, flags and, with -march=native, the
# building CPU. Regenerated at every build (cmake/build_id.cmake).
set(WETBED_HOST_CPU "")
if(WETBED_NATIVE AND EXISTS /proc/cpuinfo)
  file(STRINGS /proc/cpuinfo cpu_lines REGEX "^(model name|flags)" LIMIT_COUNT 2)
  string(JOIN ";" WETBED_HOST_CPU ${cpu_lines})
endif()
string(TOUPPER "${CMAKE_BUILD_TYPE}" build_type_upper)
set(WETBED_BUILD_CONFIG
    "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION} ${CMAKE_BUILD_TYPE} ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${build_type_upper}} native=${WETBED_NATIVE} ${WETBED_HOST_CPU}")
set(WETBED_BUILD_ID_HEADER ${CMAKE_BINARY_DIR}/generated/wetbed_build_id.hpp)
add_custom_target(wetbed_build_id
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DOUT=${WETBED_BUILD_ID_HEADER}
          "-DCONFIG=${WETBED_BUILD_CONFIG}" -P ${CMAKE_SOURCE_DIR}/cmake/build_id.cmake
  BYPRODUCTS ${WETBED_BUILD_ID_HEADER}
  COMMENT "wetbed build identity"
  VERBATIM)

enable_testing()
add_subdirectory(common)
add_subdirectory(solver)
add_subdirectory(worker)
add_subdirectory(bench)
add_subdirectory(proto)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(tests)
