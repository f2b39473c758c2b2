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

void set_fixed_thread_shares(std::vector<double> shares) {
  double total = 0.0;
  for (double s : shares) total += s;
  if (total > 0.0)
    for (double& s : shares) s /= total;
  fixed_shares_store() = std::move(shares);
}

namespace detail {
const std::vector<double>& fixed_thread_shares() { return fixed_shares_store(); }
}  // namespace detail
}  // namespace wetbed
