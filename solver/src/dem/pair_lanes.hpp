#pragma once
// The pair law over lanes: the active pairs of a run of particles, laid out
// as structure of arrays, evaluated in one loop without branches so that the
// compiler runs it on vector registers (docs/dem-model.md, "Pair lanes").
//
// Why: in a developed wet bed every particle has two to three active pairs,
// and one pair at a time the law is a chain of dependent square roots and
// divisions behind branches the predictor cannot learn (touching or not,
// sticking or sliding), so the pair pass was latency-bound. Over lanes the
// branches become selects and eight pairs share each instruction.
//
// Every lane takes exactly the operations of the scalar law, in the same
// order (the DEM translation unit is compiled with -ffp-contract=off, and
// vector +, -, *, / and sqrt round as the scalar ones do), so the result is
// bitwise that of one pair at a time: the selects only choose which of the
// computed values a lane keeps. The bridge force's exp is evaluated per lane
// by the law itself (the scalar libm call), between two vector loops.
#include <cmath>
#include <cstdint>
#include <vector>

#include "wetbed/core/vec3.hpp"

namespace wetbed::detail {

// One contact pair's constants (equal spheres, Table 1 laws).
struct PairConstants {
  double dp = 0.0;      // diameter, m (contact when the distance is below it)
  double radius = 0.0;  // lever arm and gap scale, m
  double dt = 0.0;      // s
  double kn = 0.0, gamma_n = 0.0;
  double kt = 0.0, gamma_t = 0.0, mu = 0.0;
};

// Lanes of directed pair entries, canonical orientation (a = lower id).
// Inputs are filled by the caller; the kernel overwrites flags and spring
// with the updated history and writes force on a and torque.
struct PairLanes {
  static constexpr int64_t kContact = 1;
  static constexpr int64_t kBridge = 2;

  std::vector<int64_t> entry;  // neighbour entry of the lane
  std::vector<int64_t> flags;
  std::vector<uint8_t> i_is_a;  // the owning particle is a (else b)
  std::vector<double> dx, dy, dz, r2;   // x_b - x_a, minimum image; |d|^2
  std::vector<double> vrx, vry, vrz;    // v_a - v_b, m/s
  std::vector<double> wsx, wsy, wsz;    // w_a + w_b, rad/s (friction)
  std::vector<double> sx, sy, sz;       // tangential spring, m (friction)
  std::vector<double> fx, fy, fz;       // force on a, N
  std::vector<double> tx, ty, tz;       // torque on a and on b, N m (friction)
  std::vector<double> nx, ny, nz;       // unit normal a -> b (wet)
  std::vector<double> gap_h;            // surface gap over radius (wet)
  std::vector<uint8_t> pulls;           // the lane's bridge pulls this step (wet)
  std::vector<double> bridge_force;     // |f_b| of pulling lanes, N (wet)
  // Per particle of the run: one past its last lane.
  std::vector<int32_t> lane_end;

