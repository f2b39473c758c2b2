// BalancedSplit: one contiguous range per thread, sized by each thread's speed.
//
// On shared (virtual) machines the cores of one run are often not equally
// fast. On the 2-vCPU EPYC this project is developed on, one thread's half
// of the DEM step took 1.4-1.5x as long as the other's in some spells (the
// same particle count, and which thread was slower changed from run to run):
// a static schedule then leaves the faster thread idle at every barrier. A
// dynamic schedule balances but hands particles to another core every step;
// it measured 1.45x slower (the cores' caches lose their particles).
//
// The split keeps one contiguous range per thread, as a static schedule
// does, and after every call moves each share halfway towards the one that
// would have made all threads finish together. The cuts then drift by a few
// per cent at a time and the ranges stay in their cores' caches. It serves
// loops whose iterations are independent only, so no result depends on
// where the cuts fall (wetbed/load_balance.hpp).
#pragma once

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

namespace wetbed::detail {

// The shares set by set_fixed_thread_shares (empty: measured ones).
const std::vector<double>& fixed_thread_shares();

class BalancedSplit {
 public:
  // Prepares the split for a team of `threads` and a loop of `items`
  // iterations (outside the region, before every use: a changed team size
  // starts again from even shares). Below kMinItemsPerThread items per
  // thread the cuts stay even and are not adapted: with a chunk or two per
  // thread, a thread whose range came out empty would time as infinitely
  // fast and take the work back from the others, call after call.
  static constexpr int64_t kMinItemsPerThread = 4;
  void begin(int threads, int64_t items) {
    const std::vector<double>& fixed = fixed_thread_shares();
    coarse_ = items < kMinItemsPerThread * threads;
    fixed_ = static_cast<int>(fixed.size()) == threads;
    if (fixed_) {
      set_shares(fixed);
    } else if (static_cast<int>(share_.size()) != threads || was_fixed_ || coarse_) {
      set_shares(std::vector<double>(static_cast<size_t>(threads), 1.0 / threads));
    }
    was_fixed_ = fixed_;
    seconds_.resize(static_cast<size_t>(threads));
    for (Padded& s : seconds_) s.value = 0.0;
  }

  // The calling thread's range of [0, n): cuts at multiples of align,
  // rounded to the nearest. A team other than the one begin() was told of
  // gets even cuts.
  std::pair<int64_t, int64_t> range(int64_t n, int64_t align) const {
    const int t = omp_get_thread_num(), team = omp_get_num_threads();
    if (team != static_cast<int>(share_.size())) {
      const auto even = [&](int k) { return k >= team ? n : std::min(n, (n * k / team + align / 2) / align * align); };
      return {even(t), even(t + 1)};
    }
    return {cut_at(t, n, align), cut_at(t + 1, n, align)};
  }

  // Adds the time the calling thread spent on its range (by each thread;
  // a loop run in pieces records each piece).
  void record(double seconds) {
    const size_t t = static_cast<size_t>(omp_get_thread_num());
    if (t < seconds_.size()) seconds_[t].value += seconds;
  }

  // After the region: each share moves halfway to the one that would have
  // made all threads finish together (speed = share / seconds). Half steps
  // damp the timing noise; a floor keeps some work, and so a measurable
  // speed, for a thread that was briefly descheduled.
  void rebalance() {
    const int threads = static_cast<int>(share_.size());
    if (threads < 2 || fixed_ || coarse_) return;
    double speed_sum = 0.0;
    for (int t = 0; t < threads; ++t) {
      if (!(seconds_[t].value > 0.0)) return;  // nothing measurable this time
      speed_sum += share_[t] / seconds_[t].value;
    }
    const double floor = 0.25 / threads;
    std::vector<double>& next = scratch_;
    next.resize(share_.size());
    for (int t = 0; t < threads; ++t) {
      const double ideal = share_[t] / seconds_[t].value / speed_sum;
      next[t] = std::max(floor, 0.5 * (share_[t] + ideal));
    }
    set_shares(next);
  }

  const std::vector<double>& shares() const { return share_; }

 private:
  void set_shares(const std::vector<double>& shares) {
    double total = 0.0;
    for (double s : shares) total += s;
    share_.resize(shares.size());
    cumulative_.resize(shares.size() + 1);
    double c = 0.0;
    for (size_t t = 0; t < shares.size(); ++t) {
      share_[t] = shares[t] / total;
      cumulative_[t] = c;
      c += share_[t];
    }
    cumulative_[shares.size()] = 1.0;
  }

  int64_t cut_at(int t, int64_t n, int64_t align) const {
    if (t <= 0) return 0;
    if (t >= static_cast<int>(share_.size())) return n;
    const double raw = cumulative_[static_cast<size_t>(t)] * static_cast<double>(n);
    return std::min(n, static_cast<int64_t>(raw / static_cast<double>(align) + 0.5) * align);
  }

  struct alignas(64) Padded {  // one line per thread: no false sharing
    double value = 0.0;
  };
  std::vector<double> share_, cumulative_, scratch_;
  std::vector<Padded> seconds_;
  bool fixed_ = false, was_fixed_ = false, coarse_ = false;
};

// Inside a parallel region (or outside one, serially): f(i) for the calling
// thread's range of [0, n) by the split's cuts, then a barrier, as a
// worksharing loop. The time on the range (not the wait) is recorded; the
// caller rebalances after the region.
template <class F>
void for_range_in_team(BalancedSplit& split, int64_t n, int64_t align, F&& f) {
  const double started = omp_get_wtime();
  const auto [first, end] = split.range(n, align);
  for (int64_t i = first; i < end; ++i) f(i);
  split.record(omp_get_wtime() - started);
#pragma omp barrier
}

}  // namespace wetbed::detail
