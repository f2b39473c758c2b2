#!/usr/bin/env bash
# Benchmark LAMMPS on the same DEM scene as `wetbed-bench dem` and print one
# JSON line per run. This is an optional comparison: if lmp is missing we
# say so and exit 0.
#
# Scene: fully periodic box 0.008 x 0.032 x 0.008 m, SI units, no gravity,
# monodisperse spheres dp = 1.45e-4 m, rho = 1600 kg/m^3, solid fraction phi,
# N = round(phi * V_box / V_p), random non-overlapping positions, gaussian
# velocities with 0.1 m/s rms per component and zero total momentum.
# The Debian LAMMPS (29 Sep 2021) has no `create_atoms ... overlap`, so the
# positions come from a small awk random-sequential-addition sampler (cell
# grid, periodic minimum image) and are loaded with read_data.
#
# Contact law (pair gran/hooke/history, LAMMPS source pair_gran_hooke_history.cpp):
#   F_n = Kn*delta*n - meff*gamma_n*v_n          meff = mi*mj/(mi+mj) = m/2
#   F_t = -(Kt*xi_t  + meff*gamma_t*v_t), |F_t| <= xmu*|F_n|
# Kn and Kt are plain spring constants (N/m) for the hooke styles; Kt acts on
# the accumulated tangential displacement xi_t. So they are passed as is:
#   Kn = 2.05 N/m, Kt = 0.586 N/m, xmu = 0.5, dampflag = 1.
# LAMMPS's gammas are rates (1/s) that get multiplied by meff, while our
# damping coefficients are in kg/s, hence
#   gamma_n = gamma_t = 3.43e-6 kg/s / (m/2) = 3.43e-6 / 1.277e-9 ~ 2686 1/s.
#
# Velocities: `velocity create` takes a temperature. With gaussian components
# of rms sigma, k_B*T = m*sigma^2, so T = m*sigma^2/k_B (~1.85e12 K here).
set -euo pipefail
# shellcheck source=scripts/bench/peer-decks.sh
source "$(dirname "$0")/peer-decks.sh"

steps=2000 warmup=100 phi=0.05 ranks="1" repeat=1 seed=12345

usage() {
  cat <<USAGE
usage: $0 [--steps N] [--warmup N] [--phi PHI] [--ranks "1 2"] [--repeat K]
  --steps N    timed steps (default $steps)
  --warmup N   untimed steps before the timed run (default $warmup)
  --phi PHI    solid volume fraction (default $phi -> 64150 particles)
  --ranks L    space-separated list of MPI rank counts (default "$ranks")
  --repeat K   runs per rank count; with K > 1 a median line follows (default $repeat)
Prints {"code": "lammps", "ranks", "particles", "steps", "wall_s", "particle_steps_per_s"}
per run, taken from LAMMPS's "Loop time" line of the timed run.
USAGE
}

while [[ $# -gt 0 ]]; do
  case "$1" in
    --steps)  steps=$2;  shift 2 ;;
    --warmup) warmup=$2; shift 2 ;;
    --phi)    phi=$2;    shift 2 ;;
    --ranks)  ranks=$2;  shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

LMP=${LMP:-lmp}
if ! command -v "$LMP" >/dev/null 2>&1; then
  echo "lammps-dem: '$LMP' not found (Debian: apt-get install lammps); skipping the LAMMPS comparison." >&2
  exit 0
fi

# Derived quantities, computed once with awk (double precision).
read -r natoms mass gamma temp < <(awk -v phi="$phi" 'BEGIN {
  pi = atan2(0, -1); dp = 1.45e-4; rho = 1600; sigma = 0.1; kB = 1.380649e-23
  vp = pi / 6 * dp^3; vbox = 0.008 * 0.032 * 0.008
  m = rho * vp
  printf "%d %.10g %.10g %.10g\n", int(phi * vbox / vp + 0.5), m, 3.43e-6 / (m / 2), m * sigma^2 / kB }')

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Random sequential addition: draw a point, accept it if no accepted sphere
# centre lies closer than dp (checked in the 27 surrounding cells of size >= dp).
awk -v n="$natoms" -v seed="$seed" 'BEGIN {
  srand(seed); dp = 1.45e-4; L[0] = 0.008; L[1] = 0.032; L[2] = 0.008
  for (d = 0; d < 3; d++) nc[d] = int(L[d] / dp)
  print "LAMMPS data file: wetbed dem scene\n"; print n " atoms"; print "1 atom types"
  printf "0 %g xlo xhi\n0 %g ylo yhi\n0 %g zlo zhi\n\nAtoms # sphere\n\n", L[0], L[1], L[2]
  for (i = 1; i <= n; i++) {
    for (t = 0; ; t++) {
      if (t == 100000) { print "lammps-dem: could not place particle " i > "/dev/stderr"; exit 1 }
      for (d = 0; d < 3; d++) { p[d] = rand() * L[d]; c[d] = int(p[d] / L[d] * nc[d]) % nc[d] }
      ok = 1
      for (a = -1; a <= 1 && ok; a++) for (b = -1; b <= 1 && ok; b++) for (e = -1; e <= 1 && ok; e++) {
        key = ((c[0] + a + nc[0]) % nc[0]) SUBSEP ((c[1] + b + nc[1]) % nc[1]) SUBSEP ((c[2] + e + nc[2]) % nc[2])
        for (k = 1; k <= cnt[key] && ok; k++) {
          j = id[key, k]; r2 = 0
          for (d = 0; d < 3; d++) { dx = p[d] - x[j, d]; dx -= L[d] * int(2 * dx / L[d]); r2 += dx * dx }
          if (r2 < dp * dp) ok = 0
        }
      }
      if (ok) break
    }
    key = c[0] SUBSEP c[1] SUBSEP c[2]; id[key, ++cnt[key]] = i
    for (d = 0; d < 3; d++) x[i, d] = p[d]
    printf "%d 1 1.45e-4 1600 %.12g %.12g %.12g\n", i, p[0], p[1], p[2]
  } }' > "$work/atoms.data"

{
  echo "# LAMMPS version of the wetbed-bench dem scene (mass $mass kg)"
  lammps_deck atoms.data 3.625e-5 1e-6 "pair_style      gran/hooke/history 2.05 0.586 $gamma $gamma 0.5 1
pair_coeff      * *" "velocity        all create $temp $seed dist gaussian mom yes rot no"
  cat <<IN
thermo          0
run             $warmup
run             $steps
IN
} > "$work/in.dem"

ENGINE=lammps
# shellcheck source=scripts/bench/engine-runs.sh
source "$(dirname "$0")/engine-runs.sh"

export OMP_NUM_THREADS=1
for r in $ranks; do
  launch=$(mpi_launcher "$r")
  walls=()
  for ((k = 0; k < repeat; k++)); do
    # shellcheck disable=SC2086  # $launch is meant to word-split
    if ! (cd "$work" && $launch "$LMP" -nocite -log none -in in.dem > out.txt 2>&1); then
      echo "lammps-dem: lmp failed (ranks=$r), last output:" >&2; tail -n 20 "$work/out.txt" >&2; exit 1
    fi
    report_loop_time "$work/out.txt"
    walls+=("$loop_wall")
  done
  if [[ $repeat -gt 1 ]]; then report_median "${walls[@]}"; fi
done
