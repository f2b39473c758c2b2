#include "wetbed/analysis/filtered_drag.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "wetbed/core/errors.hpp"
#include "wetbed/coupling/interpolation_kernel.hpp"

namespace wetbed {

int FilteredDragSettings::bins() const { return std::max(1, static_cast<int>(std::ceil(phi_max / bin_width - 1e-9))); }

double FilteredDragLaw::K(double phi, double slip_speed) const {
  return with_drag_law(law, [&](auto drag) { return drag.coefficient(phi, slip_speed, dp, gas); });
}

std::vector<double> box_filter(const std::vector<double>& field, const GasGrid& g, int k) {
  if (k < 1 || k % 2 == 0) throw SceneError("filter size " + std::to_string(k) + " cells must be odd and positive");
  const int half = k / 2;
  std::vector<double> a = field, b(field.size());
  // One axis at a time: b(c) = mean over c - half .. c + half along axis d (periodic).
  for (int d = 0; d < 3; ++d) {
    const int n = g.n[d];
#pragma omp parallel for schedule(static) collapse(2)
    for (int z = 0; z < g.n[2]; ++z)
      for (int y = 0; y < g.n[1]; ++y)
        for (int x = 0; x < g.n[0]; ++x) {
          int q[3] = {x, y, z};
          const int centre = q[d];
          double s = 0.0;
          for (int o = -half; o <= half; ++o) {
            q[d] = ((centre + o) % n + n) % n;
            s += a[g.index(q[0], q[1], q[2])];
          }
          b[g.index(x, y, z)] = s / k;
        }
    a.swap(b);
  }
  return a;
}

namespace {

double interpolate(const std::vector<double>& f, const TrilinearKernel::Place& p, const GasGrid& g) {
  double v = 0.0;
  TrilinearKernel::for_each_corner(p, g, [&](int64_t c, double w) { v += w * f[c]; });
  return v;
}

}  // namespace

FilteredDragSample sample_filtered_drag(const FilteredDragParticles& P, const GasGrid& g,
                                        const std::vector<GasCellState>& cells, const FilteredDragLaw& law,
                                        const FilteredDragSettings& s, double time) {
  const int64_t nc = g.cells();
  const size_t np = P.position.size();
  const int nf = static_cast<int>(s.filter_cells.size());
  const int nb = s.bins();
  FilteredDragSample out;
  out.time = time;
  const size_t cells_fb = static_cast<size_t>(nf * nb);
  out.numerator.assign(cells_fb, 0.0);
  out.slip.assign(cells_fb, 0.0);
  out.micro.assign(cells_fb, 0.0);
  out.phi.assign(cells_fb, 0.0);
  out.count.assign(cells_fb, 0);
  out.near_zero.assign(cells_fb, 0);
  out.ratio_sum.assign(cells_fb, 0.0);
  out.ratio_count.assign(cells_fb, 0);
  const double vp = std::numbers::pi / 6.0 * law.dp * law.dp * law.dp;

  if (nc <= 0 || static_cast<int64_t>(cells.size()) != nc)
    throw SolverError("filtered drag: the cell state has " + std::to_string(cells.size()) + " cells, the grid " +
                      std::to_string(nc));
  std::vector<double> phi(static_cast<size_t>(nc)), eps(phi.size()), gradp_y(phi.size());
  std::vector<double> eps_u[3];
  for (auto& f : eps_u) f.resize(phi.size());
  for (int64_t c = 0; c < nc; ++c) {
    phi[c] = cells[c].phi;
    eps[c] = 1.0 - cells[c].phi;
    gradp_y[c] = cells[c].pressure_gradient.y;
    for (int d = 0; d < 3; ++d) eps_u[d][c] = eps[c] * cells[c].velocity[d];
  }
  std::vector<TrilinearKernel::Place> place(np);
  std::vector<double> gradp_here(np);
  for (size_t i = 0; i < np; ++i) {
    place[i] = TrilinearKernel::place(P.position[i], g);
    gradp_here[i] = interpolate(gradp_y, place[i], g);
  }
  for (int f = 0; f < nf; ++f) {
    const int k = s.filter_cells[static_cast<size_t>(f)];
    const auto phi_f = box_filter(phi, g, k), eps_f = box_filter(eps, g, k), gradp_f = box_filter(gradp_y, g, k);
    std::vector<double> u_f[3];
    for (int d = 0; d < 3; ++d) u_f[d] = box_filter(eps_u[d], g, k);
    for (int64_t c = 0; c < nc; ++c)
      for (int d = 0; d < 3; ++d) u_f[d][c] /= eps_f[c];  // eps-weighted (Favre-like) filtered velocity
    for (size_t i = 0; i < np; ++i) {
      const auto& pl = place[i];
      const double phi_i = interpolate(phi_f, pl, g);
      const Vec3 u{interpolate(u_f[0], pl, g), interpolate(u_f[1], pl, g), interpolate(u_f[2], pl, g)};
      const Vec3 slip = u - P.velocity[i];
      const double numerator = P.drag_coefficient[i] * (P.gas_velocity[i].y - P.velocity[i].y) -
                               vp * (gradp_here[i] - interpolate(gradp_f, pl, g));
      const int bin = std::clamp(static_cast<int>(phi_i / s.bin_width), 0, nb - 1);
      const size_t q = static_cast<size_t>(f * nb + bin);
      out.numerator[q] += numerator;
      out.slip[q] += slip.y;
      const double micro = law.K(phi_i, norm(slip)) * slip.y;
      out.micro[q] += micro;
      out.phi[q] += phi_i;
      ++out.count[q];
      if (std::abs(slip.y) < s.near_zero_slip) {
        ++out.near_zero[q];
      } else if (micro != 0.0) {
        out.ratio_sum[q] += numerator / micro;
        ++out.ratio_count[q];
      }
    }
  }
  return out;
}

FilteredDragParticles filtered_drag_particles(CfdDem& sim) {
  const CouplingArrays a = sim.dem().coupling_arrays();
  FilteredDragParticles p;
  p.position.assign(a.position, a.position + a.n);
  p.velocity.assign(a.velocity, a.velocity + a.n);
  p.drag_coefficient.assign(a.drag_coefficient, a.drag_coefficient + a.n);
  p.gas_velocity.assign(a.drag_velocity, a.drag_velocity + a.n);
  return p;
}

FilteredDragTable reduce_filtered_drag(const std::vector<FilteredDragSample>& samples, double from_time,
                                       const FilteredDragSettings& s, const GasGrid& g, double dp) {
  FilteredDragTable t;
  const int nf = static_cast<int>(s.filter_cells.size());
  const int nb = s.bins();
  const size_t fb = static_cast<size_t>(nf * nb);
  t.filter_cells = s.filter_cells;
  for (int k : s.filter_cells) t.filter_size_over_dp.push_back(k * g.h / dp);
  for (int b = 0; b <= nb; ++b) t.phi_bins.push_back(b * s.bin_width);
  std::vector<double> num(fb, 0.0), slip(fb, 0.0), micro(fb, 0.0), phi(fb, 0.0), ratio(fb, 0.0);
  t.count.assign(fb, 0);
  t.particle_mean_count.assign(fb, 0);
  t.near_zero_slip.assign(fb, 0);
  for (const auto& smp : samples) {
    if (smp.time < from_time) continue;
    ++t.snapshots;
    for (size_t q = 0; q < fb; ++q) {
      num[q] += smp.numerator[q];
      slip[q] += smp.slip[q];
      micro[q] += smp.micro[q];
      phi[q] += smp.phi[q];
      t.count[q] += smp.count[q];
      t.near_zero_slip[q] += smp.near_zero[q];
    }
    // Samples restored from checkpoints written before the per-particle
    // ratios were kept have none; the mean is over the samples that do.
    if (smp.ratio_sum.size() == fb && smp.ratio_count.size() == fb) {
      for (size_t q = 0; q < fb; ++q) {
        ratio[q] += smp.ratio_sum[q];
        t.particle_mean_count[q] += smp.ratio_count[q];
      }
    }
  }
  const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
  t.beta.assign(fb, 0.0);
  t.beta_over_micro.assign(fb, 0.0);
  t.beta_over_micro_particle_mean.assign(fb, 0.0);
  for (size_t q = 0; q < fb; ++q) {
    if (t.particle_mean_count[q] > 0)
      t.beta_over_micro_particle_mean[q] = ratio[q] / static_cast<double>(t.particle_mean_count[q]);
    if (t.count[q] == 0) continue;
    // Ratios of sums; a bin whose summed slip is zero keeps 0 (reported through near_zero_slip).
    if (slip[q] != 0.0) t.beta[q] = (phi[q] / t.count[q]) * (num[q] / slip[q]) / vp;
    if (micro[q] != 0.0) t.beta_over_micro[q] = num[q] / micro[q];
  }
  // Least-squares line of beta_over_micro against 1 / (k h) per bin, over
  // the filters with data; its value at 1 / Delta = 0.
  t.beta_over_micro_inf.assign(static_cast<size_t>(nb), 0.0);
  for (int b = 0; b < nb; ++b) {
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    int m = 0;
    for (int f = 0; f < nf; ++f) {
      const size_t q = static_cast<size_t>(f * nb + b);
      if (t.count[q] == 0 || micro[q] == 0.0) continue;
      const double x = 1.0 / (s.filter_cells[static_cast<size_t>(f)] * g.h), y = t.beta_over_micro[q];
      sx += x;
      sy += y;
      sxx += x * x;
      sxy += x * y;
      ++m;
    }
    const double det = m * sxx - sx * sx;
    if (m >= 2 && det > 0.0) t.beta_over_micro_inf[static_cast<size_t>(b)] = (sy * sxx - sx * sxy) / det;
  }
  return t;
}

}  // namespace wetbed
