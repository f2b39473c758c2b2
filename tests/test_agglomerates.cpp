// Agglomerate statistics (docs/model.md, "Agglomerates"): hand-built bridge
// graphs with exact expected sizes, and the periodic-wrap ("spans the
// domain") detection on rings, open chains and clusters sitting across faces.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "wetbed/analysis/agglomerates.hpp"

using namespace wetbed;

namespace {

struct Graph {
  int64_t n = 0;
  std::vector<BridgePair> bridges;
  std::vector<Vec3> positions;
  Vec3 box{1.0, 1.0, 1.0};
};

BridgePair bridge(int64_t a, int64_t b) { return BridgePair{a, b, 1e-12}; }

AgglomerateStats analyse(const Graph& g) { return analyse_agglomerates(g.n, g.bridges, g.positions, g.box); }

void expect_spans(const AgglomerateStats& st, bool x, bool y, bool z) {
  EXPECT_EQ(st.spans[0], x);
  EXPECT_EQ(st.spans[1], y);
  EXPECT_EQ(st.spans[2], z);
}

// N particles evenly spaced straight across the box along `axis` (spacing
// L/N, so every bond is short), the others coordinates at mid-box. Bonds join
// neighbours i, i+1; `closed` adds the bond (0, N-1) that crosses the face
// back to the first particle. `skip` drops one of the neighbour bonds
// (i, i+1) (-1: none).
Graph straight_ring(int axis, int64_t count, Vec3 box, bool closed, int64_t skip = -1) {
  Graph g;
  g.n = count;
  g.box = box;
  for (int64_t i = 0; i < count; ++i) {
    Vec3 p{0.5 * box.x, 0.5 * box.y, 0.5 * box.z};
    p[axis] = (static_cast<double>(i) + 0.5) * box[axis] / static_cast<double>(count);
    g.positions.push_back(p);
  }
  for (int64_t i = 0; i + 1 < count; ++i) {
    if (i != skip) g.bridges.push_back(bridge(i, i + 1));
  }
  if (closed) g.bridges.push_back(bridge(0, count - 1));
  return g;
}

// Appends graph h to g with ids shifted by g.n (same box).
void append(Graph& g, const Graph& h) {
  for (const BridgePair& b : h.bridges) g.bridges.push_back(bridge(b.a + g.n, b.b + g.n));
  g.positions.insert(g.positions.end(), h.positions.begin(), h.positions.end());
  g.n += h.n;
}

// A closed hexagon of radius 0.1 around the middle of the box: a loop that
// does not cross any face.
Graph hexagon(Vec3 box) {
  Graph g;
  g.n = 6;
  g.box = box;
  for (int i = 0; i < 6; ++i) {
    const double t = i * 2.0 * 3.14159265358979323846 / 6.0;
    g.positions.push_back({0.5 * box.x + 0.1 * std::cos(t), 0.5 * box.y + 0.1 * std::sin(t), 0.5 * box.z});
    g.bridges.push_back(bridge(i, (i + 1) % 6));
  }
  return g;
}

// ------------------------------------------------------------ sizes

TEST(Agglomerates, EmptySceneGivesZeros) {
  const AgglomerateStats st = analyse_agglomerates(0, {}, {}, {1.0, 1.0, 1.0});
  EXPECT_EQ(st.agglomerates, 0);
  EXPECT_EQ(st.particles_in_agglomerates, 0);
  EXPECT_EQ(st.mean_size, 0.0);
  EXPECT_EQ(st.weighted_size, 0.0);
  EXPECT_EQ(st.largest, 0);
  expect_spans(st, false, false, false);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, NoBridgesGivesZeros) {
  // Five particles, none bridged: each is its own component of size 1, and
  // size-1 components are not agglomerates.
  const std::vector<Vec3> pos{{0.1, 0.1, 0.1}, {0.2, 0.2, 0.2}, {0.3, 0.3, 0.3}, {0.4, 0.4, 0.4}, {0.5, 0.5, 0.5}};
  const AgglomerateStats st = analyse_agglomerates(5, {}, pos, {1.0, 1.0, 1.0});
  EXPECT_EQ(st.agglomerates, 0);
  EXPECT_EQ(st.particles_in_agglomerates, 0);
  EXPECT_EQ(st.mean_size, 0.0);
  EXPECT_EQ(st.weighted_size, 0.0);
  EXPECT_EQ(st.largest, 0);
  expect_spans(st, false, false, false);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, IsolatedParticlesAreLeftOut) {
  // Ten particles, one bridge: one agglomerate of 2; the 8 loose particles
  // would pull the mean to 10/9 if they were counted.
  Graph g;
  g.n = 10;
  for (int i = 0; i < 10; ++i) g.positions.push_back({0.4 + 0.01 * i, 0.5, 0.5});
  g.bridges = {bridge(3, 7)};
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.agglomerates, 1);
  EXPECT_EQ(st.particles_in_agglomerates, 2);
  EXPECT_DOUBLE_EQ(st.mean_size, 2.0);
  EXPECT_DOUBLE_EQ(st.weighted_size, 2.0);
  EXPECT_EQ(st.largest, 2);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, ChainsAndTreesOfSizes2_3_5) {
  // 14 particles: a pair {0, 9}; a chain 2-5-11; a tree of 5 (star 4-1, 4-6,
  // 4-12 with 12-13 hanging off); 3, 7, 8, 10 isolated. Bridges given in a
  // scrambled order and with interleaved ids, so the components are not
  // contiguous id ranges.
  Graph g;
  g.n = 14;
  for (int i = 0; i < 14; ++i) g.positions.push_back({0.4 + 0.01 * i, 0.5 + 0.005 * (i % 3), 0.5});
  g.bridges = {bridge(4, 12), bridge(5, 11), bridge(0, 9), bridge(1, 4),
               bridge(12, 13), bridge(2, 5), bridge(4, 6)};
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.agglomerates, 3);
  EXPECT_EQ(st.particles_in_agglomerates, 10);
  EXPECT_DOUBLE_EQ(st.mean_size, 10.0 / 3.0);
  EXPECT_DOUBLE_EQ(st.weighted_size, (4.0 + 9.0 + 25.0) / 10.0);
  EXPECT_EQ(st.largest, 5);
  expect_spans(st, false, false, false);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, MergingBridgeJoinsComponents) {
  // Same graph plus the bridge 9-2: the pair and the chain become one
  // agglomerate of 5 next to the tree of 5. Sizes 5, 5: mean 5, weighted 5.
  Graph g;
  g.n = 14;
  for (int i = 0; i < 14; ++i) g.positions.push_back({0.4 + 0.01 * i, 0.5, 0.5});
  g.bridges = {bridge(4, 12), bridge(5, 11), bridge(0, 9), bridge(1, 4),
               bridge(12, 13), bridge(2, 5), bridge(4, 6), bridge(2, 9)};
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.agglomerates, 2);
  EXPECT_EQ(st.particles_in_agglomerates, 10);
  EXPECT_DOUBLE_EQ(st.mean_size, 5.0);
  EXPECT_DOUBLE_EQ(st.weighted_size, 5.0);
  EXPECT_EQ(st.largest, 5);
}

