#!/usr/bin/env bash
# Homogeneous cooling of the dry granular gas in wetbed, LAMMPS and (when
# installed) LIGGGHTS, from the same start, and the ratio of the energies
# they keep: docs/verification.md's granular-gas case. If lmp is missing we say
# so and exit 0 (an optional comparison, as lammps-dem.sh).
#
# Scene (the `homogeneous-cooling` preset): a periodic box, no gravity, Table 1
# particles and contacts (dp 1.45e-4 m, rho 1600 kg/m^3, kn 2.05 N/m,
# kt 0.586 N/m, gamma_n = gamma_t = 3.43e-6 kg/s, mu 0.5), solid fraction phi,
# Gaussian velocities of rms 0.1 m/s per component, dt 1e-6 s, t_end 20 ms;
# with friction (mu 0.5) and without (wetbed: friction = false; the other
# engines: mu = 0, which keeps their tangential force at zero).
#
# Same start: wetbed runs the scene for one step (t_end = dt) and its /final
# positions, velocities and spins become the other engines' data file; they
# then run the remaining steps. wetbed's first step moves the particles by
# v dt and leaves velocities as they were (the random start has no overlaps,
# so almost no pair touches in it); a common start removes the start's share
# of the sampling noise from the difference. Contact history of the few pairs
# that touch in step 1 is not carried (a data file cannot hold it).
#
# Reported per run: translational KE(t_end)/KE(0) (`ke_ratio`), the same with
# the rotational energy added (`total_ratio`) and rotational over
# translational energy at t_end (`rot_over_trans`); then per engine and
# friction setting the mean over seeds, its difference from wetbed's and
# whether it lies within --tolerance (relative). Exit 1 if any lies outside.
#
# LAMMPS: pair gran/hooke/history Kn Kt gamma_n gamma_t xmu 1 (dampflag 1),
# whose gammas are rates (1/s) multiplied by meff = m/2, so gamma = 3.43e-6 kg/s
# / (m/2); its spring is projected onto the tangent plane (wetbed rotates it
# keeping its length) and its lever arm is the radius (as wetbed's since 2026-12-22).
# LIGGGHTS 3.8: model hooke/stiffness, tangential history, absolute_damping on
# (gammas in kg/s as given), limitForce off, as liggghts-wet.sh; lever arm
# dist/2. lammps-granular (optional, not in the default --engines): LAMMPS's
# newer pair granular, hooke with velocity damping and linear_history, which
# has gran/hooke/history's rescale, keeps the spring's length as it rotates
# (as wetbed) and takes the torque at dist/2 but the contact velocity at the
# radius. Energies: compute ke (sum of m v^2 / 2, no degrees-of-freedom
# correction) and compute erotate/sphere, printed at the first and last step.
set -euo pipefail
# shellcheck source=scripts/bench/peer-decks.sh
source "$(dirname "$0")/peer-decks.sh"

here=$(cd "$(dirname "$0")" && pwd)
worker=${WETBED_WORKER:-$here/../../build/bin/wetbed-worker}
box="0.008 0.032 0.008" phi=0.05 seeds="1" t_end=0.02 threads=2 engines="lammps liggghts"
frictions="on off" tolerance=0.01

usage() {
  cat <<USAGE
usage: $0 [--worker PATH] [--box "LX LY LZ"] [--phi PHI] [--seeds "1 2"] [--t-end S]
          [--threads N] [--engines "lammps liggghts"] [--friction "on off"] [--tolerance REL]
  --worker PATH   wetbed-worker to run (default build/bin/wetbed-worker, or \$WETBED_WORKER)
  --box L         box in metres (default "$box": Table 1's, 64,150 particles at phi 0.05)
  --phi PHI       solid volume fraction (default $phi)
  --seeds L       wetbed seeds of the random start, one run per seed and engine (default "$seeds")
  --t-end S       simulated time (default $t_end s)
  --threads N     wetbed threads (default $threads; the other engines run one MPI rank)
  --engines L     peer engines to run, of lammps, liggghts and lammps-granular (default
                  "$engines"; a missing liggghts is skipped with a message)
  --friction L    on, off or both (default "$frictions")
  --tolerance R   allowed relative difference of the mean ke_ratio (default $tolerance)
Prints one JSON line per run ({"code", "friction", "seed", "particles", "steps", "ke_ratio",
"total_ratio", "rot_over_trans", "wall_s"}), then one per peer engine and friction setting
({"compare", "friction", "seeds", "wetbed_ke_ratio", "engine_ke_ratio", "rel_diff", "within"}).
USAGE
}

while [[ $# -gt 0 ]]; do
  case "$1" in
    --worker)    worker=$2;    shift 2 ;;
    --box)       box=$2;       shift 2 ;;
    --phi)       phi=$2;       shift 2 ;;
    --seeds)     seeds=$2;     shift 2 ;;
    --t-end)     t_end=$2;     shift 2 ;;
    --threads)   threads=$2;   shift 2 ;;
    --engines)   engines=$2;   shift 2 ;;
    --friction)  frictions=$2; shift 2 ;;
    --tolerance) tolerance=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

