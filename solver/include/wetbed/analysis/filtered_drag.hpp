#pragma once
// Filtered drag analysis (docs/model.md section 4): box filters of k x k x k
// cells, per-particle effective filtered drag coefficient, binned by filtered
// phi, ratio to the microscopic law at the filtered state, and the
// extrapolation to infinite filter size.
//
// For a particle, the actual gas force is f = -V_p grad p + K (u - v) with
// the fields at the particle. The filtered model writes the same force as
// -V_p grad<p> + <K> (<u> - v); the mean gradient G cancels, so the vertical
// effective coefficient is <K> = (K (u - v)_y - V_p (grad p' - grad<p'>)_y) / (<u> - v)_y.
// Per bin the ensemble estimate is a ratio of sums, sum numerator / sum
// (<u> - v)_y, so samples with near-zero filtered slip do not blow it up;
// they are still counted and reported. The mean of the per-particle ratios
// <K>_i / K_micro,i (the study's average), over the particles whose filtered
// slip is not near zero, is reported beside it (docs/analysis.md).
#include <cstdint>
#include <string>
#include <vector>

#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/coupling/drag.hpp"
#include "wetbed/gas/gas.hpp"

namespace wetbed {

struct FilteredDragSettings {
  std::vector<int> filter_cells{3, 5, 7, 9};  // odd k
  double bin_width = 0.025;                   // filtered phi bin width
  double phi_max = 0.65;                      // upper edge of the last bin (rounded up to a whole bin)
  double near_zero_slip = 1e-6;               // |filtered slip_y| below this (m/s) counts as near zero
  int bins() const;
};

// Partial sums of one snapshot, filters x bins, row-major (filter first).
struct FilteredDragSample {
  double time = 0.0;
  std::vector<double> numerator;   // sum (K (u - v) - V_p (grad p' - grad<p'>))_y, N
  std::vector<double> slip;        // sum (<u> - v)_y, m/s
  std::vector<double> micro;       // sum K_micro(<phi>, |<u> - v|) (<u> - v)_y, N
  std::vector<double> phi;         // sum filtered phi
  std::vector<int64_t> count;
  std::vector<int64_t> near_zero;  // samples with near-zero filtered slip (kept in the sums)
  std::vector<double> ratio_sum;     // sum of per-particle <K>_i / K_micro,i, slip not near zero
  std::vector<int64_t> ratio_count;  // particles in ratio_sum
};

// What a particle contributes; in any order.
struct FilteredDragParticles {
  std::vector<Vec3> position;            // m
  std::vector<Vec3> velocity;            // m/s
  std::vector<double> drag_coefficient;  // K, kg/s
  std::vector<Vec3> gas_velocity;        // u at the particle, m/s
};

struct FilteredDragLaw {
  DragLaw law = DragLaw::Beetstra;
  GasProperties gas;
  double dp = 1.45e-4;
  double K(double phi, double slip_speed) const;
};

FilteredDragSample sample_filtered_drag(const FilteredDragParticles& particles, const GasGrid& grid,
                                        const std::vector<GasCellState>& cells, const FilteredDragLaw& law,
                                        const FilteredDragSettings& settings, double time);

// The particle data of a running coupled simulation at its current state.
FilteredDragParticles filtered_drag_particles(CfdDem& sim);

struct FilteredDragTable {
  std::vector<int> filter_cells;
  std::vector<double> filter_size_over_dp;   // k h / dp
  std::vector<double> phi_bins;              // bin edges, bins + 1
  std::vector<double> beta;                  // filters x bins: <phi> <K> / V_p, kg/(m^3 s); 0 where count is 0
  std::vector<double> beta_over_micro;       // filters x bins; 0 where count is 0
  std::vector<int64_t> count;                // filters x bins
  std::vector<double> beta_over_micro_inf;   // bins: linear fit in 1/(k h) extrapolated to 0; 0 without 2 filters
  std::vector<int64_t> near_zero_slip;       // filters x bins
  // filters x bins: mean of the per-particle ratios <K>_i / K_micro,i over
  // the particles whose filtered slip is not near zero; 0 where none.
  std::vector<double> beta_over_micro_particle_mean;
  std::vector<int64_t> particle_mean_count;  // filters x bins: particles in that mean
  int64_t snapshots = 0;
};

// Sums the samples taken at or after from_time.
FilteredDragTable reduce_filtered_drag(const std::vector<FilteredDragSample>& samples, double from_time,
                                       const FilteredDragSettings& settings, const GasGrid& grid, double dp);

// Periodic box filter of k^3 cells of a cell field (k odd), separable.
std::vector<double> box_filter(const std::vector<double>& field, const GasGrid& grid, int k);

}  // namespace wetbed
