#pragma once
// Scene values the tests share: the small wet fluidized bed (6 x 24 x 6
// cells of 3.07 dp, phi 0.05, Bo 25) whose pair history and bridges go
// through restarts and branches.
#include <cstdint>
#include <map>
#include <string>

#include "wetbed/scene/scene.hpp"

namespace wetbed::test {

inline std::map<std::string, SceneValue> small_wet_bed(double t_end) {
  constexpr double dp = 1.45e-4;  // Table 1
  return {{"cell_size", 3.07 * dp},
          {"Nx", int64_t{6}},
          {"Ny", int64_t{24}},
          {"Nz", int64_t{6}},
          {"phi", 0.05},
          {"Bo", 25.0},
          {"Lambda", 0.0015},
          {"t_end", t_end},
          {"output_every", int64_t{100}},
          {"filter_every", 0.001},
          {"agglomerate_every", 0.001}};
}

}  // namespace wetbed::test