TEST(Agglomerates, DuplicateAndReversedBridgesChangeNothing) {
  // The x ring of 8, with every bridge listed twice, once as (b, a), in a
  // shuffled order: same single spanning agglomerate of 8.
  const Graph ring = straight_ring(0, 8, {1.0, 2.0, 3.0}, true);
  Graph g = ring;
  for (const BridgePair& b : ring.bridges) g.bridges.push_back(bridge(b.b, b.a));
  std::mt19937 rng(7);
  std::shuffle(g.bridges.begin(), g.bridges.end(), rng);
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.agglomerates, 1);
  EXPECT_EQ(st.largest, 8);
  EXPECT_DOUBLE_EQ(st.weighted_size, 8.0);
  expect_spans(st, true, false, false);
  EXPECT_TRUE(st.domain_limited);
}

// ------------------------------------------------------------ spanning

TEST(Agglomerates, LoopInsideTheBoxDoesNotSpan) {
  // A closed loop is not a wrap: walking it returns to the same image.
  const AgglomerateStats st = analyse(hexagon({1.0, 1.0, 1.0}));
  EXPECT_EQ(st.largest, 6);
  expect_spans(st, false, false, false);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, RingAcrossTheBoxAlongXSpansXOnly) {
  // Non-cubic box so that an axis mix-up would show.
  const AgglomerateStats st = analyse(straight_ring(0, 8, {1.0, 2.0, 3.0}, true));
  EXPECT_EQ(st.agglomerates, 1);
  EXPECT_EQ(st.particles_in_agglomerates, 8);
  EXPECT_EQ(st.largest, 8);
  expect_spans(st, true, false, false);
  EXPECT_TRUE(st.domain_limited);
}

