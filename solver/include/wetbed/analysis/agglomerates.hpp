#pragma once
// Agglomerate statistics of a wet scene (docs/model.md, "Agglomerates"):
// particles connected through liquid bridges form agglomerates; particles in
// no bridge are left out. The study reports the mean size n = sum n_i / m and
// the weighted size n_w = sum n_i^2 / sum n_i, and excludes scenes whose
// largest agglomerate spans the periodic box as domain-limited.
//
// "Spans" in a fully periodic box: following bridges one can walk from a
// particle to an image of itself shifted by a non-zero multiple of the box
// along some axis, i.e. the agglomerate is connected to its own periodic
// image (an infinite network through the boundary, not just a cluster that
// happens to sit across a face).
#include <cstdint>
#include <vector>

#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/vec3.hpp"

namespace wetbed {

struct AgglomerateStats {
  int64_t agglomerates = 0;      // connected components with at least 2 particles
  int64_t particles_in_agglomerates = 0;
  double mean_size = 0.0;        // sum n_i / m (0 when there are none)
  double weighted_size = 0.0;    // sum n_i^2 / sum n_i (0 when there are none)
  int64_t largest = 0;           // size of the largest agglomerate
  bool spans[3] = {false, false, false};  // the largest agglomerate wraps onto its own image along x, y, z
  bool domain_limited = false;   // some agglomerate spans the box along any axis
};

// Components of the bridge graph and whether they wrap onto their own
// periodic image.
//
// n: particle count; bridges: pairs of particle ids in [0, n) (the engine
// gives a < b; the order of a and b does not matter here); positions: by id,
// inside [0, L) (up to one box length off a face is tolerated, so positions a
// rounding step outside still work); box: periodic lengths Lx, Ly, Lz.
// Every bridge must be shorter than half the box along each axis: its bond
// vector is the minimum image of x_b - x_a.
//
// When several agglomerates share the largest size, spans[] describes the one
// holding the lowest particle id; domain_limited looks at all of them.
//
// Throws std::invalid_argument on a negative n, ids out of range, a bridge of
// a particle with itself, positions.size() != n, a non-finite position or one
// more than a box length outside the box, and box lengths that are not finite
// and positive.
//
// O(N + B) time and memory; no recursion (chains of 10^6 particles are fine).
AgglomerateStats analyse_agglomerates(int64_t n, const std::vector<BridgePair>& bridges,
                                      const std::vector<Vec3>& positions, const Vec3& box);

// One agglomerate sample of a run: its simulated time (s) and statistics.
struct AgglomerateSample {
  double time = 0.0;
  AgglomerateStats stats;
};

// The samples of an averaging window (time >= window_start), averaged: mean
// and weighted sizes, and domain_limited if any of them spans the box. A
// window shorter than the sample spacing (an early sem_tol stop) may hold
// none; the last sample then stands for it, so that a bed that spans the box
// is still flagged. samples = how many were averaged (0 only without any).
struct AgglomerateWindow {
  double mean_size = 0.0;
  double weighted_size = 0.0;
  int64_t samples = 0;
  bool domain_limited = false;
  // docs/model.md's own test: the largest agglomerate spans the width (x or z;
  // y is the vertical) in some sample. domain_limited also counts the other
  // agglomerates and the vertical axis (docs/analysis.md).
  bool largest_spans_width = false;
};
AgglomerateWindow average_agglomerates(const std::vector<AgglomerateSample>& samples, double window_start);

}  // namespace wetbed