  int64_t capacity() const { return static_cast<int64_t>(entry.size()); }
  void reserve_lanes(int64_t lanes, int64_t particles) {
    if (lanes > capacity()) {
      const size_t n = static_cast<size_t>(lanes);
      for (auto* v : {&entry, &flags}) v->resize(n);
      for (auto* v : {&i_is_a, &pulls}) v->resize(n);
      for (auto* v : {&dx, &dy, &dz, &r2, &vrx, &vry, &vrz, &wsx, &wsy, &wsz, &sx, &sy, &sz, &fx, &fy, &fz, &tx,
                      &ty, &tz, &nx, &ny, &nz, &gap_h, &bridge_force})
        v->resize(n);
    }
    if (particles > static_cast<int64_t>(lane_end.size())) lane_end.resize(static_cast<size_t>(particles));
  }
};

// Contact, friction and the bridge's flags over lanes [0, n). Wet: a
// touching pair forms its bridge (a constant-volume bridge always does), a
// bridge beyond rupture_h ruptures, and the lanes whose bridge pulls get
// gap_h and pulls set for the bridge force. The scalar law this reproduces
// is DemSystem::pair_force (dem_system.hpp) with its contact laws
// (contact_normal_linear.hpp, contact_tangential_coulomb.hpp).
template <bool Friction, bool Wet>
void contact_lanes(PairLanes& L, int64_t n, const PairConstants& c, double rupture_h) {
  const double dp = c.dp, arm = c.radius, dt = c.dt;
  const double kn = c.kn, gamma_n = c.gamma_n, kt = c.kt, gamma_t = c.gamma_t, mu = c.mu;
  const double minus_kt = -kt;
  const bool spring_kept = kt > 0.0;
  double* __restrict fx = L.fx.data();
  double* __restrict fy = L.fy.data();
  double* __restrict fz = L.fz.data();
  double* __restrict tx = L.tx.data();
  double* __restrict ty = L.ty.data();
  double* __restrict tz = L.tz.data();
  double* __restrict sx = L.sx.data();
  double* __restrict sy = L.sy.data();
  double* __restrict sz = L.sz.data();
  double* __restrict nxo = L.nx.data();
  double* __restrict nyo = L.ny.data();
  double* __restrict nzo = L.nz.data();
  double* __restrict gap = L.gap_h.data();
  uint8_t* __restrict pulls = L.pulls.data();
  int64_t* __restrict flags = L.flags.data();
  const double* __restrict dx = L.dx.data();
  const double* __restrict dy = L.dy.data();
  const double* __restrict dz = L.dz.data();
  const double* __restrict r2s = L.r2.data();
  const double* __restrict vrxs = L.vrx.data();
  const double* __restrict vrys = L.vry.data();
  const double* __restrict vrzs = L.vrz.data();
  const double* __restrict wsx = L.wsx.data();
  const double* __restrict wsy = L.wsy.data();
  const double* __restrict wsz = L.wsz.data();
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const double dist = std::sqrt(r2s[k]);
    const bool apart = dist > 0.0;
    // +y for centres at one point (only duplicated input puts them there).
    const double inv = 1.0 / dist;
    const double nx = apart ? dx[k] * inv : 0.0;
    const double ny = apart ? dy[k] * inv : 1.0;
    const double nz = apart ? dz[k] * inv : 0.0;
    const double overlap = dp - dist;
    const bool touching = overlap > 0.0;
    double vrx = vrxs[k], vry = vrys[k], vrz = vrzs[k];
    if constexpr (Friction) {
      // v_rel += arm (w_a + w_b) x n
      vrx = vrx + (wsy[k] * nz - wsz[k] * ny) * arm;
      vry = vry + (wsz[k] * nx - wsx[k] * nz) * arm;
      vrz = vrz + (wsx[k] * ny - wsy[k] * nx) * arm;
    }
    const double vn = vrx * nx + vry * ny + vrz * nz;
    const double repulsion = kn * overlap + gamma_n * vn;
    const double minus_rep = -repulsion;
    double ffx = nx * minus_rep, ffy = ny * minus_rep, ffz = nz * minus_rep;
    if constexpr (Friction) {
      const double vtx = vrx - nx * vn, vty = vry - ny * vn, vtz = vrz - nz * vn;
      // The spring turned into the tangent plane at its length, plus v_t dt.
      const double s0x = sx[k], s0y = sy[k], s0z = sz[k];
      const double len2_old = s0x * s0x + s0y * s0y + s0z * s0z;
      const double along = s0x * nx + s0y * ny + s0z * nz;
      const double px = s0x - nx * along, py = s0y - ny * along, pz = s0z - nz * along;
      const double len2_new = px * px + py * py + pz * pz;
      const double keep = std::sqrt(len2_old / len2_new);
      const bool turned = len2_old > 0.0, rescaled = len2_new > 0.0;
      const double rx = turned ? (rescaled ? px * keep : px) : s0x;
      const double ry = turned ? (rescaled ? py * keep : py) : s0y;
      const double rz = turned ? (rescaled ? pz * keep : pz) : s0z;
      const double spx = rx + vtx * dt, spy = ry + vty * dt, spz = rz + vtz * dt;
      // Coulomb limit on the whole trial force (gran/hooke/history's rescale).
      const double trx = spx * minus_kt - vtx * gamma_t;
      const double try_ = spy * minus_kt - vty * gamma_t;
      const double trz = spz * minus_kt - vtz * gamma_t;
      const double limit = mu * std::fabs(repulsion);
      const double trial2 = trx * trx + try_ * try_ + trz * trz;
      const bool sticks = trial2 <= limit * limit;
      const double scale = limit / std::sqrt(trial2);
      const double back = (scale - 1.0) * gamma_t / kt;
      const bool rewind = !sticks && spring_kept;
      const double nsx = rewind ? spx * scale + vtx * back : spx;
      const double nsy = rewind ? spy * scale + vty * back : spy;
      const double nsz = rewind ? spz * scale + vtz * back : spz;
      const double ftx = sticks ? trx : trx * scale;
      const double fty = sticks ? try_ : try_ * scale;
      const double ftz = sticks ? trz : trz * scale;
      ffx = ffx + ftx;
      ffy = ffy + fty;
      ffz = ffz + ftz;
      // torque = arm n x f_t
      tx[k] = touching ? (ny * ftz - nz * fty) * arm : 0.0;
      ty[k] = touching ? (nz * ftx - nx * ftz) * arm : 0.0;
      tz[k] = touching ? (nx * fty - ny * ftx) * arm : 0.0;
      sx[k] = touching ? nsx : 0.0;
      sy[k] = touching ? nsy : 0.0;
      sz[k] = touching ? nsz : 0.0;
    }
    fx[k] = touching ? ffx : 0.0;
    fy[k] = touching ? ffy : 0.0;
    fz[k] = touching ? ffz : 0.0;
    int64_t f = flags[k];
    f = touching ? (f | PairLanes::kContact | (Wet ? PairLanes::kBridge : 0)) : (f & ~PairLanes::kContact);
    if constexpr (Wet) {
      const double h = -overlap / arm;
      const bool bridged = (f & PairLanes::kBridge) != 0;
      const bool ruptures = bridged && h > rupture_h;
      f = ruptures ? (f & ~PairLanes::kBridge) : f;
      pulls[k] = bridged && !ruptures;
      gap[k] = h;
      nxo[k] = nx;
      nyo[k] = ny;
      nzo[k] = nz;
    }
    flags[k] = f;
  }
}