TEST(Agglomerates, RingsAlongYAndZSpanThatAxisOnly) {
  const Vec3 box{1.0, 2.0, 3.0};
  const AgglomerateStats sy = analyse(straight_ring(1, 8, box, true));
  expect_spans(sy, false, true, false);
  EXPECT_TRUE(sy.domain_limited);
  const AgglomerateStats sz = analyse(straight_ring(2, 8, box, true));
  expect_spans(sz, false, false, true);
  EXPECT_TRUE(sz.domain_limited);
}

TEST(Agglomerates, SmallestRingOfThreeSpans) {
  // Three particles L/3 apart: every bond (also the closing one, 2L/3 raw,
  // L/3 minimum image) is shorter than L/2.
  const AgglomerateStats st = analyse(straight_ring(0, 3, {1.0, 1.0, 1.0}, true));
  EXPECT_EQ(st.largest, 3);
  expect_spans(st, true, false, false);
}

TEST(Agglomerates, ChainMissingOneBondDoesNotSpan) {
  // The same 8 particles, one bond left out, for every choice of that bond
  // (the 7 inner ones and the closing one across the face). The particles
  // stay one agglomerate of 8 (through the face bond where it is kept) but
  // there is no loop, so nothing wraps.
  const Vec3 box{1.0, 2.0, 3.0};
  for (int64_t skip = 0; skip < 7; ++skip) {
    const AgglomerateStats st = analyse(straight_ring(0, 8, box, true, skip));
    EXPECT_EQ(st.agglomerates, 1) << "skip " << skip;
    EXPECT_EQ(st.largest, 8) << "skip " << skip;
    expect_spans(st, false, false, false);
    EXPECT_FALSE(st.domain_limited) << "skip " << skip;
  }
  const AgglomerateStats open = analyse(straight_ring(0, 8, box, false));
  EXPECT_EQ(open.largest, 8);
  expect_spans(open, false, false, false);
  EXPECT_FALSE(open.domain_limited);
}

TEST(Agglomerates, CompactClusterAcrossACornerDoesNotSpan) {
  // 8 particles at {0.05, 0.95}^3 in the unit box: a small cube (edge 0.1
  // through the faces) sitting across the corner, so it crosses the x, y
  // and z faces and its raw coordinates touch both sides of every axis. All
  // 28 pairs bridged: many loops, each crossing faces, none wrapping. A
  // "touches both faces" test would flag all three axes here.
  Graph g;
  g.n = 8;
  for (int i = 0; i < 8; ++i) {
    g.positions.push_back({(i & 1) ? 0.95 : 0.05, (i & 2) ? 0.95 : 0.05, (i & 4) ? 0.95 : 0.05});
  }
  for (int a = 0; a < 8; ++a) {
    for (int b = a + 1; b < 8; ++b) g.bridges.push_back(bridge(a, b));
  }
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.agglomerates, 1);
  EXPECT_EQ(st.largest, 8);
  expect_spans(st, false, false, false);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, LoopAcrossOneFaceDoesNotSpan) {
  // A square loop 0-1-3-2-0 with two of its bonds crossing the x face.
  Graph g;
  g.n = 4;
  g.box = {1.0, 2.0, 3.0};
  g.positions = {{0.02, 0.9, 1.5}, {0.98, 0.9, 1.5}, {0.02, 1.0, 1.5}, {0.98, 1.0, 1.5}};
  g.bridges = {bridge(0, 1), bridge(1, 3), bridge(2, 3), bridge(0, 2)};
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.largest, 4);
  expect_spans(st, false, false, false);
  EXPECT_FALSE(st.domain_limited);
}

