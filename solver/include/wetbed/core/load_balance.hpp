// How the solver's parallel loops share their work among the threads.
//
// Loops whose iterations are independent (the DEM step's particles, the
// coupling's deposit chunks, layers and particles, the gas step's cell rows)
// give each thread one contiguous range sized by that thread's measured
// speed, so that a slower core (common on shared virtual machines) does not
// hold the others at every barrier. Where the cuts fall does not change any
// result: runs stay bitwise reproducible for a given thread count, and do
// not depend on the thread count either.
#pragma once

#include <vector>

namespace wetbed {

// Fixes every thread's share of those loops (shares[t] for thread t, in a
// team of shares.size() threads; they are normalised) instead of measuring
// them: for tests that check the results do not depend on the cuts. An
// empty vector goes back to measured shares. Throws std::invalid_argument
// for a share that is not positive and finite. Not thread-safe: call it
// outside the solver's runs.
void set_fixed_thread_shares(std::vector<double> shares);

// The coupled runs time their gas step on the whole team and on one thread
// and keep the faster (solver/src/core/team_size_tuner.hpp: on small grids one
// thread wins); the gas step's results do not depend on the thread count.
// A positive value fixes the gas step's team to that many threads (at most
// the team) instead, for tests that check that; 0 goes back to measuring.
// Not thread-safe: call it outside the solver's runs.
void set_fixed_gas_team(int threads);

}  // namespace wetbed
