#!/usr/bin/env bash
# Benchmark LIGGGHTS 3.8 (Debian package `liggghts`) on the particles of a wet
# wetbed result and print one JSON line per run. This is an optional
# comparison: if liggghts (or /usr/bin/python3 with h5py, needed to read the
# result) is missing we say so and exit 0.
#
# Particles: /final/position, /final/velocity and /final/angular_velocity of
# the result file (N x 3, particle id order), written to a LIGGGHTS data file
# (atom_style granular: id type diameter density x y z; Velocities: v, omega).
# Positions are wrapped into the box. Everything else comes from the scene the
# result was run with (/summary attribute scene_toml, defaults filled in):
# box Lx x Ly x Lz (periodic in x, y, z), dp, rho_p, kn, kt, gamma_n, gamma_t,
# mu_pp, dt_p, neighbor_skin_over_dp, Bo, g, Lambda, theta. No gas and no
# gravity: this times the DEM part only (the fluidized scene's weight is
# carried by the gas, which LIGGGHTS does not have).
#
# Contact law: `model hooke/stiffness`, not `model hooke`. Plain hooke derives
# k_n, k_t and the damping from Young's modulus, Poisson's ratio and a
# restitution coefficient (and k_t is tied to k_n, = k_n or 2/7 k_n), so it
# cannot take Table 1's two independent spring constants. hooke/stiffness
# reads them as given (fix property/global kn / kt, peratomtypepair, N/m):
#   F_n = kn*delta - gamma_n*v_n,   F_t = -kt*xi_t - gamma_t*v_t (|F_t| <= mu |F_n|)
#   kn = 2.05 N/m, kt = 0.586 N/m, mu = 0.5 (coefficientFriction).
# Damping: by default hooke/stiffness multiplies gamman/gammat by the effective
# mass (a rate in 1/s, as in LAMMPS). With `absolute_damping on` it reads
# gamman_abs / gammat_abs in kg/s and uses them as they are, which is wetbed's
# convention, so gamma_n = gamma_t = 3.43e-6 kg/s are passed unchanged (the
# per-mass alternative would be 3.43e-6 / (m/2) = 2686 1/s, the same force for
# equal spheres). limitForce off (wetbed does not clip F_n at zero), tangential
# damping on. The friction cap sees the contact force alone (damping included),
# never the bridge: easo's `tangential_reduce` keeps its default, off.
#
# Bridges: `cohesion easo/capillary/viscous`. Its capillary force is the Soulie
# form of the Mikami regression, for equal spheres exactly wetbed's
#   |F| = pi r gamma (exp(A h + B) + C),  h = gap / r,  V = V_b / r^3,
# with the "public" coefficients (-0.148, -0.0082, 0.0018), and the Lian rupture
# gap (1 + theta/2) V_b^(1/3); bridges form on contact and break at rupture.
# Surface tension from the scene's Bond number: gamma = Bo dp^2 rho_p g / 6
# (5.50e-4 N/m for Bo 10). Liquid volume: easo keeps a per-particle liquid
# content c (fix property/global surfaceLiquidContentInitial, the default of
# the per-atom transport equation it creates) and gives a bridge between equal
# spheres V_b = c V_p (1 - sqrt(3)/2), recomputed from the current contents.
# Its doc says c is in % of the solid volume, but the 3.8 code uses it as a
# plain fraction (a two-particle run breaks at 2.14e-5 m = V_b^(1/3) with
# c = 0.0455): so c = Lambda / (1 - sqrt(3)/2) = 0.04553 for Lambda = 0.0061.
# With the same c on every particle the rupture transfer (which equalises the
# two contents) moves nothing, so every bridge keeps V_b = Lambda V_p, as
# wetbed's constant bridge volume (liquid_model clbv) does.
# Viscous term: fluidViscosity = 0 Pa s (LIGGGHTS accepts it), so the
# lubrication force is exactly zero; wetbed has no viscous bridge force.
# minSeparationDistanceRatio (only used by that term) = 0.01.
# Range: the pair list and the bridge evaluation reach (r_i + r_j) times
# maxSeparationDistanceRatio (+ skin for the list), so it is set to
# 1 + 1.02 * rupture_gap / dp (1.150 here): bridges break at the Lian gap,
# not at the cut-off. Skin = neighbor_skin_over_dp * dp (3.625e-5 m).
#
# Differences from wetbed that remain:
# - Mikami coefficients: LIGGGHTS has the "public" ones only; a scene with
#   mikami_coefficients = "study" (the default) has a 3.4 % stronger bridge at
#   contact for Lambda 0.0061.
# - Initial bridges: a data file cannot carry contact history, so only pairs
#   that overlap get a bridge; pairs that were bridged at a gap in the wetbed
#   result start without one (the warm-up re-forms bridges on contact).
# - Tangential spring: LIGGGHTS projects it onto the tangent plane (wetbed
#   rotates it keeping its length), slides when the spring alone exceeds the
#   Coulomb limit and then drops the damping term (wetbed: LAMMPS's slider,
#   docs/dem-model.md), and takes the lever arm at dist/2 (wetbed: dp/2).
# - LIGGGHTS lists every pair out to dp * maxSeparationDistanceRatio + skin;
#   wetbed lists unbridged pairs only out to dp + skin.
# - This model combination is not in the Debian build's contact-model
#   whitelist, so LIGGGHTS warns that it runs the generic (unoptimised)
#   template code, "increasing runtime by up to 20%".
# - theta != 0 is refused: easo combines contact angles as 0.5 * t_i * t_j
#   (its doc says 0.5 * (t_i + t_j)); only theta = 0 maps without doubt.
# shellcheck disable=SC2154  # the scene values are assigned by the sourced params.sh
set -euo pipefail
# shellcheck source=scripts/bench/peer-decks.sh
source "$(dirname "$0")/peer-decks.sh"