TEST(Agglomerates, DiagonalWrapSpansTwoAxes) {
  // 10 particles along the x-y diagonal of a box with Ly = 2 Lx; the ring
  // closes through the corner, so walking it moves one box along x and one
  // along y at once.
  Graph g;
  g.n = 10;
  g.box = {1.0, 2.0, 1.0};
  for (int i = 0; i < 10; ++i) g.positions.push_back({(i + 0.5) / 10.0, 2.0 * (i + 0.5) / 10.0, 0.5});
  for (int i = 0; i + 1 < 10; ++i) g.bridges.push_back(bridge(i, i + 1));
  g.bridges.push_back(bridge(0, 9));
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.largest, 10);
  expect_spans(st, true, true, false);
  EXPECT_TRUE(st.domain_limited);
}

TEST(Agglomerates, RingWindingTwiceSpans) {
  // 16 particles stepping L/8 along x, so the ring goes round the box twice
  // before it closes (winding number 2, still a wrap). Particles i and i + 8
  // share x and are told apart by y.
  Graph g;
  g.n = 16;
  for (int i = 0; i < 16; ++i) g.positions.push_back({std::fmod((i + 0.5) / 8.0, 1.0), i < 8 ? 0.5 : 0.52, 0.5});
  for (int i = 0; i + 1 < 16; ++i) g.bridges.push_back(bridge(i, i + 1));
  g.bridges.push_back(bridge(0, 15));
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.largest, 16);
  expect_spans(st, true, false, false);
  EXPECT_TRUE(st.domain_limited);
}

TEST(Agglomerates, SpansDescribeTheLargestDomainLimitedAnyAgglomerate) {
  const Vec3 box{1.0, 1.0, 1.0};
  // A spanning ring of 3 along z next to a non-spanning hexagon of 6: the
  // largest does not span, but the scene is domain-limited.
  {
    Graph g = straight_ring(2, 3, box, true);
    append(g, hexagon(box));
    const AgglomerateStats st = analyse(g);
    EXPECT_EQ(st.agglomerates, 2);
    EXPECT_EQ(st.largest, 6);
    expect_spans(st, false, false, false);
    EXPECT_TRUE(st.domain_limited);
  }
  // A spanning ring of 8 along y next to the hexagon: the largest spans y.
  {
    Graph g = hexagon(box);
    append(g, straight_ring(1, 8, box, true));
    const AgglomerateStats st = analyse(g);
    EXPECT_EQ(st.largest, 8);
    expect_spans(st, false, true, false);
    EXPECT_TRUE(st.domain_limited);
  }
}

TEST(Agglomerates, TieForLargestReportsTheOneWithTheLowestId) {
  // Two agglomerates of 6: the hexagon and a spanning x ring of 6. The
  // documented tie rule picks the one holding the lowest particle id.
  const Vec3 box{1.0, 1.0, 1.0};
  {
    Graph g = hexagon(box);
    append(g, straight_ring(0, 6, box, true));
    const AgglomerateStats st = analyse(g);
    EXPECT_EQ(st.largest, 6);
    expect_spans(st, false, false, false);
    EXPECT_TRUE(st.domain_limited);
  }
  {
    Graph g = straight_ring(0, 6, box, true);
    append(g, hexagon(box));
    const AgglomerateStats st = analyse(g);
    EXPECT_EQ(st.largest, 6);
    expect_spans(st, true, false, false);
    EXPECT_TRUE(st.domain_limited);
  }
}

