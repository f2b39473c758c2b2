#include "wetbed/scene/presets.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>

#include "wetbed/core/errors.hpp"

namespace wetbed {

namespace {
uint64_t splitmix64(uint64_t& x) {
  uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
}  // namespace

Random::Random(uint64_t seed) {
  for (auto& s : s_) s = splitmix64(seed);
}

uint64_t Random::next() {
  const uint64_t result = rotl(s_[1] * 5, 7) * 9;
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

double Random::uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

double Random::normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u1 = uniform();
  while (u1 <= 0.0) u1 = uniform();
  const double u2 = uniform();
  const double r = std::sqrt(-2.0 * std::log(u1));
  spare_ = r * std::sin(2.0 * std::numbers::pi * u2);
  has_spare_ = true;
  return r * std::cos(2.0 * std::numbers::pi * u2);
}

int64_t particle_count_for(double phi, const Vec3& box, double dp) {
  const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
  return std::llround(phi * box.x * box.y * box.z / vp);
}

std::vector<Vec3> random_positions(int64_t n, const Vec3& box, double dp, Random& rng) {
  // Cells of at least dp: an overlap can only be with the 27 surrounding cells.
  int nc[3];
  for (int k = 0; k < 3; ++k) nc[k] = std::max(1, static_cast<int>(std::floor(box[k] / dp)));
  const int64_t ncells = int64_t{nc[0]} * nc[1] * nc[2];
  std::vector<std::vector<int32_t>> cells(static_cast<size_t>(ncells));
  std::vector<Vec3> pos;
  pos.reserve(static_cast<size_t>(n));
  const double dp2 = dp * dp;
  const auto cell_of = [&](const Vec3& p, int c[3]) {
    for (int k = 0; k < 3; ++k) c[k] = std::min(nc[k] - 1, static_cast<int>(p[k] / box[k] * nc[k]));
  };
  const int64_t max_attempts = 2000 * n + 100000;
  int64_t attempts = 0;
  while (static_cast<int64_t>(pos.size()) < n) {
    if (++attempts > max_attempts) {
      std::ostringstream o;
      o << "could not place " << n << " particles without overlap in the box (placed " << pos.size()
        << "); random insertion reaches about phi = 0.3 (scenes above phi = 0.25 start from a lattice)";
      throw SceneError(o.str());
    }
    const Vec3 p{rng.uniform() * box.x, rng.uniform() * box.y, rng.uniform() * box.z};
    int c[3];
    cell_of(p, c);
    bool ok = true;
    for (int dz = -1; dz <= 1 && ok; ++dz)
      for (int dy = -1; dy <= 1 && ok; ++dy)
        for (int dx = -1; dx <= 1 && ok; ++dx) {
          const int cx = (c[0] + dx + nc[0]) % nc[0], cy = (c[1] + dy + nc[1]) % nc[1],
                    cz = (c[2] + dz + nc[2]) % nc[2];
          for (int32_t q : cells[static_cast<size_t>((int64_t{cz} * nc[1] + cy) * nc[0] + cx)]) {
            Vec3 d = pos[static_cast<size_t>(q)] - p;
            for (int k = 0; k < 3; ++k) d[k] -= box[k] * std::nearbyint(d[k] / box[k]);
            if (norm2(d) < dp2) {
              ok = false;
              break;
            }
          }
        }
    if (!ok) continue;
    cells[static_cast<size_t>((int64_t{c[2]} * nc[1] + c[1]) * nc[0] + c[0])].push_back(
        static_cast<int32_t>(pos.size()));
    pos.push_back(p);
  }
  return pos;
}

namespace {

// Sites of a lattice with `basis` points per unit cell (fractional
// coordinates), m[k] unit cells along each axis, commensurate with the box.
struct Lattice {
  int m[3];
  std::vector<Vec3> basis;
  int64_t sites() const { return int64_t{m[0]} * m[1] * m[2] * static_cast<int64_t>(basis.size()); }
  // Smallest distance between two sites.
  double nearest(const Vec3& box) const {
    double d = INFINITY;
    const Vec3 b{box.x / m[0], box.y / m[1], box.z / m[2]};
    for (int k = 0; k < 3; ++k) d = std::min(d, b[k]);  // the same basis point one cell over
    for (size_t p = 0; p < basis.size(); ++p)
      for (size_t q = p + 1; q < basis.size(); ++q) {
        Vec3 o = basis[p] - basis[q];
        for (int k = 0; k < 3; ++k) o[k] = std::abs(o[k]) > 0.5 ? 1.0 - std::abs(o[k]) : std::abs(o[k]);
        d = std::min(d, norm(Vec3{o.x * b.x, o.y * b.y, o.z * b.z}));
      }
    return d;
  }
};

// The fewest unit cells (per axis about box / spacing) holding n sites.
Lattice fit_lattice(int64_t n, const Vec3& box, std::vector<Vec3> basis) {
  Lattice l;
  l.basis = std::move(basis);
  const double per_cell = static_cast<double>(l.basis.size());
  const double a0 = std::cbrt(box.x * box.y * box.z * per_cell / static_cast<double>(n));
  for (int k = 0; k < 3; ++k) l.m[k] = std::max(1, static_cast<int>(std::floor(box[k] / a0)));
  while (l.sites() < n) {
    int k = 0;  // add a layer along the axis with the widest spacing
    for (int q = 1; q < 3; ++q)
      if (box[q] / l.m[q] > box[k] / l.m[k]) k = q;
    ++l.m[k];
  }
  return l;
}

}  // namespace

std::vector<Vec3> jittered_lattice(int64_t n, const Vec3& box, double dp, Random& rng) {
  // Simple cubic sites when they are far enough apart, face-centred cubic
  // otherwise (it reaches phi 0.74); a random subset of sites stays empty.
  // Each particle moves by at most half the free gap, so none overlap.
  Lattice lat = fit_lattice(n, box, {Vec3{0.5, 0.5, 0.5}});
  if (lat.nearest(box) < dp * 1.001)
    lat = fit_lattice(n, box, {Vec3{0.25, 0.25, 0.25}, Vec3{0.75, 0.75, 0.25}, Vec3{0.75, 0.25, 0.75},
                               Vec3{0.25, 0.75, 0.75}});
  const double spacing = lat.nearest(box);
  if (spacing < dp) {
    std::ostringstream o;
    const double phi = static_cast<double>(n) * std::numbers::pi / 6.0 * dp * dp * dp / (box.x * box.y * box.z);
    o << "cannot place " << n << " particles (phi = " << phi << ") on a lattice in the box: the closest sites are "
      << spacing << " m apart, below dp; phi is too high for the box (an FCC lattice reaches about 0.7 in large "
      << "boxes)";
    throw SceneError(o.str());
  }
  const int64_t sites = lat.sites();
  std::vector<int64_t> order(static_cast<size_t>(sites));
  for (int64_t s = 0; s < sites; ++s) order[static_cast<size_t>(s)] = s;
  for (int64_t s = sites - 1; s > 0; --s) {  // Fisher-Yates with our own generator
    const auto r = static_cast<int64_t>(rng.next() % static_cast<uint64_t>(s + 1));
    std::swap(order[static_cast<size_t>(s)], order[static_cast<size_t>(r)]);
  }
  std::sort(order.begin(), order.begin() + n);
  const double jitter = 0.5 * (spacing - dp) * 0.999;
  const int64_t nb = static_cast<int64_t>(lat.basis.size());
  std::vector<Vec3> pos(static_cast<size_t>(n));
  for (int64_t q = 0; q < n; ++q) {
    const int64_t s = order[static_cast<size_t>(q)];
    const int64_t cellno = s / nb;
    const Vec3& f = lat.basis[static_cast<size_t>(s % nb)];
    const int64_t idx[3] = {cellno % lat.m[0], (cellno / lat.m[0]) % lat.m[1], cellno / (int64_t{lat.m[0]} * lat.m[1])};
    Vec3 p;
    for (int k = 0; k < 3; ++k) {
      const double centre = (static_cast<double>(idx[k]) + f[k]) * box[k] / lat.m[k];
      p[k] = centre + jitter / std::sqrt(3.0) * (2.0 * rng.uniform() - 1.0);
    }
    pos[static_cast<size_t>(q)] = p;
  }
  return pos;
}

std::vector<Vec3> random_velocities(int64_t n, double rms, Random& rng) {
  std::vector<Vec3> v(static_cast<size_t>(n));
  Vec3 mean;
  for (auto& x : v) {
    x = {rng.normal() * rms, rng.normal() * rms, rng.normal() * rms};
    mean += x;
  }
  if (n > 0) mean *= 1.0 / static_cast<double>(n);
  for (auto& x : v) x -= mean;
  return v;
}

ParticleInit initial_state(const Scene& sc) {
  ParticleInit init;
  const Vec3 box{sc.real("Lx"), sc.real("Ly"), sc.real("Lz")};
  const double dp = sc.real("dp");
  switch (sc.preset) {
    case Preset::BinaryCollision: {
      // Pair along x around the box centre, surfaces initial_gap apart; the
      // relative velocity of 0 w.r.t. 1 is (+normal_speed, +tangential_speed, 0).
      const double gap = sc.real("initial_gap_over_dp") * dp;
      const Vec3 c = box * 0.5;
      const double half = 0.5 * (dp + gap);
      init.position = {c - Vec3{half, 0, 0}, c + Vec3{half, 0, 0}};
      const double vn = 0.5 * sc.real("normal_speed"), vt = 0.5 * sc.real("tangential_speed");
      init.velocity = {Vec3{vn, vt, 0}, Vec3{-vn, -vt, 0}};
      init.angular_velocity = {sc.vec("spin_a"), sc.vec("spin_b")};
      break;
    }
    case Preset::Sedimentation: {
      init.position = {box * 0.5};
      init.velocity = {Vec3{}};
      break;
    }
    case Preset::Fluidized: {
      // Nearly homogeneous, non-overlapping, at rest (docs/model.md section 3).
      Random rng(static_cast<uint64_t>(sc.integer("seed")));
      const double phi = sc.real("phi");
      const int64_t n = particle_count_for(phi, box, dp);
      init.position = phi <= 0.25 ? random_positions(n, box, dp, rng) : jittered_lattice(n, box, dp, rng);
      init.velocity.assign(static_cast<size_t>(n), Vec3{});
      break;
    }
    case Preset::HomogeneousCooling: {
      Random rng(static_cast<uint64_t>(sc.integer("seed")));
      const double phi = sc.real("phi");
      const int64_t n = particle_count_for(phi, box, dp);
      // As the fluidized preset: random insertion jams near phi 0.3, so
      // denser granular gases start from a jittered lattice.
      init.position = phi <= 0.25 ? random_positions(n, box, dp, rng) : jittered_lattice(n, box, dp, rng);
      init.velocity = random_velocities(n, sc.real("rms_velocity"), rng);
      break;
    }
  }
  return init;
}

}  // namespace wetbed