result="" steps=2000 warmup=500 ranks="2" repeat=1 check=0

usage() {
  cat <<USAGE
usage: $0 --result FILE [--steps N] [--warmup N] [--ranks "1 2"] [--repeat K] [--check]
  --result FILE  wetbed result (HDF5) of a wet scene; its /final particles are used
  --steps N      timed steps (default $steps)
  --warmup N     untimed steps before the timed run (default $warmup)
  --ranks L      space-separated list of MPI rank counts (default "$ranks")
  --repeat K     runs per rank count; with K > 1 a median line follows (default $repeat)
  --check        one extra untimed run first (first rank count) that counts LIGGGHTS's
                 contacts and liquid bridges after the warm-up and after the timed steps
                 and prints them beside the result's final counts
Prints {"code": "liggghts", "ranks", "particles", "steps", "wall_s", "particle_steps_per_s"}
per run, taken from LIGGGHTS's "Loop time" line of the timed run.
USAGE
}

while [[ $# -gt 0 ]]; do
  case "$1" in
    --result) result=$2; shift 2 ;;
    --steps)  steps=$2;  shift 2 ;;
    --warmup) warmup=$2; shift 2 ;;
    --ranks)  ranks=$2;  shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    --check)  check=1;   shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

if [[ -z $result ]]; then echo "liggghts-wet: --result FILE is required" >&2; usage >&2; exit 2; fi
if [[ ! -r $result ]]; then echo "liggghts-wet: cannot read $result" >&2; exit 2; fi
result=$(cd "$(dirname "$result")" && pwd)/$(basename "$result")

LIGGGHTS=${LIGGGHTS:-liggghts}
if ! command -v "$LIGGGHTS" >/dev/null 2>&1; then
  echo "liggghts-wet: '$LIGGGHTS' not found (Debian: apt-get install liggghts); skipping the LIGGGHTS comparison." >&2
  exit 0
fi
PY=/usr/bin/python3
if ! "$PY" -c 'import h5py' >/dev/null 2>&1; then
  echo "liggghts-wet: $PY with h5py not found (Debian: apt-get install python3-h5py); skipping the LIGGGHTS comparison." >&2
  exit 0