TEST(Agglomerates, PositionsJustOutsideTheBoxStillWork) {
  // A rounding step can leave a coordinate at -tiny or exactly L. The ring
  // still spans; the corner cube with one particle exactly at L still does not.
  Graph ring = straight_ring(0, 8, {1.0, 1.0, 1.0}, true);
  ring.positions[0].x = -1e-15;
  ring.positions[7].x = 1.0;
  const AgglomerateStats sr = analyse(ring);
  expect_spans(sr, true, false, false);

  Graph g;
  g.n = 4;
  g.positions = {{1.0, 0.5, 0.5}, {0.05, 0.5, 0.5}, {0.95, 0.55, 0.5}, {0.0, 0.55, 0.5}};
  g.bridges = {bridge(0, 1), bridge(1, 3), bridge(2, 3), bridge(0, 2)};
  const AgglomerateStats sc = analyse(g);
  EXPECT_EQ(sc.largest, 4);
  expect_spans(sc, false, false, false);
  EXPECT_FALSE(sc.domain_limited);
}

// ------------------------------------------------------------ large

TEST(Agglomerates, MillionParticleRingAlongX) {
  // 10^6 particles 1 apart along x in a box 10^6 long: a depth-first
  // recursion would overflow the stack here. Closed: spans x; open: nothing.
  const int64_t count = 1'000'000;
  Graph g = straight_ring(0, count, {static_cast<double>(count), 10.0, 10.0}, true);
  const AgglomerateStats st = analyse(g);
  EXPECT_EQ(st.agglomerates, 1);
  EXPECT_EQ(st.particles_in_agglomerates, count);
  EXPECT_EQ(st.largest, count);
  EXPECT_DOUBLE_EQ(st.mean_size, static_cast<double>(count));
  EXPECT_DOUBLE_EQ(st.weighted_size, static_cast<double>(count));
  expect_spans(st, true, false, false);
  EXPECT_TRUE(st.domain_limited);

  g.bridges.pop_back();  // the closing bond
  const AgglomerateStats open = analyse(g);
  EXPECT_EQ(open.largest, count);
  expect_spans(open, false, false, false);
  EXPECT_FALSE(open.domain_limited);
}

TEST(Agglomerates, MillionParticleChainWindingManyTimes) {
  // 10^6 particles stepping 0.3 along x in the unit box: the chain winds
  // 3 * 10^5 times round the box. Open, it has no loop and does not span
  // however far its unwrapped images run; closed (10^6 * 0.3 is a whole
  // number of boxes) it does.
  const int64_t count = 1'000'000;
  Graph g;
  g.n = count;
  for (int64_t i = 0; i < count; ++i) g.positions.push_back({std::fmod(0.3 * static_cast<double>(i), 1.0), 0.5, 0.5});
  for (int64_t i = 0; i + 1 < count; ++i) g.bridges.push_back(bridge(i, i + 1));
  const AgglomerateStats open = analyse(g);
  EXPECT_EQ(open.largest, count);
  expect_spans(open, false, false, false);
  EXPECT_FALSE(open.domain_limited);

  g.bridges.push_back(bridge(0, count - 1));
  const AgglomerateStats closed = analyse(g);
  expect_spans(closed, true, false, false);
  EXPECT_TRUE(closed.domain_limited);
}

// ------------------------------------------------------------ bad input

TEST(Agglomerates, IdsOutOfRangeThrow) {
  const std::vector<Vec3> pos(4, Vec3{0.5, 0.5, 0.5});
  const Vec3 box{1.0, 1.0, 1.0};
  EXPECT_THROW(analyse_agglomerates(4, {bridge(-1, 2)}, pos, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {bridge(1, 4)}, pos, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {bridge(0, 1), bridge(2, 100)}, pos, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {bridge(4, 5)}, pos, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {bridge(1, -7)}, pos, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(0, {bridge(0, 1)}, {}, box), std::invalid_argument);
  // The largest valid ids are fine.
  EXPECT_NO_THROW(analyse_agglomerates(4, {bridge(0, 3)}, pos, box));
}

TEST(Agglomerates, OtherBadInputThrows) {
  const std::vector<Vec3> pos(4, Vec3{0.5, 0.5, 0.5});
  const Vec3 box{1.0, 1.0, 1.0};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(analyse_agglomerates(-1, {}, {}, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {bridge(2, 2)}, pos, box), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(5, {}, pos, box), std::invalid_argument);  // 4 positions for 5
  EXPECT_THROW(analyse_agglomerates(4, {}, pos, {1.0, 0.0, 1.0}), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {}, pos, {1.0, 1.0, -1.0}), std::invalid_argument);
  EXPECT_THROW(analyse_agglomerates(4, {}, pos, {nan, 1.0, 1.0}), std::invalid_argument);
  std::vector<Vec3> bad = pos;
  bad[2].y = nan;
  EXPECT_THROW(analyse_agglomerates(4, {bridge(0, 1)}, bad, box), std::invalid_argument);
  bad = pos;
  bad[1].z = 5.0;  // far outside the box
  EXPECT_THROW(analyse_agglomerates(4, {bridge(0, 1)}, bad, box), std::invalid_argument);
}

}  // namespace

