#pragma once
// Thread teams and sums whose results do not depend on the thread count:
// every part of the solver (DEM, gas, coupling) reduces through these, so a
// run is bitwise the same for a given seed and thread count
// (docs/architecture.md, "Determinism").
#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "core/balanced_split.hpp"

namespace wetbed::detail {

// Sums f(i) over [0, n) in fixed chunks, so the result does not depend on the
// thread count (an OpenMP reduction would change the summation order).
// Within a chunk, term i goes to accumulator i % kLanes and the accumulators
// are added in a fixed order at the end: the same sum for every run, with
// kLanes independent addition chains instead of one (a single chain is bound
// by the add latency, about 4 cycles per term).
constexpr int64_t kSumChunk = 2048;

inline int64_t sum_chunks(int64_t n) { return (n + kSumChunk - 1) / kSumChunk; }

// One chunk's sum, [begin, end) in kLanes lanes. f may also write (a fused
// pass): it is called once per index.
template <class T, class F>
T chunk_sum(int64_t begin, int64_t end, F&& f) {
  constexpr int kLanes = 8;
  T lane[kLanes]{};
  int64_t i = begin;
  for (; i + kLanes <= end; i += kLanes)
#pragma GCC unroll 8
    for (int l = 0; l < kLanes; ++l) lane[l] += f(i + l);
  for (int l = 0; i < end; ++i, ++l) lane[l] += f(i);
  for (int w = kLanes / 2; w > 0; w /= 2)
    for (int l = 0; l < w; ++l) lane[l] += lane[l + w];
  return lane[0];
}

// The same sum, called by every thread of a parallel region (or outside
// one): the chunks are shared out, written to partial (sum_chunks(n)
// entries), and after the loop's barrier every thread adds them in chunk
// order, so all return the same total. Two team sums in a row need two
// partial arrays (a thread may still be reading the first when another
// writes the second).
template <class T, class F>
T team_sum(int64_t n, T* partial, F&& f) {
  const int64_t nchunks = sum_chunks(n);
#pragma omp for schedule(static)
  for (int64_t c = 0; c < nchunks; ++c) partial[c] = chunk_sum<T>(c * kSumChunk, std::min(n, (c + 1) * kSumChunk), f);
  T total{};
  for (int64_t c = 0; c < nchunks; ++c) total += partial[c];
  return total;
}

// The same sum with the chunks cut among the threads by a split's measured
// speeds (balanced_split.hpp): the chunks, and so the total, are the same.
template <class T, class F>
T team_sum(int64_t n, T* partial, F&& f, BalancedSplit& split) {
  const int64_t nchunks = sum_chunks(n);
  for_range_in_team(split, nchunks, 1, [&](int64_t c) {
    partial[c] = chunk_sum<T>(c * kSumChunk, std::min(n, (c + 1) * kSumChunk), f);
  });
  T total{};
  for (int64_t c = 0; c < nchunks; ++c) total += partial[c];
  return total;
}

// Runs body() by a team of omp_get_max_threads() threads, or directly when
// that is one: its worksharing loops then run whole in the caller. libgomp
// charges a team of one about 1.4 us per parallel region and per barrier
// (measured on the 2-core EPYC); on a small grid a gas step has tens of them
// and lasts tens of microseconds.
template <class F>
void run_in_team(F&& body) {
  if (omp_get_max_threads() == 1) {
    body();
    return;
  }
#pragma omp parallel
  body();
}

// body(first, end) by every thread of a team that run_in_team makes, on the
// thread's range of [0, items) as the split cuts it (cuts at multiples of
// align); the time on the range is recorded and the split rebalanced after
// the team (balanced_split.hpp).
template <class Body>
void for_each_range(BalancedSplit& split, int64_t items, int64_t align, Body&& body) {
  split.begin(omp_get_max_threads(), items);
  run_in_team([&] {
    const double started = omp_get_wtime();
    const auto [first, end] = split.range(items, align);
    body(first, end);
    split.record(omp_get_wtime() - started);
  });
  split.rebalance();
}

// f(i) for every i in [0, n), shared out among a team as run_in_team makes one.
template <class F>
void for_each_index(int64_t n, F&& f) {
  run_in_team([&] {
#pragma omp for schedule(static)
    for (int64_t i = 0; i < n; ++i) f(i);
  });
}

template <class T, class F>
T deterministic_sum(int64_t n, F&& f) {
  std::vector<T> partial(static_cast<size_t>(sum_chunks(n)), T{});
  T total{};
  run_in_team([&] {
    const T t = team_sum<T>(n, partial.data(), f);
    if (omp_get_thread_num() == 0) total = t;
  });
  return total;
}

}  // namespace wetbed::detail
