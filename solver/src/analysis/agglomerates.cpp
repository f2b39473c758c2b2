// Agglomerate statistics: union-find for the components, a graph walk with
// integer image counters for the periodic wrap (see agglomerates.hpp).
#include "wetbed/analysis/agglomerates.hpp"

#include <array>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace wetbed {

namespace {

// ---------------------------------------------------------------- checks

void check_box(const Vec3& box) {
  for (int k = 0; k < 3; ++k) {
    // Written so that NaN fails too.
    if (!(std::isfinite(box[k]) && box[k] > 0.0)) {
      throw std::invalid_argument("analyse_agglomerates: box length " + std::to_string(k) + " is " +
                                  std::to_string(box[k]) + "; must be finite and > 0");
    }
  }
}

// Positions should lie in [0, L). One box length of slack either side keeps a
// particle that a rounding step put just outside working, and bounds every
// coordinate difference to |d| < 3 L, so the image shifts below are small
// integers and the conversion to int64_t cannot overflow.
void check_positions(int64_t n, const std::vector<Vec3>& positions, const Vec3& box) {
  if (static_cast<int64_t>(positions.size()) != n) {
    throw std::invalid_argument("analyse_agglomerates: " + std::to_string(positions.size()) +
                                " positions for " + std::to_string(n) + " particles");
  }
  for (int64_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      const double p = positions[i][k];
      if (!(p >= -box[k] && p <= 2.0 * box[k])) {  // also rejects NaN
        throw std::invalid_argument("analyse_agglomerates: particle " + std::to_string(i) +
                                    " has coordinate " + std::to_string(k) + " = " + std::to_string(p) +
                                    ", outside the box [0, " + std::to_string(box[k]) + ")");
      }
    }
  }
}

void check_bridges(int64_t n, const std::vector<BridgePair>& bridges) {
  for (size_t j = 0; j < bridges.size(); ++j) {
    const BridgePair& br = bridges[j];
    if (br.a < 0 || br.a >= n || br.b < 0 || br.b >= n) {
      throw std::invalid_argument("analyse_agglomerates: bridge " + std::to_string(j) + " joins ids " +
                                  std::to_string(br.a) + " and " + std::to_string(br.b) +
                                  ", outside [0, " + std::to_string(n) + ")");
    }
    // A particle bridged to itself is corrupt input, not a loop of the graph.
    if (br.a == br.b) {
      throw std::invalid_argument("analyse_agglomerates: bridge " + std::to_string(j) +
                                  " joins particle " + std::to_string(br.a) + " with itself");
    }
  }
}

// ---------------------------------------------------------------- union-find

// Disjoint sets with union by size and path compression: near-constant time
// per operation, and find() is iterative so long chains cannot overflow the
// stack.
class DisjointSets {
 public:
  explicit DisjointSets(int64_t n) : parent_(static_cast<size_t>(n)), size_(static_cast<size_t>(n), 1) {
    for (int64_t i = 0; i < n; ++i) parent_[i] = i;
  }

  int64_t find(int64_t i) {
    int64_t root = i;
    while (parent_[root] != root) root = parent_[root];
    // Second pass: point every node on the path straight at the root.
    while (parent_[i] != root) {
      const int64_t next = parent_[i];
      parent_[i] = root;
      i = next;
    }
    return root;
  }

  void unite(int64_t a, int64_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (size_[a] < size_[b]) std::swap(a, b);  // hang the smaller tree below the larger
    parent_[b] = a;
    size_[a] += size_[b];
  }

  // Component size; valid for roots.
  int64_t size_of_root(int64_t root) const { return size_[root]; }

 private:
  std::vector<int64_t> parent_;
  std::vector<int64_t> size_;
};

// ---------------------------------------------------------------- graph

// Bridge graph in compressed sparse rows: the neighbours of particle i are
// neighbours[offsets[i] .. offsets[i + 1]). Each bridge appears from both ends.
struct Adjacency {
  std::vector<int64_t> offsets;
  std::vector<int64_t> neighbours;
};

Adjacency build_adjacency(int64_t n, const std::vector<BridgePair>& bridges) {
  Adjacency g;
  g.offsets.assign(static_cast<size_t>(n) + 1, 0);
  for (const BridgePair& br : bridges) {
    ++g.offsets[br.a + 1];
    ++g.offsets[br.b + 1];
  }
  for (int64_t i = 0; i < n; ++i) g.offsets[i + 1] += g.offsets[i];
  g.neighbours.resize(2 * bridges.size());
  std::vector<int64_t> fill(g.offsets.begin(), g.offsets.end() - 1);
  for (const BridgePair& br : bridges) {
    g.neighbours[fill[br.a]++] = br.b;
    g.neighbours[fill[br.b]++] = br.a;
  }
  return g;
}

using Image = std::array<int64_t, 3>;  // periodic image of a particle, in box lengths

// Image shift of the bond u -> v: the minimum-image bond vector is
// (x_v - x_u) + s L, so if u sits in image I_u (unwrapped x_u + I_u L), v
// reached along this bond sits in image I_u + s. round() is odd-symmetric, so
// the shift of v -> u is exactly -s and a tree bond walked back gives no
// false mismatch.
Image bond_shift(const Vec3& xu, const Vec3& xv, const Vec3& box) {
  Image s{};
  for (int k = 0; k < 3; ++k) s[k] = -static_cast<int64_t>(std::round((xv[k] - xu[k]) / box[k]));
  return s;
}