// The window's samples are averaged; a window that holds none (shorter than
// the sample spacing) is represented by the last sample, so that a spanning
// bed is still flagged.
TEST(AgglomerateWindow, AveragesTheWindowOrFallsBackToTheLastSample) {
  const auto sample = [](double t, double mean, double weighted, bool spans) {
    AgglomerateSample a;
    a.time = t;
    a.stats.mean_size = mean;
    a.stats.weighted_size = weighted;
    a.stats.domain_limited = spans;
    return a;
  };
  const std::vector<AgglomerateSample> samples = {sample(0.05, 2.0, 3.0, false), sample(0.10, 4.0, 6.0, false),
                                                  sample(0.15, 6.0, 12.0, true)};
  const AgglomerateWindow w = average_agglomerates(samples, 0.10);
  EXPECT_EQ(w.samples, 2);
  EXPECT_DOUBLE_EQ(w.mean_size, 5.0);
  EXPECT_DOUBLE_EQ(w.weighted_size, 9.0);
  EXPECT_TRUE(w.domain_limited);
  const AgglomerateWindow early = average_agglomerates(samples, 0.06);
  EXPECT_EQ(early.samples, 2);
  EXPECT_DOUBLE_EQ(early.mean_size, 5.0);
  // Window after the last sample: the last one stands for it.
  const AgglomerateWindow none = average_agglomerates(samples, 0.16);
  EXPECT_EQ(none.samples, 1);
  EXPECT_DOUBLE_EQ(none.mean_size, 6.0);
  EXPECT_TRUE(none.domain_limited);
  const AgglomerateWindow empty = average_agglomerates({}, 0.0);
  EXPECT_EQ(empty.samples, 0);
  EXPECT_EQ(empty.mean_size, 0.0);
  EXPECT_FALSE(empty.domain_limited);
}

// largest_spans_width is the spec's test: the largest agglomerate across x
// or z. A vertical span, or one of another agglomerate, sets only
// domain_limited.
TEST(AgglomerateWindow, TheLargestSpanningTheWidthIsToldApartFromAnySpan) {
  const auto sample = [](double t, bool x, bool y, bool z, bool any) {
    AgglomerateSample a;
    a.time = t;
    a.stats.spans[0] = x;
    a.stats.spans[1] = y;
    a.stats.spans[2] = z;
    a.stats.domain_limited = any;
    return a;
  };
  const AgglomerateWindow vertical = average_agglomerates({sample(0.1, false, true, false, true)}, 0.0);
  EXPECT_TRUE(vertical.domain_limited);
  EXPECT_FALSE(vertical.largest_spans_width);
  const AgglomerateWindow other = average_agglomerates({sample(0.1, false, false, false, true)}, 0.0);
  EXPECT_TRUE(other.domain_limited);
  EXPECT_FALSE(other.largest_spans_width);
  for (bool along_x : {true, false}) {
    const AgglomerateWindow width =
        average_agglomerates({sample(0.1, false, false, false, false), sample(0.2, along_x, false, !along_x, true)}, 0.0);
    EXPECT_TRUE(width.largest_spans_width) << along_x;
    EXPECT_TRUE(width.domain_limited);
  }
  // Outside the window it does not count.
  EXPECT_FALSE(average_agglomerates({sample(0.1, true, false, false, true), sample(0.2, false, false, false, false)}, 0.15)
                   .largest_spans_width);
}
