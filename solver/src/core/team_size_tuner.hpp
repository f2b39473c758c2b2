// TeamSizeTuner: whether a phase runs on the whole OpenMP team or on one
// thread, chosen by timing both.
//
// The gas step on a small grid spends more in its barriers and in the
// pressure preconditioner's transposes than a second thread gains: on the
// 9 x 36 x 9 developed dry bed (2,916 cells, two vCPUs) the pressure solve
// took 0.052 s per 200 steps on two threads and 0.028 s on one
// (docs/performance.md, thirteenth pass), while on the 18 x 72 x 18 grid
// two threads win. Where the line falls depends on the machine, so it is
// measured: every round times kSamples calls with each team size,
// interleaved, keeps the size with the shorter best call, and runs with it
// for kRunLength calls before the next round (the bed develops; the
// pressure iterations grow). The gas step's results do not depend on the
// thread count (fixed-chunk sums, wetbed/load_balance.hpp), so the choice
// changes no value, only the time.
#pragma once

#include <algorithm>
#include <limits>

namespace wetbed::detail {

// The team size a test fixed for tuned phases (0: measured).
int fixed_phase_team();

class TeamSizeTuner {
 public:
  static constexpr int kSamples = 3;       // calls timed with each size per round
  static constexpr int kRunLength = 1000;  // calls with the chosen size between rounds

  // Threads for the next call, in a team of `team`.
  int threads(int team) {
    if (const int fixed = fixed_phase_team(); fixed > 0) return chosen_ = std::min(fixed, team);
    if (team != team_) start_round(team);
    if (team_ <= 1) return chosen_ = 1;
    if (sampled_ < 2 * kSamples) return sampled_ % 2 == 0 ? team_ : 1;
    return chosen_;
  }

  // The seconds the call made with `threads` (as threads() returned) took.
  void record(int threads, double seconds) {
    if (fixed_phase_team() > 0 || team_ <= 1) return;
    if (sampled_ < 2 * kSamples) {
      double& best = threads == 1 ? best_one_ : best_team_;
      best = std::min(best, seconds);
      if (++sampled_ == 2 * kSamples) {
        chosen_ = best_one_ < best_team_ ? 1 : team_;
        since_round_ = 0;
      }
    } else if (++since_round_ >= kRunLength) {
      start_round(team_);
    }
  }

  // The size calls run with outside a round's samples (the team's during the
  // first round).
  int chosen() const { return chosen_; }

 private:
  void start_round(int team) {
    team_ = team;
    chosen_ = team;
    sampled_ = 0;
    best_one_ = best_team_ = std::numeric_limits<double>::infinity();
  }

  int team_ = 0, chosen_ = 1, sampled_ = 0, since_round_ = 0;
  double best_one_ = 0.0, best_team_ = 0.0;
};

}  // namespace wetbed::detail