// Walks the component of `start` (explicit stack, no recursion) and gives
// each particle an integer image so that unwrapped positions x_i + I_i L
// follow the bonds. A bond that closes a loop and lands on a different image
// than the one already assigned means the walk around that loop came back to
// a shifted copy of the particle: the component wraps along every axis where
// the images differ. Integer images make this test exact (no tolerance, no
// round-off accumulated along long chains). Returns a bit mask, bit k = axis k.
//
// The non-tree bonds close a set of fundamental cycles whose integer
// combinations give every cycle of the component, so a component whose
// fundamental cycles have no shift along axis k has no cycle with one: checking
// each closing bond is sufficient.
unsigned wrap_mask_of_component(int64_t start, const Adjacency& g, const std::vector<Vec3>& positions,
                                const Vec3& box, std::vector<Image>& image, std::vector<uint8_t>& seen,
                                std::vector<int64_t>& stack) {
  unsigned mask = 0;
  image[start] = Image{};
  seen[start] = 1;
  stack.clear();
  stack.push_back(start);
  while (!stack.empty()) {
    const int64_t u = stack.back();
    stack.pop_back();
    for (int64_t e = g.offsets[u]; e < g.offsets[u + 1]; ++e) {
      const int64_t v = g.neighbours[e];
      const Image s = bond_shift(positions[u], positions[v], box);
      const Image expected{image[u][0] + s[0], image[u][1] + s[1], image[u][2] + s[2]};
      if (!seen[v]) {
        image[v] = expected;
        seen[v] = 1;
        stack.push_back(v);
        continue;
      }
      for (int k = 0; k < 3; ++k) {
        if (expected[k] != image[v][k]) mask |= 1u << k;
      }
    }
  }
  return mask;
}

// Wrap mask of every component, indexed by its union-find root (0 elsewhere).
std::vector<uint8_t> wrap_masks(int64_t n, const Adjacency& g, const std::vector<Vec3>& positions,
                                const Vec3& box, DisjointSets& sets) {
  std::vector<uint8_t> mask_by_root(static_cast<size_t>(n), 0);
  std::vector<Image> image(static_cast<size_t>(n));
  std::vector<uint8_t> seen(static_cast<size_t>(n), 0);
  std::vector<int64_t> stack;
  for (int64_t i = 0; i < n; ++i) {
    const bool bridged = g.offsets[i + 1] > g.offsets[i];
    if (seen[i] || !bridged) continue;
    mask_by_root[sets.find(i)] =
        static_cast<uint8_t>(wrap_mask_of_component(i, g, positions, box, image, seen, stack));
  }
  return mask_by_root;
}

// ---------------------------------------------------------------- summary

// Sizes, the largest agglomerate and its wrap. Among equally large
// agglomerates the one holding the lowest particle id is reported.
AgglomerateStats summarise(int64_t n, DisjointSets& sets, const std::vector<uint8_t>& mask_by_root) {
  AgglomerateStats st;
  double sum_sq = 0.0;  // sum n_i^2 as double: exact up to 2^53, no int64 overflow
  for (int64_t i = 0; i < n; ++i) {
    if (sets.find(i) != i) continue;
    const int64_t size = sets.size_of_root(i);
    if (size < 2) continue;  // an isolated particle is no agglomerate
    ++st.agglomerates;
    st.particles_in_agglomerates += size;
    sum_sq += static_cast<double>(size) * static_cast<double>(size);
    if (mask_by_root[i] != 0) st.domain_limited = true;
    if (size > st.largest) st.largest = size;
  }
  if (st.agglomerates == 0) return st;
  // A root need not be the lowest id of its component, so pick the largest
  // agglomerate by a second scan over ids: the first id that lies in one wins.
  int64_t largest_root = -1;
  for (int64_t i = 0; i < n; ++i) {
    const int64_t root = sets.find(i);
    if (sets.size_of_root(root) == st.largest) {
      largest_root = root;
      break;
    }
  }
  st.mean_size = static_cast<double>(st.particles_in_agglomerates) / static_cast<double>(st.agglomerates);
  st.weighted_size = sum_sq / static_cast<double>(st.particles_in_agglomerates);
  for (int k = 0; k < 3; ++k) st.spans[k] = (mask_by_root[largest_root] >> k) & 1u;
  return st;
}

}  // namespace

AgglomerateStats analyse_agglomerates(int64_t n, const std::vector<BridgePair>& bridges,
                                      const std::vector<Vec3>& positions, const Vec3& box) {
  if (n < 0) throw std::invalid_argument("analyse_agglomerates: particle count " + std::to_string(n) + " < 0");
  check_box(box);
  check_positions(n, positions, box);
  check_bridges(n, bridges);

  DisjointSets sets(n);
  for (const BridgePair& br : bridges) sets.unite(br.a, br.b);
  const Adjacency g = build_adjacency(n, bridges);
  const std::vector<uint8_t> mask_by_root = wrap_masks(n, g, positions, box, sets);
  return summarise(n, sets, mask_by_root);
}

AgglomerateWindow average_agglomerates(const std::vector<AgglomerateSample>& samples, double window_start) {
  AgglomerateWindow w;
  const auto add = [&](const AgglomerateSample& a) {
    ++w.samples;
    w.mean_size += a.stats.mean_size;
    w.weighted_size += a.stats.weighted_size;
    w.domain_limited = w.domain_limited || a.stats.domain_limited;
    w.largest_spans_width = w.largest_spans_width || a.stats.spans[0] || a.stats.spans[2];
  };
  for (const AgglomerateSample& a : samples)
    if (a.time >= window_start) add(a);
  if (w.samples == 0 && !samples.empty()) add(samples.back());
  if (w.samples > 0) {
    w.mean_size /= static_cast<double>(w.samples);
    w.weighted_size /= static_cast<double>(w.samples);
  }
  return w;
}

}  // namespace wetbed
