// BalancedSplit (solver/src/core/balanced_split.hpp): per-thread ranges of the
// solver's independent loops, cut by measured thread speeds.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <omp.h>

#include <vector>

#include "core/balanced_split.hpp"
#include "core/team_size_tuner.hpp"
#include "wetbed/core/load_balance.hpp"

using wetbed::detail::BalancedSplit;

namespace {

// Every thread's range for a team of `threads`, as range() gives them.
std::vector<std::pair<int64_t, int64_t>> ranges(const BalancedSplit& split, int threads, int64_t n, int64_t align) {
  std::vector<std::pair<int64_t, int64_t>> out(static_cast<size_t>(threads));
#pragma omp parallel num_threads(threads)
  out[static_cast<size_t>(omp_get_thread_num())] = split.range(n, align);
  return out;
}

// One call where thread t takes seconds_per_item[t] per unit of its share.
void timed_call(BalancedSplit& split, const std::vector<double>& seconds_per_share, int64_t items = 1000) {
  const int threads = static_cast<int>(seconds_per_share.size());
  split.begin(threads, items);
  const std::vector<double> shares = split.shares();
#pragma omp parallel num_threads(threads)
  split.record(shares[static_cast<size_t>(omp_get_thread_num())] * seconds_per_share[static_cast<size_t>(omp_get_thread_num())]);
  split.rebalance();
}

}  // namespace

TEST(BalancedSplit, RangesTileTheLoopWithAlignedCuts) {
  omp_set_dynamic(0);
  for (int threads : {1, 2, 3, 4}) {
    for (int64_t n : {int64_t{0}, int64_t{5}, int64_t{64150}, int64_t{1296}}) {
      BalancedSplit split;
      split.begin(threads, n);
      const auto r = ranges(split, threads, n, 16);
      int64_t next = 0;
      for (int t = 0; t < threads; ++t) {
        EXPECT_EQ(r[t].first, next) << threads << " threads, n = " << n << ", thread " << t;
        EXPECT_LE(r[t].first, r[t].second);
        if (t + 1 < threads) {
          EXPECT_EQ(r[t].second % 16, 0) << "cut not aligned";
        }
        next = r[t].second;
      }
      EXPECT_EQ(next, n) << threads << " threads, n = " << n;
    }
  }
  // Even shares to begin with: 64150 particles in 16s on two threads.
  BalancedSplit split;
  split.begin(2, 64150);
  EXPECT_EQ(ranges(split, 2, 64150, 16)[0].second, 32080);
}

TEST(BalancedSplit, SharesMoveToTheMeasuredSpeeds) {
  omp_set_dynamic(0);
  BalancedSplit split;
  // Thread 0 takes twice as long per unit of work: it should end with 1/3.
  for (int k = 0; k < 20; ++k) timed_call(split, {2.0, 1.0});
  EXPECT_NEAR(split.shares()[0], 1.0 / 3.0, 1e-4);
  EXPECT_NEAR(split.shares()[1], 2.0 / 3.0, 1e-4);
  // Half steps: after one call from even shares the share is halfway, 0.4167.
  BalancedSplit one;
  timed_call(one, {2.0, 1.0});
  EXPECT_NEAR(one.shares()[0], 0.5 * (0.5 + 1.0 / 3.0), 1e-12);
  // A thread a hundred times slower keeps the floor, 0.25 / threads.
  BalancedSplit slow;
  for (int k = 0; k < 30; ++k) timed_call(slow, {100.0, 1.0, 1.0, 1.0});
  EXPECT_GE(slow.shares()[0], 0.0625 / 1.1);
  EXPECT_LT(slow.shares()[0], 0.07);
  // A call with nothing measured leaves the shares as they were.
  const double before = split.shares()[0];
  split.begin(2, 1000);
  split.rebalance();
  EXPECT_DOUBLE_EQ(split.shares()[0], before);
  // A new team size starts from even shares again.
  split.begin(3, 1000);
  EXPECT_DOUBLE_EQ(split.shares()[0], 1.0 / 3.0);
}

// Fewer than four items per thread: even cuts, not adapted (a thread whose
// range came out empty would time as infinitely fast).
TEST(BalancedSplit, CoarseLoopsKeepEvenCuts) {
  omp_set_dynamic(0);
  BalancedSplit split;
  for (int k = 0; k < 10; ++k) timed_call(split, {2.0, 1.0}, /*items=*/7);
  EXPECT_DOUBLE_EQ(split.shares()[0], 0.5);
  // With enough items the same timings move the shares ...
  for (int k = 0; k < 10; ++k) timed_call(split, {2.0, 1.0}, /*items=*/8);
  EXPECT_LT(split.shares()[0], 0.34);
  // ... and a coarse loop after them starts even again.
  split.begin(2, 7);
  EXPECT_DOUBLE_EQ(split.shares()[0], 0.5);
}

