#pragma once
// The window a coupled run's summary averages over (docs/analysis.md): the
// steady window that analyse_steady_state finds in the slip history, or the
// second half of the run when it finds none (the summary then says
// steady = 0). Agglomerates and the filtered drag are averaged from its
// start_time on (average_agglomerates, reduce_filtered_drag).
#include <cstddef>
#include <cstdint>
#include <vector>

#include "wetbed/analysis/steady_state.hpp"

namespace wetbed {

struct AveragingWindow {
  SteadyStats slip;            // steady state of slip / v_t over the whole history
  size_t start_index = 0;      // first sample in the window
  double start_time = 0.0;     // s, time[start_index]; 0 for an empty history
  MeanStd slip_over_vt;        // over the window
  MeanStd bridges_per_particle;  // Z = 2 N_bridges / N_p over the window (0 without particles)
};

// time, slip_over_vt and bridges: one entry per sample (the run's time series).
AveragingWindow averaging_window(const std::vector<double>& time, const std::vector<double>& slip_over_vt,
                                 const std::vector<int64_t>& bridges, double particles);

}  // namespace wetbed
