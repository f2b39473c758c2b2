#include "wetbed/io/build_info.hpp"

// Generated at every build (cmake/build_id.cmake): WETBED_BUILD_COMMIT,
// WETBED_BUILD_CONFIG_HASH. Rewritten only when its text changes, and this is
// the one file that includes it, so a new commit recompiles only this file.
#include "wetbed_build_id.hpp"

namespace wetbed {

std::string solver_version() { return WETBED_VERSION; }

std::string solver_build() {
  __builtin_cpu_init();
  const char* isa = __builtin_cpu_supports("avx512f") ? "avx512"
                    : __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") ? "avx2"
                    : __builtin_cpu_supports("avx") ? "avx"
                                                     : "sse2";
  return std::string(WETBED_VERSION) + "+" + WETBED_BUILD_COMMIT + "." + WETBED_BUILD_CONFIG_HASH + " cpu " + isa;
}

}  // namespace wetbed
