// The pressure equation's default preconditioner: the exact inverse of the
// constant-coefficient periodic operator, applied with single-precision FFTs
// (FFTW). Its transforms, their plans and the shipped FFTW wisdom live in
// pressure_preconditioner_fft.cpp.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/balanced_split.hpp"

namespace wetbed::detail {

struct PressureTransforms;  // pressure_preconditioner_fft.cpp

// The constant-coefficient operator is -div(a grad .) with the coefficient
// a_f averaged per axis. The true coefficient eps_f^2 / A_f varies only as
// much as eps and the drag do, so CG needs few iterations whatever the grid
// size. SpectralCg's preconditioner (pressure_cg.hpp).
class SpectralPreconditioner {
 public:
  SpectralPreconditioner();
  SpectralPreconditioner(const SpectralPreconditioner&) = delete;
  SpectralPreconditioner& operator=(const SpectralPreconditioner&) = delete;
  ~SpectralPreconditioner();

  // Plans the transforms of an n[0] x n[1] x n[2] grid (from the shipped
  // wisdom where it covers the grid) and the eigenvalue factors.
  void setup(const int n[3]);

  // Mean coefficient per axis, 1/(Pa s) (a / h^2, as in the matrix).
  void set_coefficients(const double a[3]);

  // z = M^-1 r in single precision: r written to input(), transform_in_team()
  // by every thread of the parallel region, z read from output() (the same
  // array: the inverse FFT is written back over the input).
  float* input() { return real_; }
  const float* output() const { return real_; }
  int64_t size() const { return size_; }
  void transform_in_team(BalancedSplit& split);

 private:
  int n_[3] = {1, 1, 1};
  std::unique_ptr<PressureTransforms> fft_;
  float* real_ = nullptr;  // fft_'s real array, input and output
  int64_t size_ = 0;       // cells, the real array's length
  std::vector<float> inv_lambda_;
  std::vector<double> factor_[3];
};

}  // namespace wetbed::detail