LMP=${LMP:-lmp}
LIGGGHTS=${LIGGGHTS:-liggghts}
PY=/usr/bin/python3
if ! command -v "$LMP" >/dev/null 2>&1; then
  echo "lammps-cooling: '$LMP' not found (Debian: apt-get install lammps); skipping the LAMMPS comparison." >&2
  exit 0
fi
if ! "$PY" -c 'import h5py' >/dev/null 2>&1; then
  echo "lammps-cooling: $PY with h5py not found (Debian: apt-get install python3-h5py); skipping." >&2
  exit 0
fi
if [[ ! -x $worker ]]; then echo "lammps-cooling: no wetbed-worker at $worker (build first, or --worker)" >&2; exit 2; fi
peers=()
for e in $engines; do
  case "$e" in
    lammps|lammps-granular) peers+=("$e") ;;
    liggghts)
      if command -v "$LIGGGHTS" >/dev/null 2>&1; then peers+=(liggghts)
      else echo "lammps-cooling: '$LIGGGHTS' not found (Debian: apt-get install liggghts); skipping LIGGGHTS." >&2; fi ;;
    *) echo "lammps-cooling: --engines: unknown engine '$e' (lammps, liggghts, lammps-granular)" >&2; exit 2 ;;
  esac
done
for f in $frictions; do
  [[ $f == on || $f == off ]] || { echo "lammps-cooling: --friction: '$f' is neither on nor off" >&2; exit 2; }
done
read -r Lx Ly Lz <<<"$box"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
runs=$work/runs.jsonl
: > "$runs"

# Table 1, as wetbed's defaults (the scene files below set none of them).
dp=1.45e-4 rho=1600 kn=2.05 kt=0.586 gamma=3.43e-6 mu=0.5 dt=1e-6 skin=3.625e-5
steps=$(awk -v t="$t_end" -v dt="$dt" 'BEGIN { printf "%d", t / dt + 0.5 }')
gamma_rate=$(awk -v g="$gamma" -v dp="$dp" -v rho="$rho" 'BEGIN {
  pi = atan2(0, -1); m = rho * pi / 6 * dp^3; printf "%.10g", g / (m / 2) }')

scene_file() {  # $1 = file, $2 = seed, $3 = on|off, $4 = t_end
  cat > "$1" <<TOML
preset = "homogeneous-cooling"
Lx = $Lx
Ly = $Ly
Lz = $Lz
phi = $phi
rms_velocity = 0.1
seed = $2
friction = $([[ $3 == on ]] && echo true || echo false)
t_end = $4
output_every = 1000
TOML
}

# Ratios of a wetbed result: first and last time-series sample.
wetbed_ratios() {  # $1 = result
  "$PY" - "$1" <<'PY'
import sys, h5py
with h5py.File(sys.argv[1], "r") as f:
    ts = f["timeseries"]
    ke, rot = ts["kinetic_energy"][:], ts["rotational_energy"][:]
    print(len(f["final/position"]), ke[-1] / ke[0], (ke[-1] + rot[-1]) / (ke[0] + rot[0]), rot[-1] / ke[-1])
PY
}

