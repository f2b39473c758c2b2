// The spectral preconditioner of the pressure equation (see
// pressure_preconditioner_fft.hpp): its FFTs, their plans from the FFTW
// wisdom shipped with the solver, and the eigenvalues it divides by.
#include "gas/pressure_preconditioner_fft.hpp"

#include <fftw3.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <numbers>
#include <string>
#include <vector>

#include "core/parallel.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/gas/gas.hpp"

namespace wetbed {

namespace {

// FFTW's planner is not thread-safe (only fftw_execute is): plans are made
// and destroyed under this lock, so that several solvers may be built at
// once in one process (wetbed-bench accuracy --jobs).
std::mutex& fftw_planner_lock() {
  static std::mutex m;
  return m;
}

// FFTW_PATIENT wisdom for the preconditioner's transforms on common grids
// (made by `wetbed-bench fft-wisdom`, see docs/performance.md).
#include "gas/pressure_fft_wisdom.inc"

}  // namespace

namespace detail {

// The preconditioner's transform z = F^-1 (s F r) for an nx x ny x nz grid,
// on arrays from fftwf_malloc (their alignment, which the plans depend on,
// is then always the same), split so that the threads of a parallel region
// share it out in pieces that do not depend on the thread count:
//   1. a 2D real-to-complex transform of every z-plane (y, x),
//   2. per block of z-columns (kx, ky): the forward transform along z, the
//      multiplication by s, the backward transform along z, while the block
//      is in cache,
//   3. a 2D complex-to-real transform of every z-plane.
// Each piece is one plan executed on its own part of the arrays (FFTW's
// new-array execute), so a column or a plane gets the same arithmetic
// whichever thread runs it. A grid whose planes or column blocks would not
// start at the plan's 16-byte alignment class (nx * ny not a multiple of 4,
// or (nx/2 + 1) * ny odd) uses one 3D plan pair on one thread instead.
//
// Planning starts from the shipped wisdom alone, forgetting whatever earlier
// plans in the process left: a grid the wisdom covers gets the measured
// plans, any other grid FFTW_ESTIMATE's, and neither depends on timing or on
// what the process planned before, so results stay deterministic. Call
// under fftw_planner_lock().
struct PressureTransforms {
  enum class Planning { FromShippedWisdom, Measure };  // Measure: FFTW_PATIENT, for fft-wisdom only
  struct FftwFree {
    void operator()(void* p) const { fftwf_free(p); }
  };
  std::unique_ptr<float[], FftwFree> real;
  std::unique_ptr<std::complex<float>[], FftwFree> spec;
  size_t real_size = 0, spec_size = 0;
  bool split = false, from_wisdom = false;
  // split: plane[0] forward, plane[1] backward; column[tail][direction].
  fftwf_plan plane[2] = {nullptr, nullptr}, column[2][2] = {{nullptr, nullptr}, {nullptr, nullptr}};
  fftwf_plan whole[2] = {nullptr, nullptr};  // not split: the 3D pair
  int n[3] = {1, 1, 1};
  int64_t plane_real = 0, plane_spec = 0, columns = 0, block = 0, blocks = 0;
  int64_t last_block = 0;  // columns in the last block: block, or fewer (its own plans, column[1])

  PressureTransforms(const int dims[3], Planning planning) {
    for (int d = 0; d < 3; ++d) n[d] = dims[d];
    const int nxh = n[0] / 2 + 1;
    plane_real = int64_t{n[0]} * n[1];
    plane_spec = int64_t{nxh} * n[1];
    real_size = static_cast<size_t>(plane_real * n[2]);
    spec_size = static_cast<size_t>(plane_spec * n[2]);
    // Columns in about 10 blocks of an even count (16-byte offsets). Smaller
    // blocks ran slower on one thread (18 x 72 x 18, one thread: 720 columns
    // in 10 blocks 0.98-1.04x the 3D plan's time, in 30 blocks 1.08x).
    columns = plane_spec;
    block = std::max<int64_t>(2, ((columns + 9) / 10 + 1) / 2 * 2);
    blocks = (columns + block - 1) / block;
    last_block = columns - (blocks - 1) * block;
    split = n[2] > 1 && plane_real % 4 == 0 && plane_spec % 2 == 0;
    real.reset(fftwf_alloc_real(real_size));
    spec.reset(reinterpret_cast<std::complex<float>*>(fftwf_alloc_complex(spec_size)));
    if (planning == Planning::Measure) {
      plan(FFTW_PATIENT);
    } else {
      fftwf_forget_wisdom();
      fftwf_import_wisdom_from_string(kPressureFftWisdom);
      plan(FFTW_ESTIMATE | FFTW_WISDOM_ONLY);
      from_wisdom = complete();
      destroy();
      plan(FFTW_ESTIMATE);
      fftwf_forget_wisdom();
    }
    if (!complete()) throw SolverError("FFTW could not plan the pressure preconditioner's transforms");
  }
  PressureTransforms(const PressureTransforms&) = delete;
  PressureTransforms& operator=(const PressureTransforms&) = delete;
  ~PressureTransforms() { destroy(); }

