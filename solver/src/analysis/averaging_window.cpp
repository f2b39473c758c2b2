#include "wetbed/analysis/averaging_window.hpp"

#include <algorithm>
#include <span>

namespace wetbed {

namespace {

// The window's part of x.
std::span<const double> window_of(const std::vector<double>& x, size_t start) {
  return std::span<const double>(x).subspan(std::min(start, x.size()));
}

// Mean and standard deviation about 0, not about the first value as the
// steady-state analysis takes them: the summary's numbers keep the bits they
// have had since they were first written (about the first value, the
// 0.3 s dry bed's slip_over_vt_mean reads 0.78159634503024566 instead of
// ...544; the physics is the same).
MeanStd window_mean_and_std(const std::vector<double>& x, size_t start) { return mean_and_std(window_of(x, start), 0.0); }

}  // namespace

AveragingWindow averaging_window(const std::vector<double>& time, const std::vector<double>& slip_over_vt,
                                 const std::vector<int64_t>& bridges, double particles) {
  AveragingWindow w;
  w.slip = analyse_steady_state(time, slip_over_vt);
  w.start_index = w.slip.steady ? w.slip.start_index : time.size() / 2;
  w.start_time = time.empty() ? 0.0 : time[w.start_index];
  w.slip_over_vt = window_mean_and_std(slip_over_vt, w.start_index);
  std::vector<double> z(bridges.size());
  for (size_t k = 0; k < z.size(); ++k) z[k] = particles > 0 ? 2.0 * static_cast<double>(bridges[k]) / particles : 0.0;
  w.bridges_per_particle = window_mean_and_std(z, w.start_index);
  return w;
}

}  // namespace wetbed
