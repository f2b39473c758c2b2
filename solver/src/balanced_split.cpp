#include "balanced_split.hpp"

#include <utility>

#include "wetbed/load_balance.hpp"

namespace wetbed {
namespace {
std::vector<double>& fixed_shares_store() {
  static std::vector<double> shares;
  return shares;
}
}  // namespace

// Stored as given: BalancedSplit normalises whatever shares it is set to.
void set_fixed_thread_shares(std::vector<double> shares) { fixed_shares_store() = std::move(shares); }

namespace detail {
const std::vector<double>& fixed_thread_shares() { return fixed_shares_store(); }
}  // namespace detail
}  // namespace wetbed