  // real <- F^-1 (scale F real), by every thread of the enclosing parallel
  // region (or serially outside one).
  void apply_in_team(const float* scale, detail::BalancedSplit& cuts) {
    float* const r = real.get();
    auto* const sp = reinterpret_cast<fftwf_complex*>(spec.get());
    std::complex<float>* const sc = spec.get();
    if (!split) {
#pragma omp single
      {
        fftwf_execute(whole[0]);
        for (size_t q = 0; q < spec_size; ++q) sc[q] *= scale[q];
        fftwf_execute(whole[1]);
      }
      return;
    }
    detail::for_range_in_team(cuts, n[2], 1, [&](int64_t z) {
      fftwf_execute_dft_r2c(plane[0], r + z * plane_real, sp + z * plane_spec);
    });
    detail::for_range_in_team(cuts, blocks, 1, [&](int64_t k) {
      const int64_t first = k * block;
      const int tail = k == blocks - 1 && last_block != block;
      fftwf_execute_dft(column[tail][0], sp + first, sp + first);
      const int64_t count = tail ? last_block : block;
      for (int z = 0; z < n[2]; ++z)
        for (int64_t q = z * plane_spec + first; q < z * plane_spec + first + count; ++q) sc[q] *= scale[q];
      fftwf_execute_dft(column[tail][1], sp + first, sp + first);
    });
    detail::for_range_in_team(cuts, n[2], 1, [&](int64_t z) {
      fftwf_execute_dft_c2r(plane[1], sp + z * plane_spec, r + z * plane_real);
    });
  }