# The one-step wetbed result as a data file for atom_style sphere (LAMMPS)
# and granular (LIGGGHTS), which read the same columns; positions wrapped.
write_data() {  # $1 = result, $2 = data file
  "$PY" - "$1" "$2" "$Lx" "$Ly" "$Lz" <<'PY'
import sys, h5py, numpy as np
res, out, L = sys.argv[1], sys.argv[2], np.array([float(a) for a in sys.argv[3:6]])
with h5py.File(res, "r") as f:
    x, v, w = (np.asarray(f["final/" + k], dtype=float) for k in ("position", "velocity", "angular_velocity"))
x = np.mod(x, L)
x[x >= L] = 0.0
with open(out, "w") as o:
    o.write("wetbed cooling start from %s\n\n%d atoms\n1 atom types\n" % (res, len(x)))
    for d, a in zip(L, "xyz"):
        o.write("0 %.17g %slo %shi\n" % (d, a, a))
    o.write("\nAtoms\n\n")
    for i, p in enumerate(x):
        o.write("%d 1 1.45e-4 1600 %.17g %.17g %.17g\n" % (i + 1, *p))
    o.write("\nVelocities\n\n")
    for i in range(len(x)):
        o.write("%d %.17g %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, *v[i], *w[i]))
PY
}

lammps_input() {  # $1 = friction coefficient, $2 = steps, $3 = lammps|lammps-granular
  local pair="pair_style      gran/hooke/history $kn $kt $gamma_rate $gamma_rate $1 1
pair_coeff      * *"
  [[ $3 == lammps-granular ]] && pair="pair_style      granular
pair_coeff      * * hooke $kn $gamma tangential linear_history $kt 1.0 $1 damping velocity"
  lammps_deck atoms.data "$skin" "$dt" "$pair"
  cat <<IN
compute         ke all ke
compute         rot all erotate/sphere
thermo_style    custom step c_ke c_rot
thermo_modify   format float %.17g
thermo          $2
run             $2
IN
}

liggghts_input() {  # $1 = friction coefficient, $2 = steps
  liggghts_deck atoms.data "$skin" "$dt" "$kn" "$kt" "$gamma" "$gamma" "$1" \
    "hooke/stiffness tangential history absolute_damping on tangential_damping on limitForce off"
  cat <<IN
compute         ke all ke
compute         rot all erotate/sphere
thermo_style    custom step c_ke c_rot
thermo_modify   format float %.17g
thermo          $2
run             $2
IN
}

# The thermo lines "step ke rot" of steps 0 and N of a peer run's output.
peer_ratios() {  # $1 = output, $2 = steps
  awk -v n="$2" '$1 == "Step" { on = 1; next } on && $1 == "0" && NF == 3 { k0 = $2; r0 = $3 }
    on && $1 == n && NF == 3 { k1 = $2; r1 = $3; on = 0 }
    END { if (k0 == "" || k1 == "") exit 1; printf "%.10g %.10g %.10g\n", k1 / k0, (k1 + r1) / (k0 + r0), r1 / k1 }' "$1"
}

emit() {  # code friction seed particles steps ke_ratio total_ratio rot_over_trans wall
  printf '{"code": "%s", "friction": %s, "seed": %s, "particles": %s, "steps": %s, "ke_ratio": %.6f, "total_ratio": %.6f, "rot_over_trans": %.6f, "wall_s": %.1f}\n' \
    "$1" "$([[ $2 == on ]] && echo true || echo false)" "$3" "$4" "$5" "$6" "$7" "$8" "$9" | tee -a "$runs"
}

export OMP_NUM_THREADS=1
for fr in $frictions; do
  mu_run=$([[ $fr == on ]] && echo "$mu" || echo 0)
  for seed in $seeds; do
    dir=$work/$fr-$seed
    mkdir -p "$dir"
    scene_file "$dir/full.toml" "$seed" "$fr" "$t_end"
    scene_file "$dir/start.toml" "$seed" "$fr" "$dt"
    t0=$(date +%s.%N)
    if ! "$worker" run "$dir/full.toml" --out "$dir/full.h5" --threads "$threads" > "$dir/w.txt" 2>&1; then
      echo "lammps-cooling: wetbed failed, last output:" >&2; tail -n 20 "$dir/w.txt" >&2; exit 1
    fi
    wall=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { print b - a }')
    read -r n ke tot rot < <(wetbed_ratios "$dir/full.h5")
    emit wetbed "$fr" "$seed" "$n" "$steps" "$ke" "$tot" "$rot" "$wall"
    "$worker" run "$dir/start.toml" --out "$dir/start.h5" --threads "$threads" > "$dir/w1.txt" 2>&1 ||
      { echo "lammps-cooling: wetbed start run failed:" >&2; tail -n 20 "$dir/w1.txt" >&2; exit 1; }
    write_data "$dir/start.h5" "$dir/atoms.data"
    for peer in "${peers[@]}"; do
      if [[ $peer == lammps* ]]; then
        lammps_input "$mu_run" $((steps - 1)) "$peer" > "$dir/in.$peer"
        cmd=("$LMP" -nocite -log none -in "in.$peer")
      else
        liggghts_input "$mu_run" $((steps - 1)) > "$dir/in.$peer"
        cmd=("$LIGGGHTS" -log none -in "in.$peer")
      fi
      t0=$(date +%s.%N)
      if ! (cd "$dir" && "${cmd[@]}" > "out.$peer" 2>&1); then
        echo "lammps-cooling: $peer failed, last output:" >&2; tail -n 20 "$dir/out.$peer" >&2; exit 1
      fi
      wall=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { print b - a }')
      read -r ke tot rot < <(peer_ratios "$dir/out.$peer" $((steps - 1))) ||
        { echo "lammps-cooling: no energies in $peer's output" >&2; exit 1; }
      emit "$peer" "$fr" "$seed" "$n" "$steps" "$ke" "$tot" "$rot" "$wall"
    done
  done
done

# Means over seeds, each peer against wetbed.
"$PY" - "$runs" "$tolerance" <<'PY'
import json, sys
runs = [json.loads(l) for l in open(sys.argv[1])]
tol = float(sys.argv[2])
bad = 0
mean = lambda xs: sum(xs) / len(xs)
for fr in sorted({r["friction"] for r in runs}, reverse=True):
    ours = [r["ke_ratio"] for r in runs if r["code"] == "wetbed" and r["friction"] == fr]
    for peer in sorted({r["code"] for r in runs} - {"wetbed"}):
        theirs = [r["ke_ratio"] for r in runs if r["code"] == peer and r["friction"] == fr]
        rel = mean(ours) / mean(theirs) - 1
        bad += abs(rel) > tol
        print(json.dumps({"compare": peer, "friction": fr, "seeds": len(ours),
                          "wetbed_ke_ratio": round(mean(ours), 6), "engine_ke_ratio": round(mean(theirs), 6),
                          "rel_diff": round(rel, 6), "within": abs(rel) <= tol}))
sys.exit(1 if bad else 0)
PY
