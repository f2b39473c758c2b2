// SpectralCg::solve (pressure_cg.hpp).
#include "gas/pressure_cg.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/parallel.hpp"

namespace wetbed::detail {

CgOutcome SpectralCg::solve(const StencilOperator& A, SpectralPreconditioner& M, const double* b, double b_norm2,
                            double* x, double tol, int max_iterations) {
  const int64_t n = M.size();
  for (auto* v : {&r, &p, &q}) v->resize(static_cast<size_t>(n));
  for (auto& v : partial) v.resize(static_cast<size_t>(detail::sum_chunks(n)));
  double* const rv = r.data();
  double* const pp = p.data();
  double* const qq = q.data();
  float* const m_in = M.input();
  const float* const m_out = M.output();
  const double threshold = std::max(tol * tol * b_norm2, std::numeric_limits<double>::min());
  CgOutcome out;
  double residual2 = 0.0;
  // Its loops have rows, cells, sum chunks, planes or column blocks as
  // items; the shares are measured over all of them, the rows decide.
  split.begin(omp_get_max_threads(), int64_t{A.rows()});
  detail::run_in_team([&] {
    A.apply_in_team(x, qq, split);
    double r2 = detail::team_sum<double>(n, partial[0].data(), [&](int64_t c) {
      const double rc = b[c] - qq[c];
      rv[c] = rc;
      m_in[c] = static_cast<float>(rc);
      return rc * rc;
    }, split);
    int it = 0;
    if (r2 >= threshold) {
      M.transform_in_team(split);
      double rz = detail::team_sum<double>(n, partial[1].data(), [&](int64_t c) {
        const double z = m_out[c];
        pp[c] = z;
        return rv[c] * z;
      }, split);
      while (it < max_iterations) {
        A.apply_in_team(pp, qq, split);
        const double pq = detail::team_sum<double>(n, partial[0].data(), [&](int64_t c) { return pp[c] * qq[c]; }, split);
        const double alpha = rz / pq;
        r2 = detail::team_sum<double>(n, partial[1].data(), [&](int64_t c) {
          x[c] += alpha * pp[c];
          const double rc = rv[c] - alpha * qq[c];
          rv[c] = rc;
          m_in[c] = static_cast<float>(rc);
          return rc * rc;
        }, split);
        if (r2 < threshold) break;  // the same decision in every thread: the same r2
        M.transform_in_team(split);
        const double rz_old = rz;
        rz = detail::team_sum<double>(n, partial[0].data(), [&](int64_t c) { return rv[c] * double{m_out[c]}; }, split);
        const double beta = rz / rz_old;
        detail::for_range_in_team(split, n, 16, [&](int64_t c) { pp[c] = double{m_out[c]} + beta * pp[c]; });
        ++it;
      }
    }
    if (omp_get_thread_num() == 0) {
      out.iterations = it;
      residual2 = r2;
    }
  });
  split.rebalance();
  out.relative_residual = std::sqrt(residual2 / b_norm2);
  return out;
}

}  // namespace wetbed::detail