// The bridge force of the pulling lanes: |f_b| from the law (one lane at a
// time, the law's own scalar code with its exp), then added along n.
template <class Law>
void bridge_lanes(PairLanes& L, int64_t n, const Law& law, double pi_r_gamma) {
  const uint8_t* pulls = L.pulls.data();
  const double* gap = L.gap_h.data();
  double* magnitude = L.bridge_force.data();
  for (int64_t k = 0; k < n; ++k)
    magnitude[k] = pulls[k] ? pi_r_gamma * law.force_over_pi_r_gamma(gap[k]) : 0.0;
  double* __restrict fx = L.fx.data();
  double* __restrict fy = L.fy.data();
  double* __restrict fz = L.fz.data();
  const double* __restrict nx = L.nx.data();
  const double* __restrict ny = L.ny.data();
  const double* __restrict nz = L.nz.data();
#pragma omp simd
  for (int64_t k = 0; k < n; ++k) {
    const bool pull = pulls[k] != 0;
    const double b = magnitude[k];
    fx[k] = pull ? fx[k] + nx[k] * b : fx[k];
    fy[k] = pull ? fy[k] + ny[k] * b : fy[k];
    fz[k] = pull ? fz[k] + nz[k] * b : fz[k];
  }
}

}  // namespace wetbed::detail