TEST(BalancedSplit, FixedSharesOverrideTheMeasuredOnes) {
  omp_set_dynamic(0);
  wetbed::set_fixed_thread_shares({3.0, 1.0});
  BalancedSplit split;
  for (int k = 0; k < 5; ++k) timed_call(split, {1.0, 1.0});
  EXPECT_DOUBLE_EQ(split.shares()[0], 0.75);
  EXPECT_EQ(ranges(split, 2, 1000, 1)[0].second, 750);
  // Not for another team size: even there.
  split.begin(4, 1000);
  EXPECT_DOUBLE_EQ(split.shares()[0], 0.25);
  wetbed::set_fixed_thread_shares({});
  split.begin(2, 1000);
  EXPECT_DOUBLE_EQ(split.shares()[0], 0.5) << "measured shares start even again";
  // Shares that could not cut a loop are refused, naming the share.
  for (const std::vector<double>& bad : {std::vector<double>{1.0, 0.0}, {-1.0, 2.0}, {1.0, std::nan("")}}) {
    try {
      wetbed::set_fixed_thread_shares(bad);
      ADD_FAILURE() << "accepted shares " << bad[0] << ", " << bad[1];
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("positive and finite"), std::string::npos) << e.what();
    }
  }
  split.begin(2, 1000);
  EXPECT_DOUBLE_EQ(split.shares()[0], 0.5) << "a refused call leaves the measured shares";
}

// TeamSizeTuner (solver/src/core/team_size_tuner.hpp): the gas step's team size
// by measurement. Fed made-up timings, it must interleave its samples, keep
// the faster size, hold it for a run, then measure again; a team of one and
// a size fixed by a test skip the measuring.
namespace {
using wetbed::detail::TeamSizeTuner;

// Runs one round's samples with the given seconds per call for the team
// and for one thread; returns the sizes asked for, in order.
std::vector<int> sample_round(TeamSizeTuner& tuner, int team, double team_s, double one_s) {
  std::vector<int> asked;
  for (int k = 0; k < 2 * TeamSizeTuner::kSamples; ++k) {
    const int t = tuner.threads(team);
    asked.push_back(t);
    tuner.record(t, t == 1 ? one_s : team_s);
  }
  return asked;
}
}  // namespace

TEST(TeamSizeTuner, KeepsTheFasterSizeAndMeasuresAgainAfterARun) {
  TeamSizeTuner tuner;
  const std::vector<int> asked = sample_round(tuner, 2, 1e-3, 4e-4);
  EXPECT_EQ(asked, (std::vector<int>{2, 1, 2, 1, 2, 1})) << "samples interleave the two sizes";
  EXPECT_EQ(tuner.chosen(), 1);
  for (int k = 0; k < TeamSizeTuner::kRunLength; ++k) {
    ASSERT_EQ(tuner.threads(2), 1) << "call " << k << " of the run";
    tuner.record(1, 4e-4);
  }
  // The next round: now the team is faster (a larger grid, a quieter core).
  sample_round(tuner, 2, 2e-4, 4e-4);
  EXPECT_EQ(tuner.chosen(), 2);
  EXPECT_EQ(tuner.threads(2), 2);
}

TEST(TeamSizeTuner, OneSlowSampleDoesNotDecide) {
  TeamSizeTuner tuner;
  std::vector<double> team_s = {5e-3, 2e-4, 2e-4};  // the first team call was descheduled
  for (int k = 0; k < 2 * TeamSizeTuner::kSamples; ++k) {
    const int t = tuner.threads(2);
    tuner.record(t, t == 1 ? 3e-4 : team_s[static_cast<size_t>(k / 2)]);
  }
  EXPECT_EQ(tuner.chosen(), 2) << "the best call of each size decides";
}

TEST(TeamSizeTuner, ATeamOfOneOrAFixedSizeIsNotMeasured) {
  TeamSizeTuner alone;
  for (int k = 0; k < 4; ++k) EXPECT_EQ(alone.threads(1), 1);
  TeamSizeTuner tuner;
  wetbed::set_fixed_gas_team(1);
  for (int k = 0; k < 8; ++k) {
    EXPECT_EQ(tuner.threads(2), 1);
    tuner.record(1, 1.0);
  }
  wetbed::set_fixed_gas_team(8);
  EXPECT_EQ(tuner.threads(2), 2) << "a fixed size is capped at the team";
  wetbed::set_fixed_gas_team(0);
  EXPECT_THROW(wetbed::set_fixed_gas_team(-1), std::invalid_argument);
}
