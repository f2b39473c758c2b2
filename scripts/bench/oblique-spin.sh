#!/usr/bin/env bash
# The spin an oblique dry impact leaves, in wetbed, LAMMPS and (when
# installed) LIGGGHTS, from the same start. If lmp is missing we say so and
# exit 0 (an optional comparison, as lammps-dem.sh).
#
# Start: the `binary-collision` preset's pair, Table 1 particles in a 3 mm
# periodic cube, centres along x around the box centre, surfaces 0.01 dp
# apart, relative velocity of particle 1 to 2 (+normal_speed, +tangential_speed,
# 0), each particle carrying half, no spin. Contacts as in lammps-cooling.sh
# (LAMMPS gran/hooke/history, lever arm the radius; LIGGGHTS hooke/stiffness
# with tangential history, lever arm dist/2). Each engine runs 400 steps of
# 1e-6 s (the contact lasts about 80); printed: the z spin of particle 1
# (rad/s) and its velocity after the impact.
set -euo pipefail
# shellcheck source=scripts/bench/peer-decks.sh
source "$(dirname "$0")/peer-decks.sh"

here=$(cd "$(dirname "$0")" && pwd)
worker=${WETBED_WORKER:-$here/../../build/bin/wetbed-worker}
vn=0.1 speeds="0.01 0.05 0.1"

usage() {
  cat <<USAGE
usage: $0 [--worker PATH] [--normal-speed VN] [--tangential-speeds "0.01 0.05 0.1"]
Prints {"code", "normal_speed", "tangential_speed", "spin_z", "vx", "vy"} per engine and speed.
USAGE
}
while [[ $# -gt 0 ]]; do
  case "$1" in
    --worker) worker=$2; shift 2 ;;
    --normal-speed) vn=$2; shift 2 ;;
    --tangential-speeds) speeds=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
  esac
done

LMP=${LMP:-lmp}
LIGGGHTS=${LIGGGHTS:-liggghts}
PY=/usr/bin/python3
if ! command -v "$LMP" >/dev/null 2>&1; then
  echo "oblique-spin: '$LMP' not found (Debian: apt-get install lammps); skipping the comparison." >&2
  exit 0
fi
if [[ ! -x $worker ]]; then echo "oblique-spin: no wetbed-worker at $worker (build first, or --worker)" >&2; exit 2; fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

gamma_rate=$(awk 'BEGIN { pi = atan2(0, -1); m = 1600 * pi / 6 * 1.45e-4^3; printf "%.10g", 3.43e-6 / (m / 2) }')

line() {  # code vt spin vx vy
  printf '{"code": "%s", "normal_speed": %s, "tangential_speed": %s, "spin_z": %.6g, "vx": %.6g, "vy": %.6g}\n' \
    "$1" "$vn" "$2" "$3" "$4" "$5"
}

for vt in $speeds; do
  printf 'preset = "binary-collision"\nnormal_speed = %s\ntangential_speed = %s\n' "$vn" "$vt" > "$work/pair.toml"
  "$worker" run "$work/pair.toml" --out "$work/pair.h5" > "$work/w.txt" 2>&1 ||
    { echo "oblique-spin: wetbed failed:" >&2; tail -n 20 "$work/w.txt" >&2; exit 1; }
  read -r w vx vy < <("$PY" -c '
import sys, h5py
with h5py.File(sys.argv[1], "r") as f:
    w, v = f["final/angular_velocity"][0], f["final/velocity"][0]
print(w[2], v[0], v[1])' "$work/pair.h5")
  line wetbed "$vt" "$w" "$vx" "$vy"

  awk -v vn="$vn" -v vt="$vt" 'BEGIN { dp = 1.45e-4
    print "oblique pair\n\n2 atoms\n1 atom types\n0 0.003 xlo xhi\n0 0.003 ylo yhi\n0 0.003 zlo zhi\n\nAtoms\n"
    printf "1 1 1.45e-4 1600 %.17g 0.0015 0.0015\n2 1 1.45e-4 1600 %.17g 0.0015 0.0015\n", 0.0015 - 0.505 * dp, 0.0015 + 0.505 * dp
    printf "\nVelocities\n\n1 %.17g %.17g 0 0 0 0\n2 %.17g %.17g 0 0 0 0\n", vn / 2, vt / 2, -vn / 2, -vt / 2 }' > "$work/pair.data"
  {
    lammps_deck pair.data 3.625e-5 1e-6 "pair_style gran/hooke/history 2.05 0.586 $gamma_rate $gamma_rate 0.5 1
pair_coeff * *"
    cat <<IN
thermo 0
run 400
write_dump all custom lammps.dump id vx vy omegaz modify format float %.17g
IN
  } > "$work/in.lammps"
  (cd "$work" && "$LMP" -nocite -log none -in in.lammps > out.lammps 2>&1) ||
    { echo "oblique-spin: lmp failed:" >&2; tail -n 20 "$work/out.lammps" >&2; exit 1; }
  read -r _ vx vy w < <(grep '^1 ' "$work/lammps.dump")
  line lammps "$vt" "$w" "$vx" "$vy"

  if command -v "$LIGGGHTS" >/dev/null 2>&1; then
    {
      liggghts_deck pair.data 3.625e-5 1e-6 2.05 0.586 3.43e-6 3.43e-6 0.5 \
        "hooke/stiffness tangential history absolute_damping on tangential_damping on limitForce off"
      cat <<IN
thermo 0
run 400
dump d all custom 1 liggghts.dump id vx vy omegaz
dump_modify d format "%d %.17g %.17g %.17g"
run 0
IN
    } > "$work/in.liggghts"
    (cd "$work" && "$LIGGGHTS" -log none -in in.liggghts > out.liggghts 2>&1) ||
      { echo "oblique-spin: liggghts failed:" >&2; tail -n 20 "$work/out.liggghts" >&2; exit 1; }
    read -r _ vx vy w < <(grep '^1 ' "$work/liggghts.dump" | tail -n 1)
    line liggghts "$vt" "$w" "$vx" "$vy"
  fi
done
