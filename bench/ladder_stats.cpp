#include "ladder_stats.hpp"

#include <algorithm>
#include <cmath>

#include "wetbed/analysis/steady_state.hpp"

namespace wetbed_bench {

WindowMean window_mean(const std::vector<double>& time, const std::vector<double>& x,
                       const std::vector<int64_t>& bridges, int64_t particles, double from, double to) {
  WindowMean w;
  double sum = 0.0, z = 0.0;
  for (size_t i = 0; i < time.size() && i < x.size(); ++i) {
    if (!(time[i] > from && time[i] <= to)) continue;
    sum += x[i];
    if (i < bridges.size() && particles > 0) z += 2.0 * static_cast<double>(bridges[i]) / static_cast<double>(particles);
    ++w.samples;
  }
  w.mean = w.samples > 0 ? sum / static_cast<double>(w.samples) : NAN;
  w.Z = w.samples > 0 ? z / static_cast<double>(w.samples) : NAN;
  return w;
}

Replicated combine_replicates(const std::vector<double>& values) {
  Replicated r;
  r.n = static_cast<int>(values.size());
  if (r.n == 0) {
    r.mean = r.sd = r.se = NAN;
    return r;
  }
  double sum = 0.0;
  for (double v : values) sum += v;
  r.mean = sum / r.n;
  if (r.n < 2) {
    r.sd = r.se = NAN;
    return r;
  }
  double ss = 0.0;
  for (double v : values) ss += (v - r.mean) * (v - r.mean);
  r.sd = std::sqrt(ss / (r.n - 1));
  r.se = r.sd / std::sqrt(static_cast<double>(r.n));
  return r;
}

Verdict judge_row(const Replicated& row, const Replicated& ref) {
  Verdict v;
  v.error = row.mean - ref.mean;
  if (row.n < 2 || ref.n < 2 || !std::isfinite(row.se) || !std::isfinite(ref.se)) {
    v.sigma = v.t = v.dof = NAN;
    v.within = -1;
    return v;
  }
  const double a = row.se * row.se, b = ref.se * ref.se;
  v.sigma = std::sqrt(a + b);
  // Welch-Satterthwaite: (a + b)^2 / (a^2 / (n1 - 1) + b^2 / (n2 - 1)); with
  // equal errors and counts 2 (n - 1).
  const double den = a * a / (row.n - 1) + b * b / (ref.n - 1);
  v.dof = den > 0.0 ? (a + b) * (a + b) / den : static_cast<double>(row.n + ref.n - 2);
  v.t = wetbed::student_t_975(std::max<int64_t>(1, static_cast<int64_t>(std::floor(v.dof))));
  if (std::abs(v.error) <= ref.se && row.se <= ref.se) v.within = 1;
  else if (std::abs(v.error) - v.t * v.sigma > ref.se) v.within = 0;
  else v.within = -1;
  return v;
}

}  // namespace wetbed_bench
