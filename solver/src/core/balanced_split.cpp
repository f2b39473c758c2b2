#include "core/balanced_split.hpp"
#include "core/team_size_tuner.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "wetbed/core/load_balance.hpp"

namespace wetbed {
namespace {
std::vector<double>& fixed_shares_store() {
  static std::vector<double> shares;
  return shares;
}
}  // namespace

// Stored as given: BalancedSplit normalises whatever shares it is set to.
void set_fixed_thread_shares(std::vector<double> shares) {
  for (size_t t = 0; t < shares.size(); ++t)
    if (!(shares[t] > 0.0) || !std::isfinite(shares[t]))
      throw std::invalid_argument("set_fixed_thread_shares: share " + std::to_string(t) + " is " +
                                  std::to_string(shares[t]) + "; every share must be positive and finite");
  fixed_shares_store() = std::move(shares);
}

int& fixed_gas_team_store() {
  static int threads = 0;
  return threads;
}

void set_fixed_gas_team(int threads) {
  if (threads < 0) throw std::invalid_argument("set_fixed_gas_team: " + std::to_string(threads) + " threads");
  fixed_gas_team_store() = threads;
}

namespace detail {
const std::vector<double>& fixed_thread_shares() { return fixed_shares_store(); }
int fixed_phase_team() { return fixed_gas_team_store(); }
}  // namespace detail
}  // namespace wetbed