 private:
  void plan(unsigned flags) {
    float* const r = real.get();
    auto* const sp = reinterpret_cast<fftwf_complex*>(spec.get());
    if (!split) {
      // Row-major dims (z, y, x): x is the fastest index, as in GasGrid::index.
      whole[0] = fftwf_plan_dft_r2c_3d(n[2], n[1], n[0], r, sp, flags);
      whole[1] = fftwf_plan_dft_c2r_3d(n[2], n[1], n[0], sp, r, flags);
      return;
    }
    const int dims2[2] = {n[1], n[0]};
    plane[0] = fftwf_plan_many_dft_r2c(2, dims2, 1, r, nullptr, 1, 0, sp, nullptr, 1, 0, flags);
    plane[1] = fftwf_plan_many_dft_c2r(2, dims2, 1, sp, nullptr, 1, 0, r, nullptr, 1, 0, flags);
    const int stride = static_cast<int>(plane_spec);
    for (int tail = 0; tail < 2; ++tail) {
      const int count = static_cast<int>(tail ? last_block : block);
      if (tail && last_block == block) break;
      for (int dir = 0; dir < 2; ++dir)
        column[tail][dir] = fftwf_plan_many_dft(1, &n[2], count, sp, nullptr, stride, 1, sp, nullptr, stride, 1,
                                                dir == 0 ? FFTW_FORWARD : FFTW_BACKWARD, flags);
    }
  }
  bool complete() const {
    if (!split) return whole[0] && whole[1];
    return plane[0] && plane[1] && column[0][0] && column[0][1] &&
           (last_block == block || (column[1][0] && column[1][1]));
  }
  void destroy() {
    for (fftwf_plan* p : {&plane[0], &plane[1], &column[0][0], &column[0][1], &column[1][0], &column[1][1], &whole[0],
                          &whole[1]}) {
      if (*p) fftwf_destroy_plan(*p);
      *p = nullptr;
    }
  }
};

SpectralPreconditioner::SpectralPreconditioner() = default;

SpectralPreconditioner::~SpectralPreconditioner() {
  const std::lock_guard<std::mutex> lock(fftw_planner_lock());
  fft_.reset();
}

void SpectralPreconditioner::setup(const int n[3]) {
  for (int d = 0; d < 3; ++d) n_[d] = n[d];
  const int nxh = n[0] / 2 + 1;
  {
    const std::lock_guard<std::mutex> lock(fftw_planner_lock());
    fft_ = std::make_unique<PressureTransforms>(n, PressureTransforms::Planning::FromShippedWisdom);
  }
  // The 1D eigenvalue factors 2 - 2 cos(2 pi m / n) per axis, once: the
  // mean coefficients change every step, the factors never.
  const double two_pi = 2.0 * std::numbers::pi;
  for (int d = 0; d < 3; ++d) {
    const int modes = d == 0 ? nxh : n[d];
    factor_[d].resize(static_cast<size_t>(modes));
    for (int m = 0; m < modes; ++m) factor_[d][m] = 2.0 - 2.0 * std::cos(two_pi * m / n[d]);
  }
  inv_lambda_.resize(fft_->spec_size);
  real_ = fft_->real.get();
  size_ = static_cast<int64_t>(fft_->real_size);
}

void SpectralPreconditioner::set_coefficients(const double a[3]) {
  const int nxh = n_[0] / 2 + 1;
  // The smallest non-zero eigenvalue is that of a mode along one axis
  // (a_d f_d[m]): any other mode adds non-negative terms to one of those,
  // and a floating-point sum of non-negative terms is at least each term.
  // The constant mode (all f = 0), the operator's null space, is sent to
  // zero, like any mode below half the smallest (only round-off could put
  // one there).
  const double tiny = 1e-300 * (a[0] + a[1] + a[2]);
  double lambda_min = INFINITY;
  for (int d = 0; d < 3; ++d)
    for (size_t m = 1; m < factor_[d].size(); ++m)
      if (a[d] * factor_[d][m] > tiny) lambda_min = std::min(lambda_min, a[d] * factor_[d][m]);
  const double floor = 0.5 * lambda_min;
  const double scale = 1.0 / static_cast<double>(fft_->real_size);
  const double* const fx = factor_[0].data();
  float* const inv = inv_lambda_.data();
  detail::run_in_team([&] {
#pragma omp for schedule(static) collapse(2)
    for (int k = 0; k < n_[2]; ++k)
      for (int j = 0; j < n_[1]; ++j) {
        const double lyz = a[1] * factor_[1][j] + a[2] * factor_[2][k];
        float* const row = inv + (static_cast<size_t>(k) * n_[1] + j) * nxh;
#pragma omp simd
        for (int i = 0; i < nxh; ++i) {
          const double l = a[0] * fx[i] + lyz;
          row[i] = l > floor ? static_cast<float>(scale / l) : 0.0f;
        }
      }
  });
}

void SpectralPreconditioner::transform_in_team(BalancedSplit& split) {
  fft_->apply_in_team(inv_lambda_.data(), split);
}

}  // namespace detail

using detail::PressureTransforms;

std::string measure_pressure_fft_wisdom(const std::vector<std::array<int, 3>>& grids) {
  const std::lock_guard<std::mutex> lock(fftw_planner_lock());
  fftwf_forget_wisdom();
  for (const auto& n : grids) {
    const int dims[3] = {n[0], n[1], n[2]};
    const PressureTransforms measured(dims, PressureTransforms::Planning::Measure);
  }
  char* text = fftwf_export_wisdom_to_string();
  std::string wisdom = text ? text : "";
  std::free(text);
  fftwf_forget_wisdom();
  return wisdom;
}

bool pressure_fft_from_shipped_wisdom(const GasGrid& grid) {
  const std::lock_guard<std::mutex> lock(fftw_planner_lock());
  return PressureTransforms(grid.n, PressureTransforms::Planning::FromShippedWisdom).from_wisdom;
}

}  // namespace wetbed