fi

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Read the result: write the data file and the derived parameters (as shell
# assignments), refuse what cannot be mapped, warn about what maps loosely.
"$PY" - "$result" "$work" > "$work/params.sh" <<'PY'
import math, sys, tomllib
import h5py
import numpy as np

path, work = sys.argv[1], sys.argv[2]
def fail(msg):
    sys.stderr.write("liggghts-wet: %s: %s\n" % (path, msg)); sys.exit(1)
def warn(msg):
    sys.stderr.write("liggghts-wet: note: %s\n" % msg)

with h5py.File(path, "r") as f:
    if "summary" not in f or "scene_toml" not in f["summary"].attrs:
        fail("no /summary attribute scene_toml (not a wetbed result?)")
    raw = f["summary"].attrs["scene_toml"]
    sc = tomllib.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
    try:
        x = np.asarray(f["final/position"], dtype=float)
        v = np.asarray(f["final/velocity"], dtype=float)
        w = np.asarray(f["final/angular_velocity"], dtype=float)
    except KeyError as e:
        fail("missing dataset %s" % e)
    ts = f.get("timeseries")
    last = lambda k: int(ts[k][-1]) if ts is not None and k in ts and len(ts[k]) else -1
    bridges_final, contacts_final = last("bridges"), last("contacts")

n = x.shape[0]
if x.shape != (n, 3) or v.shape != (n, 3) or w.shape != (n, 3) or n == 0:
    fail("/final/position, velocity, angular_velocity must be N x 3 (got %s %s %s)" % (x.shape, v.shape, w.shape))
get = lambda k: float(sc[k])
L = [get("Lx"), get("Ly"), get("Lz")]
dp, rho, Bo, Lam, theta = get("dp"), get("rho_p"), get("Bo"), get("Lambda"), get("theta")
if Bo <= 0 or Lam <= 0:
    fail("dry scene (Bo = %g, Lambda = %g): this benchmark needs a wet result" % (Bo, Lam))
if theta != 0:
    fail("theta = %g: easo/capillary/viscous combines contact angles as 0.5*t_i*t_j; only theta = 0 is mapped" % theta)
if not sc.get("bridges", True):
    fail("scene has bridges = false")
if sc.get("liquid_model", "clbv") != "clbv":
    warn("liquid_model = %s; LIGGGHTS gets a uniform liquid content giving V_b = Lambda V_p (clbv)" % sc["liquid_model"])
if sc.get("bridge_law", "mikami") != "mikami":
    warn("bridge_law = %s; easo/capillary/viscous is the Mikami (Soulie) law" % sc["bridge_law"])
if sc.get("mikami_coefficients", "study") != "public":
    warn("mikami_coefficients = %s; LIGGGHTS uses the public ones (-0.148, -0.0082, 0.0018)"
         % sc.get("mikami_coefficients", "study"))

vp = math.pi / 6 * dp**3
gamma_s = Bo * dp**2 * rho * get("g") / 6           # Bo = 6 gamma / (dp^2 rho_p g)
share = 1 - math.sqrt(3) / 2                          # easo: V_b = c V_p (1 - sqrt(1 - r^2/(2r)^2))
content = Lam / share
rupture = math.cbrt(Lam * vp)                          # Lian, theta = 0
maxsep = 1 + 1.02 * rupture / dp
skin = float(sc.get("neighbor_skin_over_dp", 0.25)) * dp
mu = get("mu_pp") if sc.get("friction", True) else 0.0

xw = np.mod(x, L)
xw[xw >= L] = 0.0                                      # mod can round up to L
with open(work + "/atoms.data", "w") as out:
    out.write("LIGGGHTS data file: particles of %s\n\n%d atoms\n1 atom types\n" % (path, n))
    for d, lo in zip(L, "xyz"):
        out.write("0 %.17g %slo %shi\n" % (d, lo, lo))
    out.write("\nAtoms\n\n")
    for i in range(n):
        out.write("%d 1 %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, dp, rho, *xw[i]))
    out.write("\nVelocities\n\n")
    for i in range(n):
        out.write("%d %.17g %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, *v[i], *w[i]))

for k, val in [("natoms", n), ("Lx", L[0]), ("Ly", L[1]), ("Lz", L[2]), ("dp", dp),
               ("kn", get("kn")), ("kt", get("kt")), ("gamma_n", get("gamma_n")), ("gamma_t", get("gamma_t")),
               ("mu", mu), ("dt", get("dt_p")), ("skin", skin), ("sigma", gamma_s),
               ("content", content), ("rupture", rupture), ("maxsep", maxsep),
               ("bridges_final", bridges_final), ("contacts_final", contacts_final)]:
    print("%s=%.10g" % (k, val) if isinstance(val, float) else "%s=%d" % (k, val))
PY
# shellcheck disable=SC1091
source "$work/params.sh"

write_input() {  # $1 = 1 to add the contact/bridge count dump
  echo "# LIGGGHTS version of a wetbed wet bed: $natoms particles from $result"
  liggghts_deck atoms.data "$skin" "$dt" "$kn" "$kt" "$gamma_n" "$gamma_t" "$mu" \
    "hooke/stiffness tangential history cohesion easo/capillary/viscous absolute_damping on tangential_damping on limitForce off" \
    "fix m6  all property/global surfaceTension scalar $sigma
fix m7  all property/global contactAngle peratomtype 0
fix m8  all property/global fluidViscosity scalar 0
fix m9  all property/global minSeparationDistanceRatio scalar 0.01
fix m10 all property/global maxSeparationDistanceRatio scalar $maxsep
fix m11 all property/global surfaceLiquidContentInitial scalar $content"
  echo "thermo          0"
  # pair/gran/local lists the pairs that got a force this step: overlapping
  # contacts (each also bridged here) and bridges at a positive gap. LIGGGHTS
  # wants it defined before the first run.
  [[ $1 == 1 ]] && echo "compute         pgl all pair/gran/local pos id"
  echo "run             $warmup"
  # Step 0 of the timed run and its last step get a frame.
  [[ $1 == 1 ]] && printf '%s\n' "reset_timestep  0" \
    "dump            pairs all local $steps pairs.txt c_pgl[1] c_pgl[2] c_pgl[3] c_pgl[4] c_pgl[5] c_pgl[6]"
  echo "run             $steps"
}
write_input 0 > "$work/in.wet"
write_input 1 > "$work/in.check"

ENGINE=liggghts-wet
# shellcheck source=scripts/bench/engine-runs.sh
source "$(dirname "$0")/engine-runs.sh"

run_liggghts() {  # $1 = ranks, $2 = input file
  local launch
  launch=$(mpi_launcher "$1")
  # shellcheck disable=SC2086  # $launch is meant to word-split
  if ! (cd "$work" && $launch "$LIGGGHTS" -in "$2" -log none > out.txt 2>&1); then
    echo "liggghts-wet: liggghts failed (ranks=$1), last output:" >&2; tail -n 20 "$work/out.txt" >&2; exit 1
  fi
}

export OMP_NUM_THREADS=1
if [[ $check == 1 ]]; then
  r=${ranks%% *}
  run_liggghts "$r" in.check
  # Each dump frame: count entries, and those at a positive gap (minimum image).
  awk -v Lx="$Lx" -v Ly="$Ly" -v Lz="$Lz" -v dp="$dp" -v n="$natoms" -v w="$warmup" \
      -v bf="$bridges_final" -v cf="$contacts_final" -v rc="$rupture" '
    function mi(d, L) { d -= L * int(2 * d / L); return d }
    /^ITEM: TIMESTEP/ { getline; k++; step[k] = $1; next }
    /^ITEM:/ { next }
    NF == 6 { dx = mi($4 - $1, Lx); dy = mi($5 - $2, Ly); dz = mi($6 - $3, Lz)
              gap = sqrt(dx * dx + dy * dy + dz * dz) - dp
              if (gap <= 0) c[k]++; else { b[k]++; if (gap > gmax[k]) gmax[k] = gap } }
    END { for (i = 1; i <= k; i++)
      printf "{\"code\": \"liggghts\", \"check\": \"%s\", \"step\": %d, \"particles\": %d, \"contacts\": %d, \"bridges\": %d, \"bridges_at_gap\": %d, \"max_bridge_gap_m\": %.4g, \"rupture_gap_m\": %.4g, \"wetbed_contacts_final\": %d, \"wetbed_bridges_final\": %d}\n",
        (step[i] == 0) ? "after warm-up" : "after timed steps", w + step[i], n, c[i], c[i] + b[i], b[i], gmax[i], rc, cf, bf }' \
    "$work/pairs.txt"
fi

for r in $ranks; do
  walls=()
  for ((k = 0; k < repeat; k++)); do
    run_liggghts "$r" in.wet
    ENGINE=liggghts report_loop_time "$work/out.txt"
    walls+=("$loop_wall")
  done
  if [[ $repeat -gt 1 ]]; then ENGINE=liggghts report_median "${walls[@]}"; fi
done
