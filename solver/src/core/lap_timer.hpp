// LapTimer: consecutive phases of one stretch of work, timed without gaps.
// Each lap() returns the wall seconds since the previous lap (or since the
// timer was made), so the phases of a step add up to the step.
#pragma once

#include <chrono>

namespace wetbed::detail {

class LapTimer {
 public:
  LapTimer() : last_(Clock::now()) {}
  double lap() {
    const Clock::time_point now = Clock::now();
    const double seconds = std::chrono::duration<double>(now - last_).count();
    last_ = now;
    return seconds;
  }

 private:
  using Clock = std::chrono::steady_clock;
  Clock::time_point last_;
};

}  // namespace wetbed::detail
